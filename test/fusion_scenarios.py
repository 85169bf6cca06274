"""E9–E11 with the sensor sets S1 (wheels + IMU), S2 (+ localization at 5 Hz, 0.15 s late) and
S3 (today's pose sensor at 100 Hz): the runs and their figures, shared by the tests and the
README's table (``python test/fusion_scenarios.py`` prints it).

Figures (after the onset of slip: the first step where a slipping wheel's |true slip| > 0.01, as
test_creep_scenarios.py takes it): slip RMSE of the slipping wheels, mean ‖e‖ (metrics.json),
±2σ coverage of each wheel's true slip, and on E10 the slip difference and the end pose error of
the estimate and of diff_drive_controller's encoder odometry (plants/sensors_odometry.py, from the
same measured wheel speeds with the nominal r and b).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PARAMS = ROOT / "params"
SCENARIOS = {
    "e9": ("e9_creep_incline_circle", (0, 1)),
    "e10": ("e10_creep_patch_line", (0,)),
    "e11": ("e11_creep_towing_circle", (0, 1)),
}


def run(exp: str, sensors: str, sets: tuple[str, ...] = ()):
    """``(log, metrics, config)`` of one in-process run."""
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config

    config = load_config(PARAMS / f"{SCENARIOS[exp][0]}_{sensors}.yaml", list(sets))
    log, metrics = run_experiment(config)
    return log, metrics, config


def onset_index(log, wheels: tuple[int, ...]) -> int:
    true = np.where(log.slip_valid, log.slip, 0.0)
    return int(min(np.flatnonzero(np.abs(true[:, k]) > 0.01)[0] for k in wheels))


def encoder_odometry_end(log, config) -> np.ndarray:
    """diff_drive_controller's pose at the end from the logged measured wheel speeds."""
    from slip_ukf_ros.compose.factory import robot_params
    from slip_ukf_ros.plants.sensors_odometry import EncoderOdometry

    params = robot_params(config.shared)
    plant = config.node("plant")
    odo = EncoderOdometry(
        params.r,
        params.b,
        1.0 / config.shared["dt"],
        1,
        [0.0] * 6,
        [0.0] * 6,
        np.asarray(plant["initial_pose"], dtype=float),
    )
    last = None
    for t, y in zip(log.t, log.measurement, strict=True):
        out = odo.step(int(round(t * 1e9)), y[3:5])
        last = out[-1] if out else last
    return np.asarray(last.values[:3], dtype=float)


def figures(exp: str, log, metrics, config) -> dict[str, float]:
    """The table's figures of one run (see the module docstring)."""
    wheels = SCENARIOS[exp][1]
    k0 = onset_index(log, wheels)
    after = np.arange(len(log.t)) >= k0
    out: dict[str, float] = {"e_mean": float(metrics["tracking_error"]["mean"])}
    rmse, cover = [], []
    for k in (0, 1):
        sel = after & log.slip_valid[:, k]
        err = log.x_hat[sel, 5 + k] - log.slip[sel, k]
        sd = np.sqrt(log.P[sel, 5 + k, 5 + k])
        cover.append(float(np.mean(np.abs(err) <= 2 * sd)))
        if k in wheels:
            rmse.append(float(np.sqrt(np.mean(err**2))))
    out["slip_rmse"] = float(np.mean(rmse))
    out["coverage_min"] = min(cover)
    sel = after & log.slip_valid.all(axis=1)
    d_true = log.slip[sel, 1] - log.slip[sel, 0]
    d_est = log.x_hat[sel, 6] - log.x_hat[sel, 5]
    out["diff_rmse"] = float(np.sqrt(np.mean((d_est - d_true) ** 2)))
    out["diff_mean_abs"] = float(np.mean(np.abs(d_true)))
    true_end = log.pose[-1]
    enc = encoder_odometry_end(log, config)
    est = log.x_hat[-1, :3]
    wrap = lambda a: float(np.abs((a + np.pi) % (2 * np.pi) - np.pi))  # noqa: E731
    out["heading_err"], out["heading_err_encoder"] = wrap(est[2] - true_end[2]), wrap(enc[2] - true_end[2])
    out["pos_err"] = float(np.hypot(*(est[:2] - true_end[:2])))
    out["pos_err_encoder"] = float(np.hypot(*(enc[:2] - true_end[:2])))
    return out


def main() -> int:
    rows = []
    for exp in sys.argv[1:] or list(SCENARIOS):
        for s in ("s1", "s2", "s3"):
            log, metrics, config = run(exp, s)
            f = figures(exp, log, metrics, config)
            rows.append((exp, s, f))
            print(exp, s, {k: round(v, 4) for k, v in f.items()}, f"wall {log.wall_s:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
