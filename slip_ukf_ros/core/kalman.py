"""What the slip UKF and EKF share (SPEC §4): state layout, process and measurement models, the
Kalman update of the linear measurement model, slip bounds (the posterior truncated to them,
:mod:`slip_ukf_ros.core.constraints`) and covariance repair.

State ``x = (x, y, θ, ω_L, ω_R, i_L, i_R)`` (n = 7), input ``τ`` (model force, N), measurement
``y = (x, y, θ, ω_L, ω_R)`` with additive noise of covariance R. Every filter here is *batched*: N
independent filters in arrays with a leading filter axis (``x`` ``(N, 7)``, ``P`` ``(N, 7, 7)``);
:class:`SingleFilter` wraps N = 1 with un-batched accessors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from slip_ukf_ros.core import jit
from slip_ukf_ros.core.angles import wrap_angle
from slip_ukf_ros.core.constraints import project_slip
from slip_ukf_ros.core.model import RobotParams, _inertia_matrices, body_velocity, wheel_acceleration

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


@dataclass(frozen=True)
class FilterSettings:
    """Tuning of a slip filter. α, β, κ are the UKF's sigma-point parameters (unused by the EKF);
    ``slip_bounds=None`` leaves the slip states unclamped; ``nis_gate`` is a NIS threshold (e.g. a
    χ²(5) quantile) above which a measurement is rejected as an outlier. Outliers come alone: after
    ``nis_gate_max_rejects`` consecutive measurements over the gate (the plant changed, e.g. a slip
    step, rather than one bad reading) the gate is suspended until a measurement is within it
    again, so the filter cannot lock itself out (0: never suspended)."""

    alpha: float = 0.001
    beta: float = 2.0
    kappa: float = 0.0
    Q: np.ndarray = field(default_factory=lambda: np.eye(N_STATE) * 1e-5)
    R: np.ndarray = field(default_factory=lambda: np.eye(N_MEAS) * 1e-5)
    slip_bounds: tuple[float, float] | None = (0.0, 0.95)
    #: outlier gate: an update whose NIS exceeds this threshold is skipped (inf: no gate)
    nis_gate: float = np.inf
    nis_gate_max_rejects: int = 10
    #: ``estimator.adaptive: innovation``: a core.adaptive.AdaptiveSettings (None: Q and R fixed)
    adaptive: object = None


def _inverse_or_nan(S: np.ndarray) -> np.ndarray:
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


def commit_update(filt, x_new: np.ndarray, P_new: np.ndarray, nis: np.ndarray, mask: np.ndarray | None,
                  gate: float | None) -> np.ndarray:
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
        #: run the compiled kernels (core/jit) where they cover the call; False: numpy reference
        self.compiled = jit.enabled()
        self._clip_slip()

    @property
    def n_filters(self) -> int:
        return len(self.x)

    def update(
        self, y: np.ndarray, mask: np.ndarray | None = None, rows: tuple[int, ...] | None = None,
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
        SI = _inverse_or_nan(S)
        K = Pxz @ SI
        w = SI @ nu[..., None]  # S⁻¹ν: gives both the correction Kν = Pxz S⁻¹ν and the NIS νᵀS⁻¹ν
        x_new = self.x + (Pxz @ w)[..., 0]
        P_new = self.P - K @ np.swapaxes(Pxz, -1, -2)
        nis = (nu[:, None, :] @ w)[:, 0, 0]
        nis = commit_update(self, x_new, P_new, nis, mask, gate)
        self.S, self.innovation, self.K = S, nu, K
        self._clip_slip()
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

    def _clip_slip(self) -> None:
        """Keep the slips in ``settings.slip_bounds``: where an update left them, the estimate and
        P become those of the posterior truncated to the bounds (core/constraints.py)."""
        x, P = project_slip(self.x, self.P, self.settings.slip_bounds)
        if x is not self.x:
            self.x, self.P = x, P

    # --- compiled path (core/jit/filters.py); the numpy code above is the reference
    def _kernel(self, name: str):
        """The serial or (from PARALLEL_FROM filters on) parallel compiled kernel ``name``."""
        kernels = self.__dict__.setdefault("_kernels", {})
        if name not in kernels:
            from slip_ukf_ros.core.jit import filters

            par = self.n_filters >= filters.PARALLEL_FROM
            kernels[name] = getattr(filters, f"{name}_par" if par else name, None)
        return kernels[name]

    def _model_args(self) -> np.ndarray:
        """``(r, b, M̄₀⁻¹ row-major)`` of the current model (m, m, 1/(kg·m²)) as the kernels take it."""
        p = self.params
        cached = self.__dict__.get("_model_cache")
        if cached is None or cached[0] is not p:
            cached = (p, np.concatenate([[p.r, p.b], _inertia_matrices(p)[1].reshape(4)]))
            self._model_cache = cached
        return cached[1]

    def _batch_input(self, a: np.ndarray, width: int) -> np.ndarray:
        """``a`` as a C-contiguous ``(N, width)`` float array (broadcast over the filters)."""
        a = np.asarray(a, dtype=float).reshape(-1, width)
        n = self.n_filters
        if len(a) == n and a.flags.c_contiguous and a.flags.writeable:
            return a
        return np.array(np.broadcast_to(a, (n, width)))  # a writable C-contiguous copy

    def _stack(self, M: np.ndarray, n: int) -> np.ndarray:
        """Q or R as the kernels take it: a read-only ``(N, n, n)`` view (stride 0 when shared;
        always this one array type, so one compiled signature). Cached per matrix object: a view,
        so changes made in place to Q or R are seen."""
        cache = self.__dict__.setdefault("_stacks", {})
        hit = cache.get(n)
        if hit is None or hit[0] is not M:
            hit = (M, np.broadcast_to(_contiguous(M).reshape(-1, n, n), (self.n_filters, n, n)))
            cache[n] = hit
        return hit[1]

    def _update_plan_now(self) -> tuple:
        """``(R, slip bounds, update kernel, R stack, (clip?, lower, upper))`` in force (cached)."""
        plan = self.__dict__.get("_update_plan")
        bounds = self.settings.slip_bounds
        if plan is None or plan[0] is not self.R or plan[1] is not bounds:
            limits = np.array([0.0, 0.0, 0.0] if bounds is None else [1.0, bounds[0], bounds[1]], dtype=float)
            plan = self._update_plan = (self.R, bounds, self._kernel("update"), self._stack(self.R, N_MEAS), limits)
        return plan

    def _update_compiled(self, y: np.ndarray) -> np.ndarray | None:
        """The update without mask and gate by the compiled kernel; None (nothing changed) where
        it cannot decide: a singular S or NaN anywhere, which the numpy reference then handles."""
        plan = self._update_plan_now()
        x_new, P_new, S, K, nu, nis, ok = plan[2](_contiguous(self.x), _contiguous(self.P),
                                                  self._batch_input(y, N_MEAS), plan[3], plan[4])
        if not ok:
            return None
        self.x, self.P = x_new, P_new
        self.nis_raw = nis
        self.S, self.innovation, self.K = S, nu, K
        self.nis = nis
        return nis


def _all_none(args: tuple, kwargs: dict) -> bool:
    return all(a is None for a in args) and all(v is None for v in kwargs.values())


def _contiguous(a: np.ndarray) -> np.ndarray:
    """``a`` itself when C-contiguous float64 (the usual case: no call), else a contiguous copy."""
    return a if a.flags.c_contiguous and a.dtype == np.float64 else np.ascontiguousarray(a, dtype=float)


def _deferred(name: str, doc: str) -> property:
    """An attribute that a deferred predict changes: reading or setting it runs that predict first."""
    key = "_" + name

    def get(self):
        if self._pending is not None:
            self._flush()
        try:
            return self.__dict__[key]
        except KeyError:
            raise AttributeError(name) from None

    def put(self, value) -> None:
        if self._pending is not None:
            self._flush()
        self.__dict__[key] = value

    return property(get, put, doc=doc)


class CompiledFilter(BatchedFilter):
    """A :class:`BatchedFilter` on the compiled kernels when ``compiled`` is True.

    - ``predict`` is *deferred*: it records ``(τ, dt)`` and the model, Q in force, and the next
      plain update (no mask, no NIS gate, no further options) runs predict and update in one
      compiled call (``{ukf,ekf}_step``: the same arithmetic as the two kernels one after the
      other, so the numbers do not change), serial below ``PARALLEL_FROM`` filters and parallel
      from there on. Anything else that needs the predicted state first
      (reading or setting ``x``, ``P``, ``repairs``, ``sigmas_f``, a second predict, any other
      update) runs the deferred predict on its own, as before: the result is always that of the
      eager sequence. Subclasses give ``_predict_numpy``, ``_predict_plan`` and ``_run_predict``.
    - Where a kernel cannot decide (a covariance to repair, a singular S, NaN) nothing is
      changed and the numpy reference runs the step, repairing and counting.

    After a fused step ``S``, ``K`` and ``innovation`` are buffers of the filter written in place at
    each fused step (copy them to keep them); ``x``, ``P`` and the NIS returned are new arrays.

    The first filter of each class built in a process loads the kernels (from the disk cache,
    ~0.3 s; compiling them if the cache is cold) by stepping a throw-away filter, so that cost is
    paid where the filter is made (a node's start), not at its first measurement."""

    _warmed: set[type] = set()
    _pending: tuple | None = None  # (τ (N, 2), dt, plan) of a deferred predict
    x = _deferred("x", "state (N, 7): x, y (m), θ (rad), ω_L, ω_R (rad/s), i_L, i_R (1)")
    P = _deferred("P", "covariance of the state (N, 7, 7), units of x squared")
    repairs = _deferred("repairs", "covariance repairs per filter (N,)")
    sigmas_f = _deferred("sigmas_f", "propagated sigma points of the last UKF predict (N, 15, 7)")

    def __init__(self, params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        super().__init__(params, settings, x0, P0)
        cls = type(self)
        if self.compiled and cls not in CompiledFilter._warmed:
            CompiledFilter._warmed.add(cls)
            try:
                dummy = cls(params, FilterSettings(), np.zeros((1, N_STATE)), np.eye(N_STATE)[None])
            except TypeError:  # a subclass with another constructor: it loads at its first step
                return
            dummy.update(np.zeros(N_MEAS))  # the update kernel (first step: no predict)
            dummy.predict(np.zeros(2), 0.01)
            dummy.update(np.zeros(N_MEAS))  # the fused step
            dummy.predict(np.zeros(2), 0.01)
            dummy._flush()  # the predict kernel alone

    @property
    def n_filters(self) -> int:
        return len(self.__dict__["_x"])  # (not through x: that would run a deferred predict)

    # ---- what the subclasses provide
    def _predict_numpy(self, tau: np.ndarray, dt: float) -> None:
        raise NotImplementedError

    def _predict_plan(self) -> tuple:
        """``(predict kernel, step kernel, model constants, Q stack)`` of the model and Q in force."""
        raise NotImplementedError

    # ---- predict, deferred
    def predict(self, tau: np.ndarray, dt: float) -> None:
        """Advance every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)`` or ``(2,)``."""
        if not self.compiled:
            self._predict_numpy(tau, dt)
            return
        if self._pending is not None:
            self._flush()
        tau = np.array(tau, dtype=np.float64, ndmin=2)  # a copy: the caller may reuse its array
        n = len(self.__dict__["_x"])
        if tau.shape != (n, 2):
            tau = np.array(np.broadcast_to(tau.reshape(-1, 2), (n, 2)))
        self._pending = (tau, float(dt), self._predict_plan())

    def _state_args(self) -> tuple[np.ndarray, np.ndarray]:
        """``x``, ``P`` as the kernels take them (C-contiguous float64; those a kernel made are)."""
        d = self.__dict__
        x, P = d["_x"], d["_P"]
        if x is not d.get("_x_made"):
            x = _contiguous(x)
        if P is not d.get("_P_made"):
            P = _contiguous(P)
        return x, P

    def _set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        d = self.__dict__
        d["_x"] = d["_x_made"] = x
        d["_P"] = d["_P_made"] = P

    def _flush(self) -> None:
        """Run the deferred predict on its own (compiled; the numpy reference where it declines)."""
        tau, dt, plan = self._pending
        self._pending = None
        out = plan[0](*self._state_args(), tau, dt, plan[2], plan[3])
        if not out[-1]:
            self._predict_numpy(tau, dt)
            return
        self._set_state(out[0], out[1])
        if len(out) == 4:
            self.__dict__["_sigmas_f"] = out[2]

    def _step(self, y: np.ndarray) -> np.ndarray | None:
        """The deferred predict and a plain update in one compiled call; None (nothing changed,
        the predict still pending) where the kernel cannot decide. ``sigmas_f`` is left to the
        predict alone (the step does not return it: it is dropped)."""
        tau, dt, plan = self._pending
        upd = self._update_plan_now()
        y = np.array(y, dtype=np.float64, ndmin=2)
        if y.shape != tau.shape[:1] + (N_MEAS,):
            y = self._batch_input(y, N_MEAS)
        d = self.__dict__
        out = d.get("_step_out")
        if out is None or len(out[0]) != len(y):
            n = len(y)
            out = (np.empty((n, N_MEAS, N_MEAS)), np.empty((n, N_STATE, N_MEAS)), np.empty((n, N_MEAS)))
            d["_step_out"] = out
        x_new, P_new, nis, ok = plan[1](*self._state_args(), tau, dt, plan[2], plan[3], y, upd[3], upd[4], *out)
        if not ok:
            return None
        self._pending = None
        self._set_state(x_new, P_new)
        d.pop("_sigmas_f", None)
        d["S"], d["K"], d["innovation"] = out
        d["nis_raw"] = d["nis"] = nis
        return nis

    def update(self, y: np.ndarray, mask: np.ndarray | None = None, *args, **kwargs) -> np.ndarray:
        if (self.compiled and mask is None and self.settings.nis_gate == np.inf
                and (not (args or kwargs) or _all_none(args, kwargs))):
            nis = self._step(y) if self._pending is not None and self._pending[2][1] is not None else None
            if nis is None:
                nis = self._update_compiled(y)  # (runs a pending predict first, through x)
            if nis is not None:
                return nis
        return super().update(y, mask, *args, **kwargs)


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
