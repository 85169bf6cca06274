"""E8 (report Figs. 8-11) in-process on the PyBullet plant: the estimate against the measured truth."""

from __future__ import annotations

import pytest
from conftest import PARAMS

from slip_ukf_ros.config import load_config
from slip_ukf_ros.sim import run_experiment


@pytest.fixture(scope="module")
def e8() -> dict[str, dict]:
    names = ["e8_bullet_high_friction_tuned", "e8_bullet_low_friction_tuned", "e8_bullet_high_friction"]
    return {n: run_experiment(load_config(PARAMS / f"{n}.yaml", ["duration=30.0"]))[1] for n in names}


@pytest.mark.parametrize("name", ["e8_bullet_high_friction_tuned", "e8_bullet_low_friction_tuned"])
def test_steady_estimate_within_005_of_true_slip(e8, name: str) -> None:
    steady = e8[name]["steady"]
    for side in ("left", "right"):
        assert abs(steady["slip_estimate_mean"][side] - steady["true_slip_mean"][side]) <= 0.05
    assert e8[name]["tracking_error"]["final"] < 0.05


def test_low_friction_slips_more_than_high_in_truth_and_estimate(e8) -> None:
    high, low = e8["e8_bullet_high_friction_tuned"], e8["e8_bullet_low_friction_tuned"]
    for side in ("left", "right"):
        assert low["true_slip_mean"][side] > high["true_slip_mean"][side]
        assert low["slip_estimate_mean"][side] > high["slip_estimate_mean"][side]


def test_report_tuning_reads_model_error_as_slip(e8) -> None:
    """With the report's Q = 1e-5·I on a physical plant the filter reports slip where there is none
    (the report's "≈ 0.1 at high μ"): our measured truth shows it, the tuned filter does not."""
    m = e8["e8_bullet_high_friction"]
    assert max(abs(v) for v in m["true_slip_mean"].values()) < 0.01
    assert min(m["slip_estimate_mean"].values()) > 0.1
