"""Terrain and load of the PyBullet plant: incline, friction patches, a towed cart, a payload.

Frames: the world frame is the ground frame (x, y on the ground, z along its normal). An incline
``ground_incline`` α (rad) about the world y axis with +x uphill is simulated by tilting gravity,
``g = 9.81·(−sin α, 0, −cos α)`` m/s²: for a rigid robot on an unbounded plane that is the same
physics as a tilted plane, and the planar pose (x, y, θ) the model of SPEC §2 uses stays exact.
Friction patches are axis-aligned rectangles on the ground with their own μ and longitudinal slip
compliance (the last listed patch containing a wheel's contact point wins; μ2 keeps the plant's
μ2/μ ratio). The tow force (N) is a towed cart: a force on the base opposite to its ground velocity,
regularised below ``TOW_SPEED_FLOOR`` m/s so that it vanishes at rest. The payload (kg) is added to
the base link at its centre of mass and is unknown to the estimator's and controller's model.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from slip_ukf_ros.base.config_terrain import friction_patch_problem

GRAVITY = 9.81  # m/s²
TOW_SPEED_FLOOR = 0.05  # m/s: below it the tow force scales with the speed


@dataclass(frozen=True)
class Patch:
    """A rectangle x_min ≤ x ≤ x_max, y_min ≤ y ≤ y_max (m) with friction μ and compliance (F/N⁻¹)."""

    x_min: float
    y_min: float
    x_max: float
    y_max: float
    mu: float
    compliance: float

    def contains(self, x: float, y: float) -> bool:
        return self.x_min <= x <= self.x_max and self.y_min <= y <= self.y_max


def parse_patches(flat: Sequence[float]) -> tuple[Patch, ...]:
    """``friction_patches`` (6 numbers a patch) as patches; ValueError naming what is wrong."""
    if problem := friction_patch_problem(flat):
        raise ValueError(problem)
    values = [float(v) for v in flat]
    return tuple(Patch(*values[k : k + 6]) for k in range(0, len(values), 6))


def patch_at(patches: Sequence[Patch], x: float, y: float) -> Patch | None:
    """The patch under the ground point (x, y) (the last listed one that contains it), or None."""
    for p in reversed(patches):
        if p.contains(x, y):
            return p
    return None


def gravity_vector(incline: float) -> tuple[float, float, float]:
    """Gravity (m/s², world = ground frame) for a ground tilted by ``incline`` rad, +x uphill."""
    return (-GRAVITY * math.sin(incline), 0.0, -GRAVITY * math.cos(incline))


def tow_force(magnitude: float, vx: float, vy: float) -> tuple[float, float, float]:
    """The towed cart's pull (N, world) on a base moving at (vx, vy) m/s: opposite to the motion."""
    speed = math.hypot(vx, vy)
    if magnitude == 0.0 or speed == 0.0:
        return (0.0, 0.0, 0.0)
    s = -magnitude / max(speed, TOW_SPEED_FLOOR)
    return (s * vx, s * vy, 0.0)
