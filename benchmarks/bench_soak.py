"""Soak and chaos: the estimator and controller nodes as a robot runs them for hours.

``memory``: one estimator node in this process (its callbacks called with decoded messages, its
publishers real) stepped ``--steps`` times (10⁶ by default: 2.8 h at 100 Hz); the RSS after the
first 10⁵ steps and at the end, and the growth between them (target ≤ 5 MB).

``chaos``: the estimator and controller as real processes over DDS, fed robot-style by the robot
of benchmarks/soak_robot.py (an ODE base on a base controller of its own, so its trajectory is
the same whatever the nodes answer) for ``--sim-seconds`` of simulated time at 100 Hz (3600 by
default), with faults of every kind of docs/faults.md injected in random order, ``--gap`` s apart,
until 20 s before the end; then the same run without faults. The robot keeps at most a few
seconds of steps ahead of the nodes' answers (flow control; no wall-clock bound decides
anything). Reported: the nodes' exit status (and no traceback), non-finite values published, the
peak commanded torque against the limit, the nodes' RSS every 60 s and its growth from 10 min to
the end, and the slip RMSE over the 10 s after the last fault against the fault-free run's over
the same 10 s (target ≤ 1.2×).

    python benchmarks/bench_soak.py memory [--steps 1000000]
    python benchmarks/bench_soak.py chaos [--sim-seconds 3600] [--seed 3] [--gap 2 8] [--parallel]
                                          [--memory-trace DIR] [--bare]

Prints one JSON line per run.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "test"))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")

from soak_robot import DT, rss_mb  # noqa: E402 - benchmarks/ is on the path from here on

# --------------------------------------------------------------------------- memory


def memory(steps: int) -> dict:
    """RSS of an estimator node stepped ``steps`` times in this process."""
    import rclpy
    import ros_helpers as rh

    from slip_ukf_ros.nodes.estimator import EstimatorNode
    from slip_ukf_ros.wire import msgs

    rclpy.init(args=["--ros-args", "--params-file", str(rh.E2), "-r", "__node:=estimator"], domain_id=rh.domain_id())
    node = EstimatorNode()
    T = msgs.rosbags_resolver()
    rng = np.random.default_rng(1)
    marks: dict[int, float] = {}
    tic = time.perf_counter()
    for k in range(steps):
        t = msgs.Nanoseconds(k * 10_000_000)
        s = 0.2 * k * DT
        y = np.array([1 + s * 0.7071, 1 + s * 0.7071, math.pi / 4, 2.03, 2.03]) + 1e-3 * rng.standard_normal(5)
        node.on_odom(msgs.odometry(T, t, y[:3], (0.0, 0.0)))
        node.on_joints(msgs.measured_joint_states(T, t, y[3:5]))
        left, right = msgs.wheel_torques(T, t, np.zeros(2))
        node.on_torque(0, left)
        node.on_torque(1, right)
        if (k + 1) % 100_000 == 0 or k + 1 in (10_000, steps):
            marks[k + 1] = rss_mb()
    wall = time.perf_counter() - tic
    node.destroy_node()
    rclpy.shutdown()
    start = marks.get(100_000, marks[min(marks)])
    return {
        "bench": "soak_memory",
        "steps": steps,
        "published_steps": node.k + 1,
        "rss_mb": marks,
        "growth_mb_after_1e5": marks[steps] - start,
        "target_mb": 5.0,
        "wall_s": wall,
        "loadavg": os.getloadavg(),
    }


# --------------------------------------------------------------------------- chaos

PACE_STEPS = 10  # the robot waits for the nodes' answer to the quiet step this many steps back
SETTLE_STEPS = 200  # steps after a fault before a step counts as quiet (one the nodes surely answer)
RSS_EVERY = 6000  # steps between two RSS samples (60 s of simulated time)
RECOVERY_S = 3.0  # s of stamps after the last fault from which every step must have its torques


def run_chaos(
    sim_s: float,
    seed: int,
    faults: bool,
    workdir: Path,
    gap_s: tuple[float, float] = (2.0, 8.0),
    memory_trace: Path | None = None,
    bare: bool = False,
) -> dict:
    """One run of the robot of benchmarks/soak_robot.py (with ``faults`` or without); its figures.
    ``memory_trace``: the nodes trace their memory into that folder (nodes/memory_trace.py);
    ``bare``: a bare rclpy node with the same traffic beside them (benchmarks/bare_subscriber.py),
    its RSS sampled with theirs."""
    import subprocess

    import ros_helpers as rh
    from faults_peer import start_node, stop_node
    from soak_robot import Robot, schedule

    from slip_ukf_ros.nodes.memory_trace import MEMORY_TRACE_ENV

    domain = rh.domain_id()
    if memory_trace is not None:
        memory_trace.mkdir(parents=True, exist_ok=True)
        os.environ[MEMORY_TRACE_ENV] = str(memory_trace)  # the nodes' environment is this one's
    logs = {name: workdir / f"{name}.log" for name in ("estimator", "controller")}
    procs = {name: start_node(name, domain, log) for name, log in logs.items()}
    if bare:
        logs["bare"] = workdir / "bare.log"
        cmd = [sys.executable, str(ROOT / "benchmarks" / "bare_subscriber.py"), str(domain)]
        procs["bare"] = subprocess.Popen(
            cmd, env=rh.ros_env(domain), stdout=logs["bare"].open("w"), stderr=subprocess.STDOUT
        )
    robot = Robot(domain, seed)
    for name, proc in procs.items():
        robot.peer.watch(proc, logs[name])  # a node that exits ends every wait at once
    plan = schedule(sim_s, np.random.default_rng(seed), gap_s)
    try:
        robot.wait_for(robot.matched, "the nodes")
        out = _loop(robot, plan if faults else [], sim_s, domain, procs)
    finally:
        robot.close()
        codes = {n: stop_node(p, logs[n]) for n, p in procs.items()}
    out["fault_kinds"] = sorted({f for _, f in plan}) if faults else []
    out.update(_score(robot, plan, sim_s, out.pop("stamps")), exit_codes=codes, faults=len(plan) if faults else 0)
    return out


def _loop(robot, plan: list[tuple[float, str]], sim_s: float, domain: int, procs: dict) -> dict:
    """Step the robot through ``sim_s`` s with the faults of ``plan``; stamps, RSS samples, wall time."""
    from soak_robot import CLOCK_STEP_NS, FAULT_S

    steps = int(round(sim_s / DT))
    starts = {int(round(t / DT)): f for t, f in plan}
    active, until, quiet_from = None, -1, SETTLE_STEPS  # (the first steps: the nodes start up)
    quiet = np.zeros(steps, dtype=bool)
    stamps, rss = np.zeros(steps, dtype=np.int64), []
    sample = robot.plant.reset()
    tic = time.perf_counter()
    for k in range(steps):
        if k in starts:
            # a fault starts on no backlog: a second /odom writer would have the steps before it rejected
            if k and quiet[k - 1]:
                robot.pace(lambda j=k - 1: robot.answered(j))
            active, until = starts[k], k + max(1, int(round(FAULT_S[starts[k]] / DT)))
            if active in CLOCK_STEP_NS:
                robot.jump_clock(active)
            if active == "rogue":
                robot.start_rogue(domain)
        if k == until:
            robot.stop_rogue()
            active, quiet_from = None, k + SETTLE_STEPS
        stamps[k] = robot.send(k, sample, active)
        quiet[k] = active is None and k >= quiet_from
        for _ in range(4):
            robot.spin_some()
        j = k - PACE_STEPS  # flow control: the nodes keep up with the robot, within 0.1 s of stamps
        if j >= 0 and quiet[j]:
            robot.pace(lambda j=j: robot.answered(j))
        robot.control(k, sample)
        sample = robot.plant.step(robot.tau)
        if (k + 1) % RSS_EVERY == 0 or k + 1 == steps:
            rss.append((round((k + 1) * DT), *(round(rss_mb(p.pid), 2) for p in procs.values())))
            print(
                json.dumps(
                    {
                        "progress": "faults" if plan else "clean",
                        "sim_s": rss[-1][0],
                        "rss_mb": rss[-1][1:],
                        "wall_s": round(time.perf_counter() - tic, 1),
                        "loadavg": os.getloadavg()[0],
                    }
                ),
                file=sys.stderr,
                flush=True,
            )
    last = int(stamps[-1])
    robot.wait_for(lambda: last in robot.got.slip and last in robot.got.torque, "the answers to the last step")
    robot.peer.spin(0.5)
    return {"stamps": stamps, "rss_mb": rss, "wall_s": time.perf_counter() - tic, "pace_timeouts": robot.pace_timeouts}


def _score(robot, plan: list[tuple[float, str]], sim_s: float, stamps: np.ndarray) -> dict:
    """Slip RMSE over the 10 s after the last fault of ``plan`` (the same 10 s in a run without
    faults), the controller's answers there, non-finite values, the peak torque, RSS growth."""
    from soak_robot import last_fault_end

    got = robot.got
    start = last_fault_end(plan, sim_s)
    window = range(int(math.ceil(start / DT)), min(len(stamps), int(math.ceil((start + 10.0) / DT))))
    err = [
        got.slip[int(stamps[k])] - np.array([robot.truth[0](k * DT), robot.truth[1](k * DT)])
        for k in window
        if int(stamps[k]) in got.slip
    ]
    answered = np.array([all(math.isfinite(v) for v in got.torque.get(int(stamps[k]), [math.nan])) for k in window])
    late = np.flatnonzero(~answered)  # steps of the window without a torque pair
    after = int(round(RECOVERY_S / DT))
    e = np.asarray(err)
    return {
        "window_s": (start, start + 10.0),
        "window_steps": len(window),
        "estimates_in_window": len(e),
        "torques_in_window": int(answered.sum()),
        "torques_after_recovery": int(answered[after:].sum()),
        "steps_after_recovery": len(answered[after:]),
        "answered_from_s": round((late[-1] + 1) * DT, 2) if len(late) else 0.0,
        "slip_rmse": float(np.sqrt(np.mean(e**2))) if len(e) else None,
        "estimates": got.estimates,
        "torque_pairs": got.torques,
        "nonfinite": dict(got.nonfinite),
        "all_finite": not got.nonfinite,
        "peak_torque": got.peak_torque,
        "torque_limit": robot.limit,
    }


def rss_growth(rss: list[tuple]) -> dict[str, float]:
    """RSS growth (MB) of each node from the sample at 10 min (a sixth of a shorter run: start-up
    and the heap's settling left out) to the end."""
    first = next((r for r in rss if r[0] >= min(600, rss[-1][0] / 6)), rss[0])
    names = ("estimator", "controller", "bare")[: len(rss[-1]) - 1]
    return {**{n: round(rss[-1][i + 1] - first[i + 1], 2) for i, n in enumerate(names)}, "from_s": first[0]}


def chaos(
    sim_s: float,
    seed: int,
    gap_s: tuple[float, float] = (2.0, 8.0),
    parallel: bool = False,
    memory_trace: Path | None = None,
    bare: bool = False,
) -> dict:
    """The run with faults and the same run without (at once in two processes with ``parallel``:
    each run is paced by its own nodes' answers, so the two do not interact); both runs' figures
    and the ratio of their slip RMSEs. ``memory_trace``, ``bare``: :func:`run_chaos`'s (the
    traces in ``memory_trace/chaos`` and ``memory_trace/clean``)."""
    with tempfile.TemporaryDirectory() as d:
        jobs = [
            (
                sim_s,
                seed,
                name == "chaos",
                Path(d) / name,
                gap_s,
                None if memory_trace is None else memory_trace / name,
                bare,
            )
            for name in ("chaos", "clean")
        ]
        for job in jobs:
            job[3].mkdir()
        if parallel:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            with ProcessPoolExecutor(2, mp_context=multiprocessing.get_context("spawn")) as pool:
                results = list(pool.map(run_chaos, *zip(*jobs, strict=True)))
        else:
            results = [run_chaos(*job) for job in jobs]
    runs = dict(zip(("chaos", "clean"), results, strict=True))
    for run in runs.values():
        run["rss_growth_mb"] = rss_growth(run["rss_mb"])
    a, b = runs["chaos"]["slip_rmse"], runs["clean"]["slip_rmse"]
    return {
        "bench": "soak_chaos",
        "sim_s": sim_s,
        "seed": seed,
        "gap_s": gap_s,
        **runs,
        "rmse_ratio": a / b if a and b else None,
        "target_ratio": 1.2,
        "loadavg": os.getloadavg(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="mode", required=True)
    m = sub.add_parser("memory")
    m.add_argument("--steps", type=int, default=1_000_000)
    c = sub.add_parser("chaos")
    c.add_argument("--sim-seconds", type=float, default=3600.0)
    c.add_argument("--seed", type=int, default=3)
    c.add_argument(
        "--gap", type=float, nargs=2, default=(2.0, 8.0), metavar=("MIN", "MAX"), help="s between two faults (uniform)"
    )
    c.add_argument("--parallel", action="store_true", help="the two runs at once, in two processes")
    c.add_argument(
        "--memory-trace",
        type=Path,
        metavar="DIR",
        help="the nodes trace their memory (tracemalloc) into DIR/chaos and DIR/clean",
    )
    c.add_argument("--bare", action="store_true", help="a bare rclpy node with the same traffic beside the nodes")
    args = parser.parse_args(argv)
    result = (
        memory(args.steps)
        if args.mode == "memory"
        else chaos(args.sim_seconds, args.seed, tuple(args.gap), args.parallel, args.memory_trace, args.bare)
    )
    print(json.dumps(result, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
