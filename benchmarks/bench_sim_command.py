"""The whole ``slip-ukf-sim`` command, start to exit: E2, ODE plant, 100 s (target ≥ 100× real time).

Prints the best of ``--repeat`` wall times of the command as a subprocess (python start, imports,
the loop, run.mcap, metrics.json), its real-time factor (simulated s / wall s) and ratio to the
target, and in one fresh interpreter the CPU seconds of each phase: imports
(``slip_ukf_ros.app.sim``), importing numba with the kernel modules, the closed loop with the report
(``sim.run_experiment``: the fused kernel loaded from the numba cache, then run), writing run.mcap
(``runlog.write_run_mcap``), and the loop's own wall time (``wall_s`` of metrics.json).
CPU seconds (``time.process_time``) next to wall, so that the breakdown means something on a
loaded machine; the load average is printed with the numbers; nothing is asserted.

    .venv/bin/python benchmarks/bench_sim_command.py [--repeat 3] [--duration 100]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

from bench_reestimate import best_fields, command_s  # this folder: sys.path[0] when run

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
TARGET_RTF = 100.0

PHASES = """
import time
c0, w0 = time.process_time(), time.perf_counter()
from pathlib import Path
from slip_ukf_ros.app import sim
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import robot_params
c1 = time.process_time()
import slip_ukf_ros.core.jit.closed_loop  # numba and the kernel modules (no kernel loaded yet)
c2 = time.process_time()
config = load_config(PARAMS, SETS)
log, metrics = sim.run_experiment(config)
c3 = time.process_time()
from slip_ukf_ros.bag.runlog import write_run_mcap
write_run_mcap(log, Path(OUT), config, robot_params(config.shared))
c4 = time.process_time()
print(c1 - c0, c2 - c1, c3 - c2, c4 - c3, time.perf_counter() - w0, log.wall_s)
"""


def phases(sets: list[str], tmp: Path, repeat: int) -> list[float]:
    """Best CPU seconds of imports, numba import, loop, write, the wall total and the loop's own
    wall (``log.wall_s``), each in a fresh interpreter."""
    return best_fields(
        [
            f"PARAMS = {str(E2)!r}\nSETS = {sets!r}\nOUT = {str(tmp / f'phases{k}.mcap')!r}\n" + PHASES
            for k in range(repeat)
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="repeats of each figure (best taken)")
    parser.add_argument("--duration", type=float, default=100.0, help="simulated seconds")
    args = parser.parse_args()
    sets = [f"duration={args.duration}"]
    sim = str(Path(sys.executable).parent / "slip-ukf-sim")
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        argv = [sim, str(E2), "--out", str(tmp / "run"), "--overwrite", "--quiet"]
        whole = command_s([*argv, *[a for s in sets for a in ("--set", s)]], args.repeat)
        start = command_s([sys.executable, "-c", "import slip_ukf_ros.app.sim"], args.repeat)
        imp, numba, loop, write, wall, inner = phases(sets, tmp, args.repeat)
    rtf = args.duration / whole
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| figure | value | target | ratio to target |")
    print("|---|---|---|---|")
    print(
        f"| `slip-ukf-sim` E2 ODE {args.duration:g} s, start to exit | {whole:.2f} s = {rtf:.0f}× real time "
        f"| ≥ {TARGET_RTF:.0f}× | {rtf / TARGET_RTF:.2f} |"
    )
    print(f"| python start + `import slip_ukf_ros.app.sim` | {start:.2f} s | | |")
    total = imp + numba + loop + write
    for name, cpu in (
        ("imports", imp),
        ("import numba and the kernel modules", numba),
        ("closed loop + report (run_experiment: first kernel load, fused loop)", loop),
        ("write run.mcap", write),
    ):
        print(f"| phase: {name} | {cpu:.3f} CPU s ({cpu / total:.0%}) | | |")
    print(f"| phases in one process | {total:.3f} CPU s, {wall:.3f} s wall | | |")
    print(f"| the closed loop itself (metrics wall_s, kernel loaded) | {inner:.3f} s | | |")


if __name__ == "__main__":
    main()
