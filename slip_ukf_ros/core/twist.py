"""The estimated body twist (v, ω) of the 7-state estimate and its first-order covariance.

State x = (x, y, θ, ω_L, ω_R, i_L, i_R); v (m/s) and ω (rad/s) in the base frame from
:func:`slip_ukf_ros.core.model.body_velocity` (v = r/2 Σ ω_j (1 − i_j), ω = r/b (ω_R (1 − i_R) −
ω_L (1 − i_L))); covariance J P Jᵀ with J the Jacobian of (v, ω) with respect to (ω_L, ω_R, i_L,
i_R). What the estimator node publishes on ``/slip_ukf/odom`` and what the simulator's and
re-estimation's bags carry.
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.model import RobotParams, body_velocity


def twist_jacobian(params: RobotParams, x: np.ndarray) -> np.ndarray:
    """(..., 2, 4) Jacobian of (v, ω) with respect to (ω_L, ω_R, i_L, i_R) at states ``x`` (..., 7)."""
    x = np.asarray(x, dtype=float)
    xi, s = x[..., 3:5], x[..., 5:7]
    r, b = params.r, params.b
    J = np.empty(x.shape[:-1] + (2, 4))
    J[..., 0, 0], J[..., 0, 1] = 0.5 * r * (1 - s[..., 0]), 0.5 * r * (1 - s[..., 1])
    J[..., 0, 2], J[..., 0, 3] = -0.5 * r * xi[..., 0], -0.5 * r * xi[..., 1]
    J[..., 1, 0], J[..., 1, 1] = -r / b * (1 - s[..., 0]), r / b * (1 - s[..., 1])
    J[..., 1, 2], J[..., 1, 3] = r / b * xi[..., 0], -r / b * xi[..., 1]
    return J


def body_twist(params: RobotParams, x: np.ndarray, P: np.ndarray) -> tuple[tuple[float, float], np.ndarray]:
    """Estimated body twist ``(v, ω)`` of one state ``x`` (7,) and its (2, 2) covariance."""
    v, w = body_velocity(params, x[3:5], x[5:7])
    J = twist_jacobian(params, x)
    return (float(v), float(w)), J @ P[3:7, 3:7] @ J.T


def twist_covariances(params: RobotParams, x: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(N, 2, 2) covariances of the body twist of states ``x`` (N, 7) with covariances ``P`` (N, 7, 7)."""
    J = twist_jacobian(params, x)
    return J @ np.asarray(P)[:, 3:7, 3:7] @ np.swapaxes(J, -1, -2)
