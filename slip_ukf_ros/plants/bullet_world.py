"""Building the PyBullet world of :class:`slip_ukf_ros.plants.bullet.BulletPlant`: the sub-step
arithmetic, the links' dynamics (motors off, wheel friction, compliant casters) and placing the
settled robot at its initial pose. Units SI; world = the ground frame (z up).
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import pybullet
from pybullet_utils import bullet_client

from slip_ukf_ros.plants.rotations import matmul, matrix_quat

CASTER_STIFFNESS = 1.0e6  # N/m per caster contact
CASTER_DAMPING = 2.0e4  # N·s/m per caster contact (pitch mode ≈ 10 Hz, damping ratio ≈ 0.6)
MAX_WHEEL_SPEED = 500.0  # rad/s: Bullet's joint-velocity clamp (its default 100 rad/s would cap spin)


def connect(gui: bool) -> Any:
    """A new PyBullet client (GUI or DIRECT) without the ``argv[0]=`` line PyBullet's C code prints
    on stdout at every connect: a plant's stdout is the user's (``slip-ukf-sim``, ``make demo``)."""
    if gui:
        return bullet_client.BulletClient(pybullet.GUI)
    sys.stdout.flush()
    saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        return bullet_client.BulletClient(pybullet.DIRECT)
    finally:
        ctypes.CDLL(None).fflush(None)  # C stdio's buffer goes to /dev/null, not to the restored fd
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def substeps_exact(dt: float, n: int) -> bool:
    """True if Bullet's fixed-step accumulator runs exactly ``n`` sub-steps per ``dt`` forever.

    ``stepSimulation(dt, n, dt/n)`` adds dt to a time accumulator and runs
    ``int(acc / (dt/n))`` sub-steps, subtracting their duration. In IEEE doubles (PyBullet's
    btScalar) that is exactly n every call when ``int(dt / h) == n`` and ``dt − n·h ≥ 0`` with
    ``h = dt/n``: the accumulator then never falls below zero. Otherwise stepping is explicit.
    """
    h = dt / n
    return int(dt / h) == n and dt - n * h >= 0.0


def set_link_dynamics(
    c: Any,
    rb: int,
    movable: list[int],
    wheels: Sequence[int],
    *,
    friction: float,
    rolling_friction: float,
    anisotropic_friction: Sequence[float],
) -> None:
    """Motors off, no damping; wheel friction (Bullet's part of the contact model); soft casters.

    ``c`` is the plant's PyBullet client, ``rb`` its robot body; ``friction`` and ``rolling_friction``
    (Bullet's rolling-resistance coefficient) apply to the ``wheels`` links only."""
    # Free dynamics: no default velocity motors, no artificial damping.
    c.setJointMotorControlArray(rb, movable, pybullet.VELOCITY_CONTROL, forces=[0.0] * len(movable))
    for link in [-1, *range(c.getNumJoints(rb))]:
        c.changeDynamics(rb, link, linearDamping=0.0, angularDamping=0.0, jointDamping=0.0, restitution=0.0)
        if link in wheels:
            c.changeDynamics(
                rb,
                link,
                lateralFriction=friction,
                spinningFriction=0.0,  # Bullet's has no effect on these contacts: contact.py's
                rollingFriction=rolling_friction,
                anisotropicFriction=list(anisotropic_friction),
            )
        else:  # casters (and any other collision shape): frictionless, compliant
            c.changeDynamics(
                rb,
                link,
                lateralFriction=0.0,
                spinningFriction=0.0,
                rollingFriction=0.0,
                contactStiffness=CASTER_STIFFNESS,
                contactDamping=CASTER_DAMPING,
            )

    # Bullet clamps joint speeds of a multibody (default 100 rad/s). Set on its own call:
    # PyBullet 3.2.7 applies the other arguments of a changeDynamics call that carries
    # maxJointVelocity to the base instead of the named link (found while writing this).
    c.changeDynamics(rb, -1, maxJointVelocity=MAX_WHEEL_SPEED)


def place_at_initial_pose(
    c: Any,
    robot: int,
    wheels: Sequence[int],
    link_pose: tuple[Sequence[float], Sequence[float]],
    *,
    initial_pose: Sequence[float],
    inertial_pos: Sequence[float],
    inertial_rot: Sequence[float],
) -> None:
    """Move the settled robot (keeping its height, pitch and roll) to the initial x, y, θ (m, rad, world).

    ``link_pose`` is ``base_link``'s settled position and row-major rotation; ``inertial_pos`` and
    ``inertial_rot`` the base COM frame in ``base_link`` (PyBullet places bodies by their COM)."""
    pos, R = link_pose
    x0, y0, th0 = (float(v) for v in initial_pose)
    turn = th0 - math.atan2(R[3], R[0])  # about the world vertical: keeps roll and pitch
    ct, st = math.cos(turn), math.sin(turn)
    R = matmul((ct, -st, 0.0, st, ct, 0.0, 0.0, 0.0, 1.0), R)
    px, py, pz = inertial_pos
    com = [
        x0 + R[0] * px + R[1] * py + R[2] * pz,
        y0 + R[3] * px + R[4] * py + R[5] * pz,
        pos[2] + R[6] * px + R[7] * py + R[8] * pz,
    ]
    c.resetBasePositionAndOrientation(robot, com, matrix_quat(matmul(R, inertial_rot)))
    c.resetBaseVelocity(robot, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    for w in wheels:
        c.resetJointState(robot, w, c.getJointState(robot, w)[0], 0.0)
