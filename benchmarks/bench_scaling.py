"""How cost grows: batched UKF throughput against N, in-process loop real-time factors,
and time per simulated second against run length (must stay flat: no growth from history).

    python benchmarks/bench_scaling.py [--lengths 10 100 1000]
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.ukf import BatchedSlipUKF, UKFSettings

PARAMS = Path(__file__).resolve().parents[1] / "params"


def batched_throughput(n: int, steps: int, compiled: bool = True, split: bool = False) -> float:
    """Filter-steps per second (predict + update) of N filters advanced together (compiled
    kernels, or the numpy reference with ``compiled=False``). ``split`` reads the state between
    predict and update: the deferred predict then runs alone, two compiled calls a step instead
    of the fused one (from PARALLEL_FROM filters on, two parallel kernels)."""
    params = RobotParams(0.0985, 0.2022, 62.758, 1.6434)
    rng = np.random.default_rng(0)
    x0 = np.tile([1.0, 1.0, 0.78, 3.0, 3.0, 0.1, 0.1], (n, 1)) + 0.01 * rng.standard_normal((n, 7))
    f = BatchedSlipUKF(params, UKFSettings(), x0, np.tile(np.eye(7) * 1e-3, (n, 1, 1)))
    f.compiled = compiled and f.compiled
    tau, y = rng.normal(0, 5, (n, 2)), x0[:, :5] + 0.001
    f.predict(tau, 0.01)
    f.update(y)
    tic = time.perf_counter()
    for _ in range(steps):
        f.predict(tau, 0.01)
        if split:
            f.x  # noqa: B018
        f.update(y)
    return n * steps / (time.perf_counter() - tic)


def loop_rtf(name: str, duration: float) -> tuple[float, float]:
    """(real-time factor, wall seconds per simulated second) of the in-process loop."""
    _, m = run_experiment(load_config(PARAMS / name, [f"duration={duration}"]))
    return m["timing"]["real_time_factor"], m["timing"]["wall_s"] / duration


def bullet_loop(name: str, duration: float) -> tuple[float, float]:
    """(real-time factor, share of the loop's wall time spent in ``BulletPlant.step``: physics and
    sensing) of the in-process loop with the PyBullet plant; the rest is filter, controller, log."""
    from slip_ukf_ros.plants.bullet import BulletPlant

    step, spent = BulletPlant.step, [0.0]

    def timed(self: BulletPlant, axle_torque: np.ndarray):
        t0 = time.perf_counter()
        try:
            return step(self, axle_torque)
        finally:
            spent[0] += time.perf_counter() - t0

    BulletPlant.step = timed
    try:
        rtf, wall_per_s = loop_rtf(name, duration)
    finally:
        BulletPlant.step = step
    return rtf, spent[0] / (wall_per_s * duration)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lengths", type=float, nargs="+", default=[10.0, 100.0, 1000.0])
    args = parser.parse_args()
    print("| measurement | value | target | ratio |")
    print("|---|---|---|---|")
    for n in (1, 10, 100, 1000):
        rate = batched_throughput(n, max(20, 2000 // n))
        target = "≥ 1,000,000" if n == 1000 else ""
        ratio = f"{rate / 1e6:.2f}" if n == 1000 else ""
        print(f"| batched UKF, N = {n} | {rate:,.0f} filter-steps/s | {target} | {ratio} |")
    # fused against split at N = 1000, interleaved, best of 5 each (a shared machine disturbs runs)
    fused, split = np.zeros(5), np.zeros(5)
    for i in range(5):
        fused[i], split[i] = batched_throughput(1000, 40), batched_throughput(1000, 40, split=True)
    print(
        f"| batched UKF, N = 1000, best of 5 fused / split (predict, update: two calls) | {fused.max():,.0f} / "
        f"{split.max():,.0f} filter-steps/s | | {fused.max() / split.max():.2f} |"
    )
    print(f"| load average after the batched rows | {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores | | |")
    rtf_ode, _ = loop_rtf("e2_ode_alpha0001_bezier.yaml", 20.0)
    rtf_bullet, plant_share = bullet_loop("e8_bullet_low_friction_tuned.yaml", 20.0)
    print(f"| in-process loop, ODE plant | {rtf_ode:.1f}× real time | ≥ 100× | {rtf_ode / 100:.2f} |")
    print(f"| in-process loop, PyBullet plant | {rtf_bullet:.1f}× real time | ≥ 20× | {rtf_bullet / 20:.2f} |")
    print(f"| ... of its wall time in the plant's step (physics + sensing) | {plant_share:.0%} | | |")
    per = [loop_rtf("e2_ode_alpha0001_bezier.yaml", length)[1] for length in args.lengths]
    for length, cost in zip(args.lengths, per, strict=True):
        print(f"| ODE loop, {length:g} s run | {cost * 1e3:.1f} ms wall per simulated s | flat | {per[0] / cost:.2f} |")


if __name__ == "__main__":
    main()
