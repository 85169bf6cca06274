"""MuJoCo plant speed: physics + sensing in-process, 100 Hz control, 500 Hz physics (the default),
against the 50× real-time target on one core (MuJoCo steps in the calling thread).

Runs the plant for ``--seconds`` of simulated time (default 20 s) with constant wheel torques on
the E9 world (2.5° incline, μ = 1, rigid upper body) and on the full articulated model (torso and
arm servos), and prints the real-time factor on CPU time (simulated s / process CPU s: one core,
whatever else the machine runs) and on wall time, its ratio to the target, and where the time goes
(physics ``mj_step`` vs sensing). The PyBullet creep plant runs the same torques in the same
process as a baseline (its own target is 30×).

    python benchmarks/bench_mujoco.py [--seconds 20]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from slip_ukf_ros.plants.mujoco import MujocoPlant

TARGET_RTF = 50.0
TORQUE = (0.6, 0.5)  # N·m: a gentle left curve
E9 = {"ground_incline": math.radians(2.5), "mu": 1.0}


def run(plant, seconds: float, split: bool) -> dict[str, float]:
    """Step ``plant`` for ``seconds``; CPU and wall real-time factors, physics/sensing split (µs/step)."""
    plant.reset()
    steps = int(round(seconds / plant.dt))
    torque = np.array(TORQUE)
    physics = sensing = 0.0
    wall0, cpu0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        if split:
            a = time.process_time()
            plant.advance(*TORQUE)
            b = time.process_time()
            plant.t += plant.dt
            sample = plant.sense()
            sensing += time.process_time() - b
            physics += b - a
        else:
            sample = plant.step(torque)
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    assert np.all(np.isfinite(sample.pose))
    sim = steps * plant.dt
    return {
        "rtf_cpu": sim / cpu,
        "rtf_wall": sim / wall,
        "physics_us": physics / steps * 1e6,
        "sensing_us": sensing / steps * 1e6,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores; {args.seconds:g} s simulated per run")
    rows = {
        "mujoco, E9 world (frozen upper body)": run(
            MujocoPlant(rng=np.random.default_rng(1), **E9), args.seconds, False
        ),
        "mujoco, full model (torso + arm servos)": run(
            MujocoPlant(rng=np.random.default_rng(1), torso_times=[0.0, 10.0], torso_values=[0.0, 0.2], **E9),
            args.seconds,
            False,
        ),
    }
    split = run(MujocoPlant(rng=np.random.default_rng(1), **E9), args.seconds, True)
    try:
        from slip_ukf_ros.plants.bullet import BulletPlant

        bullet = BulletPlant(rng=np.random.default_rng(1), ground_incline=E9["ground_incline"], mu=1.0)
        rows["pybullet creep, same world (baseline)"] = run_bullet(bullet, args.seconds)
    except ImportError:
        pass
    for name, r in rows.items():
        print(f"{name:42s} {r['rtf_cpu']:7.1f}× real time (CPU)  {r['rtf_wall']:7.1f}× (wall)")
    print(f"mujoco per control step: physics {split['physics_us']:.0f} µs, sensing {split['sensing_us']:.0f} µs (CPU)")
    head = next(iter(rows.values()))["rtf_cpu"]
    ok = head >= TARGET_RTF
    base = rows.get("pybullet creep, same world (baseline)")
    if base:
        print(f"mujoco / pybullet creep (same run, CPU): {head / base['rtf_cpu']:.2f}×")
    print(
        f"target {TARGET_RTF:g}× on one core: {head:.1f}× ({head / TARGET_RTF:.2f} of the target) "
        f"{'PASS' if ok else 'FAIL'}"
    )
    return 0 if ok else 1


def run_bullet(plant, seconds: float) -> dict[str, float]:
    """The PyBullet baseline (its step takes a list of torques)."""
    try:
        plant.reset()
        steps = int(round(seconds / plant.dt))
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            plant.step(np.array(TORQUE))
        sim = steps * plant.dt
        return {"rtf_cpu": sim / (time.process_time() - cpu0), "rtf_wall": sim / (time.perf_counter() - wall0)}
    finally:
        plant.close()


if __name__ == "__main__":
    raise SystemExit(main())
