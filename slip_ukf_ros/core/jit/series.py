"""A whole measurement series through N filters in one compiled call (re-estimation, tuning):
the kernel.

Step k predicts ``count[k]`` times by ``h[k]`` seconds under the model force ``tau[k]`` (N), then
updates with all five rows of ``y[k]`` (slip bounds imposed as core/constraints.py does), with
the kernels of ``core/jit/filters.py`` — ``ukf_predict_one``/``ekf_predict_one`` then
``update_one``, the very calls of the fused step — and no Python between the steps. The schedule
and the filter's side are :mod:`slip_ukf_ros.core.series` (``schedule``, ``run_series``).
"""

from __future__ import annotations

import math

import numpy as np

from slip_ukf_ros.core.jit import layout, njit
from slip_ukf_ros.core.jit.filters import NS, NX, NY, ekf_predict_one, prange, ukf_predict_one, update_one


def _series(ukf, x0, P0, tau, count, h, consts, Q, y, R, bounds, X, Ps, nis, failed):
    """N filters over K steps; ``consts`` as the UKF kernels take them (the UKF constants of
    core/jit/layout.py) or the EKF's model constants ``m`` (``ukf`` False). Writes X (K, N, 7),
    Ps (K, N, 7, 7), nis (K, N) and ``failed[n]``: the first step filter n could not take (K: none)."""
    clip, lo, hi = bounds[layout.LIMIT_CLIP] != 0.0, bounds[layout.LIMIT_LOWER], bounds[layout.LIMIT_UPPER]
    K, N = y.shape[0], x0.shape[0]
    m = consts[0 : layout.MODEL_LEN]
    lam = consts[layout.UKF_LAM] if ukf else 0.0
    Wm, Wc = consts[layout.UKF_WM : layout.UKF_WC], consts[layout.UKF_WC : layout.UKF_LEN]
    for n in prange(N):
        x, P = x0[n].copy(), P0[n].copy()
        xp, Pp, sigf = np.empty(NX), np.empty((NX, NX)), np.empty((NS, NX))
        S, Kg, nu = np.empty((NY, NY)), np.empty((NX, NY)), np.empty(NY)
        failed[n] = K
        for k in range(K):
            ok = True
            for _ in range(count[k]):
                if ukf:
                    ok = ukf_predict_one(x, P, tau[k, 0], tau[k, 1], h[k], m, lam, Wm, Wc, Q[n], xp, Pp, sigf)
                else:
                    ok = ekf_predict_one(x, P, tau[k, 0], tau[k, 1], h[k], m, Q[n], xp, Pp)
                if not ok:
                    break
                x[:] = xp
                P[:, :] = Pp
            if ok:
                nis[k, n] = update_one(x, P, y[k], R[n], clip, lo, hi, X[k, n], Ps[k, n], S, Kg, nu)
            if not ok or math.isnan(nis[k, n]):
                failed[n] = k
                break
            x[:] = X[k, n]
            P[:, :] = Ps[k, n]


series = njit(_series)
series_par = njit(parallel=True)(_series)
