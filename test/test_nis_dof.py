"""NIS judged with the rows each update really had (core/metrics.py).

An asynchronous run: the ODE plant at 200 Hz, noise-free dynamics with constant slip, sensor
noise equal to the filter's R; the step engine (the estimator node's) updates with the pose rows
(3) at even steps and the wheel-speed rows (2) at odd ones. The NIS average must lie in the band
of Σ NIS ~ χ²(Σm) for those rows (about 2.5), where the fixed χ²(5) band (about 5) rejects it;
and a lock-step run of 5-row updates keeps exactly the band it had.
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core import metrics
from slip_ukf_ros.core.engine import POSE_ROWS, WHEEL_ROWS, Measurement, StepEngine
from slip_ukf_ros.core.kalman import FilterSettings
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.profiles import PiecewiseLinear
from slip_ukf_ros.core.ukf import SlipUKF
from slip_ukf_ros.plants.ode import OdePlant

PARAMS = RobotParams(r=0.0985, b=0.4044, m=62.758, I=1.64335)
DT = 0.005
STD = 0.01


def asynchronous_run(seconds: float = 30.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """NIS, rows per update and NEES of the run described in the module docstring."""
    slip = (0.1, 0.2)
    plant = OdePlant(
        PARAMS,
        DT,
        PiecewiseLinear((0.0, 1e3), (slip[0],) * 2),
        PiecewiseLinear((0.0, 1e3), (slip[1],) * 2),
        np.full(5, STD),
        np.random.default_rng(4),
        np.zeros(3),
    )
    sample = plant.reset()
    settings = FilterSettings(Q=np.eye(7) * 1e-9, R=np.eye(5) * STD**2, slip_bounds=None)
    x0 = np.array([0, 0, 0, 0, 0, *slip], dtype=float)
    filt = SlipUKF(PARAMS, settings, x0, np.diag([1e-4, 1e-4, 1e-4, 1e-4, 1e-4, 1e-6, 1e-6]))
    engine = StepEngine(filt.batch, DT)
    nis, rows, nees = [], [], []
    steps = int(round(seconds / DT))
    for k in range(steps):
        t = k * DT
        axle = np.array([1.0 * np.sin(0.7 * t), 1.0 * np.sin(0.9 * t + 1.0)])
        stamp = k * engine.dt_ns
        which = POSE_ROWS if k % 2 == 0 else WHEEL_ROWS
        step = engine.apply(stamp, [Measurement(stamp, which, sample.measurement[list(which)], PARAMS)])
        nis.append(float(step.nis[0]))
        rows.append(len(step.rows))
        truth = np.concatenate([sample.pose, sample.wheel_speed, sample.slip])
        nees.append(float(metrics.nees(step.x.copy(), step.P, truth[None])[0]))
        engine.add_torque(stamp, axle)
        sample = plant.step(axle)
    return np.array(nis), np.array(rows), np.array(nees)


def test_anis_of_three_and_two_row_updates_is_inside_its_own_band() -> None:
    nis, rows, nees = asynchronous_run()
    assert set(rows.tolist()) == {2, 3}
    c = metrics.consistency(nees, nis, nis_dof=rows)
    lo, hi = c["nis_bounds"]
    assert c["nis_dof_mean"] == 2.5 and c["nis_dof_counts"] == {"2": len(rows) // 2, "3": len(rows) // 2}
    assert lo <= c["anis"] <= hi, (c["anis"], lo, hi)
    assert 0.8 <= c["nis_fraction_in_step_bounds"] <= 1.0  # each NIS against its own χ²(m) band
    wrong = metrics.consistency(nees, nis)  # as before: every NIS taken as χ²(5)
    assert not (wrong["nis_bounds"][0] <= c["anis"] <= wrong["nis_bounds"][1])


def test_five_row_updates_keep_the_band_they_had() -> None:
    rng = np.random.default_rng(0)
    nis = rng.chisquare(5, size=1000)
    nis[::7] = np.nan
    old = metrics.average_chi2_band(5, int(np.isfinite(nis).sum()))
    for dof in (None, 5, np.full(1000, 5)):
        c = metrics.consistency(np.zeros(0), nis, nis_dof=dof)
        assert c["nis_bounds"] == list(old)
        assert c["nis_step_bounds"] == [
            metrics.chi2_quantile(-metrics.Z_975, 5),
            metrics.chi2_quantile(metrics.Z_975, 5),
        ]
