"""Where the node suite's lock-step time goes (issue 14): cProfile every node process of one
``slip-ukf-launch`` run (ODE plant, E2, 20 s by default) and print, per node, the CPU time, the
share spent waiting/inside rclpy (DDS, executor, serialisation) and the top functions of our own.

The node processes are not changed: a ``sitecustomize.py`` in a temporary folder put first on
``PYTHONPATH`` starts ``cProfile`` in every Python process that has ``SLIP_UKF_PROFILE_DIR`` set
and writes ``<dir>/<module>-<pid>.prof`` at exit (a node that ends on its own, as in a complete
run). The launcher process itself is profiled too.

    python benchmarks/profile_nodes.py [--duration 20] [--top 8] [--keep DIR]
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

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"

SITECUSTOMIZE = '''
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
'''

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
    lines = [f"  total {total:.2f} s: " + ", ".join(f"{k} {v / total:.0%}" for k, v in
                                                     sorted(per.items(), key=lambda kv: -kv[1]))]
    ours = [(v[3], k) for k, v in stats.stats.items() if "slip_ukf_ros" in k[0]]
    for cum, (filename, line, func) in sorted(ours, reverse=True)[:top]:
        short = filename[filename.index("slip_ukf_ros"):]
        lines.append(f"    {cum:7.2f} s cumulative  {short}:{line} {func}")
    waits = [(v[2], k) for k, v in stats.stats.items() if k[0] == "~"]
    for tt, (_, _, func) in sorted(waits, reverse=True)[:3]:
        lines.append(f"    {tt:7.2f} s own  {func}")
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds")
    parser.add_argument("--top", type=int, default=8, help="own functions listed per node")
    parser.add_argument("--keep", type=Path, default=None, help="keep the .prof files in this folder")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="profile_nodes_") as tmp:
        tmp = Path(tmp)
        hook, prof = tmp / "hook", args.keep or tmp / "prof"
        hook.mkdir()
        prof.mkdir(parents=True, exist_ok=True)
        (hook / "sitecustomize.py").write_text(SITECUSTOMIZE)
        env = {**os.environ, "SLIP_UKF_PROFILE_DIR": str(prof),
               "PYTHONPATH": os.pathsep.join([str(hook), *filter(None, [os.environ.get("PYTHONPATH")])])}
        env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        out = tmp / "run"
        cmd = [sys.executable, "-m", "slip_ukf_ros.launch", str(E2), "--out", str(out), "--set",
               f"duration={args.duration}"]
        tic = time.perf_counter()
        run = subprocess.run(cmd, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - tic
        if run.returncode != 0:
            raise SystemExit(f"slip-ukf-launch failed ({run.returncode}):\n{run.stdout}\n{run.stderr[-3000:]}")
        metrics = json.loads((out / "metrics.json").read_text())
        t = metrics["timing"]
        print(f"node suite lock-step, ODE plant (E2), {args.duration:g} s simulated, every process under cProfile")
        print(f"run wall {t['wall_s']:.2f} s = {t['real_time_factor']:.2f}× real time (profiled: slower than "
              f"bench_nodes.py), {wall:.1f} s with start-up; load average {os.getloadavg()[0]:.1f} "
              f"on {os.cpu_count()} cores\n")
        for path in sorted(prof.glob("*.prof")):
            print(path.stem.rsplit("-", 1)[0])
            print("\n".join(summarise(path, args.top)))


if __name__ == "__main__":
    main()
