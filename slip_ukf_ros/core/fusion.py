"""A UKF over the extended slip state of :mod:`slip_ukf_ros.core.fusion_model`, any dimension.

The steps are FilterPy's ``UnscentedKalmanFilter`` (names ``sigmas_f``, ``Wm``, ``Wc``, ``K``,
``S``, ``y`` as there) with ``MerweScaledSigmaPoints``, and the sigma points, weights, Cholesky
repair and predict are those of the 7-state UKF (:class:`~slip_ukf_ros.core.ukf.SigmaPointFilter`):

- predict: ``sigmas_f = f(X)``, ``x̄ = Σ Wm sigmas_f``, ``P̄ = Σ Wc d dᵀ + Q``;
- update with the rows a reading measures: sigma points redrawn from ``(x̄, P̄)``,
  ``Z = h(X, rows)``, ``ẑ = Σ Wm Z``, ``S = Σ Wc dz dzᵀ + R``, ``Pxz = Σ Wc dx dzᵀ``,
  ``K = Pxz S⁻¹``, ``x = x̄ + K ν``, ``P = P̄ − K S Kᵀ``; ν's angle rows wrapped.

``R`` comes with each reading (its message's covariance or the input's override), never from the
settings. The NIS gate is the 7-state filter's (:func:`~slip_ukf_ros.core.kalman.commit_update`),
with the threshold the engine gives for the number of rows. Like :class:`BatchedFilter` it runs N
filters at once (``x`` ``(N, n)``), so the :class:`~slip_ukf_ros.core.engine.StepEngine` drives it
unchanged. With ``compiled`` (``SLIP_UKF_JIT``, core/jit) predict and update run the kernels of
``core/jit/fusion.py`` (the numpy code here stays the reference, and runs a step the kernels decline:
a covariance to repair, a singular S, NaN).
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core import jit
from slip_ukf_ros.core.compiled import as_contiguous
from slip_ukf_ros.core.fusion_model import FusionLayout, measure, odom_from_map, process, row_residual
from slip_ukf_ros.core.kalman import BatchedFilter, FilterSettings, commit_update, inverse_or_nan
from slip_ukf_ros.core.model import RobotParams, inertia_matrices
from slip_ukf_ros.core.ukf import SigmaPointFilter, settings_weights, sigma_mean, weighted_outer


class FusionUKF(SigmaPointFilter):
    """N UKFs over the state of ``layout``; ``x`` ``(N, n)``, ``P`` ``(N, n, n)``, ``Q`` ``(n, n)``.

    ``init_offset_from_first_pose``: the first map pose sets the offset's mean to the transform
    that carries the current odom pose onto it (its covariance stays the prior's), so the offset's
    prior need not be near the truth. ``slip_in_dynamics``: see :func:`~slip_ukf_ros.core.fusion_model.process`
    (off by default: on a real base the torque-to-acceleration relation is not the model's)."""

    def __init__(
        self,
        params: RobotParams,
        settings: FilterSettings,
        layout: FusionLayout,
        x0: np.ndarray,
        P0: np.ndarray,
        init_offset_from_first_pose: bool = True,
        slip_in_dynamics: bool = False,
    ) -> None:
        self.params, self.settings, self.layout = params, settings, layout
        self.slip_in_dynamics = slip_in_dynamics
        self.n_state = layout.n
        self.x = np.array(x0, dtype=float, ndmin=2)
        self.P = np.array(P0, dtype=float, ndmin=3)
        self.Q = np.asarray(settings.Q, dtype=float)
        n = self.n_state
        if self.x.shape[1:] != (n,) or self.P.shape[1:] != (n, n) or self.Q.shape != (n, n):
            raise ValueError(
                f"x0 must be (N, {n}), P0 (N, {n}, {n}) and Q ({n}, {n}), "
                f"got {self.x.shape}, {self.P.shape} and {self.Q.shape}"
            )
        self.lam, self.Wm, self.Wc = settings_weights(n, settings)
        k = len(self.x)
        self.repairs = np.zeros(k, dtype=int)
        self.nis = np.zeros(k)
        self.nis_raw = np.zeros(k)
        self.gated = np.zeros(k, dtype=bool)
        self.gate_rejects = np.zeros(k, dtype=int)
        self.gate_open = np.zeros(k, dtype=bool)
        self.gate_openings = np.zeros(k, dtype=int)
        #: the map offset has been set from a first map pose (saved in the engine's snapshots)
        self.offset_set = np.array([not (init_offset_from_first_pose and layout.map_offset)] * k)
        #: run the compiled kernels (core/jit/fusion.py); False: the numpy reference
        self.compiled = jit.enabled()
        self.clip_slip()
        if self.compiled and not FusionUKF._warmed:
            FusionUKF._warmed = True
            warm_kernels(params)

    #: the kernels were loaded in this process (a node pays that where it builds its filter, ~0.3 s
    #: from numba's disk cache, not at its first message)
    _warmed = False

    @property
    def n_filters(self) -> int:
        return len(self.x)

    def _process(self, X: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        return process(self.params, X, tau, dt, self.slip_in_dynamics, self.layout.load_states)

    def predict(self, tau: np.ndarray, dt: float) -> None:
        """Advance every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)`` or ``(2,)``."""
        if not (self.compiled and self._predict_compiled(tau, dt)):
            self.predict_numpy(tau, dt)

    def update(
        self,
        y: np.ndarray,
        mask: np.ndarray | None = None,
        rows: tuple[int, ...] | None = None,
        gate: float | None = None,
        R: np.ndarray | None = None,
    ) -> np.ndarray:
        """Correct with the measured ``rows`` (increasing, :mod:`~slip_ukf_ros.core.fusion_model`)
        of values ``y`` ``(N, m)`` and covariance ``R`` ``(m, m)`` (None: the block of
        ``settings.R`` for rows 0–4, today's measurement); NIS per filter (NaN
        where masked or gated; ``nis_raw`` keeps every value)."""
        if rows is None:
            raise ValueError("FusionUKF.update needs the measured rows")
        rows = tuple(rows)
        if R is None:  # today's rows (pose, wheel speeds): the settings' R, as the 7-state filter
            if max(rows) > 4:
                raise ValueError(f"rows {rows}: a fused reading brings its covariance")
            R = np.asarray(self.settings.R, dtype=float)[np.ix_(rows, rows)]
        y = np.asarray(y, dtype=float).reshape(-1, len(rows))
        self._set_offset_from(y, rows)
        if self.compiled:
            nis = self._update_compiled(y, rows, R, mask, gate)
            if nis is not None:
                return nis
        X = self.sigma_points(self.x, self.P)
        Z = measure(self.params, self.layout, X, rows, slip_sum=(self.x[:, 5] + self.x[:, 6])[:, None])
        z_hat = sigma_mean(Z, self.Wm)
        dz = Z - z_hat[:, None, :]
        S = weighted_outer(self.Wc, dz, dz) + np.asarray(R, dtype=float)
        Pxz = weighted_outer(self.Wc, X - self.x[:, None, :], dz)
        nu = row_residual(np.broadcast_to(y, z_hat.shape), z_hat, rows)
        SI = inverse_or_nan(S)
        K = Pxz @ SI
        w = SI @ nu[..., None]
        x_new = self.x + (Pxz @ w)[..., 0]
        P_new = self.P - K @ S @ np.swapaxes(K, -1, -2)
        nis = (nu[:, None, :] @ w)[:, 0, 0]
        self.gated = np.zeros(len(nis), dtype=bool)
        nis = commit_update(self, x_new, P_new, nis, mask, gate)
        self.S, self.innovation, self.K, self.y = S, nu, K, nu
        self.clip_slip()
        self.nis = nis
        return nis

    def _set_offset_from(self, y: np.ndarray, rows: tuple[int, ...]) -> None:
        """At the first full map pose (rows 6–8), set the offset's mean from it."""
        off = self.layout.offset
        if off is None or bool(self.offset_set.all()) or not {6, 7, 8} <= set(rows):
            return
        j = [rows.index(6), rows.index(7), rows.index(8)]
        for k in np.flatnonzero(~self.offset_set):
            self.x[k, off] = odom_from_map(y[min(k, len(y) - 1), j], self.x[k, :3])
        self.offset_set = np.ones_like(self.offset_set)

    clip_slip = BatchedFilter.clip_slip

    # --- compiled path (core/jit/fusion.py); the numpy code above is the reference
    def _plan(self) -> tuple:
        """``(kernels module, consts, lay, bounds)`` of the model, weights and layout in force (cached)."""
        plan = self.__dict__.get("_jit_plan")
        p, bounds = self.params, self.settings.slip_bounds
        if plan is None or plan[4] is not p or plan[5] != (self.slip_in_dynamics, bounds):
            from slip_ukf_ros.core.jit import fusion as kernels

            lay = self.layout
            consts = np.concatenate([[p.r, p.b], inertia_matrices(p)[1].reshape(4), [self.lam], self.Wm, self.Wc])
            index = np.array(
                [
                    int(self.slip_in_dynamics),
                    -1 if lay.load_states is None else lay.load_states.start,
                    -1 if lay.bias is None else lay.bias,
                    -1 if lay.offset is None else lay.offset.start,
                ],
                dtype=np.int64,
            )
            limits = np.array([0.0, 0.0, 0.0] if bounds is None else [1.0, bounds[0], bounds[1]], dtype=float)
            plan = self._jit_plan = (kernels, consts, index, limits, p, (self.slip_in_dynamics, bounds))
        return plan

    def _predict_compiled(self, tau: np.ndarray, dt: float) -> bool:
        """The predict by the kernel; False (nothing changed) where it declines."""
        kernels, consts, index, _, _, _ = self._plan()
        tau = _rows_of(tau, len(self.x), 2)
        x, P, sigmas_f, ok = kernels.predict(
            as_contiguous(self.x), as_contiguous(self.P), tau, float(dt), consts, index, as_contiguous(self.Q)
        )
        if ok:
            self.x, self.P, self.sigmas_f = x, P, sigmas_f
        return bool(ok)

    def _update_compiled(
        self, y: np.ndarray, rows: tuple[int, ...], R: np.ndarray, mask: np.ndarray | None, gate: float | None
    ) -> np.ndarray | None:
        """The update by the kernel, the gate and mask as the reference's; None (nothing changed)
        where the kernel declines. The kernel applies the slip bounds to the updated state: the
        same as bounding after the gate, since a state the gate keeps is inside them already."""
        kernels, consts, index, limits, _, _ = self._plan()
        index_of = self.__dict__.setdefault("_row_index", {})
        if rows not in index_of:
            index_of[rows] = np.array(rows, dtype=np.int64)
        x_new, P_new, S, K, nu, nis, ok = kernels.update(
            as_contiguous(self.x),
            as_contiguous(self.P),
            _rows_of(y, len(self.x), len(rows)),
            index_of[rows],
            as_contiguous(np.asarray(R)),
            consts,
            index,
            limits,
        )
        if not ok:
            return None
        self.gated = np.zeros(len(nis), dtype=bool)
        nis = commit_update(self, x_new, P_new, nis, mask, gate)
        self.S, self.innovation, self.K, self.y = S, nu, K, nu
        self.nis = nis
        return nis


def _rows_of(a: np.ndarray, n: int, width: int) -> np.ndarray:
    """``a`` as a C-contiguous float ``(n, width)`` array (itself when it is one: no copy)."""
    a = np.asarray(a, dtype=float).reshape(-1, width)
    return a if len(a) == n and a.flags.c_contiguous else np.array(np.broadcast_to(a, (n, width)))


def warm_kernels(params: RobotParams) -> list[str]:
    """Load (or compile) the fusion kernels by stepping a throw-away filter of the S2 layout
    (every layout shares their one signature); ``python -m slip_ukf_ros.core.jit`` runs it too."""
    layout = FusionLayout(gyro_bias=True, map_offset=True, load=True)
    n = layout.n
    f = FusionUKF(params, FilterSettings(Q=np.eye(n) * 1e-6), layout, np.zeros((1, n)), np.eye(n)[None])
    f.compiled = True
    f.predict(np.ones(2), 0.01)
    f.update(np.zeros(3), rows=(6, 7, 8), R=np.eye(3))
    return ["FusionUKF predict, update"]
