"""PyBullet plant speed (issues 3 and 12): physics + sensing in-process, 100 Hz control, the creep
contact (500 Hz physics, 20 solver iterations, forces each sub-step) beside the coulomb one (1 kHz,
internal sub-steps) in one run, against the 30× (creep) and 20× (coulomb) real-time targets.

Runs the plant for ``--seconds`` of simulated time (default 20 s) with constant wheel torques and
prints the real-time factor (simulated s / wall s), its ratio to the target, and where the time
goes (physics vs sensing, CPU time). Also times the full articulated model (torso and arm servos)
and explicit per-sub-step stepping for comparison.

    python benchmarks/bench_bullet.py [--seconds 20] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from slip_ukf_ros.plants.bullet import BulletPlant

TARGET_RTF = 20.0  # coulomb plant (issue 3)
TARGET_RTF_CREEP = 30.0  # creep plant (issue 12)
TORQUE = (0.6, 0.5)  # N·m: a gentle left curve, no slip


def run(seconds: float, **kw) -> dict[str, float]:
    plant = BulletPlant(
        dt=0.01, rng=np.random.default_rng(1), initial_pose=(1.0, 1.0, math.pi / 4), **kw
    )
    try:
        plant.reset()
        steps = int(round(seconds / plant.dt))
        physics = sensing = 0.0
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            a = time.process_time()
            plant._advance(list(TORQUE))  # the physics of Plant.step ...
            b = time.process_time()
            plant.t += plant.dt
            sample = plant._sense()  # ... and its sensing, timed apart
            sensing += time.process_time() - b
            physics += b - a
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        # the public path, for the headline number
        plant.reset()
        wall1 = time.perf_counter()
        for _ in range(steps):
            sample = plant.step(TORQUE)
        wall_step = time.perf_counter() - wall1
        assert np.all(np.isfinite(sample.pose))
        return {
            "sim_s": steps * plant.dt,
            "wall_s": wall_step,
            "rtf": steps * plant.dt / wall_step,
            "rtf_cpu": steps * plant.dt / cpu,
            "physics_us": physics / steps * 1e6,
            "sensing_us": sensing / steps * 1e6,
            "split_wall_s": wall,
            "distance_m": float(np.linalg.norm(sample.pose[:2] - np.array([1.0, 1.0]))),
        }
    finally:
        plant.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    parser.add_argument("--quick", action="store_true", help="only the default configuration")
    args = parser.parse_args()
    coulomb = {"contact_model": "coulomb"}
    cases = [
        ("creep contact (default: 500 Hz, 20 iterations)", {}),
        ("coulomb contact (1 kHz, internal sub-steps)", coulomb),
    ]
    if not args.quick:
        cases += [
            ("coulomb, explicit sub-steps (torque sent before each)", {**coulomb, "internal_substeps": False}),
            ("coulomb, full articulated model (torso/arm servos)", {**coulomb, "rigid_upper_body": False}),
            ("creep, 60 N tow and 5° incline (extra forces each sub-step)",
             {"tow_force": 60.0, "ground_incline": 0.087}),
        ]
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(f"PyBullet plant, 100 Hz control, {args.seconds:g} s simulated, torques {TORQUE} N·m")
    print(f"machine load average (1 min) at start: {load:.2f} on {os.cpu_count()} cores\n")
    print("| configuration | wall s | real-time factor | vs target | CPU RTF | physics µs/step | sensing µs/step |")
    print("|---|---|---|---|---|---|---|")
    results = {}
    for name, kw in cases:
        r = run(args.seconds, **kw)
        results[name] = r
        target = TARGET_RTF if kw.get("contact_model") == "coulomb" else TARGET_RTF_CREEP
        print(
            f"| {name} | {r['wall_s']:.2f} | {r['rtf']:.1f}× | {r['rtf'] / target:.2f} | {r['rtf_cpu']:.1f}× "
            f"| {r['physics_us']:.0f} | {r['sensing_us']:.0f} |"
        )
    creep, rigid = results[cases[0][0]], results[cases[1][0]]
    for what, r, target in (("creep", creep, TARGET_RTF_CREEP), ("coulomb", rigid, TARGET_RTF)):
        verdict = "meets" if r["rtf"] >= target else "MISSES"
        ratio = r["rtf"] / target
        print(f"\n{what}: real-time factor {r['rtf']:.1f}× = {ratio:.2f} × the {target:g}× target: {verdict} it")
    print(f"creep / coulomb speed ratio in this run: {creep['rtf'] / rigid['rtf']:.2f} "
          f"(CPU: {creep['rtf_cpu'] / rigid['rtf_cpu']:.2f})")
    print("(wall-clock numbers depend on what else runs on the machine; the CPU RTF column does less so)")


if __name__ == "__main__":
    main()
