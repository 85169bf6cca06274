"""Core speed (issue 2): one UKF step against FilterPy on the same model and data, and the whole
100 s E2 closed loop (10,000 steps of plant, filter and controller), measured in the same run.

    python benchmarks/bench_core.py [--steps N]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter

from slip_ukf_ros.config import load_config
from slip_ukf_ros.core.model import model_force, wrap_angle
from slip_ukf_ros.core.ukf import SlipUKF, UKFSettings, process_model
from slip_ukf_ros.factory import robot_params
from slip_ukf_ros.sim import run_experiment

E2 = Path(__file__).resolve().parents[1] / "params" / "e2_ode_alpha0001_bezier.yaml"


def _residual_z(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    d = a - b
    d[2] = wrap_angle(d[2])
    return d


def time_filters(log, params, est: dict, steps: int) -> tuple[float, float]:
    """Seconds per predict+update for ours and FilterPy's on the first ``steps`` of the log."""
    settings = UKFSettings(
        est["alpha"], est["beta"], est["kappa"], np.diag(est["q_diag"]), np.diag(est["r_diag"]), None
    )
    x0, P0 = np.asarray(est["x0"], dtype=float), np.diag(est["p0_diag"])
    tau = model_force(params, log.axle)
    ours = SlipUKF(params, settings, x0, P0)
    tic = time.perf_counter()
    for k in range(1, steps + 1):
        ours.predict(tau[k - 1], 0.01)
        ours.update(log.measurement[k])
    t_ours = (time.perf_counter() - tic) / steps
    points = MerweScaledSigmaPoints(7, est["alpha"], est["beta"], est["kappa"])
    ref = UnscentedKalmanFilter(
        7,
        5,
        0.01,
        hx=lambda x: x[:5].copy(),
        fx=lambda x, dt, tau: process_model(params, x, tau, dt),
        points=points,
        residual_z=_residual_z,
    )
    ref.x, ref.P, ref.Q, ref.R = x0.copy(), P0.copy(), settings.Q, settings.R
    tic = time.perf_counter()
    for k in range(1, steps + 1):
        ref.predict(tau=tau[k - 1])
        ref.update(log.measurement[k])
    t_ref = (time.perf_counter() - tic) / steps
    return t_ours, t_ref


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000, help="filter steps to time")
    args = parser.parse_args()
    config = load_config(E2)
    log, metrics = run_experiment(config)
    wall = metrics["timing"]["wall_s"]
    t_ours, t_ref = time_filters(log, robot_params(config.shared), config.node("estimator"), args.steps)
    print("| measurement | value | target | ratio |")
    print("|---|---|---|---|")
    print(f"| UKF step (predict+update), ours | {t_ours * 1e6:.1f} µs | | |")
    print(f"| UKF step, FilterPy | {t_ref * 1e6:.1f} µs | | |")
    print(f"| FilterPy / ours | {t_ref / t_ours:.1f}× | ≥ 10× | {t_ref / t_ours / 10:.2f} |")
    print(f"| E2 100 s closed loop, 10,000 steps | {wall:.2f} s | < 2 s | {2.0 / wall:.2f} |")
    print(f"| E2 real-time factor | {100.0 / wall:.1f}× | | |")


if __name__ == "__main__":
    main()
