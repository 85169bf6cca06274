"""The PyBullet plant reads the world once per physics sub-step: that one read serves the
next sub-step's creep forces, the friction patches and the control step's sensing. Held here to a
reference step that makes every read where it is used, on the real engine."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable

import numpy as np
import pybullet
import pytest

from slip_ukf_ros.plants import terrain
from slip_ukf_ros.plants.base import PlantSample
from slip_ukf_ros.plants.bullet import BulletPlant
from slip_ukf_ros.plants.bullet_build import ARM_TORQUE, TORSO_FORCE
from slip_ukf_ros.plants.frozen_urdf import profile_at

POSE0 = (1.0, 1.0, math.pi / 4)
# every per-sub-step path of the creep contact: patches, tow, incline, sideways creep, spin, rolling
ALL_PATHS = {
    "friction_patches": [-5.0, -5.0, 5.0, 1.1, 0.3, 0.05],  # the right wheel starts on it
    "tow_force": 30.0,
    "ground_incline": 0.05,
    "slip_compliance_lateral": 0.3,
    "spinning_friction": 0.01,
    "rolling_friction": 0.002,
}


def torques(k: int) -> tuple[float, float]:
    """A drive with a start, a turn and a hard brake (N·m): slip, patches and saturation."""
    return (2.5, 1.0) if k < 60 else (-1.0, 3.0) if k < 120 else (-6.0, -6.0)


class ReferenceStep:
    """``plant.step(tau)`` with every world read made where it is used (the reference), written with
    PyBullet's own calls and the plant's public parts.

    The same PyBullet calls that change the world, in the same order and with the same arguments;
    only the reads (link states, contact points) come at other moments and more often. Holds what
    the plant remembers between steps: each wheel's patch μ and the servo targets last sent.
    """

    def __init__(self) -> None:
        self.plant: BulletPlant | None = None

    def __call__(self, plant: BulletPlant, tau: tuple[float, float]) -> PlantSample:
        if plant is not self.plant:  # just reset: the plant's memory as reset left it
            self.plant, self.patch_mu = plant, [None, None]
            self.servo_target = {j: profile_at(0.0, *prof) for j, prof in self.servos(plant)}
        c, rb = plant.client, plant.robot
        lim = plant.effort_limit
        forces = [min(lim, max(-lim, tau[0])), min(lim, max(-lim, tau[1]))]
        plant.applied_torque = (forces[0], forces[1])
        plant.world_changed()
        self.patch_friction(plant, self.links(plant))
        for _ in range(plant.substeps):
            plant.contact.apply(forces, self.links(plant))
            if plant.tow_force > 0:
                (px, py, pz), _ = c.getBasePositionAndOrientation(rb)
                (vx, vy, _), _ = c.getBaseVelocity(rb)
                c.applyExternalForce(
                    rb, -1, terrain.tow_force(plant.tow_force, vx, vy), [px, py, pz], flags=pybullet.WORLD_FRAME
                )
            c.setJointMotorControlArray(rb, list(plant.wheels), pybullet.TORQUE_CONTROL, forces=forces)
            c.stepSimulation()
            plant.contact.normal = self.normal_forces(plant)
        plant.t += plant.dt
        for (joint, profile), force in zip(self.servos(plant), self.forces(plant), strict=True):
            target = profile_at(plant.t, *profile)
            if target != self.servo_target.get(joint):
                self.servo_target[joint] = target
                c.setJointMotorControl2(
                    rb,
                    joint,
                    pybullet.POSITION_CONTROL,
                    targetPosition=target[0],
                    targetVelocity=target[1],
                    force=force,
                )
        return plant.sense()  # the world changed: sensing reads it itself

    @staticmethod
    def links(plant: BulletPlant) -> list[tuple]:
        """The wheels' link states with velocities, the frames of the last step."""
        return plant.client.getLinkStates(plant.robot, list(plant.wheels), 1, 0)

    @staticmethod
    def normal_forces(plant: BulletPlant) -> list[float]:
        """Each wheel's normal force (N) summed over its contact points with the ground."""
        normal = [0.0, 0.0]
        for cp in plant.client.getContactPoints(plant.robot, plant.ground, -2, -2):
            if cp[3] in plant.wheels:
                normal[plant.wheels.index(cp[3])] += cp[9]
        return normal

    def patch_friction(self, plant: BulletPlant, links: list[tuple]) -> None:
        """Bullet's friction of each wheel follows the patch it stands on (sent when it changes)."""
        if not plant.patches:
            return
        for k, ls in enumerate(links):
            mu = plant.grip(k, ls[4][0], ls[4][1]).mu
            if mu != self.patch_mu[k]:
                self.patch_mu[k] = mu
                plant.client.changeDynamics(plant.robot, plant.wheels[k], lateralFriction=mu)

    @staticmethod
    def servos(plant: BulletPlant) -> list[tuple[int, tuple]]:
        """(joint, profile) of the torso and arm servos the robot has."""
        both = ((plant.torso, plant.torso_profile), (plant.arm, plant.arm_profile))
        return [(j, prof) for j, prof in both if j is not None]

    @staticmethod
    def forces(plant: BulletPlant) -> list[float]:
        """Each servo's force limit (N, N·m), in :meth:`servos`' order."""
        return [f for j, f in ((plant.torso, TORSO_FORCE), (plant.arm, ARM_TORQUE)) if j is not None]


def as_row(s: PlantSample) -> np.ndarray:
    """Every number of a sample, extra diagnostics included, in a fixed order."""
    extra = [s.extra[k] for k in sorted(s.extra)]
    return np.r_[
        s.t,
        s.measurement,
        s.pose,
        s.wheel_speed,
        s.twist,
        s.slip,
        s.slip_valid,
        s.slip_velocity,
        s.model.m,
        s.model.I,
        extra,
    ]


def run(step: Callable[[BulletPlant, tuple[float, float]], PlantSample], steps: int, **kw) -> np.ndarray:
    with BulletPlant(rng=np.random.default_rng(3), initial_pose=POSE0, **kw) as plant:
        rows = [as_row(plant.reset())]
        rows += [as_row(step(plant, torques(k))) for k in range(steps)]
    return np.array(rows)


@pytest.mark.parametrize("kw", [{}, ALL_PATHS], ids=["creep", "creep-all-paths"])
def test_one_read_per_substep_gives_the_same_trajectory_bit_for_bit(kw: dict) -> None:
    # PyBullet is deterministic for one sequence of world-changing calls and reading does not change
    # the world, so the two runs must agree exactly; the Python arithmetic is the same code in both.
    shared = run(BulletPlant.step, 180, **kw)
    fresh = run(ReferenceStep(), 180, **kw)
    assert np.array_equal(shared, fresh)
    pose = shared[:, 6:9]
    assert np.abs(pose[-1, :2] - pose[0, :2]).max() > 0.1  # it drove
    slip = shared[:, 14:16]
    assert np.abs(slip).max() > 0.05  # with real slip


def test_a_creep_control_step_reads_links_and_contacts_once_per_substep(monkeypatch) -> None:
    calls = {"getLinkStates": 0, "getContactPoints": 0}

    def counted(read: functools.partial) -> Callable[[], list]:
        def call() -> list:
            calls[read.func.__name__] += 1
            return read()

        return call

    bind_world = BulletPlant.bind_world

    def counting(plant: BulletPlant, rb: int) -> None:  # the plant's bound reads of links and contacts, counted
        bind_world(plant, rb)
        for attr, fn in list(vars(plant).items()):
            if isinstance(fn, functools.partial) and fn.func in (pybullet.getLinkStates, pybullet.getContactPoints):
                setattr(plant, attr, counted(fn))

    monkeypatch.setattr(BulletPlant, "bind_world", counting)
    with BulletPlant(rng=np.random.default_rng(3), initial_pose=POSE0) as plant:
        plant.reset()
        plant.step((1.0, 1.0))
        calls.update(dict.fromkeys(calls, 0))
        for _ in range(10):
            plant.step((1.0, 1.0))
        assert calls == {"getLinkStates": 10 * plant.substeps, "getContactPoints": 10 * plant.substeps}


def test_reset_senses_the_world_after_it_moved_the_robot() -> None:
    """reset() settles, then sets the pose and zeroes every velocity: its sample must read that
    world, not the settling's last read (whose wheel speeds are small but not zero)."""
    with BulletPlant(rng=np.random.default_rng(3), initial_pose=POSE0) as plant:
        for _ in range(2):
            s = plant.reset()
            speeds = [s.extra[f"wheel_{q}_{side}"] for q in ("ground_speed", "spin") for side in ("left", "right")]
            assert speeds == [0.0, 0.0, 0.0, 0.0]
            np.testing.assert_allclose(s.pose, POSE0, rtol=0, atol=1e-12)
            for k in range(30):
                plant.step(torques(k))
