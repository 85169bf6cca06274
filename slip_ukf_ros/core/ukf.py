"""Unscented Kalman filter for pose, wheel speeds and wheel slip (SPEC §4, report §2.6).

State ``x = (x, y, θ, ω_L, ω_R, i_L, i_R)`` (n = 7), input ``τ`` (model force, N), measurement
``y = (x, y, θ, ω_L, ω_R)`` with additive noise of covariance R.

One implementation, :class:`BatchedSlipUKF`, runs N independent filters at once: every array has a
leading filter axis and the sigma-point axis is vectorised too, so one predict/update is a fixed
number of numpy calls whatever N is. :class:`SlipUKF` is the same code with N = 1.

The steps follow FilterPy's ``UnscentedKalmanFilter`` with ``MerweScaledSigmaPoints`` (names
``sigmas_f``, ``Wm``, ``Wc``, ``K`` as there), so the two can be compared step by step:
- sigma points ``X = x ± columns of chol((n+λ)P)``;
- predict: ``sigmas_f = f(X)``, ``x̄ = mean(sigmas_f)``, ``P̄ = Σ Wc d dᵀ + Q``;
- update: sigma points redrawn from the predicted ``(x̄, P̄)`` (the report's ``X_{k−1}`` typo fixed),
  ``ŷ``, ``S = Σ Wc dy dyᵀ + R``, ``Pxy``, ``K = Pxy S⁻¹``, ``x = x̄ + K(y − ŷ)``, ``P = P̄ − K S Kᵀ``;
  for our linear ``h`` these sums have exact closed forms (see :meth:`slip_ukf_ros.core.kalman.BatchedFilter.update`).

Angles: the estimated θ is kept continuous (never wrapped), so the estimate does not jump when
the robot turns past ±π and sigma points, means and covariances of θ never straddle a cut. Only
the innovation ``y − ŷ`` compares a wrapped measurement with a continuous prediction: its θ
component is wrapped to (−π, π]. Means are taken relative to the central sigma point
(``x̄ = X₀ + Σ Wm (X_i − X₀)``), which stays accurate with α = 0.001 where ``W0 ≈ −10⁶``.

Positive definiteness: before every Cholesky factorisation P is symmetrised; where the
factorisation still fails (or P is not finite) P is repaired by clipping its eigenvalues and the
repair is counted per filter (``repairs``).
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.compiled import CompiledFilter, PredictPlan
from slip_ukf_ros.core.jit import layout
from slip_ukf_ros.core.kalman import (
    N_STATE,
    FilterSettings,
    SingleFilter,
    UKFSettings,
    measurement_model,
    process_model,
    repair_covariance,
    sigma_settings,
)
from slip_ukf_ros.core.model import RobotParams

__all__ = [
    "BatchedSlipUKF",
    "SlipUKF",
    "UKFSettings",
    "measurement_model",
    "merwe_weights",
    "process_model",
    "settings_weights",
]


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Scaled sigma-point weights (van der Merwe): ``λ = α²(n+κ) − n``; returns ``(λ, Wm, Wc)``."""
    lam = alpha**2 * (n + kappa) - n
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = lam / (n + lam) + 1.0 - alpha**2 + beta
    return lam, Wm, Wc


def settings_weights(n: int, settings: FilterSettings) -> tuple[float, np.ndarray, np.ndarray]:
    """:func:`merwe_weights` of ``n`` states with the sigma-point parameters of ``settings``
    (:class:`~slip_ukf_ros.core.kalman.UKFSettings`; plain FilterSettings: their defaults)."""
    sigma = sigma_settings(settings)
    return merwe_weights(n, sigma.alpha, sigma.beta, sigma.kappa)


def sigma_mean(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
    """Weighted mean over the sigma axis (−2), taken relative to the central point."""
    centre = sigmas[..., 0, :]
    return centre + Wm @ (sigmas - centre[..., None, :])


def weighted_outer(Wc: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``Σ_s Wc[s] a_s b_sᵀ`` per filter for ``a`` ``(N, S, i)`` and ``b`` ``(N, S, j)``."""
    return np.swapaxes(a * Wc[:, None], -1, -2) @ b


class SigmaPointFilter:
    """The unscented transform of N filters of ``n_state`` states: Cholesky factor (with repair),
    sigma points and the predict of the process model. Shared by :class:`BatchedSlipUKF` (7 states)
    and the fusion UKF (:mod:`slip_ukf_ros.core.fusion`, the slip states extended). Needs ``x``,
    ``P``, ``Q``, ``params``, ``repairs``, ``lam``, ``Wm``, ``Wc`` on the instance."""

    n_state: int = N_STATE

    def _factor(self, P: np.ndarray) -> np.ndarray:
        """Lower Cholesky factor of ``(n+λ)P`` for every filter, repairing P where needed."""
        scaled = (0.5 * (self.n_state + self.lam)) * (P + np.swapaxes(P, -1, -2))
        try:
            L = np.linalg.cholesky(scaled)
            if np.isfinite(L.sum()):  # one reduction catches NaN/inf anywhere
                return L
        except np.linalg.LinAlgError:
            pass
        return self._factor_repairing(scaled / (self.n_state + self.lam))

    def _factor_repairing(self, P: np.ndarray) -> np.ndarray:
        """Slow path of :meth:`_factor`: filter by filter, repairing and counting failures."""
        out = np.empty_like(P)
        for k in range(len(P)):
            try:
                out[k] = np.linalg.cholesky((self.n_state + self.lam) * P[k])
                if not np.isfinite(out[k].sum()):
                    raise np.linalg.LinAlgError
            except np.linalg.LinAlgError:
                self.repairs[k] += 1
                out[k] = np.linalg.cholesky((self.n_state + self.lam) * repair_covariance(P[k]))
        return out

    def sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """``(N, 2n+1, n)`` sigma points: ``x``, ``x + L[:, k]``, ``x − L[:, k]``."""
        L_T = np.swapaxes(self._factor(P), -1, -2)  # rows of Lᵀ are the columns of L
        x = x[:, None, :]
        return np.concatenate([x, x + L_T, x - L_T], axis=1)

    def _process(self, X: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        """The process model f applied to sigma points ``X`` (:func:`process_model`)."""
        return process_model(self.params, X, tau, dt)

    def predict_numpy(self, tau: np.ndarray, dt: float) -> None:
        """The reference predict: every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)``.
        ``process_model`` moves the first seven states and keeps any further ones (random walks)."""
        tau = np.asarray(tau, dtype=float).reshape(-1, 1, 2)
        sigmas = self.sigma_points(self.x, self.P)
        self.sigmas_f = self._process(sigmas, tau, dt)
        self.x = sigma_mean(self.sigmas_f, self.Wm)
        d = self.sigmas_f - self.x[:, None, :]
        self.P = weighted_outer(self.Wc, d, d) + self.Q


class BatchedSlipUKF(SigmaPointFilter, CompiledFilter):
    """N independent slip UKFs advanced together. ``x`` is ``(N, 7)``, ``P`` ``(N, 7, 7)``."""

    def __init__(self, params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        super().__init__(params, settings, x0, P0)
        self.lam, self.Wm, self.Wc = settings_weights(N_STATE, settings)

    def predict_plan(self) -> PredictPlan:
        plan = self.__dict__.get("_plan")
        if plan is None or plan.params is not self.params or plan.Q_source is not self.Q:
            consts = layout.ukf_constants(self.model_constants(), self.lam, self.Wm, self.Wc)
            plan = self._plan = PredictPlan(
                self._kernel("ukf_predict"),
                self._kernel("ukf_step"),
                consts,
                self._stack(self.Q, N_STATE),
                self.params,
                self.Q,
            )
        return plan


class SlipUKF(SingleFilter):
    """One slip UKF: the batched filter with N = 1 and un-batched accessors."""

    batched = BatchedSlipUKF
