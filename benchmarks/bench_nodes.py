"""Node-suite speed: lock-step and free-run through ``slip-ukf-launch`` (five processes,
real DDS, recorded to MCAP), with the figures the plant measures itself.

- lock-step at dt = 0.01 s with the PyBullet plant (E8 low friction) and the ODE plant (E2):
  real-time factor, missed steps, per-step round trip (measurement published → both torques
  back at the plant), median and p99;
- free-run at 100 Hz (real_time_factor 1) for 60 s: deadline misses and the p99 latency from
  measurement to torque command.

Targets (README, Speed): lock-step ODE E2 ≥ 6x real time (the PyBullet lock-step is printed against
the same figure) and 0 missed steps; free-run 0 deadline misses and p99 ≤ 5 ms. Every run prints
the load average at its end (2 shared cores: only ratios within one run count).

    python benchmarks/bench_nodes.py [--duration 20] [--freerun-duration 60] [--scheduling realtime|normal]
        [--skip-freerun] [--skip-bullet] [--repeat N]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
E2 = ROOT / "params" / "e2_ode_alpha0001_bezier.yaml"
E8 = ROOT / "params" / "e8_bullet_low_friction.yaml"
E8_FALLBACK = {  # the report's E8 low-friction setting, if params/ has no E8 file yet
    "/**": {"ros__parameters": {"dt": 0.01, "duration": 20.0, "seed": 1}},
    "plant": {
        "ros__parameters": {
            "backend": "pybullet",
            "initial_pose": [0.0, 0.0, 0.0],
            "lateral_friction": 0.5,
            "measurement_noise_std": [0.01] * 5,
        }
    },
    "estimator": {"ros__parameters": {"alpha": 0.001, "r_diag": [1e-4] * 5, "x0": [0.0] * 7}},
    "controller": {"ros__parameters": {"k1": 1.0, "k2": 8.0, "k3": 2.0, "k4": 3.0, "k5": 3.0}},
    "trajectory": {
        "ros__parameters": {"shape": "circle", "v": 0.8, "omega": 0.2, "ramp": "none", "initial_pose": [0.0, 0.0, 0.0]}
    },
}
TARGET_RTF = 6.0
TARGET_P99_MS = 5.0


def launch(params: Path, out: Path, sets: list[str], scheduling: str) -> dict:
    cmd = [sys.executable, "-m", "slip_ukf_ros.app.launch", str(params), "--out", str(out), "--scheduling", scheduling]
    for s in sets:
        cmd += ["--set", s]
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    tic = time.perf_counter()
    run = subprocess.run(cmd, env=env, capture_output=True, text=True)
    if run.returncode != 0:
        raise SystemExit(f"slip-ukf-launch failed ({run.returncode}):\n{run.stdout}\n{run.stderr}")
    metrics = json.loads((out / "metrics.json").read_text())
    metrics["_launch_s"] = time.perf_counter() - tic
    return metrics


def report(name: str, m: dict, freerun: bool) -> None:
    t = m["timing"]
    rt = t["round_trip_ms"]
    lost = sum((v["published"] or 0) - v["recorded"] for v in m["messages"].values())
    print(f"{name}")
    print(
        f"  steps {m['steps']}, wall {t['wall_s']:.2f} s ({m['_launch_s']:.1f} s with start-up and shutdown), "
        f"messages lost {lost}"
    )
    if freerun:
        print(
            f"  real-time factor {t['real_time_factor']:.3f} (asked 1.0), deadline misses {m['deadline_misses']} "
            f"(target 0)"
        )
        print(
            f"  measurement→torque latency median {rt['median']:.2f} ms, p99 {rt['p99']:.2f} ms, "
            f"max {rt['max']:.2f} ms"
            f"  -> p99 / target {rt['p99'] / TARGET_P99_MS:.2f} (≤ 1 meets {TARGET_P99_MS:g} ms)"
        )
    else:
        print(
            f"  real-time factor {t['real_time_factor']:.2f} ({t['steps_per_s']:.0f} steps/s)  -> "
            f"RTF / target {t['real_time_factor'] / TARGET_RTF:.2f} (≥ 1 meets {TARGET_RTF:g}x), "
            f"missed steps {m['missed_steps']} (target 0)"
        )
        print(
            f"  round trip median {rt['median']:.2f} ms, p99 {rt['p99']:.2f} ms, max {rt['max']:.2f} ms; "
            f"UKF step median {t['ukf_step_us_median']:.0f} µs"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds of each lock-step run")
    parser.add_argument("--freerun-duration", type=float, default=60.0, help="seconds of the free-run run")
    parser.add_argument(
        "--scheduling",
        choices=("realtime", "normal"),
        default="realtime",
        help="slip-ukf-launch --scheduling (default realtime: SCHED_FIFO when permitted)",
    )
    parser.add_argument("--skip-freerun", action="store_true")
    parser.add_argument("--skip-bullet", action="store_true", help="no PyBullet lock-step run (ODE lock-step only)")
    parser.add_argument("--repeat", type=int, default=1, help="ODE lock-step runs (back to back, same load)")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench_nodes_") as tmp:
        tmp = Path(tmp)
        e8 = E8
        if not e8.exists():
            e8 = tmp / "e8.yaml"
            e8.write_text(yaml.safe_dump(E8_FALLBACK))
        print(f"node suite benchmark (scheduling {args.scheduling}, {os.cpu_count()} cores)")
        if not args.skip_bullet:
            m = launch(e8, tmp / "lock_bullet", [f"duration={args.duration}"], args.scheduling)
            report(
                f"lock-step, PyBullet plant ({e8.name}), dt 0.01 s, {args.duration:g} s; "
                f"load average {os.getloadavg()[0]:.1f}",
                m,
                False,
            )
        for n in range(args.repeat):
            m = launch(E2, tmp / f"lock_ode{n}", [f"duration={args.duration}"], args.scheduling)
            report(
                f"lock-step, ODE plant ({E2.name}), dt 0.01 s, {args.duration:g} s; "
                f"load average {os.getloadavg()[0]:.1f}",
                m,
                False,
            )
        if not args.skip_freerun:
            sets = [f"duration={args.freerun_duration}", "plant.clock_mode=freerun", "plant.real_time_factor=1.0"]
            m = launch(e8, tmp / "free_bullet", sets, args.scheduling)
            report(
                f"free-run 100 Hz, PyBullet plant, {args.freerun_duration:g} s; load average {os.getloadavg()[0]:.1f}",
                m,
                True,
            )


if __name__ == "__main__":
    main()
