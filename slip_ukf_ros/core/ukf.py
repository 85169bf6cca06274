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
  for our linear ``h`` these sums have exact closed forms (see :meth:`BatchedSlipUKF.update`).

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

from dataclasses import dataclass, field

import numpy as np

from slip_ukf_ros.core.model import RobotParams, body_velocity, wheel_acceleration, wrap_angle

N_STATE = 7
N_MEAS = 5
THETA = 2
SLIP = slice(5, 7)


def merwe_weights(n: int, alpha: float, beta: float, kappa: float) -> tuple[float, np.ndarray, np.ndarray]:
    """Scaled sigma-point weights (van der Merwe): ``λ = α²(n+κ) − n``; returns ``(λ, Wm, Wc)``."""
    lam = alpha**2 * (n + kappa) - n
    Wm = np.full(2 * n + 1, 0.5 / (n + lam))
    Wc = Wm.copy()
    Wm[0] = lam / (n + lam)
    Wc[0] = lam / (n + lam) + 1.0 - alpha**2 + beta
    return lam, Wm, Wc


def process_model(params: RobotParams, X: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
    """First-order process model f (report §2.6): pose by the slip kinematics, wheel speeds by
    ``ξ̇ = M̄⁻¹B̄τ``, slips constant (their random walk is Q). ``X`` is ``(..., 7)``, ``tau`` ``(..., 2)``."""
    theta, xi, slip = X[..., THETA], X[..., 3:5], X[..., SLIP]
    v, omega = body_velocity(params, xi, slip)
    out = X.copy()
    out[..., 0] += dt * v * np.cos(theta)
    out[..., 1] += dt * v * np.sin(theta)
    out[..., 2] += dt * omega
    out[..., 3:5] += dt * wheel_acceleration(params, theta, slip, tau)
    return out


def measurement_model(X: np.ndarray) -> np.ndarray:
    """h(x): the measured components ``(x, y, θ, ω_L, ω_R)`` of the state."""
    return X[..., :N_MEAS]


def residual(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a − b`` with the θ component wrapped to (−π, π] (state or measurement vectors)."""
    d = a - b
    d[..., THETA] = wrap_angle(d[..., THETA])
    return d


def sigma_mean(sigmas: np.ndarray, Wm: np.ndarray) -> np.ndarray:
    """Weighted mean over the sigma axis (−2), taken relative to the central point."""
    centre = sigmas[..., 0, :]
    return centre + Wm @ (sigmas - centre[..., None, :])


def weighted_outer(Wc: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``Σ_s Wc[s] a_s b_sᵀ`` per filter for ``a`` ``(N, S, i)`` and ``b`` ``(N, S, j)``."""
    return np.swapaxes(a * Wc[:, None], -1, -2) @ b


@dataclass(frozen=True)
class UKFSettings:
    """Tuning of the filter. ``slip_bounds=None`` leaves the slip states unclamped."""

    alpha: float = 0.001
    beta: float = 2.0
    kappa: float = 0.0
    Q: np.ndarray = field(default_factory=lambda: np.eye(N_STATE) * 1e-5)
    R: np.ndarray = field(default_factory=lambda: np.eye(N_MEAS) * 1e-5)
    slip_bounds: tuple[float, float] | None = (0.0, 0.95)


class BatchedSlipUKF:
    """N independent slip UKFs advanced together. ``x`` is ``(N, 7)``, ``P`` ``(N, 7, 7)``."""

    def __init__(self, params: RobotParams, settings: UKFSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        self.params = params
        self.settings = settings
        self.x = np.array(x0, dtype=float, ndmin=2)
        self.P = np.array(P0, dtype=float, ndmin=3)
        if self.x.shape[1:] != (N_STATE,) or self.P.shape[1:] != (N_STATE, N_STATE) or len(self.P) != len(self.x):
            raise ValueError(f"x0 must be (N, 7) and P0 (N, 7, 7), got {self.x.shape} and {self.P.shape}")
        self.lam, self.Wm, self.Wc = merwe_weights(N_STATE, settings.alpha, settings.beta, settings.kappa)
        self.Q = np.asarray(settings.Q, dtype=float)
        self.R = np.asarray(settings.R, dtype=float)
        n = len(self.x)
        self.repairs = np.zeros(n, dtype=int)
        self.nis = np.zeros(n)
        self.S = np.zeros((n, N_MEAS, N_MEAS))
        self.innovation = np.zeros((n, N_MEAS))
        self._clip_slip()

    @property
    def n_filters(self) -> int:
        return len(self.x)

    def _factor(self, P: np.ndarray) -> np.ndarray:
        """Lower Cholesky factor of ``(n+λ)P`` for every filter, repairing P where needed."""
        scaled = (0.5 * (N_STATE + self.lam)) * (P + np.swapaxes(P, -1, -2))
        try:
            L = np.linalg.cholesky(scaled)
            if np.isfinite(L.sum()):  # one reduction catches NaN/inf anywhere
                return L
        except np.linalg.LinAlgError:
            pass
        return self._factor_repairing(scaled / (N_STATE + self.lam))

    def _factor_repairing(self, P: np.ndarray) -> np.ndarray:
        """Slow path of :meth:`_factor`: filter by filter, repairing and counting failures."""
        out = np.empty_like(P)
        for k in range(len(P)):
            try:
                out[k] = np.linalg.cholesky((N_STATE + self.lam) * P[k])
                if not np.isfinite(out[k].sum()):
                    raise np.linalg.LinAlgError
            except np.linalg.LinAlgError:
                self.repairs[k] += 1
                out[k] = np.linalg.cholesky((N_STATE + self.lam) * repair_covariance(P[k]))
        return out

    def sigma_points(self, x: np.ndarray, P: np.ndarray) -> np.ndarray:
        """``(N, 2n+1, n)`` sigma points: ``x``, ``x + L[:, k]``, ``x − L[:, k]``."""
        L_T = np.swapaxes(self._factor(P), -1, -2)  # rows of Lᵀ are the columns of L
        x = x[:, None, :]
        return np.concatenate([x, x + L_T, x - L_T], axis=1)

    def _transform(self, sigmas: np.ndarray, noise: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        mean = sigma_mean(sigmas, self.Wm)
        d = sigmas - mean[:, None, :]
        return mean, weighted_outer(self.Wc, d, d) + noise, d

    def predict(self, tau: np.ndarray, dt: float) -> None:
        """Advance every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)`` or ``(2,)``."""
        tau = np.asarray(tau, dtype=float).reshape(-1, 1, 2)
        sigmas = self.sigma_points(self.x, self.P)
        self.sigmas_f = process_model(self.params, sigmas, tau, dt)
        self.x, self.P, _ = self._transform(self.sigmas_f, self.Q)

    def update(self, y: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
        """Correct with measurements ``y`` ``(N, 5)``; filters where ``mask`` is False are left as
        predicted. Returns the NIS ``νᵀS⁻¹ν`` of each filter (NaN where not updated).

        The measurement model is linear, ``h(x) = Hx`` with ``H = [I₅ 0]``. For sigma points drawn
        from ``(x̄, P̄)`` the unscented transform of a linear map is exact: ``ŷ = Hx̄``,
        ``S = HP̄Hᵀ + R``, ``Pxy = P̄Hᵀ`` (the ± pairs cancel, the centre point has zero deviation),
        so the update uses these closed forms. It equals FilterPy's sigma-point update (tested),
        costs no second factorisation, and avoids the cancellation of ``W0 ≈ −10⁶`` at α = 0.001.
        """
        y = np.asarray(y, dtype=float).reshape(-1, N_MEAS)
        Pxz = self.P[:, :, :N_MEAS]
        S = Pxz[:, :N_MEAS, :] + self.R
        SI = np.linalg.inv(S)
        K = Pxz @ SI
        nu = residual(y, measurement_model(self.x))
        x_new = self.x + (K @ nu[..., None])[..., 0]
        P_new = self.P - K @ np.swapaxes(Pxz, -1, -2)
        nis = np.einsum("ni,nij,nj->n", nu, SI, nu)
        if mask is None:
            self.x, self.P = x_new, P_new
        else:
            mask = np.asarray(mask, dtype=bool)
            self.x = np.where(mask[:, None], x_new, self.x)
            self.P = np.where(mask[:, None, None], P_new, self.P)
            nis = np.where(mask, nis, np.nan)
        self.S, self.innovation, self.K = S, nu, K
        self._clip_slip()
        self.nis = nis
        return nis

    def _clip_slip(self) -> None:
        bounds = self.settings.slip_bounds
        if bounds is not None:
            self.x[:, SLIP] = np.clip(self.x[:, SLIP], bounds[0], bounds[1])


class SlipUKF:
    """One slip UKF: the batched filter with N = 1 and un-batched accessors."""

    def __init__(self, params: RobotParams, settings: UKFSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        self.batch = BatchedSlipUKF(params, settings, np.asarray(x0)[None], np.asarray(P0)[None])

    @property
    def x(self) -> np.ndarray:
        return self.batch.x[0]

    @property
    def P(self) -> np.ndarray:
        return self.batch.P[0]

    @property
    def repairs(self) -> int:
        return int(self.batch.repairs[0])

    @property
    def params(self) -> RobotParams:
        return self.batch.params

    @params.setter
    def params(self, value: RobotParams) -> None:
        self.batch.params = value

    def predict(self, tau: np.ndarray, dt: float) -> None:
        self.batch.predict(np.asarray(tau)[None], dt)

    def update(self, y: np.ndarray) -> float:
        return float(self.batch.update(np.asarray(y)[None])[0])

    @property
    def S(self) -> np.ndarray:
        return self.batch.S[0]


def repair_covariance(P: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """Nearest symmetric positive definite matrix by eigenvalue clipping (non-finite → identity)."""
    if not np.all(np.isfinite(P)):
        return np.eye(len(P))
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    w = np.maximum(w, max(floor, floor * float(np.max(np.abs(w)))))
    return (V * w) @ V.T
