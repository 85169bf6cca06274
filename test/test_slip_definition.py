"""One slip definition everywhere: i = (rω − v)/(rω) (core/slip.py), v the wheel centre's speed.

- both plants report a braking wheel's truth in the estimator's i (not the SAE κ), to 1e-12: the
  PyBullet plant read from a world whose base and wheel velocities were set, the ODE plant with
  a prescribed braking slip against its own wheel-centre kinematics;
- the creep law's κ converts to i at one place (κ = i/(1 − i) in braking);
- a braking-only run registers a slip onset and is scored (RMSE after onset) against that truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core import metrics
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.profiles import PiecewiseLinear
from slip_ukf_ros.core.slip import kappa, kappa_from_slip, slip_from_kappa, true_slip
from slip_ukf_ros.plants.bullet import BulletPlant
from slip_ukf_ros.plants.bullet_sensing import true_slip as plant_true_slip
from slip_ukf_ros.plants.contact import WheelGrip, saturation_slip
from slip_ukf_ros.plants.ode import OdePlant


def test_the_plants_use_the_one_function() -> None:
    assert plant_true_slip is true_slip


@pytest.mark.parametrize("v, spins", [(0.6, (4.0, 5.5)), (-0.4, (-3.0, -2.5)), (0.3, (-1.0, 2.0))])
def test_bullet_braking_wheel_reports_the_estimators_slip(v: float, spins: tuple[float, float]) -> None:
    """Base moving at v (m/s) along its heading, wheels spinning at ``spins`` (rad/s, absolute,
    about the axle), no yaw rate: the truth is 1 − v/(rω) per wheel, exactly."""
    heading = 0.7
    with BulletPlant(
        rng=np.random.default_rng(1), initial_pose=(0.0, 0.0, heading), measurement_noise_std=(0.0,) * 5
    ) as plant:
        plant.reset()
        c, rb = plant.client, plant.robot
        c.resetBaseVelocity(rb, [v * math.cos(heading), v * math.sin(heading), 0.0], [0.0, 0.0, 0.0])
        for joint, spin in zip(plant.wheels, spins, strict=True):
            axis = c.getJointInfo(rb, joint)[13]  # joint axis in the wheel frame: ±y (the axle)
            sign = 1.0 if axis[1] > 0 else -1.0
            c.resetJointState(rb, joint, 0.0, targetVelocity=sign * spin)
        plant.world_changed()  # read the world as set
        sample = plant.sense()
        r = plant.base_params.r
    expected = np.array([1.0 - v / (r * w) for w in spins])
    assert sample.slip_valid.all()
    np.testing.assert_allclose(sample.slip, expected, rtol=1e-12, atol=1e-12)
    if v * spins[0] > 0 and abs(v) > abs(r * spins[0]):  # braking: not the SAE κ = i/(1 − i)
        assert abs(sample.slip[0] - kappa(v, r * spins[0])) > 0.01


@pytest.mark.parametrize("braking", [-0.1, -0.3])
def test_ode_braking_wheel_reports_the_estimators_slip(braking: float) -> None:
    params = RobotParams(r=0.0985, b=0.4044, m=62.758, I=1.64335)
    profile = PiecewiseLinear((0.0, 10.0), (braking, braking))
    plant = OdePlant(
        params,
        0.01,
        profile,
        PiecewiseLinear((0.0, 10.0), (0.0, 0.0)),
        np.zeros(5),
        np.random.default_rng(0),
        np.zeros(3),
    )
    plant.reset()
    plant.state[3:5] = (4.0, 5.0)  # known wheel speeds, rad/s
    sample = plant.sense()
    v, w = sample.twist
    centre = (v - 0.5 * params.b * w, v + 0.5 * params.b * w)  # wheel centres' ground speeds
    for k in (0, 1):
        i, ok = true_slip(centre[k], params.r * sample.wheel_speed[k])
        assert ok
        assert abs(i - sample.slip[k]) <= 1e-12
    assert abs(sample.slip[0] - braking) <= 1e-12


def test_kappa_converts_at_one_place() -> None:
    for i in (-0.5, -0.1, 0.0, 0.2, 0.6):
        r_omega = 2.0
        v = (1.0 - i) * r_omega
        assert abs(slip_from_kappa(kappa(v, r_omega)) - i) < 1e-12
        assert abs(kappa_from_slip(i) - kappa(v, r_omega)) < 1e-12
    assert abs(kappa_from_slip(-0.1) + 0.1 / 1.1) < 1e-15  # the braking example: κ = −0.091
    traction, brake = saturation_slip(WheelGrip(mu=1.0, mu2=1.0, compliance_long=0.3, compliance_lat=0.0))
    assert traction == pytest.approx(0.3) and brake == pytest.approx(-0.3 / 0.7)
    assert true_slip(0.5, 0.005) == (0.0, False)  # below the rolling-speed floor: masked


def test_a_braking_only_run_registers_its_onset_and_is_scored() -> None:
    """ODE closed loop whose left wheel only brakes (i = −0.15 from 10 s): the onset is found at
    10 s and the slip RMSE after it is that of the estimate against the braking truth."""
    from slip_ukf_ros.app.sim import run_experiment

    sets = [
        "duration=30.0",
        "plant.slip_left.times=[0.0, 10.0, 10.0, 30.0]",
        "plant.slip_left.values=[0.0, 0.0, -0.15, -0.15]",
        "plant.slip_right.times=[0.0, 30.0]",
        "plant.slip_right.values=[0.0, 0.0]",
        "estimator.slip_bounds=[-0.5, 0.95]",
    ]
    log, m = run_experiment(load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", sets))
    assert np.all(log.slip[:, 0] <= 0.0) and np.all(log.slip[:, 1] == 0.0)
    after = m["slip_rmse"]["left_after_onset"]
    assert after is not None
    onset = int(np.flatnonzero(np.abs(log.slip[:, 0]) > 0.01)[0])
    assert log.t[onset] == pytest.approx(10.0, abs=0.011)
    sel = np.arange(len(log.t)) >= onset
    expect = float(np.sqrt(np.mean((log.x_hat[sel, 5] - log.slip[sel, 0]) ** 2)))
    assert after == pytest.approx(expect, rel=1e-12)
    assert after < 0.05  # the filter follows the braking slip (mean truth −0.15 after onset)
    assert m["slip_rmse"]["right_after_onset"] is None  # no slip on the right: no onset
    # the truth the scoring used is braking (negative) slip, never the old traction-only onset
    scores = metrics.slip_scores(log.x_hat[:, 5:7], log.slip, log.slip_valid)
    assert scores["slip_rmse"]["left_after_onset"] == pytest.approx(after, rel=1e-12)
