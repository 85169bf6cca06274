"""Extended Kalman filter of the same slip model (a baseline for the UKF; same interface).

Prediction linearises the process model of :func:`slip_ukf_ros.core.kalman.process_model` with
its analytic Jacobian ``F = ∂f/∂x``: ``x̄ = f(x)``, ``P̄ = F P Fᵀ + Q``. The update is the shared
Kalman update of the linear measurement model (identical to the UKF's).
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.compiled import CompiledFilter, PredictPlan
from slip_ukf_ros.core.kalman import N_STATE, FilterSettings, SingleFilter, process_model
from slip_ukf_ros.core.model import RobotParams, body_velocity, wheel_acceleration


def process_jacobian(params: RobotParams, x: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """``∂f/∂x`` of the first-order process model at ``x`` ``(N, 7)``; shape ``(N, 7, 7)``.

    With ``v = (r/2)Σ(1−i_j)ω_j``, ``ω = (r/b)[(1−i_R)ω_R − (1−i_L)ω_L]`` and
    ``ξ̇_j = r (M̄₀⁻¹τ)_j / (1 − i_j)`` (so ``∂ξ̇_j/∂i_j = ξ̇_j/(1 − i_j)``).
    """
    theta, xi, slip = x[:, 2], x[:, 3:5], x[:, 5:7]
    r, b = params.r, params.b
    v, _ = body_velocity(params, xi, slip)
    c, s = np.cos(theta), np.sin(theta)
    keep = 1.0 - slip
    dv = np.concatenate([0.5 * r * keep, -0.5 * r * xi], axis=1)  # ∂v/∂(ω_L, ω_R, i_L, i_R)
    dw = np.stack([-r / b * keep[:, 0], r / b * keep[:, 1], r / b * xi[:, 0], -r / b * xi[:, 1]], axis=1)
    acc = wheel_acceleration(params, theta, slip, tau)
    F = np.broadcast_to(np.eye(N_STATE), (len(x), N_STATE, N_STATE)).copy()
    F[:, 0, 2] = -dt * v * s
    F[:, 1, 2] = dt * v * c
    F[:, 0, 3:7] = dt * c[:, None] * dv
    F[:, 1, 3:7] = dt * s[:, None] * dv
    F[:, 2, 3:7] = dt * dw
    F[:, 3, 5] = dt * acc[:, 0] / keep[:, 0]
    F[:, 4, 6] = dt * acc[:, 1] / keep[:, 1]
    return F


class BatchedSlipEKF(CompiledFilter):
    """N independent slip EKFs advanced together."""

    def predict_numpy(self, tau: np.ndarray, dt: float) -> None:
        """The reference predict: every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)``."""
        tau = np.broadcast_to(np.asarray(tau, dtype=float).reshape(-1, 2), (self.n_filters, 2))
        F = process_jacobian(self.params, self.x, tau, dt)
        self.x = process_model(self.params, self.x, tau, dt)
        P = F @ self.P @ np.swapaxes(F, -1, -2) + self.Q
        self.P = 0.5 * (P + np.swapaxes(P, -1, -2))

    def predict_plan(self) -> PredictPlan:
        plan = self.__dict__.get("_plan")
        if plan is None or plan.params is not self.params or plan.Q_source is not self.Q:
            plan = self._plan = PredictPlan(
                self._kernel("ekf_predict"),
                self._kernel("ekf_step"),
                self.model_constants(),
                self._stack(self.Q, N_STATE),
                self.params,
                self.Q,
            )
        return plan


class SlipEKF(SingleFilter):
    """One slip EKF (N = 1)."""

    batched = BatchedSlipEKF


__all__ = ["BatchedSlipEKF", "FilterSettings", "SlipEKF", "process_jacobian"]
