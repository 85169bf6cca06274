"""Planar angles: yaw from and to a quaternion, and angle wrapping.

The package's one convention: a wrapped angle lies in (−π, π] (π itself stays π, −π becomes π).
Yaw from a unit quaternion (x, y, z, w) is ``atan2(2(wz + xy), 1 − 2(y² + z²))`` (rad, about the
world z axis), always through :func:`math.atan2`: every path (nodes, simulator, bag readers,
re-estimation) turns the same four doubles into the same bits. numpy's SIMD ``arctan2`` may
differ from it by 1 ulp (on CPUs with AVX-512, 3.8 % of yaws), which a filter at α = 0.001 turns
into 1e-9 differences; that is why no vectorised yaw exists here.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def yaw_to_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` (rad) about z."""
    return 0.0, 0.0, math.sin(0.5 * yaw), math.cos(0.5 * yaw)


def yaw_of(x: float, y: float, z: float, w: float) -> float:
    """Yaw (rad, in (−π, π]) of the unit quaternion (x, y, z, w): the package's one
    yaw-from-quaternion (``math.atan2``, see the module docstring)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def yaw_of_rotation(m: Any) -> float:
    """Yaw (rad, in (−π, π]) of a row-major 3×3 rotation matrix ``m`` (9 numbers): ``atan2(m10, m00)``."""
    return math.atan2(m[3], m[0])


def quaternion_yaws(q: Any) -> np.ndarray:
    """Yaws (rad) of (N, 4) quaternions (x, y, z, w), each by :func:`yaw_of` (bit for bit)."""
    rows = np.asarray(q, dtype=np.float64).reshape(-1, 4).tolist()
    return np.fromiter((yaw_of(*r) for r in rows), dtype=np.float64, count=len(rows))


def wire_yaw(yaw: float) -> float:
    """``yaw`` (rad) as it arrives after the quaternion round trip of a pose message (in (−π, π]).

    ``slip-ukf-sim`` feeds its estimator the measured θ through this, so that it sees the same bits
    as an estimator node that decodes ``/odom`` (and as re-estimation from the recorded bag).
    """
    return yaw_of(*yaw_to_quaternion(yaw))


def wrap_angle(angle: np.ndarray) -> np.ndarray:
    """Angles (rad) wrapped to (−π, π], elementwise (numpy)."""
    return np.pi - np.remainder(np.pi - angle, 2.0 * np.pi)


def wrap(angle: float) -> float:
    """One angle (rad) wrapped to (−π, π] with :mod:`math` (no numpy call: it runs every control
    step); equal to :func:`wrap_angle` of the same float."""
    a = math.fmod(angle + math.pi, 2.0 * math.pi)
    if a < 0.0:
        a += 2.0 * math.pi
    a -= math.pi
    return math.pi if a == -math.pi else a
