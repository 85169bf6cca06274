"""Slip kinematics and dynamics of a differential-drive robot (SPEC §2).

Conventions (SPEC §2, REP-103):
- pose ``q = (x, y, θ)`` of the base centre in the world/odom frame, m and rad;
- wheel speeds ``ξ = (ω_L, ω_R)`` in rad/s, positive driving the robot forward;
- slip ratios ``i = (i_L, i_R)``, dimensionless, ``i = (rω − v)/(rω)`` with ``v`` the speed of the
  wheel *centre* over the ground (a rolling wheel's contact point is at rest; the one
  definition is :mod:`slip_ukf_ros.core.slip`);
- ``τ = (τ_L, τ_R)`` is the *generalised wheel force* of the report's model, in N: the input
  matrix ``B(q)`` maps it to a world force ``(τ_L + τ_R)(cos θ, sin θ)`` and a yaw torque
  ``(τ_R − τ_L)·b/2``. The torque a wheel motor applies at its axle is ``r·τ`` in N·m
  (:func:`axle_torque`); messages and the PyBullet plant use axle torques.

Every function broadcasts over leading axes: ``theta`` has shape ``(...)``, ``slip``, ``xi`` and
``tau`` have shape ``(..., 2)``. This is what lets the UKF evaluate all sigma points of all
filters in one call.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

# Sign of each wheel's contribution to the yaw rate: left −1, right +1.
_SIDE = np.array([-1.0, 1.0])


@dataclass(frozen=True)
class RobotParams:
    """Geometry and inertia of the robot.

    Attributes:
        r: wheel radius, m.
        b: distance between the two wheel contact points (full track width), m.
        m: total mass, kg.
        I: yaw inertia about the vertical axis through the base centre, kg·m².
    """

    r: float
    b: float
    m: float
    I: float  # noqa: E741 - the report's symbol

    def __post_init__(self) -> None:
        for name in ("r", "b", "m", "I"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"RobotParams.{name} must be a positive finite number, got {value!r}")


def body_velocity(params: RobotParams, xi: np.ndarray, slip: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Forward speed v (m/s) and yaw rate ω (rad/s) of the base from wheel speeds and slip.

    ``v = (r/2)[(1−i_L)ω_L + (1−i_R)ω_R]``, ``ω = (r/b)[(1−i_R)ω_R − (1−i_L)ω_L]`` (SPEC §2, the
    report's typo in ``T`` fixed), evaluated as one product ``[(1−i)ξ] Tᵀ`` with
    ``T = [[r/2, r/2], [−r/b, r/b]]``.
    """
    vw = ((1.0 - slip) * xi) @ velocity_map(params)
    return vw[..., 0], vw[..., 1]


@functools.lru_cache(maxsize=64)
def velocity_map(params: RobotParams) -> np.ndarray:
    """``Tᵀ`` of :func:`body_velocity` (2×2)."""
    return np.array([[0.5 * params.r, -params.r / params.b], [0.5 * params.r, params.r / params.b]])


def S_matrix(params: RobotParams, theta: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Slip kinematics ``S(q)`` with ``q̇ = S(q) ξ``; shape ``(..., 3, 2)``, units m (rows x, y), 1 (θ)."""
    theta = np.asarray(theta, dtype=float)
    keep = 1.0 - np.asarray(slip, dtype=float)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    half_r = 0.5 * params.r * keep
    return np.stack([half_r * c, half_r * s, params.r / params.b * _SIDE * keep], axis=-2)


def M_matrix(params: RobotParams) -> np.ndarray:
    """Inertia matrix ``M = diag(m, m, I)`` of the base, shape ``(3, 3)``."""
    return np.diag([params.m, params.m, params.I])


def B_matrix(params: RobotParams, theta: np.ndarray) -> np.ndarray:
    """Input matrix ``B(q) = [[cos θ, cos θ], [sin θ, sin θ], [−b/2, b/2]]``, shape ``(..., 3, 2)``."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta)[..., None], np.sin(theta)[..., None]
    ones = np.ones(theta.shape + (2,))
    return np.stack([c * ones, s * ones, 0.5 * params.b * _SIDE * ones], axis=-2)


def M_bar(params: RobotParams, theta: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Reduced inertia ``M̄ = SᵀMS``, shape ``(..., 2, 2)``, kg·m²."""
    S = S_matrix(params, theta, slip)
    return np.einsum("...ji,jk,...kl->...il", S, M_matrix(params), S)


def B_bar(params: RobotParams, theta: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Reduced input matrix ``B̄ = SᵀB``, shape ``(..., 2, 2)``, m. Equals ``r·diag(1−i)``."""
    return np.einsum("...ji,...jk->...ik", S_matrix(params, theta, slip), B_matrix(params, theta))


def _wheel_inertia_terms(params: RobotParams) -> tuple[float, float]:
    """Entries of ``M̄`` at zero slip, ``M̄₀ = [[A, C], [C, A]]``: ``A, C = m r²/4 ± I r²/b²``.

    From ``M̄ = SᵀMS`` with ``S = S₀ D``, ``D = diag(1 − i)``: ``M̄ = D M̄₀ D`` (θ drops out, since
    cos² + sin² = 1), and ``B̄ = SᵀB = r D``. Hence ``M̄⁻¹B̄τ = r D⁻¹ M̄₀⁻¹ τ`` and
    ``B̄⁻¹M̄u = M̄₀ D u / r``: the closed forms below, checked against the matrix products in
    ``test/test_model.py``. They are what the filter and the plants evaluate (no 2×2 solves).
    """
    base = 0.25 * params.m * params.r**2
    turn = params.I * params.r**2 / params.b**2
    return base + turn, base - turn


@functools.lru_cache(maxsize=64)
def inertia_matrices(params: RobotParams) -> tuple[np.ndarray, np.ndarray]:
    """``M̄₀`` and ``M̄₀⁻¹`` (both symmetric 2×2) from :func:`_wheel_inertia_terms`."""
    A, C = _wheel_inertia_terms(params)
    M0 = np.array([[A, C], [C, A]])
    return M0, np.array([[A, -C], [-C, A]]) / (A * A - C * C)


def wheel_acceleration(params: RobotParams, theta: np.ndarray, slip: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Forward dynamics ``ξ̇ = M̄⁻¹ B̄ τ = r D⁻¹ M̄₀⁻¹ τ`` in rad/s², shape ``(..., 2)`` (θ-independent)."""
    return (tau @ inertia_matrices(params)[1]) * (params.r / (1.0 - slip))


def torque_for_acceleration(params: RobotParams, theta: np.ndarray, slip: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Inverse dynamics ``τ = B̄⁻¹ M̄ u = M̄₀ D u / r`` (N) that makes the wheels accelerate at ``u`` (rad/s²)."""
    return (((1.0 - slip) * u) @ inertia_matrices(params)[0]) / params.r


def pose_rate(params: RobotParams, theta: np.ndarray, xi: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Pose derivative ``q̇ = S(q)ξ`` as ``(ẋ, ẏ, θ̇)``, shape ``(..., 3)``."""
    v, omega = body_velocity(params, xi, slip)
    out = np.empty(np.shape(v) + (3,))
    out[..., 0] = v * np.cos(theta)
    out[..., 1] = v * np.sin(theta)
    out[..., 2] = omega
    return out


def state_derivative(params: RobotParams, state: np.ndarray, tau: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """Time derivative of the plant state ``(x, y, θ, ω_L, ω_R)`` under slip ``slip`` and force ``tau``."""
    out = np.empty(state.shape)
    theta, xi = state[..., 2], state[..., 3:5]
    out[..., :3] = pose_rate(params, theta, xi, slip)
    out[..., 3:5] = wheel_acceleration(params, theta, slip, tau)
    return out


def axle_torque(params: RobotParams, tau: np.ndarray) -> np.ndarray:
    """Motor torque at each wheel axle (N·m) for the model's generalised force ``tau`` (N)."""
    return params.r * np.asarray(tau, dtype=float)


def model_force(params: RobotParams, axle: np.ndarray) -> np.ndarray:
    """Inverse of :func:`axle_torque`: the model's generalised force (N) for axle torques (N·m)."""
    return np.asarray(axle, dtype=float) / params.r
