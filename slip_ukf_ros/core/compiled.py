"""The compiled path of the slip filters: :class:`CompiledFilter`, a
:class:`~slip_ukf_ros.core.kalman.BatchedFilter` that steps through the kernels of
``core/jit/filters.py`` (the numpy code of core/kalman.py, core/ukf.py and core/ekf.py stays the
reference), and the named records of its plumbing.

A filter keeps what the kernels take for its model and noise in two plans, rebuilt when the
model, Q, R or the slip bounds change: :class:`PredictPlan` (kernels, the flat constant array of
core/jit/layout.py, the Q stack) and :class:`UpdatePlan` (kernel, R stack, slip limits). A
deferred predict is a :class:`Pending`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from slip_ukf_ros.core import jit
from slip_ukf_ros.core.jit import layout
from slip_ukf_ros.core.kalman import N_MEAS, N_STATE, BatchedFilter, FilterSettings
from slip_ukf_ros.core.model import RobotParams, inertia_matrices


class PredictPlan(NamedTuple):
    """What the predict kernels take for the model and Q in force."""

    predict: Callable  #: the predict kernel (core/jit/filters.py)
    step: Callable | None  #: the fused predict-then-update kernel (None: none)
    consts: np.ndarray  #: the model's (EKF) or the UKF's constants, laid out as core/jit/layout.py says
    Q: np.ndarray  #: the process noise as the kernels take it, (N, 7, 7)
    params: RobotParams  #: the model the plan was made for
    Q_source: np.ndarray  #: the Q it was made of (the plan is rebuilt when either changes)


class UpdatePlan(NamedTuple):
    """What the update kernel takes for the R and slip bounds in force."""

    R_source: np.ndarray  #: the R it was made of
    bounds: tuple[float, float] | None  #: the slip bounds it was made of
    kernel: Callable  #: the update kernel
    R: np.ndarray  #: the measurement noise as the kernels take it, (N, 5, 5)
    limits: np.ndarray  #: the slip limits (core/jit/layout.py)


class Pending(NamedTuple):
    """A deferred predict: model forces ``tau`` (N, 2) in N, ``dt`` in s, the plan in force."""

    tau: np.ndarray
    dt: float
    plan: PredictPlan


def _all_none(args: tuple, kwargs: dict) -> bool:
    return all(a is None for a in args) and all(v is None for v in kwargs.values())


def as_contiguous(a: np.ndarray) -> np.ndarray:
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
      eager sequence. Subclasses give ``predict_numpy`` and ``predict_plan``.
    - Where a kernel cannot decide (a covariance to repair, a singular S, NaN) nothing is
      changed and the numpy reference runs the step, repairing and counting.

    After a fused step ``S``, ``K`` and ``innovation`` are buffers of the filter written in place at
    each fused step (copy them to keep them); ``x``, ``P`` and the NIS returned are new arrays.

    The first filter of each class built in a process loads the kernels (from the disk cache,
    ~0.3 s; compiling them if the cache is cold) by stepping a throw-away filter, so that cost is
    paid where the filter is made (a node's start), not at its first measurement."""

    _warmed: set[type] = set()
    _pending: Pending | None = None  # a deferred predict
    x = _deferred("x", "state (N, 7): x, y (m), θ (rad), ω_L, ω_R (rad/s), i_L, i_R (1)")
    P = _deferred("P", "covariance of the state (N, 7, 7), units of x squared")
    repairs = _deferred("repairs", "covariance repairs per filter (N,)")
    sigmas_f = _deferred("sigmas_f", "propagated sigma points of the last UKF predict (N, 15, 7)")

    def __init__(self, params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        super().__init__(params, settings, x0, P0)
        #: run the compiled kernels (core/jit) where they cover the call; False: numpy reference
        self.compiled = jit.enabled()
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

    # ---- the kernels and their constants
    def _kernel(self, name: str):
        """The serial or (from PARALLEL_FROM filters on) parallel compiled kernel ``name``."""
        kernels = self.__dict__.setdefault("_kernels", {})
        if name not in kernels:
            from slip_ukf_ros.core.jit import filters

            par = self.n_filters >= filters.PARALLEL_FROM
            kernels[name] = getattr(filters, f"{name}_par" if par else name, None)
        return kernels[name]

    def model_constants(self) -> np.ndarray:
        """The model array of the current model as the kernels take it (core/jit/layout.py:
        ``(r, b, M̄₀⁻¹ row-major)`` in m, m, 1/(kg·m²)); cached per model object."""
        p = self.params
        cached = self.__dict__.get("_model_cache")
        if cached is None or cached[0] is not p:
            cached = (p, layout.model_constants(p.r, p.b, inertia_matrices(p)[1]))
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
            hit = (M, np.broadcast_to(as_contiguous(M).reshape(-1, n, n), (self.n_filters, n, n)))
            cache[n] = hit
        return hit[1]

    def update_plan(self) -> UpdatePlan:
        """The :class:`UpdatePlan` of the R and slip bounds in force (cached while they are)."""
        plan = self.__dict__.get("_update_plan")
        bounds = self.settings.slip_bounds
        if plan is None or plan.R_source is not self.R or plan.bounds is not bounds:
            plan = self._update_plan = UpdatePlan(
                self.R, bounds, self._kernel("update"), self._stack(self.R, N_MEAS), layout.slip_limits(bounds)
            )
        return plan

    def _update_compiled(self, y: np.ndarray) -> np.ndarray | None:
        """The update without mask and gate by the compiled kernel; None (nothing changed) where
        it cannot decide: a singular S or NaN anywhere, which the numpy reference then handles."""
        plan = self.update_plan()
        x_new, P_new, S, K, nu, nis, ok = plan.kernel(
            as_contiguous(self.x), as_contiguous(self.P), self._batch_input(y, N_MEAS), plan.R, plan.limits
        )
        if not ok:
            return None
        self.x, self.P = x_new, P_new
        self.nis_raw = nis
        self.S, self.innovation, self.K = S, nu, K
        self.nis = nis
        return nis

    # ---- what the subclasses provide
    def predict_numpy(self, tau: np.ndarray, dt: float) -> None:
        raise NotImplementedError

    def predict_plan(self) -> PredictPlan:
        """The :class:`PredictPlan` of the model and Q in force (cached while they are)."""
        raise NotImplementedError

    @classmethod
    def defer_warmup(cls, classes: tuple[type, ...]) -> None:
        """Build filters of ``classes`` without loading their per-step kernels (a command that
        steps them through whole-run kernels only): they load at a first per-step call instead."""
        CompiledFilter._warmed.update(classes)

    # ---- predict, deferred
    def predict(self, tau: np.ndarray, dt: float) -> None:
        """Advance every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)`` or ``(2,)``."""
        if not self.compiled:
            self.predict_numpy(tau, dt)
            return
        if self._pending is not None:
            self._flush()
        tau = np.array(tau, dtype=np.float64, ndmin=2)  # a copy: the caller may reuse its array
        n = len(self.__dict__["_x"])
        if tau.shape != (n, 2):
            tau = np.array(np.broadcast_to(tau.reshape(-1, 2), (n, 2)))
        self._pending = Pending(tau, float(dt), self.predict_plan())

    def _state_args(self) -> tuple[np.ndarray, np.ndarray]:
        """``x``, ``P`` as the kernels take them (C-contiguous float64; those a kernel made are)."""
        d = self.__dict__
        x, P = d["_x"], d["_P"]
        if x is not d.get("_x_made"):
            x = as_contiguous(x)
        if P is not d.get("_P_made"):
            P = as_contiguous(P)
        return x, P

    def _set_state(self, x: np.ndarray, P: np.ndarray) -> None:
        d = self.__dict__
        d["_x"] = d["_x_made"] = x
        d["_P"] = d["_P_made"] = P

    def _flush(self) -> None:
        """Run the deferred predict on its own (compiled; the numpy reference where it declines)."""
        tau, dt, plan = self._pending
        self._pending = None
        out = plan.predict(*self._state_args(), tau, dt, plan.consts, plan.Q)
        if not out[-1]:
            self.predict_numpy(tau, dt)
            return
        self._set_state(out[0], out[1])
        if len(out) == 4:
            self.__dict__["_sigmas_f"] = out[2]

    def _step(self, y: np.ndarray) -> np.ndarray | None:
        """The deferred predict and a plain update in one compiled call; None (nothing changed,
        the predict still pending) where the kernel cannot decide. ``sigmas_f`` is left to the
        predict alone (the step does not return it: it is dropped)."""
        tau, dt, plan = self._pending
        upd = self.update_plan()
        y = np.array(y, dtype=np.float64, ndmin=2)
        if y.shape != tau.shape[:1] + (N_MEAS,):
            y = self._batch_input(y, N_MEAS)
        d = self.__dict__
        out = d.get("_step_out")
        if out is None or len(out[0]) != len(y):
            n = len(y)
            out = (np.empty((n, N_MEAS, N_MEAS)), np.empty((n, N_STATE, N_MEAS)), np.empty((n, N_MEAS)))
            d["_step_out"] = out
        x_new, P_new, nis, ok = plan.step(*self._state_args(), tau, dt, plan.consts, plan.Q, y, upd.R, upd.limits, *out)
        if not ok:
            return None
        self._pending = None
        self._set_state(x_new, P_new)
        d.pop("_sigmas_f", None)
        d["S"], d["K"], d["innovation"] = out
        d["nis_raw"] = d["nis"] = nis
        return nis

    def update(self, y: np.ndarray, mask: np.ndarray | None = None, *args, **kwargs) -> np.ndarray:
        if (
            self.compiled
            and mask is None
            and self.settings.nis_gate == np.inf
            and (not (args or kwargs) or _all_none(args, kwargs))
        ):
            nis = self._step(y) if self._pending is not None and self._pending.plan.step is not None else None
            if nis is None:
                nis = self._update_compiled(y)  # (runs a pending predict first, through x)
            if nis is not None:
                return nis
        return super().update(y, mask, *args, **kwargs)
