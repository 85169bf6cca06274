"""``slip-ukf-sim``: the closed loop in one process (no ROS), plant backend from the parameter file.

Writes ``DIR/metrics.json``, the time series as ``DIR/run.mcap`` (standard ROS 2 messages, the
same topics as the node suite records) and, with ``--plots``, figures in ``DIR/plots/``.
A run that diverges (:mod:`slip_ukf_ros.core.divergence`: a non-finite or runaway state, estimate,
torque or tracking error) stops there: metrics.json (``status: diverged``, ``reason``,
``divergence``) and run.mcap hold the run up to it, one line on stderr says where and why, and the
exit status is :data:`EXIT_DIVERGED` (3).
"""

from __future__ import annotations

import argparse
import errno
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis import report, run_health
from slip_ukf_ros.analysis.report import Timing
from slip_ukf_ros.base import progress
from slip_ukf_ros.base.cli import add_out_args, add_params_args, add_tail_args, prepare_out_dir, run_cli
from slip_ukf_ros.base.config import Config, load_config, steady_start
from slip_ukf_ros.compose import fusion_sim
from slip_ukf_ros.compose.factory import make_plant, make_steps, random_streams, robot_params, step_count
from slip_ukf_ros.core import divergence, jit, warm
from slip_ukf_ros.core.loop import ControllerStep, EstimatorStep, RunLog, run_closed_loop
from slip_ukf_ros.core.scoring import RunSeries


def series_from_log(log: RunLog, estimator: Any = None) -> RunSeries:
    """The scoring view of an in-process log; a fused ``estimator`` brings every update's NIS."""
    slip_true = np.where(log.slip_valid, log.slip, np.nan)
    x_true = np.concatenate([log.pose, log.wheel_speed, slip_true], axis=1)
    dof = log.nis_dof if len(log.nis_dof) == len(log.t) else None
    updates = estimator.update_nis() if hasattr(estimator, "update_nis") else None
    return RunSeries(log.t, log.reference[:, :3], log.pose, log.x_hat, log.P, x_true, log.nis, log.axle, dof, updates)


def run_experiment(
    config: Config,
    quiet: bool = True,
    plant_wrapper: Callable[[Any], Any] | None = None,
) -> tuple[RunLog, dict]:
    """Run one experiment in-process; return its log and its metrics (CONTRACT metrics.json).
    ``quiet=False``: a progress bar of the steps on stderr (when it is a terminal).
    ``plant_wrapper``: wraps the plant of the per-step loop (a campaign's per-draw deadline).
    A run that diverges (core/divergence.py) ends there; its figures are those of the steps before
    (none finite: null), numpy's overflow warnings on the way are left to that verdict."""
    plant_rng, filter_rng = random_streams(config.shared["seed"])
    params = robot_params(config.shared)
    plant = make_plant(config, params, plant_rng)
    try:
        if _fusable(plant):
            warm.defer_filter_warmup()  # the fused loop needs none of the per-step filter kernels
        estimator, control = make_steps(config, params, filter_rng)
        plant, estimator = fusion_sim.fuse(config, params, plant, estimator)  # declared inputs: fused
        steps = step_count(config)
        log = fused_loop(plant, estimator, control, steps)
        if log is not None and not quiet and sys.stderr.isatty():
            with progress.bar(steps, "slip-ukf-sim") as bar:  # one compiled call (~0.1 s): at 100 % at once
                bar.update(steps)
        guard = divergence.Guard(plant, estimator)  # stops the per-step loop where the run diverges
        if log is None:
            with progress.bar(steps, "slip-ukf-sim", quiet=quiet) as bar, np.errstate(over="ignore", invalid="ignore"):
                counted = progress.CountedPlant(guard if plant_wrapper is None else plant_wrapper(guard), bar)
                log = run_closed_loop(counted, estimator, control, steps, wire=True)
    finally:
        plant.close()
    log, diverged = divergence.settle(log, guard.divergence)
    log.readings = sensor_readings(config, params, log, plant)
    simulated = config.shared["duration"] if diverged is None else float(log.t[-1])  # s
    timing = Timing(wall_s=log.wall_s, duration_s=simulated, ukf_step_us_median=float(np.median(log.ukf_step_s) * 1e6))
    metrics = report.build(
        series_from_log(log, estimator),
        steady_start(config),
        timing,
        config,
        steps=steps,
        missed_steps=0,
        repairs=log.repairs,
        saturated_steps=log.saturated_steps,
        backend=config.node("plant")["backend"],
        trajectory=config.node("trajectory")["shape"],
        **outcome(diverged),
    )
    metrics.update(run_health.sim_figures(log, config))  # nis_check, traction
    return log, metrics if diverged is None else divergence.nulled(metrics)


def outcome(diverged: divergence.Divergence | None) -> dict[str, Any]:
    """metrics.json ``status`` (``completed`` or ``diverged``, as ``slip-ukf-launch`` names its
    outcomes) and, for a diverged run, ``reason`` and ``divergence`` (step, t in s, reason)."""
    if diverged is None:
        return {"status": "completed"}
    return {"status": "diverged", "reason": diverged.line(), "divergence": diverged.as_dict()}


def sensor_readings(config: Config, params, log: RunLog, plant: Any) -> list | None:
    """The run's sensor readings for run.mcap (plants/sensors.py): those the stepped sensed plant
    made (the fused-input path wraps it), else rebuilt from an ODE log; None with no sensor on."""
    from slip_ukf_ros.plants.sensors import run_readings

    stepped = getattr(plant, "sensed", plant)  # a ReadingPlant (fused inputs) around the SensedPlant
    return run_readings(log, config.node("plant"), params, config.shared["seed"], stepped=stepped)


def fused_loop(plant, estimator: EstimatorStep, control: ControllerStep, steps: int) -> RunLog | None:
    """The run in one compiled call (core/jit/closed_loop.py) where it covers it exactly: the ODE
    plant on its compiled RK4, the compiled filter and controller; None otherwise (PyBullet,
    ``SLIP_UKF_JIT=0``, the NIS gate, a kernel that declined a step): run the per-step loop."""
    if not _fusable(plant):
        return None
    from slip_ukf_ros.core import closed_loop

    if not closed_loop.covers(estimator, control):
        return None
    inputs = closed_loop.OdeInputs(
        plant.params,
        plant.dt,
        np.concatenate([plant.initial_pose, np.zeros(2)]),
        plant.noise_std,
        plant.rng,
        plant.slip_left,
        plant.slip_right,
        plant.effort_limit,
    )
    return closed_loop.run_fused(inputs, estimator, control, steps)


def _fusable(plant) -> bool:
    """``plant`` is the ODE plant on its compiled RK4 and the kernels are on."""
    from slip_ukf_ros.plants.ode import OdePlant

    return jit.enabled() and type(plant) is OdePlant and plant.compiled


def applied_messages(log: RunLog) -> list:
    """``/slip_ukf/applied_torque`` of the run (the pairs the plant integrated, stamped t_k for
    k < K, as the plant node publishes them): run.mcap's extra messages, so that re-estimation
    and ``slip-ukf-analyze --compare`` read the same torques as from a launch's bag."""
    from slip_ukf_ros.bag.runlog import ExtraMessage, template_rows
    from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC, applied_torque, msgs

    if len(log.t) < 2:
        return []
    resolve = msgs.rosbags_resolver()
    t_ns = np.rint(np.asarray(log.t[:-1], dtype=np.float64) * 1e9).astype(np.int64)  # = msgs.to_ns
    example = applied_torque(resolve, float(log.t[0]), log.applied[0])
    rows = template_rows(resolve, APPLIED_TORQUE_TOPIC, example, t_ns, columns=[("effort", log.applied[:-1])])
    typename = msgs.TOPICS[APPLIED_TORQUE_TOPIC]
    return [ExtraMessage(APPLIED_TORQUE_TOPIC, typename, int(t), data) for t, data in zip(t_ns, rows, strict=True)]


#: exit status of a run that diverged (0: completed, 1: failed, 2: a user mistake)
EXIT_DIVERGED = 3


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slip-ukf-sim", description=__doc__.splitlines()[0])
    add_params_args(parser)
    add_out_args(parser, overwrite_help="allow writing into an existing run directory")
    parser.add_argument("--plots", action="store_true", help="also write figures to OUT/plots/")
    return add_tail_args(parser)


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def _main(args: argparse.Namespace) -> int:
    config = load_config(args.params, args.set)
    out = prepare_out_dir(args.out, args.overwrite)
    log, metrics = run_experiment(config, quiet=args.quiet)
    metrics.update(run_health.sim_figures(log, config, str(out / "run.mcap"), str(args.params)))
    run_health.warn(metrics, "slip-ukf-sim")
    from slip_ukf_ros.bag.runlog import write_run_mcap

    try:
        write_run_mcap(
            log,
            out / "run.mcap",
            config,
            robot_params(config.shared),
            extra=applied_messages(log),
            overwrite=args.overwrite,
        )
    except OSError as exc:
        raise disk_full(exc, out, metrics) from None
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
    if args.plots:
        from slip_ukf_ros.analysis.figures import plot_bag

        plot_bag(out / "run.mcap", out / "plots", title=Path(args.params).stem)
    te, sr = metrics["tracking_error"], metrics["slip_rmse"]
    if metrics["status"] == "diverged":
        print(f"slip-ukf-sim: {metrics['reason']}; the run up to it is in {out}", file=sys.stderr)
        return EXIT_DIVERGED
    print(
        f"steps {metrics['steps']}  |e| mean {te['mean']:.4f} max {te['max']:.4f} final {te['final']:.4f}  "
        f"slip RMSE L {_fmt(sr['left'])} R {_fmt(sr['right'])}  wall {log.wall_s:.2f} s  -> {out}"
    )
    return 0


#: a write refused for want of space (a full disk, a quota, the file size limit)
NO_SPACE = (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)


def disk_full(exc: OSError, out: Path, metrics: dict) -> OSError:
    """The error to report when writing ``out/run.mcap`` failed: one line naming the file, how much
    of it is on disk and how to read it. What was written stays: the MCAP chunks before the
    failure are complete (our readers read them, ``slip-ukf-analyze OUT --repair`` rewrites the
    file for other readers); metrics.json is written too, if there is room, saying so."""
    bag = out / "run.mcap"
    if exc.errno not in NO_SPACE:
        return exc if exc.filename else OSError(exc.errno, exc.strerror or str(exc), str(bag))
    size = bag.stat().st_size if bag.exists() else 0
    note = f"incomplete: {exc.strerror} after {size} bytes"
    try:
        (out / "metrics.json").write_text(json.dumps({**metrics, "run_mcap": note}, indent=2) + "\n")
    except OSError:
        pass  # no room for it either: the bag's chunks are what is left
    return OSError(
        exc.errno,
        f"{exc.strerror} after {size} bytes; the steps written are readable "
        f"(slip-ukf-analyze {out} --repair for other readers)",
        str(bag),
    )


def _fmt(x: float | None) -> str:
    return "n/a" if x is None else f"{x:.4f}"


if __name__ == "__main__":
    sys.exit(main())
