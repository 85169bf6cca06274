"""The slip UKF with the load states (``estimator.model: load``; core/load_model.py, docs/theory.md §4.2).

:class:`BatchedLoadUKF` is the 7-state UKF's sigma points and predict
(:class:`~slip_ukf_ros.core.ukf.SigmaPointFilter`) and closed-form linear update
(:class:`~slip_ukf_ros.core.kalman.BatchedFilter`) over ``x = (x, y, θ, ω_L, ω_R, i_L, i_R, F, M)``,
with the process model :func:`load_process`. numpy only: no compiled kernel covers nine states, so
the fused compiled loop (core/jit/closed_loop.py) declines it and the per-step loop runs.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from slip_ukf_ros.core.kalman import N_STATE, BatchedFilter, FilterSettings, SingleFilter, process_model
from slip_ukf_ros.core.load_model import LOAD, N_LOAD, load_force, load_noise
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.ukf import SigmaPointFilter, settings_weights


def load_process(params: RobotParams, X: np.ndarray, tau: np.ndarray, dt: float, load: slice = LOAD) -> np.ndarray:
    """The process model of SPEC §4 (:func:`~slip_ukf_ros.core.kalman.process_model`) with the
    load states at ``load`` added to the motors' force; the load states (and any others beyond
    the seven) are random walks, unchanged."""
    return process_model(params, X, tau + load_force(params, X[..., load]), dt)


class BatchedLoadUKF(SigmaPointFilter, BatchedFilter):
    """N slip UKFs with the load states; ``x`` ``(N, 9)``, ``P`` ``(N, 9, 9)``, ``Q`` ``(9, 9)``;
    R is the 7-state filter's (5 rows). The measurement update is the 7-state filter's closed form
    (``H = [I₅ 0]``), the slip bounds its truncation."""

    n_state = N_STATE + N_LOAD

    def __init__(self, params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray) -> None:
        super().__init__(params, settings, x0, P0)
        self.compiled = False  # no compiled kernel covers nine states: the numpy reference runs
        self.lam, self.Wm, self.Wc = settings_weights(self.n_state, settings)

    def _process(self, X: np.ndarray, tau: np.ndarray, dt: float) -> np.ndarray:
        return load_process(self.params, X, tau, dt)

    def predict(self, tau: np.ndarray, dt: float) -> None:
        """Advance every filter by ``dt`` (s) under model forces ``tau`` ``(N, 2)`` or ``(2,)``."""
        self.predict_numpy(tau, dt)


class LoadUKF(SingleFilter):
    """One load UKF as the closed loop reads it: ``x``, ``P`` of the seven slip states (the
    controller's state, the log), ``load`` the (F, M) estimate; ``batch`` holds all nine."""

    batched = BatchedLoadUKF

    @property
    def x(self) -> np.ndarray:
        return self.batch.x[0, :N_STATE]

    @property
    def P(self) -> np.ndarray:
        return self.batch.P[0, :N_STATE, :N_STATE]

    @property
    def load(self) -> np.ndarray:
        """(F in N, M in N·m) estimated."""
        return self.batch.x[0, LOAD]


def load_slice(batch: Any) -> slice | None:
    """Where a batched filter keeps (F, M): the load UKF's :data:`LOAD`, a fusion layout's ``load``
    (core/fusion_model.py), None for a filter without load states."""
    if isinstance(batch, BatchedLoadUKF):
        return LOAD
    layout = getattr(batch, "layout", None)
    return getattr(layout, "load_states", None)


def load_estimate(filt: Any) -> np.ndarray | None:
    """(F in N, M in N·m) of filter ``filt`` (a single-filter view with ``batch``, or a batch: the
    first filter), None when it has no load states."""
    batch = getattr(filt, "batch", filt)
    where = load_slice(batch)
    return None if where is None else np.array(batch.x[0, where], dtype=float)


def make_load_ukf(
    params: RobotParams, settings: FilterSettings, x0: np.ndarray, P0: np.ndarray, est: dict[str, Any], dt: float
) -> LoadUKF:
    """The load UKF of an ``estimator`` section: the seven states' ``settings``, ``x0`` (7,) and
    ``P0`` (7, 7) extended by the load's zero mean, prior and random walk (:func:`load_noise`)."""
    q_load, p_load = load_noise(est, dt)
    Q = np.zeros((9, 9))
    Q[:N_STATE, :N_STATE] = settings.Q
    Q[LOAD, LOAD] = np.diag(q_load)
    P = np.zeros((9, 9))
    P[:N_STATE, :N_STATE] = P0
    P[LOAD, LOAD] = np.diag(p_load)
    return LoadUKF(params, dataclasses.replace(settings, Q=Q), np.concatenate([x0, np.zeros(N_LOAD)]), P)


def log_load_states(log: Any, k: int, filt: Any) -> None:
    """Row k of a run log's load columns (``log.load`` (K, 2): F in N, M in N·m; ``log.P_full``
    (K, n, n): the filter's whole P, as the estimator node publishes it), allocated at the first
    row of a filter with load states; a filter without them leaves both None."""
    batch = getattr(filt, "batch", None)
    where = load_slice(batch) if batch is not None else None
    if where is None:
        return
    if log.load is None:
        n = batch.P.shape[-1]
        log.load, log.P_full = np.full((len(log.t), N_LOAD), np.nan), np.full((len(log.t), n, n), np.nan)
    log.load[k] = batch.x[0, where]
    log.P_full[k] = batch.P[0]
