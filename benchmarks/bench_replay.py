"""Timing of ``slip-ukf-replay --realtime`` on ``/clock`` (moved here from test_analysis.py: a
test asserts what arrived, never how fast).

Records a 5 s E2 run with ``slip-ukf-sim``, replays its ``/clock`` in real time to a subscriber
(``clock_probe.py``) on a domain of its own, and prints the inter-arrival error (arrival interval
minus recorded interval) median / p99 / max in ms and the drift over the run. The figures the
replay aims at on an idle machine: median ≤ 0.2 ms, p99 ≤ 1 ms, drift ≤ 5 ms; printed as ratios to
those, not asserted (a loaded machine moves them: p99 was 1.37 ms on a busy 2-core machine,
2026-12-15).

    python benchmarks/bench_replay.py [--duration 5] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from slip_ukf_ros.app import domains  # noqa: E402
from slip_ukf_ros.bag import reader as rd  # noqa: E402

E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
BIN = Path(sys.executable).parent
TARGETS_MS = {"median": 0.2, "p99": 1.0, "drift": 5.0}


def replay_once(run: Path, tmp: Path, env: dict[str, str]) -> dict[str, float]:
    """One real-time replay of ``run``'s /clock: the figures in ms."""
    recorded = rd.read_series(run / "run.mcap", ["/clock"])["/clock"]["stamp_ns"]
    out = tmp / "arrivals.json"
    probe = subprocess.Popen(
        [sys.executable, str(ROOT / "benchmarks" / "clock_probe.py"), str(len(recorded)), str(out)],
        env=env,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert probe.stdout.readline().strip() == "probe up"
        r = subprocess.run(
            [str(BIN / "slip-ukf-replay"), str(run), "--topics", "/clock", "--wait-subscribers", "1", "--realtime"],
            env=env,
            capture_output=True,
            text=True,
        )
        if r.returncode != 0:
            raise SystemExit(f"slip-ukf-replay failed: {r.stderr}")
        probe.wait(120)
    finally:
        if probe.poll() is None:
            probe.kill()
    rows = np.array(json.loads(out.read_text()), dtype=np.int64)
    if len(rows) != len(recorded) or not np.array_equal(rows[:, 1], recorded):
        raise SystemExit(f"the probe got {len(rows)} of {len(recorded)} stamps (or out of order)")
    err_ms = np.abs(np.diff(rows[:, 0]) - np.diff(rows[:, 1])) / 1e6
    drift = ((rows[-1, 0] - rows[0, 0]) - (rows[-1, 1] - rows[0, 1])) / 1e6
    return {
        "median": float(np.median(err_ms)),
        "p99": float(np.percentile(err_ms, 99)),
        "max": float(err_ms.max()),
        "drift": abs(float(drift)),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=5.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    domain, lock = domains.acquire()
    env = {
        **os.environ,
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
        "ROS_DOMAIN_ID": str(domain),
        "PYTHONUNBUFFERED": "1",
    }
    with tempfile.TemporaryDirectory() as tmp_name, lock:
        tmp = Path(tmp_name)
        sim = subprocess.run(
            [str(BIN / "slip-ukf-sim"), str(E2), "--set", f"duration={args.duration}", "--out", str(tmp / "run")],
            env=env,
            capture_output=True,
            text=True,
        )
        if sim.returncode != 0:
            raise SystemExit(f"slip-ukf-sim failed: {sim.stderr}")
        print(f"replay --realtime of /clock, {args.duration:g} s at 100 Hz, domain {domain}")
        print("| try | median ms | p99 ms | max ms | drift ms | median/target | p99/target | drift/target |")
        print("|---|---|---|---|---|---|---|---|")
        for k in range(args.repeat):
            f = replay_once(tmp / "run", tmp, env)
            ratios = " | ".join(f"{f[key] / TARGETS_MS[key]:.2f}" for key in ("median", "p99", "drift"))
            print(f"| {k + 1} | {f['median']:.3f} | {f['p99']:.3f} | {f['max']:.3f} | {f['drift']:.3f} | {ratios} |")


if __name__ == "__main__":
    main()
