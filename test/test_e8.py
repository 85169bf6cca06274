"""E8 (report Figs. 8-11) in-process on the PyBullet plant: the estimate against the measured truth."""

from __future__ import annotations

import pytest
from conftest import PARAMS

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config


@pytest.fixture(scope="module")
def e8() -> dict[str, dict]:
    names = [
        "e8_bullet_high_friction_tuned",
        "e8_bullet_low_friction_tuned",
        "e8_bullet_high_friction",
        "e8_bullet_low_friction",
    ]
    runs = {n: run_experiment(load_config(PARAMS / f"{n}.yaml", ["duration=30.0"]))[1] for n in names}
    off = ["duration=30.0", "controller.compensation_knee=1.0", "seed=2"]  # lost on seeds 1-2 of 1-6 (README)
    low = PARAMS / "e8_bullet_low_friction.yaml"
    runs["e8_bullet_low_friction knee off"] = run_experiment(load_config(low, off))[1]
    return runs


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


def test_report_settings_lose_the_robot_at_low_friction_only_without_the_shaping(e8) -> None:
    """README, E8: with the report's controller (slip estimates used up to 0.9, the compensation
    shaping of core/compensation.py off) the wheels are spun ever faster once the estimate rises on
    a Coulomb contact, and the robot is lost; with the shaping (``compensation_knee: 0.5`` in the file:
    compensation falls past the knee) the same settings track, and so does the tuned file. Without the
    shaping the run is on a knife edge (rounding and the slip bounds' treatment decide which seeds are
    lost): seed 2 is lost with the controller's θ̂ and θ_r through their quaternion round trip (the
    suite's arithmetic) and without, with the slip bounds clipped and truncated (docs/equivalence.md)."""
    lost, shaped = e8["e8_bullet_low_friction knee off"], e8["e8_bullet_low_friction"]
    assert lost["tracking_error"]["mean"] > 1.0
    assert min(lost["slip_estimate_mean"].values()) > 0.5
    assert shaped["tracking_error"]["max"] < 1.0
    assert e8["e8_bullet_low_friction_tuned"]["tracking_error"]["mean"] < 0.05


def test_report_settings_track_at_high_friction(e8) -> None:
    m = e8["e8_bullet_high_friction"]
    assert max(abs(v) for v in m["true_slip_mean"].values()) < 0.01
    assert max(m["slip_estimate_mean"].values()) < 0.05
    assert m["tracking_error"]["mean"] < 0.05
