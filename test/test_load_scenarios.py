"""E9–E11 with the load model and its feed-forward (the ``*_load.yaml`` files) on the PyBullet
creep plant, against today's runs of the same scenarios (README "Load"): mean ‖e‖ ≤ 0.03 m,
max ≤ 0.08 m, and the slip RMSE after onset of each slipping wheel no more than 10 % above
today's. Slow: six 40–60 s physics runs (test_load_model.py has the short check)."""

from __future__ import annotations

import pytest
from conftest import PARAMS

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config

pytestmark = pytest.mark.slow

#: scenario → wheels that slip (E10: the left one, on the wet strip)
SCENARIOS = {
    "e9_creep_incline_circle": ("left", "right"),
    "e10_creep_patch_line": ("left",),
    "e11_creep_towing_circle": ("left", "right"),
}


@pytest.fixture(scope="module", params=list(SCENARIOS))
def runs(request) -> tuple[str, dict, dict]:
    name = request.param
    today = run_experiment(load_config(PARAMS / f"{name}.yaml"))[1]
    load = run_experiment(load_config(PARAMS / f"{name}_load.yaml"))[1]
    return name, today, load


def test_the_load_model_tracks_within_3_cm(runs) -> None:
    name, today, load = runs
    te = load["tracking_error"]
    assert te["mean"] <= 0.03 and te["max"] <= 0.08, (name, te, today["tracking_error"])


def test_the_slip_estimate_is_no_more_than_10_percent_worse(runs) -> None:
    name, today, load = runs
    for wheel in SCENARIOS[name]:
        key = f"{wheel}_after_onset"
        assert load["slip_rmse"][key] <= 1.10 * today["slip_rmse"][key], (
            name,
            wheel,
            load["slip_rmse"],
            today["slip_rmse"],
        )


#: the load settings of the *_load.yaml files, for the fused sensor sets' files
LOAD_SETS = [
    "estimator.model=load",
    "controller.load_compensation=true",
    "estimator.load_random_walk=[30, 1]",
    "estimator.q_diag=[1e-7, 1e-7, 1e-7, 1e-2, 1e-2, 1e-6, 1e-6]",
]


@pytest.fixture(scope="module")
def s2_tow() -> tuple[dict, list, dict]:
    """E11 S2 (localization at 5 Hz, no 100 Hz pose) with the load settings, recording F̂, M̂."""
    from slip_ukf_ros.core import loop

    seen: list = []
    original = loop.load_estimate

    def spy(filt):
        seen.append(original(filt))
        return seen[-1]

    loop.load_estimate = spy
    try:
        log, metrics = run_experiment(load_config(PARAMS / "e11_creep_towing_circle_s2.yaml", LOAD_SETS))
    finally:
        loop.load_estimate = original
    today = run_experiment(load_config(PARAMS / "e11_creep_towing_circle_s2.yaml"))[1]
    return metrics, seen, today


def test_the_fused_filter_estimates_the_tow_and_removes_most_of_its_lag(s2_tow) -> None:
    import numpy as np

    metrics, seen, today = s2_tow
    miss = np.array(seen)[300:, 0] + 80.0  # F̂ against the 80 N tow, from 3 s on (measured: mean 0.01, RMS 1.1 N)
    assert abs(miss.mean()) <= 1.0 and np.sqrt(np.mean(miss**2)) <= 2.0, (miss.mean(), miss.min(), miss.max())
    assert metrics["tracking_error"]["mean"] <= 0.25 * today["tracking_error"]["mean"], (
        metrics["tracking_error"],
        today["tracking_error"],
    )


@pytest.mark.xfail(
    strict=True,
    reason="S2's pose is a 5 Hz localization 0.15 s late: measured mean / max ‖e‖ "
    "0.074 / 0.127 m on E11 (the controller tracks its estimated pose to 0.013 m; the estimate is "
    "0.071 m from the truth), 0.032 / 0.089 m on E9",
)
def test_the_fused_filter_with_the_load_tracks_within_3_cm(s2_tow) -> None:
    te = s2_tow[0]["tracking_error"]
    assert te["mean"] <= 0.03 and te["max"] <= 0.08, te


@pytest.mark.parametrize("mu", [0.3, 0.08, 0.05])
def test_e9_with_the_load_holds_down_to_the_friction_the_slope_needs(mu: float) -> None:
    """E9's incline (tan 2.5° = 0.044) on lower μ: at 0.05 holding the base downhill takes nearly all
    of μN; the low-pass of the feed-forward (controller.load_filter_tau, theory §3.3) keeps the
    contact's slide from feeding itself (without it: mean ‖e‖ 10.5 m at μ = 0.05)."""
    te = run_experiment(load_config(PARAMS / "e9_creep_incline_circle_load.yaml", [f"plant.mu={mu}"]))[1][
        "tracking_error"
    ]
    assert te["mean"] <= 0.03 and te["max"] <= 0.08, (mu, te)
