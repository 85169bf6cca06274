"""``slip-ukf-reestimate`` on the bag of a fused run (``estimator.odom0``/``imu0``/``pose0`` declared).

The fusion estimator (:func:`~slip_ukf_ros.compose.fusion_sim.make_fusion_step`, its seven states started
from the second stream of ``factory.random_streams(seed)`` as the run's) is run again on the bag's
recorded inputs, each given to it as the run gave it:

- the wheel speeds of ``/joint_states`` and the mocap-like pose of ``/odom`` at each step stamp t_k;
- the sensor topics (:data:`~slip_ukf_ros.wire.robot_msgs.SENSOR_TOPICS`, suite or TIAGo names, or the
  declared topic): ``imu``, ``localization_pose``, ``wheel_odom`` decoded by
  :func:`~slip_ukf_ros.wire.robot_msgs.reading_from_message`, routed to the declared inputs as in the run
  (:class:`~slip_ukf_ros.core.fusion_loop.FusionEstimatorStep`);
- the torque pair in force over [t_{k−1}, t_k] (the applied torques or the commands, as
  ``estimator.torque_source`` says: :func:`~slip_ukf_ros.analysis.inputs.estimator_inputs`).

When each reading reached the estimator matters where it came late (a localization pose 0.15 s
after its stamp is merged by rewinding the filter; the estimate published at t_k had only the poses
that had arrived by then):

- a bag of ``slip-ukf-sim`` (no ``/slip_ukf/step_status``): a localization pose arrives
  ``plant.localization_delay`` after its stamp (the simulator's rule), every other reading at its
  stamp; each is given at the first step at or after its arrival;
- a bag of the node suite: the estimator's ``/slip_ukf/step_status`` counts its rewinds; the n-th
  late pose (stamped before the newest step) is merged just before the step whose count first
  reaches n, as the node merged it; the other readings in stamp order.

The estimate at t_k is the filter's after the step at t_k and every reading given by then: the one
the run published. Writes ``DIR/metrics.json`` (slip RMSE against the truth, the largest difference
from the recorded estimate, the NIS per update and its rows, the engine's rewinds); the
re-estimated series is not written as a bag (``--no-mcap`` is implied). A grid (``--set-grid``) is
refused: the fusion filter is not batched over grid points.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.analysis.inputs import Inputs, load_inputs, uses_applied
from slip_ukf_ros.bag.mcap_scan import raw_in_file_order
from slip_ukf_ros.base.config import Config, load_config
from slip_ukf_ros.compose.factory import make_ukf, random_streams, robot_params
from slip_ukf_ros.compose.fusion_sim import make_fusion_step
from slip_ukf_ros.core import metrics as mx
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.engine import Measurement
from slip_ukf_ros.core.fusion_inputs import InputSpec, inputs_from_config
from slip_ukf_ros.core.fusion_loop import FusionEstimatorStep, UpdateLedger
from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.wire import msgs, robot_msgs

STEP_STATUS = "/slip_ukf/step_status"
#: readings of one arrival are given in the simulator's order (plants/sensors.py)
TIE_ORDER = {"imu": 0, "loc_pose": 1, "mocap_pose": 2, "wheel_speeds": 3, "encoder_odom": 4}
#: ... and those of one stamp in the node's order: its executor takes ``joint_states`` (subscribed
#: first) before the declared inputs in each round
NODE_ORDER = {"wheel_speeds": 0, "mocap_pose": 1, "encoder_odom": 2, "imu": 3, "loc_pose": 4}


def declared(params: str | Path | None, sets: list[str]) -> bool:
    """The parameters declare fused inputs (the fusion estimator re-estimates the bag)."""
    return bool(inputs_from_config(load_config(params, list(sets)).node("estimator")))


@dataclass
class FusedEstimate:
    """The re-estimated series on the bag's steps: ``x`` (K, 7), ``P`` (K, 7, 7), every update's
    ``(NIS, rows)`` once, and the engine's counters."""

    x: np.ndarray
    P: np.ndarray
    updates: list[tuple[float, int]]
    counts: dict[str, int]


def sensor_topics(specs: list[InputSpec]) -> dict[str, str]:
    """{topic: reading kind} of every name a sensor's readings may be recorded under."""
    out = {}
    for names in robot_msgs.SENSOR_TOPICS.values():
        out.update({"/" + t.lstrip("/"): kind for kind, t in names.items()})
    kinds = {"imu0": "imu", "odom0": "encoder_odom", "pose0": "loc_pose"}
    for s in specs:
        if not (s.name == "pose0" and s.frame == "odom"):
            out["/" + s.topic.lstrip("/")] = kinds[s.name]
    return out


def bag_readings(path: Path, specs: list[InputSpec]) -> list[SensorReading]:
    """The sensor readings of the bag (each at its stamp; arrival set by :func:`schedule`)."""
    topics = sensor_topics(specs)
    names, which, _log_ns, datas = raw_in_file_order(path, lambda t: t in topics)
    store = msgs.rosbags_resolver().typestore
    out = []
    for j, data in zip(which.tolist(), datas, strict=True):
        kind = topics[names[j]]
        msg = store.deserialize_cdr(bytes(data), robot_msgs.SENSOR_TYPES[kind])
        out.append(robot_msgs.reading_from_message(kind, msg))
    return out


def step_readings(inputs: Inputs, specs: list[InputSpec]) -> list[SensorReading]:
    """The wheel speeds (and, for a pose input in ``odom``, the mocap-like pose) of every step."""
    mocap = any(s.name == "pose0" and s.frame == "odom" for s in specs)
    out = []
    for k, stamp in enumerate(inputs.stamp_ns.tolist()):
        if mocap:
            out.append(SensorReading("mocap_pose", stamp, stamp, "odom", inputs.y[k, :3], np.zeros((3, 3))))
        out.append(SensorReading("wheel_speeds", stamp, stamp, "base_link", inputs.y[k, 3:5], np.zeros((2, 2))))
    return out


def sim_schedule(
    readings: list[SensorReading], stamps: np.ndarray, delay_ns: int
) -> list[tuple[int, list[SensorReading]]]:
    """``(step index, readings)`` of a simulator's bag: each reading at the first step at or after
    its arrival (a localization pose ``delay_ns`` after its stamp), in arrival order."""
    timed = [
        SensorReading(r.kind, r.stamp_ns, r.stamp_ns + delay_ns, r.frame_id, r.values, r.covariance, r.extra)
        if r.kind == "loc_pose"
        else r
        for r in readings
    ]
    timed.sort(key=lambda r: (r.arrival_ns, TIE_ORDER[r.kind]))
    at = np.searchsorted(stamps, [r.arrival_ns for r in timed], side="left")
    plan: list[tuple[int, list[SensorReading]]] = [(k, []) for k in range(len(stamps))]
    for k, r in zip(at.tolist(), timed, strict=True):
        if k < len(stamps):
            plan[k][1].append(r)
    return plan


def published_order(run_path: Path) -> tuple[np.ndarray, list[tuple[int, int, bool]], np.ndarray] | None:
    """For a node-suite bag: the steps the estimator published first (stamps, in order), its
    ``/slip_ukf/nis`` messages in order ``(stamp, rows, first publication?)`` and its
    ``merged_late`` count at each published step; None for a simulator's bag (no step status)."""
    from slip_ukf_ros.bag.reader import read_series

    run = read_series(run_path, topics=[STEP_STATUS, "/slip_ukf/nis"])
    if not run.counts.get(STEP_STATUS, 0):
        return None
    steps = ser.topic_ns(run, STEP_STATUS)
    merged = np.array(
        [
            int(float(s.get("estimator", {}).get("values", {}).get("merged_late", 0)))
            for s in run.series[STEP_STATUS]["status"]
        ],
        dtype=np.int64,
    )
    nis, newest, out = run.series["/slip_ukf/nis"], -1, []
    for stamp, rows in zip(ser.topic_ns(run, "/slip_ukf/nis").tolist(), nis["rows"].tolist(), strict=True):
        out.append((stamp, rows, stamp > newest))
        newest = max(newest, stamp)
    return steps, out, merged


def _take(pool: dict[int, list[SensorReading]], stamp: int, rows: int, late: bool) -> list[SensorReading]:
    """The readings stamped ``stamp`` still unused whose rows add up to ``rows``, removed from
    ``pool``; where a pose and the gyro with the wheels both would, the pose if ``late`` (a
    localization pose is late by design), else the others."""
    have = pool.get(stamp, [])
    size = {"imu": 1, "wheel_speeds": 2, "encoder_odom": 2, "loc_pose": 3, "mocap_pose": 3}
    best: list[SensorReading] | None = None
    for mask in range(1, 1 << len(have)):
        pick = [r for i, r in enumerate(have) if mask >> i & 1]
        posed = any(r.kind == "loc_pose" for r in pick)
        if sum(size[r.kind] for r in pick) == rows and (best is None or late == posed):
            best = pick
    for r in best or []:
        have.remove(r)
    return best or []


def node_schedule(readings: list[SensorReading], order: tuple) -> list[tuple[int, list[SensorReading]]]:
    """``(published step index, readings)``: what the node stepped just before publishing each
    step (late readings first, merged by rewinding; then the step's own), from its published
    order (:func:`published_order`). A late update the NIS gate rejected sent no NIS: the
    ``merged_late`` count places it, the oldest unused pose first."""
    steps, nis, merged = order
    pool: dict[int, list[SensorReading]] = {}
    for r in sorted(readings, key=lambda r: (r.stamp_ns, NODE_ORDER[r.kind])):
        pool.setdefault(r.stamp_ns, []).append(r)
    out: list[tuple[int, list[SensorReading]]] = []
    late: list[SensorReading] = []
    i = 0
    for stamp, rows, first in nis:
        if not first:
            late += _take(pool, stamp, rows, True)
            continue
        while i < len(steps) and steps[i] < stamp:
            i += 1
        gated = int(merged[i] - (merged[i - 1] if i else 0)) - len(late)
        poses = sorted((s for s, rs in pool.items() for r in rs if r.kind == "loc_pose" and s < stamp))
        for s in poses[: max(gated, 0)]:
            late += [r for r in pool[s] if r.kind == "loc_pose"]
            pool[s] = [r for r in pool[s] if r.kind != "loc_pose"]
        out.append((i, late + _take(pool, stamp, rows, False)))
        late = []
    return out


def _start(config: Config) -> tuple[FusionEstimatorStep, Any]:
    """The fusion estimator step of ``config``, its seven states started as the run's, and the model."""
    est = config.node("estimator")
    params = robot_params(config.shared)
    x0 = make_ukf(est, params, random_streams(config.shared["seed"])[1]).x
    return make_fusion_step(config, params, np.asarray(x0, dtype=float), inputs_from_config(est)), params


def run_fused(
    inputs: Inputs, config: Config, plan: list[tuple[int, list[SensorReading]]], stamps: np.ndarray, node: bool
) -> FusedEstimate:
    """The fusion estimator through ``plan``: before the estimate at ``stamps[i]``, the readings
    given then (a node's late ones first, merged by rewinding to the step published before;
    ``node`` False: the simulator's step, predicted to the stamp where no reading is stamped so)."""
    step, params = _start(config)
    engine = step.engine
    assert engine is not None
    X, P = np.full((len(stamps), 7), np.nan), np.full((len(stamps), 7, 7), np.nan)
    ledger, updates, j = UpdateLedger(), [], 0
    torque_ns = inputs.torque_ns.tolist()
    for i, given in plan:
        stamp = int(stamps[i])
        while j < len(torque_ns) and torque_ns[j] < stamp:  # a pair stamped t acts from t on
            engine.add_torque(torque_ns[j], inputs.torques[j])
            j += 1
        for r in given:
            m = step._measurement(r)
            if m is not None:
                engine.add(Measurement(m.stamp_ns, m.rows, m.values, params, m.cov, m.gate))
        out = engine.process(until_ns=stamp)
        if not node and (engine.stamp_ns is None or engine.stamp_ns < stamp):
            out.append(engine.apply(stamp, []))
        for s in out:
            updates.extend(u for u in ledger.new(s) if np.isfinite(u[0]))
        X[i], P[i] = step.filter.x, step.filter.P
    return FusedEstimate(X, P, updates, dict(engine.count))


def metrics(inputs: Inputs, est: FusedEstimate) -> dict[str, Any]:
    """Slip scores against the truth, agreement with the recorded estimate, NIS per update."""
    valid = np.isfinite(inputs.truth[:, 5:7])
    out: dict[str, Any] = mx.slip_scores(est.x[:, 5:7], np.nan_to_num(inputs.truth[:, 5:7]), valid)
    nis = np.array([n for n, _ in est.updates])
    rows = np.array([m for _, m in est.updates])
    out["updates"] = {str(m): int((rows == m).sum()) for m in sorted(set(rows.tolist()))}
    out["nis_per_dof_mean"] = float(np.mean(nis / rows)) if len(nis) else None
    out["engine"] = est.counts
    if inputs.recorded is not None:
        x_rec, P_rec = inputs.recorded
        d = est.x - x_rec
        d[:, 2] = wrap_angle(d[:, 2])
        ok = np.isfinite(d).all(axis=1)
        dP = np.abs(est.P - P_rec)
        okP = np.isfinite(dP).all(axis=(1, 2))
        out["recorded_max_abs_diff"] = {
            "steps": int(ok.sum()),
            "x": float(np.abs(d[ok]).max()) if ok.any() else None,
            "slip": float(np.abs(d[ok, 5:7]).max()) if ok.any() else None,
            "P": float(dP[okP].max()) if okP.any() else None,
        }
    return out


def reestimate_bag(bag: str | Path, config: Config) -> tuple[Inputs, FusedEstimate]:
    """Read the bag's inputs and re-estimate them with the fusion estimator of ``config``; the
    estimate on the bag's measurement steps (``Inputs.stamp_ns``)."""
    loc = ser.locate(bag)
    inputs, _run = load_inputs(loc.bag, applied=uses_applied(config))
    specs = inputs_from_config(config.node("estimator"))
    readings = bag_readings(loc.bag, specs) + step_readings(inputs, specs)
    order = published_order(loc.bag)
    if order is None:
        delay_ns = int(round(1e9 * float(config.node("plant").get("localization_delay", 0.0))))
        return inputs, run_fused(
            inputs, config, sim_schedule(readings, inputs.stamp_ns, delay_ns), inputs.stamp_ns, node=False
        )
    est = run_fused(inputs, config, node_schedule(readings, order), order[0], node=True)
    i = ser.match(inputs.stamp_ns, order[0])  # the published steps that are measurement steps
    X, P = np.full((inputs.steps, 7), np.nan), np.full((inputs.steps, 7, 7), np.nan)
    X[i >= 0], P[i >= 0] = est.x[i[i >= 0]], est.P[i[i >= 0]]
    return inputs, FusedEstimate(X, P, est.updates, est.counts)


def run(args: argparse.Namespace, out: Path) -> int:
    """The command's fused path (``slip-ukf-reestimate``, parameters declaring fused inputs)."""
    from slip_ukf_ros.base.param_file import ConfigError

    if args.set_grid:
        raise ConfigError(
            "--set-grid: the fusion estimator (estimator.odom0/imu0/pose0 declared) re-estimates "
            "one point at a time; give the values with --set"
        )
    config = load_config(args.params, args.set)
    tic = time.perf_counter()
    inputs, est = reestimate_bag(args.bag, config)
    result = {
        "bag": str(ser.locate(args.bag).bag),
        "steps": inputs.steps,
        "fused": True,
        "inputs": [s.name for s in inputs_from_config(config.node("estimator"))],
        "timing": {"total_s": time.perf_counter() - tic},
        **metrics(inputs, est),
    }
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    diff = result.get("recorded_max_abs_diff", {})
    rmse = result["slip_rmse"]
    print(
        f"{inputs.steps} steps, fused ({', '.join(result['inputs'])}): slip RMSE L {rmse['left']:.4f} "
        f"R {rmse['right']:.4f}, largest difference from the recorded estimate {diff.get('x')} -> {out}"
    )
    return 0
