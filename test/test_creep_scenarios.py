"""E9–E11 in-process on the creep plant: real steady slip, the estimate following it, and
compensation removing the slip-caused tracking error (against the same load on the coulomb plant).

Slip signs: E10 brakes down a ramp (negative slip) and E9's circle climbs and descends its incline,
so slip sizes are compared as |slip| (the issue's "mean true slip" of a wheel that slips both ways
would be ≈ 0 and say nothing)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config

SCENARIOS = {
    "e9_creep_incline_circle": (0, 1),  # both wheels slip (uphill traction, downhill braking)
    "e10_creep_patch_line": (0,),  # the left wheel, on the wet strip
    "e11_creep_towing_circle": (0, 1),
}
VARIANTS = {
    "estimate": [],
    "none": ["controller.slip_compensation=none"],
    "coulomb": ["plant.contact_model=coulomb", "controller.slip_compensation=none"],
}


@pytest.fixture(scope="module", params=list(SCENARIOS))
def scenario(request) -> tuple[str, dict]:
    name = request.param
    runs = {v: run_experiment(load_config(PARAMS / f"{name}.yaml", sets)) for v, sets in VARIANTS.items()}
    return name, runs


def longest_run(mask: np.ndarray, dt: float) -> float:
    """Longest stretch (s) of consecutive True values."""
    best = run = 0
    for m in mask:
        run = run + 1 if m else 0
        best = max(best, run)
    return best * dt


def test_steady_slip_is_real_and_the_estimate_follows_it(scenario) -> None:
    name, runs = scenario
    log, _ = runs["estimate"]
    dt = float(log.t[1] - log.t[0])
    for k in SCENARIOS[name]:
        true = np.where(log.slip_valid[:, k], log.slip[:, k], 0.0)
        # ≥ 10 s in a row of |slip| ≥ 0.03 with one sign
        assert max(longest_run(true >= 0.03, dt), longest_run(true <= -0.03, dt)) >= 10.0, name
        onset = int(np.flatnonzero(np.abs(true) > 0.01)[0])
        after = np.arange(len(true)) >= onset
        sel = after & log.slip_valid[:, k]
        rmse = float(np.sqrt(np.mean((log.x_hat[sel, 5 + k] - log.slip[sel, k]) ** 2)))
        mean_true = float(np.mean(np.abs(log.slip[sel, k])))
        assert rmse <= 0.3 * mean_true, f"{name} wheel {k}: RMSE {rmse:.4f}, mean |slip| {mean_true:.4f}"


def test_compensation_removes_70_percent_of_the_slip_caused_error(scenario) -> None:
    name, runs = scenario
    e = {v: m["tracking_error"]["mean"] for v, (_, m) in runs.items()}
    slip_caused = e["none"] - e["coulomb"]
    assert slip_caused > 0.005, e  # slip really costs tracking here
    assert e["none"] - e["estimate"] >= 0.7 * slip_caused, e
    # the coulomb plant with the same load does not slip
    coulomb_log = runs["coulomb"][0]
    assert np.abs(np.where(coulomb_log.slip_valid, coulomb_log.slip, 0.0)[100:]).max() < 0.01
