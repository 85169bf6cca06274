"""Where the node suite's lock-step time goes: cProfile every node process of one
``slip-ukf-launch`` run (ODE plant, E2, 20 s by default) and print, per node, the CPU time, the
share spent waiting/inside rclpy (DDS, executor, serialisation) and the top functions of our own.

The node processes are not changed: a ``sitecustomize.py`` in a temporary folder put first on
``PYTHONPATH`` starts ``cProfile`` in every Python process that has ``SLIP_UKF_PROFILE_DIR`` set
and writes ``<dir>/<module>-<pid>.prof`` at exit (a node that ends on its own, as in a complete
run). The launcher process itself is profiled too.

    python benchmarks/profile_nodes.py [--duration 20] [--top 8] [--keep DIR]

``--trace`` instead runs the launch with ``SLIP_UKF_TRACE_DIR`` (slip_ukf_ros/nodes/trace.py: every
message received and published, every garbage collection, the plant's deadline misses, on one
monotonic clock) and prints where each step's time goes hop by hop, every deadline miss with its
hops and wall time, the collections longer than 2 ms and the moments when every process was silent
for more than 20 ms (the kernel's RT throttling, the VM descheduled); ``--freerun`` for the free-run PyBullet
run of bench_nodes.py (E8, 100 Hz, real time).

    python benchmarks/profile_nodes.py --trace [--freerun] [--duration 30]
"""

from __future__ import annotations

import argparse
import json
import os
import pstats
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from slip_ukf_ros.nodes.trace import EVENT, GC_START, GC_STOP

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
E8 = ROOT / "params" / "e8_bullet_low_friction.yaml"
NODES = ("plant", "estimator", "controller", "trajectory", "recorder")
#: the hops of a step: (label, (node, rx|tx, topic) where it starts, where it ends)
HOPS = (
    ("plant /odom -> estimator rx", ("plant", "tx", "/odom"), ("estimator", "rx", "/odom")),
    ("estimator rx -> /slip_ukf/slip tx", ("estimator", "rx", "/odom"), ("estimator", "tx", "/slip_ukf/slip")),
    ("plant /odom -> trajectory rx", ("plant", "tx", "/odom"), ("trajectory", "rx", "/odom")),
    ("trajectory rx -> /reference tx", ("trajectory", "rx", "/odom"), ("trajectory", "tx", "/reference")),
    (
        "/slip_ukf/slip tx -> controller rx",
        ("estimator", "tx", "/slip_ukf/slip"),
        ("controller", "rx", "/slip_ukf/slip"),
    ),
    ("controller rx -> torque tx", ("controller", "rx", "/slip_ukf/slip"), ("controller", "tx", "/wheel_right/torque")),
    ("torque tx -> plant rx", ("controller", "tx", "/wheel_right/torque"), ("plant", "rx", "/wheel_right/torque")),
    ("measurement -> torque (round trip)", ("plant", "tx", "/odom"), ("plant", "rx", "/wheel_right/torque")),
)

SITECUSTOMIZE = """
import atexit, cProfile, os, sys
_dir = os.environ.get("SLIP_UKF_PROFILE_DIR")
if _dir:
    _prof = cProfile.Profile()
    _prof.enable()

    def _dump():
        _prof.disable()
        name = (sys.argv[0] or "python").replace("/", "_")
        for i, a in enumerate(sys.argv[:-1]):
            if a == "-m":
                name = sys.argv[i + 1]
        if "-m" in getattr(sys, "orig_argv", []):
            name = sys.orig_argv[sys.orig_argv.index("-m") + 1]
        _prof.dump_stats(os.path.join(_dir, f"{name}-{os.getpid()}.prof"))

    atexit.register(_dump)
"""

#: where a function's file says it belongs (the first match wins)
BUCKETS = (
    ("rclpy / DDS", ("rclpy", "rosidl", "rmw", "_rclpy")),
    ("our code", ("slip_ukf_ros",)),
    ("numpy / numba", ("numpy", "numba", "llvmlite")),
    ("imports", ("<frozen importlib", "importlib")),
)


def bucket_of(filename: str, func: str) -> str:
    """The bucket of one profiled function (builtins, file "~", by their name)."""
    if filename == "~":
        if "rclpy" in func:
            return "rclpy wait + DDS (spin_once)"
        if "sleep" in func:
            return "sleep"
        if any(k in func for k in ("marshal", "_imp.", "builtins.exec", "builtins.compile")):
            return "imports"
    for name, keys in BUCKETS:
        if any(k in filename for k in keys):
            return name
    return "other (stdlib, yaml, builtins)"


def summarise(path: Path, top: int) -> list[str]:
    """Own-time per bucket and the top own-code functions by cumulative time."""
    stats = pstats.Stats(str(path))
    total = sum(v[2] for v in stats.stats.values())  # tottime sums to the profiled CPU+wait time
    per: dict[str, float] = {}
    for (filename, _, func), (_, _, tt, _, _) in stats.stats.items():
        key = bucket_of(filename, func)
        per[key] = per.get(key, 0.0) + tt
    lines = [
        f"  total {total:.2f} s: "
        + ", ".join(f"{k} {v / total:.0%}" for k, v in sorted(per.items(), key=lambda kv: -kv[1]))
    ]
    ours = [(v[3], k) for k, v in stats.stats.items() if "slip_ukf_ros" in k[0]]
    for cum, (filename, line, func) in sorted(ours, reverse=True)[:top]:
        short = filename[filename.index("slip_ukf_ros") :]
        lines.append(f"    {cum:7.2f} s cumulative  {short}:{line} {func}")
    waits = [(v[2], k) for k, v in stats.stats.items() if k[0] == "~"]
    for tt, (_, _, func) in sorted(waits, reverse=True)[:3]:
        lines.append(f"    {tt:7.2f} s own  {func}")
    return lines


def first_times(rows: list, kind: str, topic: str) -> dict[int, int]:
    """stamp (ns) -> the first trace time (ns) of ``kind`` on ``topic`` with that stamp."""
    out: dict[int, int] = {}
    for t, k, tp, stamp in rows:
        if k == kind and tp == topic and stamp not in out:
            out[stamp] = t
    return out


def trace_report(folder: Path) -> list[str]:
    """The hop table, the deadline misses and the long collections of one traced run (ms)."""
    import numpy as np

    rows = {n: json.loads((folder / f"{n}.json").read_text()) for n in NODES}
    index = {key: first_times(rows[key[0]], key[1], key[2]) for _, a, b in HOPS for key in (a, b)}
    start = index[HOPS[0][1]]
    stamps = sorted(start)
    t0 = start[stamps[0]]
    table = np.array(
        [
            [(index[b][s] - index[a][s]) / 1e6 if s in index[a] and s in index[b] else np.nan for _, a, b in HOPS]
            for s in stamps
        ]
    )
    lines = ["hop (ms over every step)                median     p99     max"]
    for j, (label, _, _) in enumerate(HOPS):
        col = table[:, j]
        lines.append(f"  {label:36s} {np.nanmedian(col):7.3f} {np.nanpercentile(col, 99):7.3f} {np.nanmax(col):7.2f}")
    misses = [s for _, k, tp, s in rows["plant"] if k == EVENT and tp == "deadline_miss"]
    lines.append(f"deadline misses {len(misses)} (wall s since step 0; the hops above, ms):")
    for s in misses:
        i = stamps.index(s)
        hops = " ".join(f"{x:6.2f}" for x in table[i])
        lines.append(f"  t {s / 1e9:7.2f} s, wall {(start[s] - t0) / 1e9:7.3f} s: {hops}")
    lines.append("collections longer than 2 ms from step 0 on (wall s since step 0, ms, generation):")
    for name in NODES:
        begun = None
        for t, k, tp, _ in rows[name]:
            if k == GC_START:
                begun = (t, tp)
            elif k == GC_STOP and begun is not None:
                if t - begun[0] > 2e6 and begun[0] >= t0:
                    lines.append(f"  {name:10s} {(begun[0] - t0) / 1e9:8.3f} {(t - begun[0]) / 1e6:7.2f} {begun[1]}")
                begun = None
    end = max(start.values())
    times = sorted(t for name in NODES for t, *_ in rows[name] if t0 <= t <= end)
    gaps = [
        f"{(a - t0) / 1e9:.3f} s: {(b - a) / 1e6:.1f} ms"
        for a, b in zip(times[:-1], times[1:], strict=True)
        if b - a > 20e6
    ]
    lines.append(f"every process silent > 20 ms (RT throttling, the VM descheduled): {', '.join(gaps) or 'never'}")
    return lines


def run_traced(args: argparse.Namespace) -> None:
    """``--trace``: one traced launch, then :func:`trace_report`."""
    with tempfile.TemporaryDirectory(prefix="trace_nodes_") as tmp:
        tmp = Path(tmp)
        (tmp / "trace").mkdir()
        sets = [f"duration={args.duration}"]
        if args.freerun:
            sets += ["plant.clock_mode=freerun", "plant.real_time_factor=1.0"]
        params = str(E8 if args.freerun else E2)
        cmd = [sys.executable, "-m", "slip_ukf_ros.app.launch", params, "--out", str(tmp / "run")]
        for item in sets:
            cmd += ["--set", item]
        env = {**os.environ, "SLIP_UKF_TRACE_DIR": str(tmp / "trace")}
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        run = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if run.returncode != 0:
            raise SystemExit(f"slip-ukf-launch failed ({run.returncode}):\n{run.stdout}\n{run.stderr[-3000:]}")
        m = json.loads((tmp / "run" / "metrics.json").read_text())
        t = m["timing"]
        print(
            f"traced {'free-run PyBullet (E8)' if args.freerun else 'lock-step ODE (E2)'}, {args.duration:g} s: "
            f"real-time factor {t['real_time_factor']:.2f}, deadline misses {m.get('deadline_misses')}, "
            f"round trip median {t['round_trip_ms']['median']:.2f} ms, p99 {t['round_trip_ms']['p99']:.2f} ms; "
            f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
        )
        print("\n".join(trace_report(tmp / "trace")))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--top", type=int, default=8, help="own functions listed per node")
    parser.add_argument("--keep", type=Path, default=None, help="keep the .prof files in this folder")
    parser.add_argument("--trace", action="store_true", help="a traced run instead of cProfile (see above)")
    parser.add_argument("--freerun", action="store_true", help="with --trace: the free-run PyBullet run")
    args = parser.parse_args()
    if args.trace:
        run_traced(args)
        return
    with tempfile.TemporaryDirectory(prefix="profile_nodes_") as tmp:
        tmp = Path(tmp)
        hook, prof = tmp / "hook", args.keep or tmp / "prof"
        hook.mkdir()
        prof.mkdir(parents=True, exist_ok=True)
        (hook / "sitecustomize.py").write_text(SITECUSTOMIZE)
        env = {
            **os.environ,
            "SLIP_UKF_PROFILE_DIR": str(prof),
            "PYTHONPATH": os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])]),
        }
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        out = tmp / "run"
        cmd = [
            sys.executable,
            "-m",
            "slip_ukf_ros.app.launch",
            str(E2),
            "--out",
            str(out),
            "--set",
            f"duration={args.duration}",
        ]
        tic = time.perf_counter()
        run = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - tic
        if run.returncode != 0:
            raise SystemExit(f"slip-ukf-launch failed ({run.returncode}):\n{run.stdout}\n{run.stderr[-3000:]}")
        metrics = json.loads((out / "metrics.json").read_text())
        t = metrics["timing"]
        print(f"node suite lock-step, ODE plant (E2), {args.duration:g} s simulated, every process under cProfile")
        print(
            f"run wall {t['wall_s']:.2f} s = {t['real_time_factor']:.2f}× real time (profiled: slower than "
            f"bench_nodes.py), {wall:.1f} s with start-up; load average {os.getloadavg()[0]:.1f} "
            f"on {os.cpu_count()} cores\n"
        )
        for path in sorted(prof.glob("*.prof")):
            print(path.stem.rsplit("-", 1)[0])
            print("\n".join(summarise(path, args.top)))


if __name__ == "__main__":
    main()
