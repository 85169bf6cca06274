"""Offline re-estimation of a 100 s x 100 Hz bag, and bag reading, against the issue's targets.

    .venv/bin/python benchmarks/bench_analysis.py [--bag RUN_OR_BAG] [--params FILE] [--repeat 3]

Without ``--bag`` it first records a 100 s E2 run with ``slip-ukf-sim`` into a temporary directory.
Prints (best of ``--repeat``):

- re-estimation wall time, bag reading included (``reestimate.load_inputs`` + one filter over every
  step): ratio against the 1 s target, split into reading and filtering;
- a 3 x 3 grid of Q x R (one batch of 9 filters) and a 2-point α grid (two batches);
- bag reading in messages/s against 200,000: ``series.read_run`` (every topic decoded into numpy
  arrays), the topics re-estimation reads, and the raw scan ``bag.reader.iter_raw`` for reference.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from slip_ukf_ros.analysis import reestimate as rees  # noqa: E402
from slip_ukf_ros.analysis import series as ser  # noqa: E402
from slip_ukf_ros.analysis.inputs import READ_TOPICS
from slip_ukf_ros.bag.mcap_scan import iter_raw
from slip_ukf_ros.base.config import load_config  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
TARGET_S = 1.0
TARGET_MSG_S = 200_000.0


def best(fn, repeat: int) -> tuple[float, object]:
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bag", help="run directory or bag (default: record a 100 s E2 run first)")
    ap.add_argument("--params", default=str(E2))
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    tmp = None
    if args.bag is None:
        from slip_ukf_ros.app.sim import main as sim

        tmp = tempfile.TemporaryDirectory(prefix="bench_analysis_")
        args.bag = str(Path(tmp.name) / "e2")
        print("recording a 100 s E2 run with slip-ukf-sim ...", flush=True)
        sim([args.params, "--out", args.bag])
    bag = ser.locate(args.bag).bag
    config = load_config(args.params)

    def single():
        t0 = time.perf_counter()
        inputs, _ = rees.load_inputs(bag)
        t1 = time.perf_counter()
        est = rees.reestimate(inputs, [config], keep_P=False)
        return t1 - t0, time.perf_counter() - t1, inputs.steps, est

    wall, (t_read, t_filter, steps, _) = best(single, args.repeat)
    print(
        f"re-estimation, 1 filter, {steps} steps: {wall:.3f} s wall (read {t_read:.3f} s, filter {t_filter:.3f} s, "
        f"{t_filter / steps * 1e6:.0f} µs/step); target {TARGET_S:g} s: ratio {wall / TARGET_S:.2f}"
    )
    inputs, _ = rees.load_inputs(bag)
    qr = [
        load_config(args.params, [f"estimator.q_diag={[q] * 7}", f"estimator.r_diag={[r] * 5}"])
        for q in (1e-6, 1e-5, 1e-4)
        for r in (1e-6, 1e-5, 1e-4)
    ]
    t_grid, _ = best(lambda: rees.reestimate(inputs, qr, keep_P=False), 1)
    print(
        f"grid Q x R, 9 filters in 1 batch: {t_grid:.3f} s ({t_grid / 9:.3f} s per point; one filter alone "
        f"{t_filter:.3f} s)"
    )
    al = [load_config(args.params, [f"estimator.alpha={a}"]) for a in (0.001, 0.5)]
    t_al, _ = best(lambda: rees.reestimate(inputs, al, keep_P=False), 1)
    print(f"grid alpha, 2 filters in 2 batches: {t_al:.3f} s")

    n_all = sum(1 for _ in iter_raw(bag))
    t_raw, _ = best(lambda: sum(1 for _ in iter_raw(bag)), args.repeat)
    t_all, run = best(lambda: ser.read_run(bag), args.repeat)
    n_some = sum(run.counts.get(t, 0) for t in READ_TOPICS)
    t_some, _ = best(lambda: ser.read_run(bag, READ_TOPICS), args.repeat)
    for what, n, t in (
        ("read_run, every topic decoded", n_all, t_all),
        ("read_run, the re-estimation topics", n_some, t_some),
        ("iter_raw, raw scan (reference)", n_all, t_raw),
    ):
        rate = n / t
        print(
            f"{what}: {n} messages in {t:.3f} s = {rate:,.0f} msg/s; target {TARGET_MSG_S:,.0f}: "
            f"ratio {rate / TARGET_MSG_S:.2f}"
        )
    if tmp is not None:
        tmp.cleanup()
    return 0


if __name__ == "__main__":
    sys.exit(main())
