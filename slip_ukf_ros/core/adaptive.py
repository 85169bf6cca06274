"""Innovation-based adaptive estimation of Q and R (``estimator.adaptive: innovation``).

After each update the filter's noise covariances are moved towards what its own innovations say
they are (A. H. Mohamed and K. P. Schwarz, "Adaptive Kalman filtering for INS/GPS", Journal of
Geodesy 73:193–203, 1999, with the residual form of R and the fading-memory window of
S. Akhlaghi, N. Zhou and Z. Huang, "Adaptive adjustment of noise covariance in Kalman filter for
dynamic state estimation", IEEE PES General Meeting 2017):

- process noise, innovation-based: ``Q̂ = K·Ĉ_ν·Kᵀ`` (the correction the update had to make,
  per prediction sub-step: divided by the number of predictions since the last update);
- measurement noise, residual-based: ``R̂ = Ĉ_ε + H·P⁺·Hᵀ`` with the post-fit residual
  ``ε = y − H·x⁺ = ν − H·K·ν``. Mohamed & Schwarz's innovation form ``Ĉ_ν − H·P⁻·Hᵀ`` is the same
  quantity in expectation but a difference of two covariances, not positive definite when the
  window is short; the residual form is a sum of positive semi-definite terms.

Ĉ_ν and Ĉ_ε are windowed averages. The window is exponential (fading memory) with time constant
``window_s``: each update weighs ``a = exp(−Δt / window_s)`` on the old estimate and ``1 − a`` on
the new term (Δt the time since the previous update), so its state is Q and R themselves, bounded
in memory, and the engine's rewind (core/engine.py) restores it with the filter's state.

Safeguards: only updates that were made (not gated, finite NIS) adapt; nothing adapts at the
first step (no prediction: the innovation is the initial error, not noise); Q and R stay positive
definite (each update is ``a`` × the previous, positive definite, plus ``1 − a`` × a positive
semi-definite term) and every diagonal element is kept at or above its floor (``floor`` × the
file's diagonal; raising diagonal elements keeps a matrix positive definite); only the rows and
columns of Q of ``q_states`` adapt (default the wheel speeds, whose torque-to-acceleration model is
the uncertain part), the others keep the file's: the pose kinematics are exact given wheel speeds
and slip, and the slips' random walk says how fast slip may change; innovations that model error
causes (a wheel's inertia, a load) would otherwise be read as pose noise or slip changing, and the
slip would lose its evidence (docs/theory.md §10 has the measurements).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: the states whose Q adapts by default: the wheel speeds (their dynamic model is the uncertain part)
WHEEL_STATES = (3, 4)


@dataclass(frozen=True)
class AdaptiveSettings:
    """The adaptive step's settings: time constant of the window (s), the floor as a fraction of
    the file's diagonals (1), the states whose rows and columns of Q adapt (the others keep the
    file's), whether Q and R adapt at all."""

    window_s: float = 2.0
    floor: float = 1e-2
    q_states: tuple[int, ...] = WHEEL_STATES
    adapt_q: bool = True
    adapt_r: bool = True


def settings_from(est: dict) -> AdaptiveSettings | None:
    """The ``estimator`` section's adaptive settings; None for ``adaptive: none``."""
    if est.get("adaptive", "none") == "none":
        return None
    return AdaptiveSettings(
        window_s=float(est.get("adaptive_window", 2.0)),
        floor=float(est.get("adaptive_floor", 1e-2)),
        q_states=tuple(int(j) for j in est.get("adaptive_q_states", WHEEL_STATES)),
    )


def _stack(M: np.ndarray, n_filters: int) -> np.ndarray:
    """``M`` as a writable (N, n, n) stack (a shared (n, n) matrix copied per filter)."""
    M = np.asarray(M, dtype=float)
    return np.array(np.broadcast_to(M, (n_filters, *M.shape[-2:])))


class InnovationAdaptive:
    """The adaptive step of one batched filter; keeps the file's Q and R for the floors."""

    def __init__(self, settings: AdaptiveSettings, Q0: np.ndarray, R0: np.ndarray) -> None:
        self.settings = settings
        q0 = np.diagonal(np.asarray(Q0, dtype=float), axis1=-2, axis2=-1)
        r0 = np.diagonal(np.asarray(R0, dtype=float), axis1=-2, axis2=-1)
        self.q_floor = settings.floor * q0
        self.r_floor = settings.floor * r0
        self.q_file = np.array(np.asarray(Q0, dtype=float), copy=True)

    def __call__(self, filt, rows: tuple[int, ...], nis: np.ndarray, elapsed_s: float, predictions: int) -> None:
        """Adapt ``filt.Q`` and ``filt.R`` after an update of ``rows`` (NIS ``nis`` (N,), NaN where
        not updated) made ``elapsed_s`` s and ``predictions`` sub-steps after the previous one."""
        used = np.isfinite(nis)
        if predictions <= 0 or not rows or not used.any() or not elapsed_s > 0:
            return
        s = self.settings
        a = math.exp(-elapsed_s / s.window_s)
        nu = np.asarray(filt.innovation, dtype=float)
        K = np.asarray(filt.K, dtype=float)
        if nu.shape[-1] != len(rows) or K.shape[-1] != len(rows):
            return  # (a step that did not leave its innovation: nothing to learn from)
        correction = (K @ nu[..., None])[..., 0]  # K·ν (N, n)
        keep = ~used
        if s.adapt_q:
            q_new = np.einsum("ni,nj->nij", correction, correction) / predictions
            Q = a * _stack(filt.Q, len(nu)) + (1.0 - a) * q_new
            fixed = [j for j in range(Q.shape[-1]) if j not in s.q_states]
            if fixed:
                file = _stack(self.q_file, len(nu))
                for j in fixed:
                    Q[:, j, :], Q[:, :, j] = file[:, j, :], file[:, :, j]
            Q = _floored(Q, self.q_floor)
            Q[keep] = _stack(filt.Q, len(nu))[keep]
            filt.Q = Q
        if s.adapt_r:
            idx = np.asarray(rows)
            eps = nu - correction[:, idx]
            P = np.asarray(filt.P, dtype=float)
            r_new = np.einsum("ni,nj->nij", eps, eps) + P[:, idx][:, :, idx]
            R = _stack(filt.R, len(nu))
            block = a * R[:, idx][:, :, idx] + (1.0 - a) * r_new
            R_upd = R.copy()
            R_upd[:, idx[:, None], idx[None, :]] = block
            R_upd = _floored(R_upd, self.r_floor)
            R_upd[keep] = R[keep]
            filt.R = R_upd


def _floored(M: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``M`` symmetrised with each diagonal element raised to at least ``floor`` (in place)."""
    M = 0.5 * (M + np.swapaxes(M, -1, -2))
    d = np.diagonal(M, axis1=-2, axis2=-1)
    lift = np.maximum(floor - d, 0.0)
    n = M.shape[-1]
    M[..., np.arange(n), np.arange(n)] += lift
    return M
