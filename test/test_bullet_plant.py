"""The PyBullet plant (plants/bullet.py) on the real engine: rest, straight driving, slip against
friction, slip masking, torque clamping, sub-stepping, friction mapping, torso/arm model."""

from __future__ import annotations

import math

import numpy as np
import pybullet
import pytest

from slip_ukf_ros.base import inertia
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.base.resources import default_urdf_path
from slip_ukf_ros.plants.bullet import BulletPlant
from slip_ukf_ros.plants.bullet_sensing import SLIP_SPEED_FLOOR

POSE0 = (1.0, 1.0, math.pi / 4)  # the report's start pose
G = 9.81


def make(**kw) -> BulletPlant:
    kw.setdefault("rng", np.random.default_rng(7))
    kw.setdefault("initial_pose", POSE0)
    kw.setdefault("contact_model", "coulomb")  # the rigid contact; the creep one: test_creep_contact.py
    return BulletPlant(**kw)


def drive(plant: BulletPlant, torque, seconds: float) -> list:
    """Reset, then hold ``torque`` (or call ``torque(sample)``) for ``seconds``; all samples."""
    samples = [plant.reset()]
    for _ in range(int(round(seconds / plant.dt))):
        tau = torque(samples[-1]) if callable(torque) else torque
        samples.append(plant.step(tau))
    return samples


def mean_slip(samples: list, t0: float) -> np.ndarray:
    later = [s for s in samples if s.t >= t0]
    assert all(s.slip_valid.all() for s in later)
    return np.mean([s.slip for s in later], axis=0)


# --------------------------------------------------------------------------- rest and straight line
def test_zero_torque_robot_stays_within_1mm_over_10s() -> None:
    with make() as plant:
        samples = drive(plant, (0.0, 0.0), 10.0)
    start = samples[0]
    np.testing.assert_allclose(start.pose, POSE0, atol=1e-9)  # placed exactly at the initial pose
    drift = max(np.linalg.norm(s.pose[:2] - start.pose[:2]) for s in samples)
    assert drift < 1e-3
    assert max(abs(s.pose[2] - start.pose[2]) for s in samples) < 1e-4
    # at rest the wheels carry the weight; contact forces sum to m·g
    last = samples[-1]
    assert all(type(v) is float for v in last.extra.values()), last.extra
    support = last.extra["normal_force_left"] + last.extra["normal_force_right"] + last.extra["caster_normal_force"]
    assert support == pytest.approx(last.model.m * G, rel=0.01)
    assert last.extra["normal_force_left"] > 0.45 * last.model.m * G


def test_equal_torques_drive_5m_with_under_half_a_degree_of_heading_drift() -> None:
    with make() as plant:
        s = plant.reset()
        while np.linalg.norm(s.pose[:2] - np.array(POSE0[:2])) < 5.0:
            s = plant.step((1.0, 1.0))
            assert s.t < 10.0
    assert abs(math.degrees(s.pose[2] - POSE0[2])) < 0.5
    heading = np.array([math.cos(POSE0[2]), math.sin(POSE0[2])])
    lateral = (s.pose[:2] - np.array(POSE0[:2])) @ np.array([-heading[1], heading[0]])
    assert abs(lateral) < 0.01
    assert s.twist[0] > 1.0 and abs(s.twist[1]) < 1e-3


# --------------------------------------------------------------------------- slip against friction
def test_slip_rises_monotonically_as_friction_falls() -> None:
    frictions = [0.3, 0.09, 0.08, 0.06, 0.04, 0.02, 0.005]
    slips = []
    for mu in frictions:
        with make(lateral_friction=mu) as plant:
            slips.append(mean_slip(drive(plant, (3.0, 3.0), 1.0), 0.3))
    slips = np.array(slips)
    assert np.all(np.diff(slips, axis=0) > 1e-3), slips  # strictly rising on both wheels
    assert np.all(np.abs(slips[0]) < 0.02)  # enough friction: no slip
    assert np.all(slips[-1] > 0.99)  # almost none: the wheels spin
    np.testing.assert_allclose(slips[:, 0], slips[:, 1], atol=0.01)  # symmetric robot, equal torques


def test_pure_rolling_reads_near_zero_slip() -> None:
    with make(lateral_friction=1.0) as plant:
        samples = drive(plant, (1.0, 1.0), 2.0)
    valid = [s for s in samples if s.slip_valid.all()]
    assert len(valid) > 190  # valid from 2 cm/s on
    assert max(np.abs(s.slip).max() for s in valid) < 0.02
    assert max(np.abs(s.slip_velocity).max() for s in samples) < 1e-3
    # What an encoder sees differs by the base's pitch rate only: stiff casters keep it small.
    enc = [[s.extra["encoder_slip_velocity_left"], s.extra["encoder_slip_velocity_right"]] for s in samples]
    assert np.abs(enc).max() < 1e-3


def test_spinning_on_near_zero_friction_reads_slip_above_0_9() -> None:
    with make(lateral_friction=0.002) as plant:
        samples = drive(plant, (2.0, 2.0), 1.0)
    later = [s for s in samples if s.t >= 0.1]
    assert all(s.slip_valid.all() and np.all(s.slip > 0.9) for s in later)
    assert np.all(later[-1].slip_velocity < -1.0)  # the contact point runs backwards


def test_slip_follows_its_definition_and_agrees_with_base_kinematics() -> None:
    rng = np.random.default_rng(3)
    torques = rng.uniform(-4.0, 4.0, size=(200, 2))
    with make(lateral_friction=0.05) as plant:
        samples = drive(plant, lambda s: torques[min(int(round(s.t / 0.01)), 199)], 2.0)
        r, b = plant.base_params.r, plant.base_params.b
    for s in samples:
        assert np.all(np.isfinite(s.slip))
        v = np.array([s.extra["wheel_ground_speed_left"], s.extra["wheel_ground_speed_right"]])
        r_omega = r * np.array([s.extra["wheel_spin_left"], s.extra["wheel_spin_right"]])
        np.testing.assert_array_equal(s.slip_valid, np.abs(r_omega) >= SLIP_SPEED_FLOOR)
        # the estimator's i = (rω − v)/(rω), in reverse and in braking too (core/slip.py)
        expected = np.where(s.slip_valid, (r_omega - v) / np.where(s.slip_valid, r_omega, 1.0), 0.0)
        np.testing.assert_allclose(s.slip, expected, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(s.slip_velocity, v - r_omega, atol=1e-12)
        # the wheels' ground speeds are those of the base: v ∓ ω·b/2 (rigid axle, level ground)
        v_base = s.twist[0] + np.array([-0.5, 0.5]) * b * s.twist[1]
        np.testing.assert_allclose(v, v_base, atol=2e-3)
        # the wheel's absolute spin is the encoder speed plus the base's pitch rate (small here)
        np.testing.assert_allclose(r_omega, r * s.wheel_speed, atol=0.02)
    assert any(s.slip_valid.all() and s.slip.max() > 0.3 for s in samples)  # it did slip


def test_slip_is_masked_at_standstill_and_never_nan() -> None:
    with make() as plant:
        samples = drive(plant, (0.0, 0.0), 0.5)
    for s in samples:
        assert not s.slip_valid.any()
        np.testing.assert_array_equal(s.slip, [0.0, 0.0])
        assert np.all(np.isfinite(s.slip_velocity))


def test_wheel_reversed_while_the_robot_slides_gives_the_exact_unclipped_slip() -> None:
    # Coast at speed, then a strong reverse torque on a slippery floor: the wheels turn backwards
    # while the robot still moves forwards (opposite signs): i = 1 − v/(rω) > 1, reported as it is
    # (no clip), finite, and masked only where |rω| is below the floor (i undefined there).
    with make(lateral_friction=0.05) as plant:
        samples = drive(plant, lambda s: (1.0, 1.0) if s.t < 1.5 else (-6.0, -6.0), 1.8)
        r = plant.base_params.r
    braking = [s for s in samples if s.t > 1.5]
    assert all(np.all(np.isfinite(s.slip)) for s in braking)
    opposite = [
        s
        for s in braking
        if s.slip_valid.all() and s.extra["wheel_spin_left"] < 0 and s.extra["wheel_ground_speed_left"] > 0
    ]
    assert opposite and max(s.slip.max() for s in opposite) > 1.0
    for s in braking:
        r_omega = r * np.array([s.extra["wheel_spin_left"], s.extra["wheel_spin_right"]])
        np.testing.assert_array_equal(s.slip_valid, np.abs(r_omega) >= SLIP_SPEED_FLOOR)


# --------------------------------------------------------------------------- actuation and stepping
def test_physics_rate_must_be_a_multiple_of_the_control_rate() -> None:
    with pytest.raises(ValueError, match="integer multiple"):
        BulletPlant(dt=0.01, physics_rate=150.0)
    with pytest.raises(ValueError, match="integer multiple"):
        BulletPlant(dt=0.0015, physics_rate=1000.0)
    assert BulletPlant(dt=0.003, physics_rate=1000.0).substeps == 3  # 333 Hz control: fine
    with pytest.raises(ValueError, match="integer multiple"):
        BulletPlant(dt=0.01, physics_rate=50.0)


def test_torque_beyond_the_effort_limit_is_clamped() -> None:
    # On a nearly frictionless floor a wheel spins up at ≈ τ / I_spin: the torque it really got.
    # (getJointState's appliedJointMotorTorque reads 0 under TORQUE_CONTROL in PyBullet 3.2.7.)
    runs = {}
    for tau in ((100.0, -100.0), (6.0, -6.0), (5.0, -5.0)):
        with make(lateral_friction=0.001, measurement_noise_std=[0.0] * 5) as plant:
            samples = drive(plant, tau, 0.1)
            i_spin = plant.client.getDynamicsInfo(plant.robot, plant.wheels[0])[2][1]
        rate = (samples[-1].wheel_speed - samples[1].wheel_speed) / (samples[-1].t - samples[1].t)
        applied = (samples[-1].extra["applied_torque_left"], samples[-1].extra["applied_torque_right"])
        runs[tau] = (np.array([s.wheel_speed for s in samples]), rate * i_spin, applied)
    assert runs[(100.0, -100.0)][2] == (6.0, -6.0)
    np.testing.assert_allclose(runs[(100.0, -100.0)][1], [6.0, -6.0], rtol=0.03)
    np.testing.assert_allclose(runs[(5.0, -5.0)][1], [5.0, -5.0], rtol=0.03)
    # same physics: the demand is clamped to the same 6.0 before the same code runs, so bit-equal
    np.testing.assert_array_equal(runs[(100.0, -100.0)][0], runs[(6.0, -6.0)][0])


def test_non_finite_torque_is_rejected() -> None:
    with make() as plant:
        plant.reset()
        with pytest.raises(ValueError):
            plant.step((float("nan"), 0.0))
        with pytest.raises(ValueError):
            plant.step((1.0, 2.0, 3.0))


def test_internal_and_explicit_substeps_give_identical_trajectories() -> None:
    def run(internal: bool):
        with make(internal_substeps=internal, lateral_friction=0.05) as plant:
            assert plant.internal_substeps is internal
            samples = drive(plant, lambda s: (2.5, 1.0) if s.t < 0.6 else (-1.0, 3.0), 1.2)
        states = np.array([np.r_[s.pose, s.twist, s.wheel_speed, s.slip] for s in samples])
        forces = np.array([[s.extra["normal_force_left"], s.extra["friction_force_right"]] for s in samples])
        return states, forces

    (states_i, forces_i), (states_e, forces_e) = run(True), run(False)
    # Bullet's own sub-step loop and ours are two code paths (equal bit for bit on the machines
    # measured so far, but nothing promises it): 1e-12 relative to each series' scale, 1e6 times
    # below anything physical here, and a contact model that differed would be off by far more
    scale = np.maximum(np.abs(states_e).max(axis=0), 1e-3)
    np.testing.assert_allclose(states_i / scale, states_e / scale, rtol=0, atol=1e-12)
    # contact forces: impulse / step time, scaled back by the plant: equal to rounding
    np.testing.assert_allclose(forces_i, forces_e, rtol=1e-12, atol=1e-9)
    assert states_i[:, 7:].max() > 0.3  # the run included real slip


def test_frozen_upper_body_model_matches_the_articulated_model() -> None:
    kw = dict(torso_values=(0.2,), arm_values=(0.6,), lateral_friction=0.5)
    ends = []
    for rigid in (True, False):
        with make(rigid_upper_body=rigid, **kw) as plant:
            assert plant.rigid_upper_body is rigid
            s = drive(plant, lambda s: (2.0, 1.5) if s.t < 1.5 else (1.0, 1.2), 3.0)[-1]
            joints = plant.client.getNumJoints(plant.robot)
            masses = sum(plant.client.getDynamicsInfo(plant.robot, k)[0] for k in range(-1, joints))
            ends.append((s.pose, s.model, masses, joints))
    (pose_r, model_r, mass_r, joints_r), (pose_f, model_f, mass_f, joints_f) = ends
    assert joints_r == 6 and joints_f == 10
    assert mass_r == pytest.approx(mass_f, abs=1e-9) and mass_r == pytest.approx(model_r.m, abs=1e-9)
    np.testing.assert_allclose(pose_r, pose_f, atol=1e-3)
    assert model_r.I == pytest.approx(model_f.I, abs=1e-5)


def test_full_model_follows_torso_and_arm_profiles_and_reports_their_inertia() -> None:
    with make(
        torso_times=(0.0, 0.5, 2.0), torso_values=(0.0, 0.0, 0.1), arm_times=(0.0, 1.0, 2.0), arm_values=(0.0, 0.0, 1.2)
    ) as plant:
        assert not plant.rigid_upper_body
        samples = drive(plant, (0.5, 0.5), 2.5)
        urdf = plant.urdf_path
    last = samples[-1]
    assert last.extra["torso_height"] == pytest.approx(0.1, abs=0.005)
    assert last.extra["arm_swing"] == pytest.approx(1.2, abs=0.01)
    for s in (samples[0], samples[120], last):
        q = {"torso_lift_joint": s.extra["torso_height"], "arm_swing_joint": s.extra["arm_swing"]}
        m, I = inertia.mass_and_yaw_inertia(urdf, q)
        assert s.model.m == pytest.approx(m, abs=1e-9)
        assert s.model.I == pytest.approx(I, abs=1e-5)
        assert s.extra["yaw_inertia"] == s.model.I
    assert samples[0].model.I - last.model.I > 0.1  # swinging the arm sideways lowers I_zz


# --------------------------------------------------------------------------- friction mapping
def test_friction_settings_reach_the_wheels_and_gazebo_names_map() -> None:
    with make(lateral_friction=0.7, rolling_friction=0.0, mu=0.4, mu2=0.1) as plant:
        plant.reset()
        assert plant.friction == 0.4 and plant.anisotropic_friction == (1.0, 0.25, 1.0)
        c = plant.client
        assert [c.getDynamicsInfo(plant.robot, w)[1] for w in plant.wheels] == [0.4, 0.4]
        assert c.getDynamicsInfo(plant.ground, -1)[1] == 1.0  # ground 1: the wheel value is effective
        others = [k for k in range(-1, c.getNumJoints(plant.robot)) if k not in plant.wheels]
        assert all(c.getDynamicsInfo(plant.robot, k)[1] == 0.0 for k in others)  # frictionless casters
    with make(lateral_friction=0.7) as plant:
        assert plant.friction == 0.7 and plant.anisotropic_friction == (1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="mu2"):
        make(mu=0.0, mu2=0.5)


def _sideways_push(plant: BulletPlant, force: float = 150.0, seconds: float = 0.5) -> float:
    """Push the base sideways (explicit sub-steps: external forces last one step); lateral metres."""
    s0 = plant.reset()
    c = plant.client
    th = s0.pose[2]
    lateral = np.array([-math.sin(th), math.cos(th), 0.0])
    for _ in range(int(round(seconds / plant.physics_dt))):
        c.setJointMotorControlArray(plant.robot, plant.wheels, pybullet.TORQUE_CONTROL, forces=[0.0, 0.0])
        com = c.getBasePositionAndOrientation(plant.robot)[0]
        c.applyExternalForce(plant.robot, -1, (force * lateral).tolist(), list(com), pybullet.WORLD_FRAME)
        c.stepSimulation()
    plant.t += seconds
    return float((plant.sense().pose[:2] - s0.pose[:2]) @ lateral[:2])


def test_mu2_sets_the_sideways_friction_and_leaves_the_rolling_direction_alone() -> None:
    def push(**kw) -> float:
        with make(internal_substeps=False, **kw) as plant:
            return _sideways_push(plant)

    held, aniso, low = push(mu=1.0), push(mu=1.0, mu2=0.1), push(mu=0.1)
    assert abs(held) < 1e-3  # 150 N < μ·N: held
    assert aniso > 0.05  # μ2 = 0.1: slides sideways ...
    assert aniso == pytest.approx(low, rel=0.05)  # ... exactly as an isotropic μ = 0.1 does
    # longitudinally μ2 changes nothing: same slip at a torque that saturates μ = 0.1
    with make(mu=0.1, mu2=1.0) as plant:
        a = mean_slip(drive(plant, (3.0, 3.0), 0.6), 0.3)
    with make(mu=0.1) as plant:
        b = mean_slip(drive(plant, (3.0, 3.0), 0.6), 0.3)
    np.testing.assert_allclose(a, b, atol=0.02)


def test_from_config_reads_the_plant_section() -> None:
    config = load_config(
        None,
        [
            "plant.backend=pybullet",
            "plant.contact_model=coulomb",
            "plant.mu=0.5",
            "plant.mu2=0.25",
            "plant.initial_pose=[0.5, -0.2, 1.0]",
            "plant.physics_rate=2000.0",
            "plant.effort_limit=4.0",
            "plant.torso_height.times=[0.0]",
            "plant.torso_height.values=[0.1]",
        ],
    )
    section = config.node("plant")
    with BulletPlant.from_config(section, config.shared["dt"], np.random.default_rng(0)) as plant:
        assert plant.substeps == 20 and plant.effort_limit == 4.0
        assert plant.friction == 0.5 and plant.anisotropic_friction == (1.0, 0.5, 1.0)
        assert plant.urdf_path == default_urdf_path()
        s = plant.reset()
        np.testing.assert_allclose(s.pose, [0.5, -0.2, 1.0], atol=1e-9)
        assert s.extra["torso_height"] == pytest.approx(0.1)
        s = plant.step((10.0, 10.0))
        assert s.extra["applied_torque_left"] == 4.0


# --------------------------------------------------------------------------- measurement and life cycle
def test_measurement_noise_and_yaw_wrapping() -> None:
    std = np.array([0.01, 0.02, 0.03, 0.5, 0.4])
    with make(measurement_noise_std=std, rng=np.random.default_rng(11)) as plant:
        samples = drive(plant, (-0.5, 0.5), 3.0)  # turn on the spot past θ = π
    yaw = np.array([s.pose[2] for s in samples])
    assert yaw[-1] > math.pi + 0.5 and np.all(np.diff(yaw) > -1e-6)  # continuous, unwrapped
    meas = np.array([s.measurement for s in samples])
    assert np.all(meas[:, 2] > -math.pi) and np.all(meas[:, 2] <= math.pi)
    truth = np.array([np.r_[s.pose, s.wheel_speed] for s in samples])
    err = meas - truth
    err[:, 2] = (err[:, 2] + math.pi) % (2 * math.pi) - math.pi
    np.testing.assert_allclose(err.std(axis=0), std, rtol=0.15)
    with make(measurement_noise_std=[0.0] * 5) as plant:
        s = drive(plant, (0.3, 0.4), 0.2)[-1]
    np.testing.assert_allclose(s.measurement, np.r_[s.pose[:2], s.pose[2], s.wheel_speed], atol=1e-15)


def test_life_cycle() -> None:
    plant = make()
    with pytest.raises(RuntimeError):
        plant.step((0.0, 0.0))  # before reset
    first = plant.reset()
    plant.step((1.0, 1.0))
    again = plant.reset()  # a reset starts over, deterministically
    assert again.t == 0.0
    np.testing.assert_array_equal(again.pose, first.pose)
    plant.close()
    plant.close()  # idempotent
    with pytest.raises(RuntimeError):
        plant.reset()
    with pytest.raises(ValueError, match="no such URDF"):
        BulletPlant(urdf_path="/nonexistent/robot.urdf")
