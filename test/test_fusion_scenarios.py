"""E9–E11 with the sensor sets S1, S2, S3 in-process on the creep plant (params/e*_s[123].yaml):
the must-holds of the fusion estimator (figures: test/fusion_scenarios.py, README "On your robot").

S1 on E10 runs in the default suite; the other eight runs are slow. Targets missed are xfail with
the value measured (README table)."""

from __future__ import annotations

import functools

import pytest
from fusion_scenarios import figures, run


@functools.cache
def measured(exp: str, sensors: str) -> dict[str, float]:
    log, metrics, config = run(exp, sensors)
    return figures(exp, log, metrics, config)


def test_s1_on_e10_sees_the_slip_difference_and_corrects_the_odometry() -> None:
    f = measured("e10", "s1")
    assert f["diff_rmse"] <= 0.3 * f["diff_mean_abs"], f  # measured 0.0042 against 0.085
    assert f["heading_err"] <= f["heading_err_encoder"] / 5, f  # 0.005 rad against 3.07 rad
    assert f["pos_err"] <= f["pos_err_encoder"] / 2, f  # 0.69 m against 19.3 m
    assert f["coverage_min"] >= 0.9, f


_E9_S2 = pytest.mark.xfail(
    reason="measured on E9: S2 slip RMSE 0.0193 = 2.84 × S3's 0.0068, mean ‖e‖ 0.115 "
    "= +18 % of 0.097 (seed 2: 3.05 ×, +21 %): a 5 Hz, 0.05 m localization against a "
    "slip sum that turns with the incline every 63 s; its pose updates are consistent "
    "(ANIS 3.15 for 3 rows), a 10 × slip random walk is worse on both seeds, the gyro bias "
    "as the plant's IMU defines it gives 0.0194, and the lateral accelerometer would read the "
    'incline\'s gravity (docs/fusion.md "The accelerometer")',
    strict=True,
)


@pytest.mark.slow
@pytest.mark.parametrize("exp", [pytest.param("e9", marks=_E9_S2), "e10", "e11"])
def test_s2_is_within_the_bound_of_s3(exp: str) -> None:
    s2, s3 = measured(exp, "s2"), measured(exp, "s3")
    assert s2["slip_rmse"] <= 1.5 * s3["slip_rmse"], (s2, s3)
    assert abs(s2["e_mean"] - s3["e_mean"]) <= 0.1 * s3["e_mean"], (s2, s3)


_E11_S1 = pytest.mark.xfail(
    reason="measured on E11 S1: 89.6 % (the unobserved slip sum's band, the prior's "
    "random walk, misses the tow's first 5 s; the gyro bias as the plant defines it: 89.6 %; "
    "with the lateral accelerometer the slip RMSE is 3 × smaller but the coverage 87.4 %: "
    'docs/fusion.md "The accelerometer")',
    strict=True,
)


@pytest.mark.slow
@pytest.mark.parametrize(
    "exp, sensors",
    [(e, s) for e in ("e9", "e10", "e11") for s in ("s1", "s2", "s3") if (e, s) != ("e11", "s1")]
    + [pytest.param("e11", "s1", marks=_E11_S1)],
)
def test_true_slip_inside_the_two_sigma_band(exp: str, sensors: str) -> None:
    f = measured(exp, sensors)
    assert f["coverage_min"] >= 0.9, f
