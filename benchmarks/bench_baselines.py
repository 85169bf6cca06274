"""Estimation baselines: no compensation (i_e = 0), our UKF, an EKF of the same model and
the truth oracle, on the same scenarios and seeds; tracking error and slip RMSE per method.

    python benchmarks/bench_baselines.py [--scenarios e2 own e8_high e8_low] [--duration S]

Slip RMSE is that of the slip the controller used: the filter's estimate for UKF/EKF, zero for
"none" (so its RMSE is the RMS of the true slip), and zero error for the oracle.
"""

from __future__ import annotations

import argparse
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

PARAMS = Path(__file__).resolve().parents[1] / "params"
SCENARIOS = {
    "e2": "e2_ode_alpha0001_bezier.yaml",
    "own": "own_small_robot_figure8.yaml",
    "e8_high": "e8_bullet_high_friction_tuned.yaml",
    "e8_low": "e8_bullet_low_friction_tuned.yaml",
}
METHODS = {
    "none": ["controller.slip_compensation=none"],
    "ukf": [],
    "ekf": ["estimator.method=ekf"],
    "truth": ["controller.slip_compensation=truth"],
}


def run(job: tuple[str, str, list[str]]) -> tuple[str, str, dict]:
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config

    scenario, method, overrides = job
    _, m = run_experiment(load_config(PARAMS / SCENARIOS[scenario], overrides))
    return scenario, method, m


def slip_rmse(method: str, m: dict) -> tuple[float | None, float | None]:
    if method == "truth":
        return 0.0, 0.0
    if method == "none":
        rms = m.get("true_slip_rms", {})
        return rms.get("left"), rms.get("right")
    return m["slip_rmse"]["left"], m["slip_rmse"]["right"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=[s for s in SCENARIOS if (PARAMS / SCENARIOS[s]).exists()])
    parser.add_argument("--duration", type=float, help="shorten every run to this many seconds")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args()
    extra = [f"duration={args.duration}"] if args.duration else []
    jobs = [(s, meth, [*ov, *extra]) for s in args.scenarios for meth, ov in METHODS.items()]
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(run, jobs))
    print("| scenario | method | ‖e‖ mean | ‖e‖ final | slip RMSE L | slip RMSE R |")
    print("|---|---|---|---|---|---|")
    for scenario, method, m in results:
        left, right = slip_rmse(method, m)
        te = m["tracking_error"]
        print(f"| {scenario} | {method} | {te['mean']:.4f} | {te['final']:.4f} | {_f(left)} | {_f(right)} |")


def _f(x: float | None) -> str:
    return "–" if x is None else f"{x:.4f}"


if __name__ == "__main__":
    main()
