"""One closed-loop step (measurement → UKF → controller → torque) and the in-process runner.

Timing of step k (period δt, DESIGN.md "Data flow"): the plant reports ``y_k`` at ``t_k``; the
filter predicts with the torque applied over ``[t_{k−1}, t_k]`` (no prediction at k = 0) and
updates with ``y_k``; the controller computes ``τ_k`` from the estimate and the reference at
``t_k``; the plant applies ``τ_k`` over ``[t_k, t_{k+1}]``. The estimator node runs the same
:class:`~slip_ukf_ros.core.engine.StepEngine` that :class:`EstimatorStep` wraps, the controller
node the same :class:`ControllerStep`, and the plant node the same torque rule
(:mod:`slip_ukf_ros.core.torques`: clamp to ``effort_limit``; which torque the filter sees), so
both give the same numbers. With ``wire=True`` (``slip-ukf-sim``) :func:`run_closed_loop` also
hands each step the numbers exactly as the node suite's messages carry them (:func:`received_pose`,
:func:`stamp_time`): every yaw through a quaternion, the reference evaluated at the step's
integer-nanosecond stamp; then the node suite and the simulator agree bit for bit up to the
arithmetic of the compiled kernels (docs/equivalence.md).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from slip_ukf_ros.core.angles import wire_yaw
from slip_ukf_ros.core.compensation import shaped_slip
from slip_ukf_ros.core.control import BacksteppingController, ControlOutput
from slip_ukf_ros.core.divergence import StopRun, truncated
from slip_ukf_ros.core.ekf import SlipEKF
from slip_ukf_ros.core.engine import ALL_ROWS, Measurement, StepEngine
from slip_ukf_ros.core.load_filter import load_estimate, log_load_states
from slip_ukf_ros.core.lowpass import LowPass
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.torques import filter_uses_applied, plant_torque
from slip_ukf_ros.core.trajectory import Reference
from slip_ukf_ros.core.ukf import SlipUKF


class PlantLike(Protocol):
    dt: float

    def reset(self) -> Any: ...
    def step(self, axle_torque: np.ndarray) -> Any: ...


def received_pose(pose: np.ndarray) -> np.ndarray:
    """A copy of ``pose`` (x, y, θ, ...) with θ as a pose message carries it: through the
    quaternion of ``/odom``, ``/slip_ukf/odom`` and ``/reference`` (:func:`~slip_ukf_ros.core.angles.wire_yaw`)."""
    out = np.array(pose, dtype=float)
    out[2] = wire_yaw(float(out[2]))
    return out


def stamp_time(t: float) -> float:
    """Time ``t`` (s) as a node reads it from a header stamp: rounded to integer nanoseconds
    (``msgs.to_ns``), then seconds (``stamp * 1e-9``), as the trajectory node evaluates the reference."""
    return int(round(float(t) * 1e9)) * 1e-9


@dataclass
class EstimatorStep:
    """The estimator's work at one step, through the :class:`~slip_ukf_ros.core.engine.StepEngine`
    the nodes use: step k is stamped k·δt; the torque pair given with it is in force from step
    k − 1 on; the engine predicts with it to t_k (none at k = 0) and updates with all of ``y_k``."""

    filter: SlipUKF | SlipEKF
    dt: float
    step_times: list[float] = field(default_factory=list)
    engine: StepEngine | None = None
    k: int = 0
    rows: int = 0  # rows of y the last step's update measured (the NIS's degrees of freedom)
    #: ``estimator.torque_source`` (core/torques.py): which torque the runner hands the filter
    torque_source: str = "auto"
    #: whether the NIS gate rejected the last step's measurement
    gated: bool = False

    @property
    def started(self) -> bool:
        return self.k > 0

    @property
    def ukf(self) -> SlipUKF | SlipEKF:
        """Another name of :attr:`filter` (it may hold an EKF), for callers that read ``ukf``."""
        return self.filter

    def __call__(self, y: np.ndarray, axle_prev: np.ndarray, params: RobotParams) -> float:
        """Process measurement ``y`` given the axle torque (N·m) applied since the last one; return NIS."""
        tic = time.perf_counter()
        if self.engine is None:
            self.engine = StepEngine(self.filter.batch, self.dt)
        engine = self.engine
        stamp = self.k * engine.dt_ns
        if self.k:
            engine.add_torque(stamp - engine.dt_ns, axle_prev)
        step = engine.apply(stamp, [Measurement(stamp, ALL_ROWS, y, params)])
        self.rows = len(step.rows)
        self.gated = bool(step.gated[0])
        self.k += 1
        self.step_times.append(time.perf_counter() - tic)
        return float(step.nis[0])


@dataclass
class ControllerStep:
    """The controller's work at one step: choose the state and slip it acts on, compute τ_k."""

    controller: BacksteppingController
    reference: Reference
    compensation: str = "estimate"
    feedback: str = "estimate"
    compensation_knee: float = 1.0  # core/compensation.py: slip shaped past the knee (≥ 1: unchanged)
    oracle_filter_tau: float = 0.0  # s, low-pass of the true slip fed to the oracle (0: none)
    load_compensation: bool = False  # feed the load estimate handed to __call__ forward (core/compensation.py)
    load_filter_tau: float = 0.1  # s, low-pass of the load estimate before it is fed forward (0: none)
    #: ``(q_r, v_r, ω_r)`` of the last call (the runner logs it without a second look-up)
    last_reference: tuple[np.ndarray, float, float] | None = None

    def __post_init__(self) -> None:
        self.oracle = LowPass(self.oracle_filter_tau, self.controller.dt)
        self.load_filter = LowPass(self.load_filter_tau, self.controller.dt)

    def __call__(
        self,
        t: float,
        x_hat: np.ndarray,
        y: np.ndarray,
        slip_true: np.ndarray | None,
        params: RobotParams,
        reference: tuple[np.ndarray, float, float] | None = None,
        load: np.ndarray | None = None,
    ) -> ControlOutput:
        """τ_k at time ``t`` (s) against ``self.reference.at(t)``, or ``reference`` = (q_r, v_r, ω_r)
        where the caller has it (as received on ``/reference``); ``load`` (F in N, M in N·m) is fed
        forward when ``load_compensation`` is on."""
        q_r, v_r, w_r = self.last_reference = self.reference.at(t) if reference is None else reference
        state = x_hat if self.feedback == "estimate" else y
        if self.compensation == "estimate":
            slip = x_hat[5:7]
        elif self.compensation == "truth":
            slip = self.oracle(np.zeros(2) if slip_true is None else slip_true)
        else:
            slip = np.zeros(2)
        if self.compensation_knee < 1.0:
            slip = shaped_slip(slip, self.compensation_knee)
        load = self.load_filter(load) if self.load_compensation and load is not None else None
        return self.controller.compute(params, state[:3], state[3:5], slip, q_r, v_r, w_r, load)


@dataclass
class RunLog:
    """Time series of an in-process run, one row per step k = 0 … K (K plant steps)."""

    t: np.ndarray
    measurement: np.ndarray
    x_hat: np.ndarray
    P: np.ndarray
    nis: np.ndarray
    gated: np.ndarray  # the NIS gate rejected step k's measurement (bool)
    reference: np.ndarray  # (x_r, y_r, θ_r, v_r, ω_r) as the trajectory computes it (before /reference)
    error: np.ndarray
    axle: np.ndarray
    applied: np.ndarray  # the axle torques the plant integrated over [t_k, t_{k+1}] (row K: zeros)
    pose: np.ndarray
    twist: np.ndarray
    wheel_speed: np.ndarray
    slip: np.ndarray
    slip_valid: np.ndarray
    slip_velocity: np.ndarray
    mass: np.ndarray
    yaw_inertia: np.ndarray
    repairs: int = 0
    saturated_steps: int = 0
    ukf_step_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    wall_s: float = 0.0
    nis_dof: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=int))  # rows per update
    #: the base's sensor readings (core/readings.py) when sensors are on; None otherwise
    readings: list | None = None
    #: with load states (core/load_filter.py): (F, M) per step (N, N·m) and the filter's full P
    load: np.ndarray | None = None
    P_full: np.ndarray | None = None

    @classmethod
    def allocate(cls, rows: int) -> RunLog:
        z = np.zeros
        return cls(
            t=z(rows),
            measurement=z((rows, 5)),
            x_hat=z((rows, 7)),
            P=z((rows, 7, 7)),
            nis=z(rows),
            gated=np.zeros(rows, dtype=bool),
            reference=z((rows, 5)),
            error=z((rows, 3)),
            axle=z((rows, 2)),
            applied=z((rows, 2)),
            pose=z((rows, 3)),
            twist=z((rows, 2)),
            wheel_speed=z((rows, 2)),
            slip=z((rows, 2)),
            slip_valid=np.zeros((rows, 2), dtype=bool),
            slip_velocity=z((rows, 2)),
            mass=z(rows),
            yaw_inertia=z(rows),
            nis_dof=np.full(rows, 5),
        )


def run_closed_loop(
    plant: PlantLike,
    estimator: EstimatorStep,
    control: ControllerStep,
    steps: int,
    sensor: Callable[[np.ndarray], np.ndarray] | None = None,
    wire: bool = False,
) -> RunLog:
    """Run ``steps`` plant steps in one process; log every step k = 0 … steps.

    The plant integrates the command through the plant node's rule (:func:`core.torques.plant_torque`
    with the plant's ``effort_limit``); the filter predicts with that applied torque or the command
    as ``estimator.torque_source`` says (:func:`core.torques.filter_uses_applied`: ``auto`` is the
    applied one, which this plant always reports). ``sensor`` maps the plant's measurement to what
    the estimator receives (default: unchanged); ``wire`` hands the estimator and the controller
    every number as the node suite's messages carry it (:func:`received_pose`, :func:`stamp_time`;
    ``sensor`` is then not used). The log keeps the plant's measurement. A plant whose ``step``
    raises :class:`~slip_ukf_ros.core.divergence.StopRun` ends the run: the log keeps rows 0 … k.
    """
    log = RunLog.allocate(steps + 1)
    limit = float(getattr(plant, "effort_limit", math.inf))
    uses_applied = filter_uses_applied(estimator.torque_source)
    tic = time.perf_counter()
    sample = plant.reset()
    held = filter_axle = np.zeros(2)
    for k in range(steps + 1):
        y = sample.measurement
        y_in = received_pose(y) if wire else (y if sensor is None else sensor(y))
        nis = estimator(y_in, filter_axle, sample.model)
        filt = estimator.filter
        truth = np.where(sample.slip_valid, sample.slip, 0.0)
        load = load_estimate(filt) if control.load_compensation else None
        if wire:
            t = stamp_time(sample.t)
            reference = control.reference.at(t)  # logged as the trajectory computes it (the writer wires it)
            q_r, v_r, w_r = reference
            out = control(t, received_pose(filt.x), y_in, truth, sample.model, (received_pose(q_r), v_r, w_r), load)
        else:
            out = control(sample.t, filt.x, y, truth, sample.model, load=load)
            reference = control.last_reference
        _log_step(log, k, sample, filt, nis, out, reference, estimator)
        if k < steps:
            applied = plant_torque(out.axle, held, limit)[0]
            log.applied[k] = held = applied
            try:
                sample = plant.step(applied)
            except StopRun:  # the plant's new state diverged (core/divergence.py): the run ends at step k
                truncated(log, k + 1)
                break
            filter_axle = applied if uses_applied else out.axle
    log.wall_s = time.perf_counter() - tic
    log.repairs = estimator.filter.repairs
    log.ukf_step_s = np.asarray(estimator.step_times)
    return log


def _log_step(
    log: RunLog,
    k: int,
    sample: Any,
    filt: Any,
    nis: float,
    out: ControlOutput,
    reference: tuple[np.ndarray, float, float] | None,
    filt_step: Any = None,
) -> None:
    """Row k of ``log``: the plant's sample, the estimate, the controller's output and reference."""
    q_r, v_r, w_r = reference  # type: ignore[misc]
    log.t[k] = sample.t
    log.measurement[k] = sample.measurement
    log.x_hat[k] = filt.x
    log.P[k] = filt.P
    log.nis[k] = nis
    log.gated[k] = getattr(filt_step, "gated", False)
    log.nis_dof[k] = getattr(filt_step, "rows", 5)
    log.reference[k, :3], log.reference[k, 3], log.reference[k, 4] = q_r, v_r, w_r
    log.error[k] = out.e
    log.axle[k] = out.axle
    log.pose[k], log.twist[k], log.wheel_speed[k] = sample.pose, sample.twist, sample.wheel_speed
    log.slip[k], log.slip_valid[k], log.slip_velocity[k] = sample.slip, sample.slip_valid, sample.slip_velocity
    log.mass[k], log.yaw_inertia[k] = sample.model.m, sample.model.I
    log.saturated_steps += out.saturated
    log_load_states(log, k, filt)
