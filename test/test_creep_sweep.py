"""Friction sweeps on the creep plant, in-process, slow-marked (``make test-slow``):
E9 at μ = 1 … 0.05 (slip truth and estimate against μ, tracking), and the report's own E8 settings
on either contact model at the same levels (no level loses the robot)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config

LEVELS = [1.0, 0.3, 0.15, 0.08, 0.05]
pytestmark = pytest.mark.slow


def abs_means(log, t0: float = 5.0) -> tuple[float, float]:
    """Mean |true slip| and mean |estimate| over both wheels from ``t0`` s (valid samples)."""
    sel = (log.t >= t0)[:, None] & log.slip_valid
    return float(np.mean(np.abs(log.slip[sel]))), float(np.mean(np.abs(log.x_hat[:, 5:7][sel])))


def test_e9_sweep_slip_rises_as_friction_falls_and_no_level_loses_the_robot() -> None:
    rows = []
    for mu in LEVELS:
        log, m = run_experiment(load_config(PARAMS / "e9_creep_incline_circle.yaml", [f"plant.mu={mu}"]))
        rows.append((mu, *abs_means(log), m["tracking_error"]["max"]))
    print("\nμ, mean |true slip|, mean |estimate|, max ‖e‖:", rows)
    true, est, e_max = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
    # Gazebo's creep is linear up to the cap, so slip is flat in μ until the cap nears: non-decreasing
    assert np.all(np.diff(true) >= -0.002), rows
    assert np.all(np.diff(est) >= -0.002), rows
    assert true[-1] > true[0]  # and it does rise where the cap is reached
    assert np.all(np.abs(est - true) <= 0.05), rows
    assert np.all(e_max < 1.0), rows


@pytest.mark.parametrize("model", ["coulomb", "creep"])
def test_report_e8_settings_lose_the_robot_at_no_friction_level(model: str) -> None:
    """The report's E8 settings (step start to 0.8 m/s, Q = 1e-5·I, slip used up to 0.9) with the
    compensation shaping (core/compensation.py, ``compensation_knee: 0.5`` in the file): the robot
    is back on its circle (final ‖e‖ < 0.5 m) and the error stays bounded (max < 3 m) at every
    μ ≥ 0.05. Measured (30 s): coulomb μ = 0.05 mean / max / final 0.81 / 1.99 / 0.17 m — the step
    start asks for 0.8 m/s at once and μg ≈ 0.5 m/s² is all the ground gives, so the robot first
    falls behind —, every other level and model mean < 0.25 m, max < 0.9 m."""
    for mu in LEVELS:
        sets = [
            f"plant.contact_model={model}",
            "plant.physics_rate=0",
            f"plant.mu={mu}",
            f"plant.mu2={mu / 2}",
            "duration=30",
        ]
        _, m = run_experiment(load_config(PARAMS / "e8_bullet_low_friction.yaml", sets))
        print(model, mu, m["tracking_error"])
        assert m["tracking_error"]["final"] < 0.5 and m["tracking_error"]["max"] < 3.0, (model, mu, m["tracking_error"])
