"""The creep contact of the PyBullet plant (plants/contact.py) on the real engine: the creep curve
F/N = C·slip and its saturation at μN, drift at rest and on a straight line, terrain and load
(incline, tow, payload, friction patch) and the torsional spin friction."""

from __future__ import annotations

import math

import numpy as np
import pytest

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.plants.bullet import BulletPlant

G = 9.81


def make(**kw) -> BulletPlant:
    kw.setdefault("rng", np.random.default_rng(7))
    kw.setdefault("initial_pose", (1.0, 1.0, math.pi / 4))
    kw.setdefault("measurement_noise_std", (0.0,) * 5)
    return BulletPlant(**kw)


def drive(plant: BulletPlant, torque, seconds: float) -> list:
    samples = [plant.reset()]
    for _ in range(int(round(seconds / plant.dt))):
        samples.append(plant.step(torque(samples[-1]) if callable(torque) else torque))
    return samples


def ratios(samples: list, t0: float) -> tuple[np.ndarray, np.ndarray]:
    """(F/N, slip) per wheel and sample from ``t0`` on."""
    later = [s for s in samples if s.t >= t0]
    fn = np.array(
        [[s.extra[f"friction_force_{w}"] / s.extra[f"normal_force_{w}"] for w in ("left", "right")] for s in later]
    )
    return fn, np.array([s.slip for s in later])


@pytest.mark.parametrize("compliance", [0.1, 1.0])
def test_traction_follows_the_creep_curve_below_saturation(compliance: float) -> None:
    """μ = 1, equal constant torques from rest: F/N = C·slip within 10 % while slip < μ/C."""
    c = 1.0 / compliance
    for torque in (1.0, 3.0, 6.0):
        with make(lateral_friction=1.0, slip_compliance_longitudinal=compliance) as plant:
            fn, slip = ratios(drive(plant, (torque, torque), 1.0), 0.5)
        assert np.all(slip > 0.001) and np.all(slip < 1.0 / c)
        np.testing.assert_allclose(fn, c * slip, rtol=0.10)


def test_traction_saturates_at_mu_n() -> None:
    with make(lateral_friction=0.2) as plant:
        fn, slip = ratios(drive(plant, (6.0, 6.0), 1.0), 0.5)
    assert np.all(slip > 0.5)  # far past the creep range μ/C = 0.02: the wheels spin
    np.testing.assert_allclose(fn, 0.2, rtol=0.01)


def test_zero_torque_robot_stays_within_1mm_over_10s() -> None:
    """No worse than the coulomb contact (test_bullet_plant: 1 mm, 1e-4 rad)."""
    with make() as plant:
        samples = drive(plant, (0.0, 0.0), 10.0)
    drift = max(np.linalg.norm(s.pose[:2] - samples[0].pose[:2]) for s in samples)
    assert drift < 1e-3
    assert max(abs(s.pose[2] - samples[0].pose[2]) for s in samples) < 1e-4


def test_equal_torques_drive_5m_with_under_half_a_degree_of_heading_drift() -> None:
    pose0 = np.array([1.0, 1.0, math.pi / 4])
    with make() as plant:
        s = plant.reset()
        while np.linalg.norm(s.pose[:2] - pose0[:2]) < 5.0:
            s = plant.step((1.0, 1.0))
            assert s.t < 10.0
    assert abs(math.degrees(s.pose[2] - pose0[2])) < 0.5
    heading = np.array([math.cos(pose0[2]), math.sin(pose0[2])])
    assert abs((s.pose[:2] - pose0[:2]) @ np.array([-heading[1], heading[0]])) < 0.01


# --------------------------------------------------------------------------- terrain and load
def test_towed_cart_is_carried_by_the_traction_at_steady_speed() -> None:
    """A 60 N tow at constant speed: the two creep forces carry it and the slip is compliance·F/N."""
    r = 0.0985
    with make(tow_force=60.0, initial_pose=(0.0, 0.0, 0.0)) as plant:
        samples = drive(plant, lambda s: (r * 30.0 + 20.0 * (0.5 - s.twist[0]),) * 2, 4.0)
    late = [s for s in samples if s.t >= 3.0]
    assert late[0].twist[0] > 0.3 and abs(late[-1].twist[0] - late[0].twist[0]) < 0.01  # steady speed
    traction = np.mean([s.extra["friction_force_left"] + s.extra["friction_force_right"] for s in late])
    assert traction == pytest.approx(60.0, rel=0.05)
    fn, slip = ratios(late, 0.0)
    np.testing.assert_allclose(slip.mean(axis=0), 0.1 * fn.mean(axis=0), rtol=0.1)
    assert np.all(slip.mean(axis=0) > 0.005)


def test_incline_climb_is_carried_by_the_traction_and_payload_loads_the_wheels() -> None:
    """5° up the slope at a steady 0.5 m/s with 20 kg unknown payload: traction = (m + m_p)·g·sin α."""
    alpha, payload, r = math.radians(5.0), 20.0, 0.0985
    with make(ground_incline=alpha, payload_mass=payload, initial_pose=(0.0, 0.0, 0.0)) as plant:
        m = plant.base_params.m
        hold = 0.5 * r * (m + payload) * G * math.sin(alpha)
        samples = drive(plant, lambda s: tuple(hold + 5.0 * (0.5 / r - w) for w in s.wheel_speed), 4.0)
    late = [s for s in samples if s.t >= 3.0]
    assert late[-1].model.m == pytest.approx(m)  # the payload is unknown to the model
    assert late[0].twist[0] > 0.3 and abs(late[-1].twist[0] - late[0].twist[0]) < 0.01  # steady climb
    traction = np.mean([s.extra["friction_force_left"] + s.extra["friction_force_right"] for s in late])
    assert traction == pytest.approx((m + payload) * G * math.sin(alpha), rel=0.03)
    last = late[-1]
    support = last.extra["normal_force_left"] + last.extra["normal_force_right"] + last.extra["caster_normal_force"]
    assert support == pytest.approx((m + payload) * G * math.cos(alpha), rel=0.01)


def test_low_friction_patch_under_one_wheel_spins_only_that_wheel() -> None:
    # robot at the origin heading +x; the left wheel (y = +0.2) stands on the patch
    patch = [-1.0, 0.05, 5.0, 1.0, 0.05, 0.1]
    with make(friction_patches=patch, initial_pose=(0.0, 0.0, 0.0)) as plant:
        samples = drive(plant, (3.0, 3.0), 0.5)
    slip = np.mean([s.slip for s in samples if s.t >= 0.2], axis=0)
    assert slip[0] > 0.5 and slip[1] < 0.05


def test_plant_parameters_of_the_other_backend_are_refused() -> None:
    with pytest.raises(ConfigError, match="plant.tow_force has no effect on backend ode"):
        load_config(None, ["plant.backend=ode", "plant.tow_force=10"])
    with pytest.raises(ConfigError, match="plant.slip_left.values has no effect on backend pybullet"):
        load_config(None, ["plant.backend=pybullet", "plant.slip_left.values=[0.1]"])
    # a complete dump (every parameter, foreign ones at their defaults) is accepted
    dump = load_config(None, ["plant.backend=pybullet"]).node("plant")
    sets = [f"plant.{k}={v!r}".replace("'", "") for k, v in dump.items() if k.startswith(("slip_", "physics"))]
    assert load_config(None, ["plant.backend=pybullet", *sets]).node("plant")["slip_left.values"] == [0.0]
    with pytest.raises(ConfigError, match="6 numbers a patch"):
        load_config(None, ["plant.backend=pybullet", "plant.friction_patches=[0, 0, 1, 1, 0.1]"])


# --------------------------------------------------------------------------- spinning friction
def turning_torque(spin: float, model: str = "creep") -> float:
    """Mean axle torque (N·m) a PI yaw-rate loop needs to turn on the spot at 0.5 rad/s."""
    integral = [0.0]

    def pi(s) -> tuple[float, float]:
        err = 0.5 - s.twist[1]
        integral[0] += 0.01 * err
        t = 10.0 * err + 40.0 * integral[0]
        return (-t, t)

    with make(spinning_friction=spin, contact_model=model, initial_pose=(0.0, 0.0, 0.0)) as plant:
        samples = drive(plant, pi, 3.0)
    late = [s for s in samples if s.t >= 2.0]
    assert np.mean([s.twist[1] for s in late]) == pytest.approx(0.5, abs=0.05)
    return float(np.mean([s.extra["applied_torque_right"] for s in late]))


@pytest.mark.parametrize("model", ["creep", "coulomb"])
def test_turning_on_the_spot_needs_torque_rising_with_spinning_friction(model: str) -> None:
    """Each patch resists with μ_spin·N; the wheels pay 2·μ_spin·N·r/b more each (within 15 %)."""
    spins = [0.0, 0.005, 0.01, 0.02]
    torques = [turning_torque(s, model) for s in spins]
    assert np.all(np.diff(torques) > 0), torques
    n = 0.5 * 62.76 * G  # each wheel carries about half the weight (casters ≈ 0 while turning)
    expected = [2.0 * s * n * 0.0985 / 0.4044 for s in spins]
    np.testing.assert_allclose(np.array(torques) - torques[0], expected, rtol=0.15, atol=0.02)


def test_lateral_compliance_makes_the_wheels_creep_sideways_in_a_turn() -> None:
    """slip_compliance_lateral c > 0: sideways slip ratio v_lat/max(|rω|, |v|) = c·F_lat/N (within
    15 %) in a steady turn; c = 0 keeps Bullet's rigid sideways grip (no sideways creep)."""
    import pybullet

    def turn(c_lat: float) -> tuple[float, float]:
        with make(slip_compliance_lateral=c_lat, initial_pose=(0.0, 0.0, 0.0)) as plant:
            speeds = (4.0, 8.0)  # rad/s: a steady left turn
            samples = drive(
                plant, lambda s: tuple(2.0 * (w_d - w) for w_d, w in zip(speeds, s.wheel_speed, strict=True)), 3.0
            )
            s = samples[-1]
            ls = pybullet.getLinkState(
                plant.robot, plant.wheels[1], computeLinkVelocity=1, physicsClientId=plant.client_id
            )
            yaw = s.pose[2]
            axle = (-math.sin(yaw), math.cos(yaw))
            v_lat = ls[6][0] * axle[0] + ls[6][1] * axle[1]
            scale = max(abs(0.0985 * s.extra["wheel_spin_right"]), abs(s.extra["wheel_ground_speed_right"]))
            return v_lat / scale, s.extra["lateral_force_right"] / s.extra["normal_force_right"]

    ratio, fn = turn(0.5)
    assert abs(fn) > 0.01  # the turn needs sideways force
    assert -ratio == pytest.approx(0.5 * fn, rel=0.15)  # the wheel creeps against the force
    rigid_ratio, _ = turn(0.0)
    # Bullet's rigid grip is not perfectly rigid either (PGS residual): measured 0.0034 against 0.022
    assert abs(rigid_ratio) < 0.25 * abs(ratio)
