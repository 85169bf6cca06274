"""The fusion estimator in one process: readings of a plant's sensors through the StepEngine.

:class:`FusionEstimatorStep` is called like :class:`~slip_ukf_ros.core.loop.EstimatorStep` by
:func:`~slip_ukf_ros.core.loop.run_closed_loop` (step k stamped k·δt, the torque pair given with
it in force from step k − 1 on), but what it fuses are :class:`~slip_ukf_ros.core.readings.SensorReading`
s handed to :meth:`FusionEstimatorStep.feed` (:class:`ReadingPlant` does that for every plant
sample): each is queued when it *arrives* (``arrival_ns``) and applied at its *stamp*, so a late
localization pose rewinds the filter through the engine's history and is replayed in order. After
the readings up to t_k the filter is predicted to t_k (a prediction-only step where no reading is
stamped t_k), which is the estimate the controller acts on.

Which readings are fused: ``wheel_speeds`` always (``joint_states``), the others as the declared
inputs say (:mod:`slip_ukf_ros.core.fusion_inputs`): ``imu`` → ``imu0``, ``encoder_odom`` →
``odom0``, ``loc_pose`` → a ``pose0`` in ``map``, ``mocap_pose`` → a ``pose0`` in ``odom``.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slip_ukf_ros.core.engine import Measurement, Step, StepEngine
from slip_ukf_ros.core.fusion import FusionUKF
from slip_ukf_ros.core.fusion_inputs import InputSpec, layout_for, to_measurement
from slip_ukf_ros.core.fusion_model import WHEEL_ROWS
from slip_ukf_ros.core.kalman import SingleFilter, UKFSettings
from slip_ukf_ros.core.load_model import is_load_model, load_noise
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.readings import SensorReading

#: history kept when a pose input is declared and ``estimator.history_length`` is 0, s
POSE_HISTORY_S = 1.0
_KIND_INPUT = {
    "imu": ("imu0", ""),
    "encoder_odom": ("odom0", ""),
    "loc_pose": ("pose0", "map"),
    "mocap_pose": ("pose0", "odom"),
}


def _updates(step: Step) -> list[tuple[tuple[int, ...], float]]:
    """``(rows, NIS)`` of every update one engine step made: each reading of a fused step
    (``Step.parts``), else the step's own update (NaN: gated or masked)."""
    parts = step.parts or ([(step.rows, step.nis, step.gated)] if step.rows else [])
    return [(tuple(rows), float(nis[0])) for rows, nis, _gated in parts]


def step_nis(step: Step) -> tuple[float, int]:
    """The NIS of one step as ``/slip_ukf/nis`` carries it: the sum over its updates that count
    (finite) and their rows; each is χ²(rows) for a consistent filter, so the sum is χ²(Σ rows).
    A step none of whose updates counts: its own NIS (NaN) and rows."""
    counted = [(rows, nis) for rows, nis in _updates(step) if np.isfinite(nis)]
    if not counted:
        return float(step.nis[0]), len(step.rows)
    return float(sum(nis for _, nis in counted)), sum(len(rows) for rows, _ in counted)


@dataclass
class UpdateLedger:
    """Every update of a run once, keyed by stamp and rows: a rewind replays updates already made
    (their NIS is not counted again) and may bring a late reading's update inside a replayed step
    (it is counted then). ``keep_ns``: forget keys that far behind the newest (a node; None: keep all)."""

    keep_ns: int | None = None
    seen: set[tuple[int, tuple[int, ...]]] = field(default_factory=set)
    newest_ns: int = 0

    def new(self, step: Step) -> list[tuple[float, int]]:
        """``(NIS, rows)`` of the step's updates not seen before (NaN: gated or masked)."""
        out = []
        for rows, nis in _updates(step):
            key = (step.stamp_ns, rows)
            if key not in self.seen:
                self.seen.add(key)
                out.append((nis, len(rows)))
        self.newest_ns = max(self.newest_ns, step.stamp_ns)
        if self.keep_ns is not None and len(self.seen) > 10_000:
            self.seen = {k for k in self.seen if k[0] >= self.newest_ns - self.keep_ns}
        return out


@dataclass
class FusionPrior:
    """Prior and random walks of the extra states: gyro bias (rad/s; rad/s/√s) and map → odom
    offset (m, m, rad; per √s)."""

    bias_std: float = 0.01
    bias_walk: float = 1e-4
    offset_std: tuple[float, float, float] = (1.0, 1.0, 0.5)
    offset_walk: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)


def build_filter(
    est: dict[str, Any], params: RobotParams, inputs: list[InputSpec], x0: np.ndarray, dt: float, prior: FusionPrior
) -> FusionUKF:
    """The fusion UKF for the declared ``inputs``: the seven states' Q, P0 from the ``estimator``
    section, the extra states' from ``prior`` (random walks as variance per ``dt``)."""
    layout = dataclasses.replace(layout_for(inputs), load=is_load_model(est))
    q = list(est["q_diag"])
    p0 = list(est["p0_diag"])
    x = list(x0)
    if layout.gyro_bias:
        q.append(prior.bias_walk**2 * dt)
        p0.append(prior.bias_std**2)
        x.append(0.0)
    if layout.map_offset:
        q.extend(w**2 * dt for w in prior.offset_walk)
        p0.extend(s**2 for s in prior.offset_std)
        x.extend([0.0, 0.0, 0.0])
    if layout.load:  # the load (F, M) last (core/load_model.py)
        q_load, p_load = load_noise(est, dt)
        q, p0, x = q + list(q_load), p0 + list(p_load), x + [0.0, 0.0]
    settings = UKFSettings(
        alpha=est["alpha"],
        beta=est["beta"],
        kappa=est["kappa"],
        Q=np.diag(q),
        R=np.diag(est["r_diag"]),
        slip_bounds=tuple(est["slip_bounds"]),
    )
    return FusionUKF(params, settings, layout, np.array(x)[None], np.diag(p0)[None])


class FusionView(SingleFilter):
    """The fusion filter as the closed loop reads it: ``x`` and ``P`` of the seven slip states
    (the controller and the log); ``batch`` holds all of them."""

    def __init__(self, batch: FusionUKF) -> None:
        self.batch = batch

    @property
    def x(self) -> np.ndarray:
        return self.batch.x[0, :7]

    @property
    def P(self) -> np.ndarray:
        return self.batch.P[0, :7, :7]


@dataclass
class FusionEstimatorStep:
    """The estimator's work at step k on fused readings (see the module docstring)."""

    filter: FusionView
    dt: float
    inputs: list[InputSpec]
    history_s: float = 0.0
    step_times: list[float] = field(default_factory=list)
    steps: list[Step] = field(default_factory=list)
    k: int = 0
    engine: StepEngine | None = None
    #: ``estimator.torque_source`` (core/torques.py): which torque the runner hands the filter
    torque_source: str = "auto"
    #: rows of the newest update of the last step (its NIS's degrees of freedom); 0: none
    rows: int = 0
    #: whether the gate rejected the last step's newest reading
    gated: bool = False
    #: every update's ``(NIS, rows)`` once (:class:`UpdateLedger`): the run's consistency
    #: (``RunSeries.update_nis``)
    updates: list[tuple[float, int]] = field(default_factory=list)
    _ledger: UpdateLedger = field(default_factory=UpdateLedger)
    _queue: list = field(default_factory=list)
    _seq: Any = field(default_factory=itertools.count)

    def __post_init__(self) -> None:
        by_name = {s.name: s for s in self.inputs}
        self._route = {
            kind: by_name.get(name)
            for kind, (name, frame) in _KIND_INPUT.items()
            if name in by_name and (not frame or by_name[name].frame == frame)
        }
        history = self.history_s or (POSE_HISTORY_S if "pose0" in by_name else 0.0)
        self.engine = StepEngine(self.filter.batch, self.dt, int(round(history * 1e9)))
        #: NIS threshold per input: its rejection threshold (a Mahalanobis distance) squared
        self._gates = {s.name: s.rejection_threshold**2 for s in self.inputs}

    def feed(self, readings: list[SensorReading]) -> None:
        """Hand over readings; each waits until the loop's time reaches its arrival."""
        for r in readings:
            heapq.heappush(self._queue, (r.arrival_ns, next(self._seq), r))

    def _measurement(self, r: SensorReading):
        if r.kind == "wheel_speeds":
            return Measurement(r.stamp_ns, WHEEL_ROWS, np.asarray(r.values, dtype=float))  # R: r_diag[3:5]
        spec = self._route.get(r.kind)
        if spec is None:
            return None
        m = to_measurement(spec, r, self.filter.params)
        if m is not None and np.isfinite(self._gates[spec.name]):
            m = Measurement(m.stamp_ns, m.rows, m.values, m.params, m.cov, self._gates[spec.name])
        return m

    def update_nis(self) -> tuple[np.ndarray, np.ndarray]:
        """NIS and rows of every update of the run (:attr:`updates`) as arrays."""
        nis = np.array([n for n, _ in self.updates], dtype=float)
        return nis, np.array([m for _, m in self.updates], dtype=int)

    def __call__(self, y: np.ndarray, axle_prev: np.ndarray, params: RobotParams) -> float:
        """Fuse what has arrived by t_k, predict to t_k; return the NIS of the newest update (every
        update's: :attr:`updates`)."""
        tic = time.perf_counter()
        engine = self.engine
        assert engine is not None
        stamp = self.k * engine.dt_ns
        if self.k:
            engine.add_torque(stamp - engine.dt_ns, axle_prev)
        while self._queue and self._queue[0][0] <= stamp:
            m = self._measurement(heapq.heappop(self._queue)[2])
            if m is not None:
                engine.add(Measurement(m.stamp_ns, m.rows, m.values, params, m.cov, m.gate))
        out = engine.process(until_ns=stamp)
        if engine.stamp_ns is None or engine.stamp_ns < stamp:
            out.append(engine.apply(stamp, []))
        self.steps.extend(out)
        for step in out:
            self.updates.extend(u for u in self._ledger.new(step) if np.isfinite(u[0]))
        self.k += 1
        self.step_times.append(time.perf_counter() - tic)
        updated = [s for s in out if not np.isnan(s.nis[0])]
        self.rows = len(updated[-1].rows) if updated else 0
        self.gated = bool(out[-1].gated[0]) if out else False
        return float(updated[-1].nis[0]) if updated else float("nan")


class ReadingPlant:
    """A plant whose samples' sensor readings go to a :class:`FusionEstimatorStep` as they are made.

    ``source(sample)`` gives the readings of one sample (the plant's sensors); :attr:`sensed` is
    the plant stepped (a :class:`~slip_ukf_ros.plants.sensors.SensedPlant` in ``slip-ukf-sim``:
    its readings go to run.mcap)."""

    def __init__(
        self, plant: Any, estimator: FusionEstimatorStep, source: Callable[[Any], list[SensorReading]]
    ) -> None:
        self.plant, self.estimator, self.source = plant, estimator, source
        self.dt = plant.dt

    @property
    def sensed(self) -> Any:
        """The plant whose samples (and sensor readings) this one hands on."""
        return self.plant

    def reset(self) -> Any:
        sample = self.plant.reset()
        self.estimator.feed(self.source(sample))
        return sample

    def step(self, axle_torque: np.ndarray) -> Any:
        sample = self.plant.step(axle_torque)
        self.estimator.feed(self.source(sample))
        return sample

    def close(self) -> None:
        self.plant.close()
