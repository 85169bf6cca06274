"""``slip-ukf-reestimate``: run the slip UKF again on a recorded run's measurements and torques.

    slip-ukf-reestimate BAG PARAMS.yaml [--set NODE.PARAM=V ...]
                        [--set-grid estimator.PARAM=V1,V2,... ...] --out DIR

The filter sees what the estimator node saw: y_k = (x, y, θ) of ``/odom`` and (ω_L, ω_R) of
``/joint_states`` stamped t_k, and the axle torques stamped t_{k−1}: those the plant applied
(``/slip_ukf/applied_torque``) where the bag has them and ``estimator.torque_source`` is ``auto``
or ``applied`` (as the node used them), else the commands (``/wheel_left/torque``,
``/wheel_right/torque``), converted by ``model.model_force`` and applied over [t_{k−1}, t_k]; it
is built by ``factory.make_ukf`` from the *second* stream of ``factory.random_streams(seed)``,
and each step is the :class:`~slip_ukf_ros.core.engine.StepEngine`'s, as in the node and
:class:`~slip_ukf_ros.core.loop.EstimatorStep` (no prediction at k = 0; a gap between two
measurement steps predicted through in steps of dt with the torque pairs in force). So
with the parameters the bag was recorded with, the estimates reproduce the recorded ones (tested
to 1e-9). The model comes from the parameter file; when ``/joint_states`` carries the torso joint
(PyBullet plant) it follows the torso height as the estimator node does.

``--set-grid`` (repeatable) runs the cartesian product of the values; a value is YAML, lists in
brackets (``estimator.q_diag=[1e-5,...],[1e-4,...]``); a plain number given to a 7- or 5-value
diagonal (``q_diag``, ``r_diag``, ``p0_diag``, ``x0_noise_std``) fills the whole diagonal. Grid
points that share the method, α, β, κ, the slip bounds, dt and the model run as ONE
:class:`~slip_ukf_ros.core.ukf.BatchedSlipUKF` (or EKF batch; Q, R, P0, x0 and the seed may differ
per filter: Q and R are given to it as (N, n, n) stacks, which its arithmetic broadcasts); points
with other sigma-point weights are separate batches (λ, Wm, Wc are scalars/vectors of a batch).
A grid of N points costs little more than one point (the step is bound by numpy call overhead).

Writes ``DIR/metrics.json`` (per point: slip RMSE against the truth, mean estimates, NIS average
and its 95 % band, ANEES, agreement with the recorded estimate when the bag has one),
``DIR/grid.csv`` and ``DIR/grid.md`` (one row per point) and, for a single point,
``DIR/reestimated.mcap``: the estimator's topics of the new estimate (``/slip_ukf/*`` and one
``/diagnostics`` status with the NIS per step) plus every other recorded topic copied, so
``slip-ukf-analyze DIR/reestimated.mcap`` shows the new estimate against the truth.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis import run_health
from slip_ukf_ros.analysis import series as ser
from slip_ukf_ros.analysis.inputs import (
    Inputs,
    estimator_inputs,
    load_inputs,
    uses_applied,
)
from slip_ukf_ros.analysis.reestimate_grid import grid_configs
from slip_ukf_ros.analysis.tables import grid_table
from slip_ukf_ros.bag.mcap_scan import BagError
from slip_ukf_ros.bag.reader import BagSeries
from slip_ukf_ros.base import progress
from slip_ukf_ros.base.cli import (
    add_out_args,
    add_params_args,
    add_tail_args,
    as_user_errors,
    prepare_out_dir,
    run_cli,
)
from slip_ukf_ros.base.config import Config
from slip_ukf_ros.base.settings import section_settings, values_of
from slip_ukf_ros.compose.factory import GEOMETRY, make_ukf, model_used, random_streams, robot_params
from slip_ukf_ros.core import jit, warm
from slip_ukf_ros.core import metrics as mx
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.engine import ALL_ROWS, Measurement, StepEngine
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.wire import msgs

#: how much memory the stored covariances of one batch may take (the grid is split beyond it)
P_STORE_BYTES = 256 * 2**20
PROGRESS_EVERY = 100  # steps between progress bar updates


# --------------------------------------------------------------------------- the filters


@dataclass
class Estimate:
    """Re-estimated series of one grid point: x (K, 7), P (K, 7, 7) or None, nis (K,), nees (K,)."""

    x: np.ndarray
    P: np.ndarray | None
    nis: np.ndarray
    nees: np.ndarray
    repairs: int


class StepModels:
    """Model per step: the file's, or the URDF's at the torso height (as the estimator node).

    ``shared`` is the configuration's shared section; ``torso`` the (K,) recorded torso height (m),
    all NaN when the run records none (then every step has the file's model, :attr:`base`)."""

    def __init__(self, shared: dict[str, Any], torso: np.ndarray):
        self.base = robot_params(shared)
        self.varying = bool(np.isfinite(torso).any())
        self.torso = torso
        self._tracker: Any = None
        if self.varying:
            from slip_ukf_ros.compose.model_tracker import ModelTracker  # Pinocchio; the node's exact cache

            self._tracker = ModelTracker(shared)

    def at(self, k: int) -> RobotParams:
        """The model of step ``k``."""
        return self._tracker.at(float(self.torso[k])) if self.varying else self.base


def estimated_twists(models: StepModels, x: np.ndarray, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N, 2) body twists (v̂, ω̂) of the estimates and their (N, 2, 2) covariances
    (:mod:`slip_ukf_ros.core.twist`), with each step's model (batched when the model is fixed)."""
    from slip_ukf_ros.core.model import body_velocity
    from slip_ukf_ros.core.twist import body_twist, twist_covariances

    if not models.varying:
        v, w = body_velocity(models.base, x[:, 3:5], x[:, 5:7])
        return np.stack([v, w], axis=1), twist_covariances(models.base, x, P)
    twist, cov = np.empty((len(x), 2)), np.empty((len(x), 2, 2))
    for k in range(len(x)):  # the model of each step (torso height), as the estimator node has it
        twist[k], cov[k] = body_twist(models.at(k), x[k], P[k])
    return twist, cov


#: estimator settings a batch carries per filter (its Q, R, initial state and covariance): the others
#: must agree within a batch (a parameter added to the schema is batch-wide until listed here)
PER_FILTER = ("q_diag", "r_diag", "p0_diag", "x0", "x0_noise_std")


def batch_key(config: Config) -> tuple:
    """The settings every filter of one batch shares: the estimator's fields (typed record,
    :mod:`slip_ukf_ros.base.settings`) but :data:`PER_FILTER`, the step and the model geometry."""
    sh = section_settings("shared", config.shared)
    model = tuple(getattr(sh, k) for k in (*GEOMETRY, "urdf"))
    return (*values_of(section_settings("estimator", config.node("estimator")), PER_FILTER), sh.dt, *model)


def compiled_series(
    batch: Any, models: StepModels, inputs: Inputs, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """x (K, N, 7), P (K, N, 7, 7), NIS (K, N) of the series by :func:`core.jit.series.run_series`
    where it covers it (compiled filters, no NIS gate, a fixed model, no torque stamped between two
    steps, no step a kernel declines), else None: the engine runs it."""
    if (
        not (getattr(batch, "compiled", False) and batch.settings.nis_gate == np.inf)
        or models.varying
        or batch.settings.adaptive is not None
    ):  # estimator.adaptive: the engine's step adapts Q, R
        return None
    from slip_ukf_ros.core import series

    plan = series.schedule(inputs.stamp_ns, inputs.torque_ns, inputs.torques, dt, models.base.r)
    return None if plan is None else series.run_series(batch, inputs.y, *plan)


def engine_series(
    batch: Any, models: StepModels, inputs: Inputs, dt: float, bar: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The same series step by step through the :class:`StepEngine` (the reference)."""
    K, N = inputs.steps, batch.n_filters
    X = np.empty((K, N, 7))
    P = np.empty((K, N, 7, 7))  # memory bounded by reestimate()'s chunks of filters
    nis = np.empty((K, N))
    y = inputs.y
    engine = StepEngine(batch, dt)  # the node's and the simulator's engine, batched; bag order is stamp order
    torque_ns, torques = inputs.torque_ns.tolist(), inputs.torques
    j = 0
    for k, stamp in enumerate(inputs.stamp_ns.tolist()):
        while j < len(torque_ns) and torque_ns[j] < stamp:  # a pair stamped t_k acts after step k
            engine.add_torque(torque_ns[j], torques[j])
            j += 1
        step = engine.apply(stamp, [Measurement(stamp, ALL_ROWS, y[k], models.at(k))])
        nis[k] = step.nis
        X[k] = step.x[:, :7]  # the seven slip states (a load filter's F, M are not scored)
        P[k] = step.P[:, :7, :7]
        if bar is not None and (k + 1) % PROGRESS_EVERY == 0:
            bar.update(PROGRESS_EVERY * N)
    if bar is not None:
        bar.update(K % PROGRESS_EVERY * N)
    return X, P, nis


def run_batch(inputs: Inputs, configs: Sequence[Config], keep_P: bool = True, bar: Any = None) -> list[Estimate]:
    """All ``configs`` (same :func:`batch_key`) as one batched filter over the K steps
    (``bar``: a progress bar advanced by the filter-steps done)."""
    cfg0 = configs[0]
    models = StepModels(cfg0.shared, inputs.torso)
    if jit.enabled() and not models.varying:
        warm.defer_filter_warmup()  # the series kernel steps them (compiled_series), not the per-step ones
    filters = [make_ukf(c.node("estimator"), models.at(0), random_streams(c.shared["seed"])[1]) for c in configs]
    batched = type(filters[0].batch)  # BatchedSlipUKF, or the EKF baseline (estimator.method)
    batch = batched(
        models.at(0),
        filters[0].batch.settings,
        np.stack([f.batch.x[0] for f in filters]),
        np.stack([f.batch.P[0] for f in filters]),
    )  # every state (the load's too: core/load_filter.py)
    Qs = np.stack([f.batch.Q for f in filters])
    Rs = np.stack([f.batch.R for f in filters])
    if len(filters) > 1 and not (np.all(Qs == Qs[0]) and np.all(Rs == Rs[0])):
        batch.Q, batch.R = Qs, Rs  # (N, n, n): broadcast by the batch's arithmetic
    dt = float(cfg0.shared["dt"])
    K, N = inputs.steps, len(configs)
    fast = compiled_series(batch, models, inputs, dt)
    if fast is not None:  # the whole series in one compiled call (core/jit/series.py)
        X, P, nis = fast
        if bar is not None:
            bar.update(K * N)
    else:
        X, P, nis = engine_series(batch, models, inputs, dt, bar)
    truth = inputs.truth
    nees = np.full((K, N), np.nan)
    ok = np.isfinite(truth).all(axis=1)
    for n in range(N):
        nees[ok, n] = mx.nees(X[ok, n].copy(), P[ok, n], truth[ok])
    return [
        Estimate(X[:, n], P[:, n] if keep_P else None, nis[:, n], nees[:, n], int(batch.repairs[n])) for n in range(N)
    ]


def reestimate(
    inputs: Inputs, configs: Sequence[Config], keep_P: bool | None = None, bar: Any = None
) -> list[Estimate]:
    """Estimates for every config, batching those with equal sigma-point weights and model (in
    chunks of filters whose stored covariances fit :data:`P_STORE_BYTES`). ``keep_P``: keep the
    covariance series in the results (default: only for a single config)."""
    groups: dict[tuple, list[int]] = {}
    for i, c in enumerate(configs):
        groups.setdefault(batch_key(c), []).append(i)
    out: list[Estimate | None] = [None] * len(configs)
    per_filter = inputs.steps * 49 * 8
    chunk = max(1, P_STORE_BYTES // max(per_filter, 1))
    for members in groups.values():
        for a in range(0, len(members), chunk):
            part = members[a : a + chunk]
            store = keep_P if keep_P is not None else len(configs) == 1
            for i, est in zip(part, run_batch(inputs, [configs[i] for i in part], store, bar), strict=True):
                out[i] = est
    return out  # type: ignore[return-value]


def reestimate_nis(run: BagSeries, config: Config, steps: np.ndarray) -> np.ndarray:
    """Per-step NIS of the estimator with ``config`` re-run on ``run``, at ``steps`` (NaN if absent)."""
    inputs = estimator_inputs(run, uses_applied(config))
    est = reestimate(inputs, [config], keep_P=False)[0]
    i = ser.match(steps, inputs.stamp_ns)
    out = np.full(len(steps), np.nan)
    out[i >= 0] = est.nis[i[i >= 0]]
    return out


# --------------------------------------------------------------------------- scores


def agreement(x: np.ndarray, P: np.ndarray | None, x_ref: np.ndarray, P_ref: np.ndarray | None) -> dict[str, Any]:
    """Largest |difference| of two estimate series (θ modulo 2π) on the steps both have."""
    d = x - x_ref
    d[:, 2] = wrap_angle(d[:, 2])
    ok = np.isfinite(d).all(axis=1)
    out: dict[str, Any] = {
        "steps": int(ok.sum()),
        "x": float(np.abs(d[ok]).max()) if ok.any() else None,
        "slip": float(np.abs(d[ok, 5:7]).max()) if ok.any() else None,
    }
    if P is not None and P_ref is not None:
        dP = np.abs(P - P_ref)
        okP = np.isfinite(dP).all(axis=(1, 2))
        out["P"] = float(dP[okP].max()) if okP.any() else None
    return out


def point_metrics(inputs: Inputs, est: Estimate) -> dict[str, Any]:
    truth_slip = inputs.truth[:, 5:7]
    valid = np.isfinite(truth_slip)
    out = mx.slip_scores(est.x[:, 5:7], np.nan_to_num(truth_slip), valid)
    cons = mx.consistency(est.nees, est.nis, nis_dof=len(ALL_ROWS))  # every re-estimated update has 5 rows
    lo, hi = cons["nis_bounds"]
    cons["anis_in_bounds"] = cons["anis"] is not None and lo <= cons["anis"] <= hi
    out["consistency"] = cons
    out["repairs"] = est.repairs
    if inputs.recorded is not None:
        out["recorded_max_abs_diff"] = agreement(est.x, est.P, *inputs.recorded)
    return out


# --------------------------------------------------------------------------- the grid


def write_estimate_mcap(
    path: Path, run_path: Path, inputs: Inputs, est: Estimate, config: Config, overwrite: bool = False
) -> dict[str, int]:
    """reestimated.mcap: the new estimator topics plus the bag's other topics copied raw (the
    estimator's messages serialised together from byte templates, bag/runlog.estimate_rows)."""
    from slip_ukf_ros.bag.mcap_scan import raw_in_file_order
    from slip_ukf_ros.bag.runlog import ESTIMATE_TOPICS, estimate_rows
    from slip_ukf_ros.bag.writer import McapFileWriter

    resolve = msgs.rosbags_resolver()
    models = StepModels(config.shared, inputs.torso)
    stamps = np.asarray(inputs.stamp_ns, dtype=np.int64)
    t_ns = np.rint((stamps.astype(np.float64) * 1e-9) * 1e9).astype(np.int64)  # msgs.to_ns(stamp * 1e-9)
    twist, twist_cov = estimated_twists(models, est.x, est.P)
    rows = estimate_rows(resolve, t_ns, est.x, est.P, twist, twist_cov)
    columns = [rows[topic] for topic in ESTIMATE_TOPICS]
    columns.append(_status_rows(resolve, t_ns, est))
    topics = (*ESTIMATE_TOPICS, "/diagnostics")
    # the bag's other topics first, as recorded (bytes of a bag already checked), then step by step
    # the new messages, each step's in the topics' order
    names, which, times, datas = raw_in_file_order(run_path, lambda t: t not in topics and t in msgs.TOPICS)
    new: list[Any] = [b""] * (len(columns) * len(stamps))
    for j, column in enumerate(columns):
        new[j :: len(columns)] = column
    names = [*names, *topics]
    which = np.concatenate([which, np.tile(np.arange(len(names) - len(topics), len(names)), len(stamps))])
    with McapFileWriter(path, overwrite=overwrite) as bag:
        for topic, typename in msgs.TOPICS.items():
            bag.add_topic(topic, typename)
        bag.write_many(names, which, np.concatenate([times, np.repeat(stamps, len(topics))]), datas + new)
        return bag.message_counts()


def _status_rows(resolve: msgs.Resolver, t_ns: np.ndarray, est: Estimate) -> list[bytes]:
    """One /diagnostics status per step (``step``, ``nis``, ``repairs``) filled together
    (wire/status_rows.py); the first row checked against rosbags' serialize_cdr as
    runlog.diagnostics_rows checks its own."""
    from slip_ukf_ros.bag.runlog import diagnostics_rows
    from slip_ukf_ros.wire import status_rows

    nis = est.nis.tolist()
    values = {
        "step": list(map(msgs.value_str, range(len(t_ns)))),
        "nis": list(map(msgs.value_str, nis)),
        "repairs": [msgs.value_str(est.repairs)] * len(t_ns),
    }
    rows = status_rows(t_ns, "reestimate", "step", msgs.HARDWARE_ID, values)
    if (
        rows
        and diagnostics_rows(
            resolve, t_ns[:1], "reestimate", "step", [{"step": 0, "nis": nis[0], "repairs": est.repairs}]
        )[0]
        != rows[0]
    ):
        raise AssertionError("status_rows differs from serialize_cdr")
    return rows


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="slip-ukf-reestimate",
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[2:4]),
    )
    parser.add_argument("bag", help="rosbag2 directory, bare .mcap, or run directory (run.mcap or bag/)")
    add_params_args(parser, "ROS 2 parameter file (the estimator section and the model)")
    parser.add_argument(
        "--set-grid",
        action="append",
        default=[],
        metavar="NODE.PARAM=V1,V2,...",
        help="sweep a parameter (repeatable: cartesian product)",
    )
    add_out_args(parser)
    parser.add_argument("--no-mcap", action="store_true", help="do not write reestimated.mcap (single point)")
    return add_tail_args(parser)


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def _main(args: argparse.Namespace) -> int:
    created = not Path(args.out).exists()
    try:
        with as_user_errors(BagError):
            return _run(args)
    finally:  # a run that failed before writing anything leaves no empty --out behind
        if created and Path(args.out).is_dir() and not any(Path(args.out).iterdir()):
            Path(args.out).rmdir()


def _run(args: argparse.Namespace) -> int:
    from slip_ukf_ros.analysis import reestimate_fused

    if reestimate_fused.declared(args.params, args.set):  # estimator.odom0/imu0/pose0: the fusion estimator
        return reestimate_fused.run(args, prepare_out_dir(args.out, args.overwrite))
    configs, rows = grid_configs(args.params, args.set, args.set_grid)  # every point validated first
    loc = ser.locate(args.bag)
    out = prepare_out_dir(args.out, args.overwrite)
    tic = time.perf_counter()
    inputs, run = load_inputs(loc.bag, applied=uses_applied(configs[0]))
    t_read = time.perf_counter() - tic
    single = len(configs) == 1
    with progress.bar(
        inputs.steps * len(configs), "slip-ukf-reestimate", unit="filter-step", quiet=args.quiet, unit_scale=True
    ) as bar:
        estimates = reestimate(inputs, configs, keep_P=True if single else None, bar=bar)
    t_est = time.perf_counter() - tic - t_read
    points = [{"grid": row, **point_metrics(inputs, e)} for row, e in zip(rows, estimates, strict=True)]
    hint = run_health.tune_hint(str(loc.bag), str(args.params))
    for point, config, e in zip(points, configs, estimates, strict=True):  # the running NIS check
        point["nis_check"] = run_health.nis_check(
            config.node("estimator"), inputs.stamp_ns * 1e-9, e.nis, len(ALL_ROWS), hint
        )
        run_health.warn(point, "slip-ukf-reestimate" + (f" {point['grid']}" if point["grid"] else ""))
    result: dict[str, Any] = {
        "bag": str(loc.bag),
        "steps": inputs.steps,
        "dropped_steps": inputs.dropped,
        "missing_torques": inputs.missing_torques,
        "torque_topic": inputs.torque_topic,
        "truncated": run.truncated,
        "grid": [a for a in rows[0]] if rows and rows[0] else [],
        "batches": len({batch_key(c) for c in configs}),
        "timing": {
            "read_s": t_read,
            "estimate_s": t_est,
            "total_s": t_read + t_est,
            "filters": len(configs),
            "filter_steps_per_s": inputs.steps * len(configs) / t_est if t_est > 0 else None,
        },
        "points": points,
        "params": configs[0].as_dict() if single else [c.as_dict()["estimator"] for c in configs],
        "model": model_used(robot_params(configs[0].shared), configs[0].shared),
    }
    if single:
        result.update({k: v for k, v in points[0].items() if k != "grid"})
    csv_text, md_text = grid_table(rows, points)
    (out / "grid.csv").write_text(csv_text)
    (out / "grid.md").write_text(md_text)
    if single and not args.no_mcap:
        t0 = time.perf_counter()
        write_estimate_mcap(out / "reestimated.mcap", loc.bag, inputs, estimates[0], configs[0], args.overwrite)
        result["timing"]["write_mcap_s"] = time.perf_counter() - t0
    (out / "metrics.json").write_text(json.dumps(result, indent=2) + "\n")
    print(md_text, end="")
    print(
        f"{inputs.steps} steps x {len(configs)} filter(s) in {result['batches']} batch(es): read {t_read:.3f} s, "
        f"estimate {t_est:.3f} s -> {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
