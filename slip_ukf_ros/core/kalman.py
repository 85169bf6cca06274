"""What the slip UKF and EKF share (SPEC §4): state layout, process and measurement models, the
Kalman update of the linear measurement model, slip bounds (the posterior truncated to them,
:mod:`slip_ukf_ros.core.constraints`) and covariance repair.

State ``x = (x, y, θ, ω_L, ω_R, i_L, i_R)`` (n = 7), input ``τ`` (model force, N), measurement
``y = (x, y, θ, ω_L, ω_R)`` with additive noise of covariance R. Every filter here is *batched*: N
independent filters in arrays with a leading filter axis (``x`` ``(N, 7)``, ``P`` ``(N, 7, 7)``);
:class:`SingleFilter` wraps N = 1 with un-batched accessors. The settings are
:class:`FilterSettings` (what every filter shares) and :class:`UKFSettings` (with the sigma-point
parameters); the compiled path of the UKF and EKF is :mod:`slip_ukf_ros.core.compiled`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.constraints import project_slip
from slip_ukf_ros.core.model import RobotParams, body_velocity, wheel_acceleration

N_STATE = 7
N_MEAS = 5
THETA = 2
SLIP = slice(5, 7)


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


@dataclass(frozen=True, kw_only=True)
class FilterSettings:
    """Tuning every slip filter shares (UKF, EKF, fusion; the UKF's own: :class:`UKFSettings`).
    ``slip_bounds=None`` leaves the slip states unclamped; ``nis_gate`` is a NIS threshold (e.g. a
    χ²(5) quantile) above which a measurement is rejected as an outlier. Outliers come alone: after
    ``nis_gate_max_rejects`` consecutive measurements over the gate (the plant changed, e.g. a slip
    step, rather than one bad reading) the gate is suspended until a measurement is within it
    again, so the filter cannot lock itself out (0: never suspended). Keyword arguments only."""

    Q: np.ndarray = field(default_factory=lambda: np.eye(N_STATE) * 1e-5)
    R: np.ndarray = field(default_factory=lambda: np.eye(N_MEAS) * 1e-5)
    slip_bounds: tuple[float, float] | None = (0.0, 0.95)
    #: outlier gate: an update whose NIS exceeds this threshold is skipped (inf: no gate)
    nis_gate: float = np.inf
    nis_gate_max_rejects: int = 10
    #: ``estimator.adaptive: innovation``: a core.adaptive.AdaptiveSettings (None: Q and R fixed)
    adaptive: object = None


@dataclass(frozen=True)
class UKFSettings(FilterSettings):
    """:class:`FilterSettings` and the UKF's sigma-point parameters α, β, κ (van der Merwe's
    scaled points: ``λ = α²(n+κ) − n``); α, β, κ may be given by position, the shared ones by
    keyword. A UKF given plain :class:`FilterSettings` uses the defaults below."""

    alpha: float = 0.001
    beta: float = 2.0
    kappa: float = 0.0


def sigma_settings(settings: FilterSettings) -> UKFSettings:
    """``settings`` where they are :class:`UKFSettings`, else the default sigma-point parameters."""
    return settings if isinstance(settings, UKFSettings) else _DEFAULT_SIGMA


_DEFAULT_SIGMA = UKFSettings()


def inverse_or_nan(S: np.ndarray) -> np.ndarray:
    """``S⁻¹`` of each matrix of the stack ``S`` (N, m, m); NaN for one that is singular (a diverged
    filter: its update then gives a non-finite state, which the callers detect and report) instead
    of numpy's LinAlgError for the whole batch."""
    try:
        return np.linalg.inv(S)
    except np.linalg.LinAlgError:
        out = np.full_like(S, np.nan)
        for n, S_n in enumerate(S):
            try:
                out[n] = np.linalg.inv(S_n)
            except np.linalg.LinAlgError:
                pass
        return out


def apply_gate(filt, nis: np.ndarray, mask: np.ndarray | None, gate: float) -> np.ndarray:
    """The NIS gate of :class:`FilterSettings` on filter ``filt`` (any filter with ``gated``,
    ``gate_rejects``, ``gate_open``, ``gate_openings`` and ``settings``): updates that memory and
    returns the mask of the filters to update (``mask`` None: all of them are measured)."""
    within = nis <= gate  # (a NaN NIS fails the gate too)
    passed = within | filt.gate_open
    used = np.ones(len(nis), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    filt.gated = ~passed & used
    rejects = np.where(used, np.where(within, 0, filt.gate_rejects + 1), filt.gate_rejects)
    limit = filt.settings.nis_gate_max_rejects
    opening = used & ~filt.gate_open & (rejects >= limit) if limit > 0 else np.zeros_like(used)
    filt.gate_openings += opening
    filt.gate_open = np.where(used, ~within & (filt.gate_open | opening), filt.gate_open)
    filt.gate_rejects = rejects
    return passed & used


def commit_update(
    filt, x_new: np.ndarray, P_new: np.ndarray, nis: np.ndarray, mask: np.ndarray | None, gate: float | None
) -> np.ndarray:
    """Take an update's ``x_new``/``P_new`` into ``filt`` where the NIS gate (``gate``; None: the
    settings') and ``mask`` let it through; returns the NIS, NaN where a filter was not updated.
    Records ``nis_raw`` (before the gate). Shared by every linear-update filter."""
    filt.nis_raw = nis
    gate = filt.settings.nis_gate if gate is None else gate
    if gate < np.inf:  # the gate is off by default: this branch is never taken then
        mask = apply_gate(filt, nis, mask, gate)
    if mask is None:
        filt.x, filt.P = x_new, P_new
        return nis
    mask = np.asarray(mask, dtype=bool)
    filt.x = np.where(mask[:, None], x_new, filt.x)
    filt.P = np.where(mask[:, None, None], P_new, filt.P)
    return np.where(mask, nis, np.nan)


class BatchedFilter:
    """State, covariance, the linear-measurement update and the slip bounds of N filters.

    Subclasses provide ``predict(tau, dt)``.
    """

    def __init__(self, params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        self.params = params
        self.settings = settings
        self.x = np.array(x0, dtype=float, ndmin=2)
        self.P = np.array(P0, dtype=float, ndmin=3)
        n = getattr(self, "n_state", N_STATE)  # 7; a filter with further states (core/load_model.py) says
        if self.x.shape[1:] != (n,) or self.P.shape[1:] != (n, n) or len(self.P) != len(self.x):
            raise ValueError(f"x0 must be (N, {n}) and P0 (N, {n}, {n}), got {self.x.shape} and {self.P.shape}")
        self.Q = np.asarray(settings.Q, dtype=float)
        self.R = np.asarray(settings.R, dtype=float)
        n = len(self.x)
        self.repairs = np.zeros(n, dtype=int)
        self.nis = np.zeros(n)
        self.S = np.zeros((n, N_MEAS, N_MEAS))
        self.innovation = np.zeros((n, N_MEAS))
        self.nis_raw = np.zeros(n)  # NIS of the last update, also where it was gated or masked
        self.gated = np.zeros(n, dtype=bool)  # the last update was rejected by the NIS gate
        self.gate_rejects = np.zeros(n, dtype=int)  # consecutive measurements over the gate
        self.gate_open = np.zeros(n, dtype=bool)  # the gate is suspended (see FilterSettings)
        self.gate_openings = np.zeros(n, dtype=int)  # how often it was
        #: run compiled kernels where they cover the call (core/compiled.py); False: numpy reference
        self.compiled = False
        self.clip_slip()

    @property
    def n_filters(self) -> int:
        return len(self.x)

    def update(
        self,
        y: np.ndarray,
        mask: np.ndarray | None = None,
        rows: tuple[int, ...] | None = None,
        gate: float | None = None,
    ) -> np.ndarray:
        """Correct with measurements ``y`` ``(N, 5)``; filters where ``mask`` is False, or whose NIS
        exceeds ``settings.nis_gate`` (``gated``), are left as predicted. Returns the NIS ``νᵀS⁻¹ν``
        of each filter (NaN where not updated; ``nis_raw`` keeps every value).

        ``rows`` (optional, increasing) names the measured components when ``y`` holds only some
        of them (``(N, m)``, e.g. the pose rows 0–2 of ``/odom``): H is then those rows of
        ``[I₅ 0]`` and R the matching block; ``gate`` replaces ``settings.nis_gate`` (a threshold
        for m rows rather than five). ``rows=None`` is the full update, unchanged.

        The measurement model is linear, ``h(x) = Hx`` with ``H = [I₅ 0]``. For sigma points drawn
        from ``(x̄, P̄)`` the unscented transform of a linear map is exact: ``ŷ = Hx̄``,
        ``S = HP̄Hᵀ + R``, ``Pxy = P̄Hᵀ`` (the ± pairs cancel, the centre point has zero deviation),
        so the update uses these closed forms. It equals FilterPy's sigma-point update (tested),
        costs no second factorisation, and avoids the cancellation of ``W0 ≈ −10⁶`` at α = 0.001.
        """
        if rows is None:
            y = np.asarray(y, dtype=float).reshape(-1, N_MEAS)
            Pxz = self.P[:, :, :N_MEAS]
            S = Pxz[:, :N_MEAS, :] + self.R
            nu = residual(y, measurement_model(self.x))
        else:
            Pxz, S, nu = self._rows_innovation(y, list(rows))
        SI = inverse_or_nan(S)
        K = Pxz @ SI
        w = SI @ nu[..., None]  # S⁻¹ν: gives both the correction Kν = Pxz S⁻¹ν and the NIS νᵀS⁻¹ν
        x_new = self.x + (Pxz @ w)[..., 0]
        P_new = self.P - K @ np.swapaxes(Pxz, -1, -2)
        nis = (nu[:, None, :] @ w)[:, 0, 0]
        nis = commit_update(self, x_new, P_new, nis, mask, gate)
        self.S, self.innovation, self.K = S, nu, K
        self.clip_slip()
        self.nis = nis
        return nis

    def _rows_innovation(self, y: np.ndarray, rows: list[int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``P̄Hᵀ``, ``S = HP̄Hᵀ + R_rows`` and the innovation ``ν`` (θ wrapped when it is measured)
        for the measured ``rows`` of ``y`` ``(N, m)``."""
        y = np.asarray(y, dtype=float).reshape(-1, len(rows))
        h = measurement_model(self.x)
        full = np.broadcast_to(h, np.broadcast_shapes(h.shape, (len(y), N_MEAS))).copy()
        full[:, rows] = y
        nu = residual(full, h)[:, rows]
        Pxz = self.P[:, :, rows]
        S = Pxz[:, rows, :] + self.R[..., rows, :][..., :, rows]
        return Pxz, S, nu

    def clip_slip(self) -> None:
        """Keep the slips in ``settings.slip_bounds``: where an update left them, the estimate and
        P become those of the posterior truncated to the bounds (core/constraints.py)."""
        x, P = project_slip(self.x, self.P, self.settings.slip_bounds)
        if x is not self.x:
            self.x, self.P = x, P


class SingleFilter:
    """One filter: a batched filter (class attribute ``batched``) with N = 1, un-batched accessors."""

    batched: type[BatchedFilter] = BatchedFilter

    def __init__(self, params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        self.batch = self.batched(params, settings, np.asarray(x0)[None], np.asarray(P0)[None])

    @property
    def x(self) -> np.ndarray:
        return self.batch.x[0]

    @property
    def P(self) -> np.ndarray:
        return self.batch.P[0]

    @property
    def S(self) -> np.ndarray:
        return self.batch.S[0]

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
        self.batch.predict(tau, dt)  # (2,) is broadcast over the one filter by the batch

    def update(self, y: np.ndarray) -> float:
        return float(self.batch.update(np.asarray(y).reshape(1, N_MEAS))[0])


def repair_covariance(P: np.ndarray, floor: float = 1e-12) -> np.ndarray:
    """Nearest symmetric positive definite matrix by eigenvalue clipping (non-finite → identity)."""
    if not np.all(np.isfinite(P)):
        return np.eye(len(P))
    P = 0.5 * (P + P.T)
    w, V = np.linalg.eigh(P)
    w = np.maximum(w, max(floor, floor * float(np.max(np.abs(w)))))
    return (V * w) @ V.T
