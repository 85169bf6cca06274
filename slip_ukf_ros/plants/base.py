"""What every plant (ODE, PyBullet) gives the closed loop: one sample per control step."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from slip_ukf_ros.core.model import RobotParams


@dataclass
class PlantSample:
    """Everything a plant reports at time ``t`` (s).

    Attributes:
        t: simulated time, s.
        measurement: noisy sensor reading ``y = (x, y, θ, ω_L, ω_R)`` (m, m, rad wrapped to
            (−π, π], rad/s, rad/s): what the estimator sees.
        pose: true pose ``(x, y, θ)`` of the base centre in ``odom``; θ continuous (not wrapped).
        wheel_speed: true wheel speeds ``(ω_L, ω_R)``, rad/s.
        twist: true body twist ``(v, ω)`` in ``base_link``, m/s and rad/s.
        slip: true slip ratio ``(i_L, i_R)``; only meaningful where ``slip_valid``.
        slip_valid: False where the ratio is undefined (rolling speed |rω| below a floor, core/slip.py).
        slip_velocity: longitudinal slip velocity ``v_contact·e_long − r·ω`` per wheel, m/s.
        model: the model parameters of the current configuration (mass and yaw inertia may
            change with the torso and arm).
        extra: plant-specific diagnostics (normal/friction forces, torso height, ...).
        body_accel: true linear acceleration of the base centre in ``base_link`` (a_x, a_y, a_z),
            m/s², gravity excluded; None where the plant does not know it.
        gravity_body: the gravity vector in ``base_link`` (g_x, g_y, g_z), m/s² (about
            (0, 0, −9.81) on flat ground; the incline shows in g_x); None where unknown.
        body_rate: true angular velocity of the base in ``base_link`` (ω_x, ω_y, ω_z), rad/s;
            None where the plant is planar (then (0, 0, twist ω)).
    """

    t: float
    measurement: np.ndarray
    pose: np.ndarray
    wheel_speed: np.ndarray
    twist: np.ndarray
    slip: np.ndarray
    slip_valid: np.ndarray
    slip_velocity: np.ndarray
    model: RobotParams
    extra: dict[str, float] = field(default_factory=dict)
    body_accel: np.ndarray | None = None
    gravity_body: np.ndarray | None = None
    body_rate: np.ndarray | None = None


class Plant(Protocol):
    """A plant stepped at the control period ``dt`` with wheel axle torques (N·m)."""

    dt: float

    def reset(self) -> PlantSample:
        """Put the robot at its initial state; return the sample at t = 0."""

    def step(self, axle_torque: np.ndarray) -> PlantSample:
        """Apply ``axle_torque = (τ_L, τ_R)`` in N·m (held over one ``dt``); return the next sample."""

    def close(self) -> None:
        """Release resources (physics client, files)."""


class ClosablePlant:
    """What a physics plant with a resource to release shares: ``with`` closes it, and a step after
    :meth:`close` (which sets ``_closed``) raises."""

    _closed: bool = False

    def close(self) -> None:
        self._closed = True

    def __enter__(self):
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError(f"{type(self).__name__} is closed")


def body_arguments(plant: Any, urdf: str) -> dict[str, Any]:
    """The constructor arguments every physics plant takes from its typed ``plant`` settings beyond
    the same-named ones: the torso and arm profiles (s, m / rad) and the URDF (empty: packaged)."""
    return {
        "torso_times": plant.torso_height_times,
        "torso_values": plant.torso_height_values,
        "arm_times": plant.arm_swing_times,
        "arm_values": plant.arm_swing_values,
        "urdf_path": urdf or None,
    }


def left_right(**pairs: Sequence[float]) -> dict[str, float]:
    """``PlantSample.extra`` entries of per-wheel quantities: ``name=(left, right)`` gives
    ``name_left`` and ``name_right``, in the order given."""
    return {f"{name}_{side}": value[k] for name, value in pairs.items() for k, side in enumerate(("left", "right"))}


def clamped_axle_torques(axle_torque: np.ndarray, limit: float) -> tuple[float, float]:
    """(τ_L, τ_R) of ``axle_torque`` (N·m) clamped to ±``limit``, as a plant's ``step`` holds them;
    ``ValueError`` unless it is two finite numbers."""
    try:
        if type(axle_torque) is np.ndarray and axle_torque.shape == (2,) and axle_torque.dtype == np.float64:
            tau_l, tau_r = axle_torque.tolist()  # what the loops pass: the same floats, faster
        else:
            tau_l, tau_r = (float(v) for v in np.asarray(axle_torque, dtype=float).ravel())
    except (TypeError, ValueError):
        raise ValueError(f"axle_torque must be 2 finite numbers (N·m), got {axle_torque!r}") from None
    if not (math.isfinite(tau_l) and math.isfinite(tau_r)):
        raise ValueError(f"axle_torque must be 2 finite numbers (N·m), got {axle_torque!r}")
    return (min(limit, max(-limit, tau_l)), min(limit, max(-limit, tau_r)))
