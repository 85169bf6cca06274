"""PyBullet plant speed: physics + sensing in-process, 100 Hz control, the creep
contact (500 Hz physics, 20 solver iterations, forces each sub-step) beside the coulomb one (1 kHz,
internal sub-steps) in one run, against the 30× (creep) and 20× (coulomb) real-time targets.

Runs the plant for ``--seconds`` of simulated time (default 20 s) with constant wheel torques and
prints the real-time factor (simulated s / wall s), its ratio to the target, and where the time
goes (physics vs sensing, CPU time). Also times the full articulated model (torso and arm servos)
and explicit per-sub-step stepping for comparison. Then the profile of the default (creep) control
step: every PyBullet call it makes, how often and how long (thread CPU time), and what is left,
the Python around them (docs/performance.md §3).

    python benchmarks/bench_bullet.py [--seconds 20] [--quick]
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import time

import numpy as np
import pybullet

from slip_ukf_ros.plants.bullet import BulletPlant

TARGET_RTF = 20.0  # coulomb plant
TARGET_RTF_CREEP = 30.0  # creep plant
TORQUE = (0.6, 0.5)  # N·m: a gentle left curve, no slip


def run(seconds: float, **kw) -> dict[str, float]:
    plant = BulletPlant(dt=0.01, rng=np.random.default_rng(1), initial_pose=(1.0, 1.0, math.pi / 4), **kw)
    try:
        plant.reset()
        steps = int(round(seconds / plant.dt))
        physics = sensing = 0.0
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            a = time.process_time()
            plant.advance(list(TORQUE))  # the physics of Plant.step ...
            b = time.process_time()
            plant.t += plant.dt
            sample = plant.sense()  # ... and its sensing, timed apart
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


def counting(entry: list[float], fn: functools.partial):
    """``fn`` that adds each call and its thread CPU time to ``entry = [count, seconds]``."""
    clock = time.thread_time

    def call(*args, **kwargs):
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            entry[0] += 1
            entry[1] += clock() - t0

    return call


def count_calls(plant: BulletPlant, calls: dict[str, list[float]]) -> None:
    """Wrap the PyBullet calls the plant has bound (``functools.partial`` of a pybullet function, on
    the plant and its contact model) with :func:`counting` (``calls[name] = [count, seconds]``).
    Calls the plant makes through its client are not counted: the default creep step makes none."""
    for owner in (plant, plant.contact):
        for attr, fn in list(vars(owner).items()):
            if isinstance(fn, functools.partial) and getattr(pybullet, fn.func.__name__, None) is fn.func:
                setattr(owner, attr, counting(calls.setdefault(fn.func.__name__, [0, 0.0]), fn))


def profile(seconds: float) -> None:
    """The default creep control step (``Plant.step``): PyBullet calls per step and their thread CPU
    time (a plant whose calls are wrapped), and the Python around them: the time of the same steps
    of an unwrapped plant, run in alternate blocks with it, less the calls' time."""
    blocks = max(1, int(round(seconds / 0.01)) // 20)
    kw = {"dt": 0.01, "initial_pose": (1.0, 1.0, math.pi / 4)}
    calls: dict[str, list[float]] = {}
    total = 0.0
    with (
        BulletPlant(rng=np.random.default_rng(1), **kw) as plain,
        BulletPlant(rng=np.random.default_rng(1), **kw) as wrapped,
    ):
        plain.reset(), wrapped.reset()
        count_calls(wrapped, calls)
        for _ in range(blocks):
            t0 = time.thread_time()
            for _ in range(20):
                plain.step(TORQUE)
            total += time.thread_time() - t0
            for _ in range(20):
                wrapped.step(TORQUE)
        steps = 20 * blocks
        counts = {n: (c / steps, t / steps) for n, (c, t) in calls.items() if c}
        noop: list[float] = [0, 0.0]  # what a call's own time includes of the wrapper
        probe = counting(noop, functools.partial(pybullet.getAPIVersion, physicsClientId=plain.client_id))
        for _ in range(10000):
            probe()
    inner = noop[1] / noop[0]
    total /= steps
    rows = sorted(((n, c, t - c * inner) for n, (c, t) in counts.items()), key=lambda r: -r[2])
    spent = sum(t for _, _, t in rows)
    print(
        f"\nprofile of one creep control step ({steps} steps, thread CPU time, load {os.getloadavg()[0]:.2f}): "
        f"{total * 1e6:.0f} µs in all\n"
    )
    print("| PyBullet call | calls per step | µs per step | µs per call |")
    print("|---|---|---|---|")
    for name, n, t in rows:
        print(f"| {name} | {n:.2f} | {t * 1e6:.1f} | {t / n * 1e6:.2f} |")
    print(f"| all | {sum(n for _, n, _ in rows):.2f} | {spent * 1e6:.1f} | |")
    step_s = next((t for n, _, t in rows if n == "stepSimulation"), 0.0)
    print(
        f"\nstepSimulation {step_s * 1e6:.0f} µs = {step_s / total:.0%} of the step; the other PyBullet calls "
        f"{(spent - step_s) * 1e6:.0f} µs = {(spent - step_s) / total:.0%}; the Python around them "
        f"{(total - spent) * 1e6:.0f} µs = {(total - spent) / total:.0%}"
    )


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
            (
                "creep, 60 N tow and 5° incline (extra forces each sub-step)",
                {"tow_force": 60.0, "ground_incline": 0.087},
            ),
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
    print(
        f"creep / coulomb speed ratio in this run: {creep['rtf'] / rigid['rtf']:.2f} "
        f"(CPU: {creep['rtf_cpu'] / rigid['rtf_cpu']:.2f})"
    )
    print("(wall-clock numbers depend on what else runs on the machine; the CPU RTF column does less so)")
    profile(min(args.seconds, 10.0))


if __name__ == "__main__":
    main()
