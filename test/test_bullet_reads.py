"""The PyBullet plant reads the world once per physics sub-step (issue 14): that one read serves the
next sub-step's creep forces, the friction patches and the control step's sensing. Held here to the
plant as it stepped before, every read made where it is used, on the real engine."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from slip_ukf_ros.plants.base import PlantSample
from slip_ukf_ros.plants.bullet import BulletPlant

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


def reference_step(plant: BulletPlant, tau: tuple[float, float]) -> PlantSample:
    """``plant.step(tau)`` with every world read made where it is used (as before issue 14's cut).

    The same PyBullet calls that change the world, in the same order and with the same arguments;
    only the reads (link states, contact points) come at other moments and more often.
    """
    lim = plant.effort_limit
    forces = [min(lim, max(-lim, tau[0])), min(lim, max(-lim, tau[1]))]
    plant.applied_torque = (forces[0], forces[1])
    plant.world_changed()
    plant._update_patch_friction(plant._p_wheel_links())
    for _ in range(plant.substeps):
        plant.contact.apply(forces, plant._p_wheel_links())
        if plant.tow_force > 0:
            plant._apply_tow()
        plant._p_torque(forces=forces)
        plant._p_step()
        plant.contact.normal = plant._wheel_normal_forces(plant._p_contacts())
    plant.t += plant.dt
    plant._command_servos(plant.t)
    return plant.sense()  # the world changed: sensing reads it itself


def as_row(s: PlantSample) -> np.ndarray:
    """Every number of a sample, extra diagnostics included, in a fixed order."""
    extra = [s.extra[k] for k in sorted(s.extra)]
    return np.r_[s.t, s.measurement, s.pose, s.wheel_speed, s.twist, s.slip, s.slip_valid,
                 s.slip_velocity, s.model.m, s.model.I, extra]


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
    fresh = run(reference_step, 180, **kw)
    assert np.array_equal(shared, fresh)
    pose = shared[:, 6:9]
    assert np.abs(pose[-1, :2] - pose[0, :2]).max() > 0.1  # it drove
    slip = shared[:, 14:16]
    assert np.abs(slip).max() > 0.05  # with real slip


def test_a_creep_control_step_reads_links_and_contacts_once_per_substep() -> None:
    with BulletPlant(rng=np.random.default_rng(3), initial_pose=POSE0) as plant:
        plant.reset()
        plant.step((1.0, 1.0))
        calls = {"links": 0, "contacts": 0}

        def counted(name: str, read: Callable[[], list]) -> Callable[[], list]:
            def call() -> list:
                calls[name] += 1
                return read()
            return call

        plant._p_wheel_links = counted("links", plant._p_wheel_links)
        plant._p_contacts = counted("contacts", plant._p_contacts)
        for _ in range(10):
            plant.step((1.0, 1.0))
        assert calls == {"links": 10 * plant.substeps, "contacts": 10 * plant.substeps}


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
