"""Where ``slip-ukf-reestimate`` of a 100 s E2 run spends its time (target ≤ 0.5 s, start to exit).

Prints, for one recorded 100 s E2 run (``slip-ukf-sim``, 10 001 steps, ~130k messages):
the whole command start to exit (with and without ``--no-mcap``), and in one process the CPU
seconds of each phase — imports, reading the bag (``reestimate.load_inputs``: the fast column
reader), importing numba with the kernel modules, the filter (``reestimate.reestimate``: the
series kernel loaded from the numba cache, then run), writing ``reestimated.mcap`` (90k
recorded messages copied raw plus 50k new ones from byte templates). Best of ``--repeat``;
CPU seconds (``time.process_time``) as well as wall, so that the breakdown means something on
a loaded machine; the ratios to the target are printed, nothing is asserted.

    .venv/bin/python benchmarks/bench_reestimate.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
TARGET_S = 0.5

PHASES = f"""
import time
c0, w0 = time.process_time(), time.perf_counter()
from pathlib import Path
from slip_ukf_ros.analysis import reestimate as rees
from slip_ukf_ros.base.config import load_config
c1, w1 = time.process_time(), time.perf_counter()
config = load_config({str(E2)!r})
inputs, run = rees.load_inputs(RUN)
c2, w2 = time.process_time(), time.perf_counter()
import slip_ukf_ros.core.jit.series  # numba and the kernel modules (no kernel loaded yet)
c2b = time.process_time()
est = rees.reestimate(inputs, [config], keep_P=True)
c3, w3 = time.process_time(), time.perf_counter()
rees.write_estimate_mcap(Path(OUT), Path(RUN), inputs, est[0], config)
c4, w4 = time.process_time(), time.perf_counter()
print(c1 - c0, c2 - c1, c2b - c2, c3 - c2b, c4 - c3, w4 - w0)
"""


def command_s(argv: list[str], repeat: int) -> float:
    """Best wall seconds of a command from start to exit."""
    best = float("inf")
    for _ in range(repeat):
        tic = time.perf_counter()
        subprocess.run(argv, check=True, capture_output=True)
        best = min(best, time.perf_counter() - tic)
    return best


def best_fields(codes: list[str]) -> list[float]:
    """Each program of ``codes`` in a fresh interpreter; the smallest of each number it prints."""
    best: list[float] = []
    for code in codes:
        text = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
        values = [float(v) for v in text.split()]
        best = [min(b, v) for b, v in zip(best, values, strict=True)] if best else values
    return best


def phases(run: Path, tmp: Path, repeat: int) -> list[float]:
    """Best CPU seconds of each phase (imports, read, numba import, estimate, write) and the wall total, each
    in a fresh interpreter."""
    return best_fields(
        [f"RUN = {str(run)!r}\nOUT = {str(tmp / f'phases{k}.mcap')!r}\n" + PHASES for k in range(repeat)]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="repeats of each figure (best taken)")
    args = parser.parse_args()
    bindir = Path(sys.executable).parent
    with tempfile.TemporaryDirectory() as tmp_name:
        tmp = Path(tmp_name)
        subprocess.run(
            [str(bindir / "slip-ukf-sim"), str(E2), "--out", str(tmp / "run"), "--quiet"],
            check=True,
            capture_output=True,
        )
        run = tmp / "run" / "run.mcap"
        base = [str(bindir / "slip-ukf-reestimate"), str(run), str(E2), "--overwrite", "--quiet"]
        whole = command_s([*base, "--out", str(tmp / "re")], args.repeat)
        no_mcap = command_s([*base, "--out", str(tmp / "re2"), "--no-mcap"], args.repeat)
        start = command_s([sys.executable, "-c", "import slip_ukf_ros.analysis.reestimate"], args.repeat)
        imp, read, numba, est, write, wall = phases(run, tmp, args.repeat)
    print(f"load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n")
    print("| figure | value | target | ratio to target |")
    print("|---|---|---|---|")
    print(
        f"| `slip-ukf-reestimate` 100 s E2, start to exit | {whole:.2f} s | ≤ {TARGET_S} s | {TARGET_S / whole:.2f} |"
    )
    print(f"| the same with `--no-mcap` | {no_mcap:.2f} s | | {TARGET_S / no_mcap:.2f} |")
    print(f"| python start + `import slip_ukf_ros.analysis.reestimate` | {start:.2f} s | | |")
    total = imp + read + numba + est + write
    for name, cpu in (
        ("imports", imp),
        ("read the bag (load_inputs)", read),
        ("import numba and the kernel modules", numba),
        ("filter (reestimate: first kernel load, the series)", est),
        ("write reestimated.mcap", write),
    ):
        print(f"| phase: {name} | {cpu:.3f} CPU s ({cpu / total:.0%}) | | |")
    print(f"| phases in one process | {total:.3f} CPU s, {wall:.3f} s wall | | |")


if __name__ == "__main__":
    main()
