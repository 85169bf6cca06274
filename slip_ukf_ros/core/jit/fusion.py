"""Compiled predict and update of the fusion UKF (numba): ``core/fusion.py`` for any state size.

The same mathematics as the numpy reference (:class:`~slip_ukf_ros.core.fusion.FusionUKF`,
:mod:`~slip_ukf_ros.core.fusion_model`), written as loops over the n states, the 2n + 1 sigma
points and the m rows a reading measures; sums are taken in the reference's order where it is
cheap to do so, but matrix products and the m×m inverse (LU with partial pivoting,
:func:`~slip_ukf_ros.core.jit.filters.inverse`, instead of LAPACK's) round differently: the tests
hold the two paths to a tolerance over whole fused runs (``test/test_fusion_jit.py``).

State ``(x, y, θ, ω_L, ω_R, i_L, i_R[, b_g][, dx, dy, dθ][, F, M])`` in m, m, rad, rad/s, rad/s,
1, 1, rad/s, m, m, rad, N, N·m; input the model force τ (N), ``dt`` in s. Arguments packed so that
one signature serves every layout:

- ``consts`` = ``(r, b, M̄₀⁻¹ row-major, λ, Wm (2n+1), Wc (2n+1))``: wheel radius and track (m),
  inverse reduced inertia (1/(kg·m²)), the sigma-point weights;
- ``lay`` (int64) = ``(slip_in_dynamics, load index, gyro bias index, map offset index)``, −1
  where the layout has no such state;
- ``bounds`` = ``(clip?, lower, upper)`` of the slips (core/constraints.py, applied after the update).

Every kernel returns an ``ok`` flag last: False where, for any filter, a Cholesky or LU
factorisation failed or gave non-finite numbers (or the NIS is NaN). The caller then runs the
step with the numpy reference, which repairs and counts; the kernels never repair.
"""

from __future__ import annotations

import math

import numpy as np

from slip_ukf_ros.core.jit import njit
from slip_ukf_ros.core.jit.constraints import project_slip
from slip_ukf_ros.core.jit.filters import cholesky, inverse

#: the angle rows of a measurement (θ in odom, θ in map): their residual is wrapped
THETA_ROW, MAP_THETA_ROW = 2, 8


@njit
def process_into(X, tau0, tau1, dt, consts, lay, out) -> None:
    """The fusion process model (fusion_model.process) of one state ``X`` (n,) into ``out``."""
    r, b = consts[0], consts[1]
    if lay[1] >= 0:  # the load's generalised force adds to the motors' (load_model.load_force)
        half, turn = 0.5 * X[lay[1]], X[lay[1] + 1] / b
        tau0, tau1 = tau0 + (half - turn), tau1 + (half + turn)
    g0 = tau0 * consts[2] + tau1 * consts[4]  # (M̄₀⁻¹ τ)_L, (M̄₀⁻¹ τ)_R
    g1 = tau0 * consts[3] + tau1 * consts[5]
    hr, rb = 0.5 * r, r / b
    kl = (1.0 - X[5]) * X[3]
    kr = (1.0 - X[6]) * X[4]
    v = kl * hr + kr * hr
    om = kl * -rb + kr * rb
    for i in range(X.shape[0]):
        out[i] = X[i]
    out[0] = X[0] + dt * v * math.cos(X[2])
    out[1] = X[1] + dt * v * math.sin(X[2])
    out[2] = X[2] + dt * om
    if lay[0] != 0:
        out[3] = X[3] + dt * (g0 * (r / (1.0 - X[5])))
        out[4] = X[4] + dt * (g1 * (r / (1.0 - X[6])))
    else:  # the wheels accelerate as at zero slip
        out[3] = X[3] + dt * (g0 * (r / 1.0))
        out[4] = X[4] + dt * (g1 * (r / 1.0))


@njit
def sigma_points_into(x, P, lam, A, L, sig) -> bool:
    """``sig`` (2n+1, n): ``x``, ``x + L[:, k]``, ``x − L[:, k]`` with ``L = chol((n+λ) sym(P))``;
    False where the factorisation fails (SigmaPointFilter.sigma_points)."""
    n = x.shape[0]
    c = 0.5 * (n + lam)
    for i in range(n):
        for j in range(i + 1):
            A[i, j] = c * (P[i, j] + P[j, i])
    if not cholesky(A, L):
        return False
    for i in range(n):
        sig[0, i] = x[i]
        for k in range(n):
            sig[1 + k, i] = x[i] + L[i, k]
            sig[1 + n + k, i] = x[i] - L[i, k]
    return True


@njit
def weighted_mean_into(Z, Wm, out) -> None:
    """``out = Z₀ + Σ_s Wm[s] (Z_s − Z₀)`` over the sigma axis (ukf.sigma_mean)."""
    for i in range(Z.shape[1]):
        acc = 0.0
        for s in range(Z.shape[0]):
            acc += Wm[s] * (Z[s, i] - Z[0, i])
        out[i] = Z[0, i] + acc


@njit
def weighted_outer_into(Wc, a, b, C, out) -> None:
    """``out = Σ_s Wc[s] a_s b_sᵀ + C`` (ukf.weighted_outer; C: Q or R, or zeros)."""
    for i in range(a.shape[1]):
        for j in range(b.shape[1]):
            acc = 0.0
            for s in range(a.shape[0]):
                acc += (a[s, i] * Wc[s]) * b[s, j]
            out[i, j] = acc + C[i, j]


@njit
def predict_into(x, P, tau0, tau1, dt, consts, lay, Q, xo, Po, sigf, A, L, sig, d) -> bool:
    """One predict of one filter (SigmaPointFilter.predict_numpy) into ``xo``, ``Po``, ``sigf``."""
    n = x.shape[0]
    ns = 2 * n + 1
    lam, Wm, Wc = consts[6], consts[7 : 7 + ns], consts[7 + ns : 7 + 2 * ns]
    if not sigma_points_into(x, P, lam, A, L, sig):
        return False
    for s in range(ns):
        process_into(sig[s], tau0, tau1, dt, consts, lay, sigf[s])
    weighted_mean_into(sigf, Wm, xo)
    for s in range(ns):
        for i in range(n):
            d[s, i] = sigf[s, i] - xo[i]
    weighted_outer_into(Wc, d, d, Q, Po)
    ok = True
    for i in range(n):
        ok = ok and math.isfinite(xo[i])
    return ok


@njit
def measure_into(X, rows, ssum, consts, lay, out) -> None:
    """h(x) of one state ``X`` for ``rows`` (fusion_model.measure with the gyro row held at the
    mean's slip sum ``ssum``: fusion_model.gyro_yaw_rate; row 9 with each state's own)."""
    for j in range(rows.shape[0]):
        row = rows[j]
        if row < 5:
            out[j] = X[row]
        elif row == 5:
            bias = X[lay[2]] if lay[2] >= 0 else 0.0
            w_l, w_r = X[3], X[4]
            dd = X[6] - X[5]
            out[j] = (consts[0] / consts[1]) * ((w_r - w_l) * (1.0 - 0.5 * ssum) - 0.5 * dd * (w_r + w_l)) + bias
        elif row == 9:  # v θ̇ (fusion_model.lateral_acceleration)
            hr, rb = 0.5 * consts[0], consts[0] / consts[1]
            kl = (1.0 - X[5]) * X[3]
            kr = (1.0 - X[6]) * X[4]
            out[j] = (kl * hr + kr * hr) * (kl * -rb + kr * rb)
        else:
            o = lay[3]
            dth = X[o + 2]
            c, s = math.cos(dth), math.sin(dth)
            if row == 6:
                out[j] = X[o] + c * X[0] - s * X[1]
            elif row == 7:
                out[j] = X[o + 1] + s * X[0] + c * X[1]
            else:
                out[j] = X[2] + dth


@njit
def wrap(a: float) -> float:
    """``a`` wrapped to (−π, π] as angles.wrap_angle (``π − ((π − a) mod 2π)``)."""
    return math.pi - ((math.pi - a) % (2.0 * math.pi))


@njit
def update_work(n: int, m: int) -> tuple:
    """Work arrays of :func:`update_into` for n states and m rows."""
    ns = 2 * n + 1
    return (
        np.empty((n, n)),
        np.empty((n, n)),
        np.empty((ns, n)),
        np.empty((ns, m)),
        np.empty((ns, n)),
        np.empty(m),
        np.empty((m, m)),
        np.empty((m, m)),
        np.empty(m, dtype=np.int64),
        np.empty(m),
        np.empty((n, m)),
    )


@njit
def update_into(x, P, y, rows, R, consts, lay, bounds, xo, Po, S, K, nu, work) -> float:
    """One update of one filter with the ``rows`` (increasing) of values ``y`` and covariance ``R``
    (FusionUKF.update, gate and mask left to the caller) into ``xo``, ``Po``, ``S``, ``K``, ``nu``;
    the slip bounds applied to ``xo``, ``Po``; returns the NIS (NaN: the step is not decided)."""
    A, L, X, Z, dX, zh, SI, lu, perm, w, Pxz = work
    n, m = x.shape[0], rows.shape[0]
    ns = 2 * n + 1
    lam, Wm, Wc = consts[6], consts[7 : 7 + ns], consts[7 + ns : 7 + 2 * ns]
    if not sigma_points_into(x, P, lam, A, L, X):
        return np.nan
    ssum = x[5] + x[6]
    for s in range(ns):
        measure_into(X[s], rows, ssum, consts, lay, Z[s])
    weighted_mean_into(Z, Wm, zh)
    for s in range(ns):
        for j in range(m):
            Z[s, j] = Z[s, j] - zh[j]  # dz
        for i in range(n):
            dX[s, i] = X[s, i] - x[i]
    weighted_outer_into(Wc, Z, Z, R, S)
    for i in range(n):  # Pxz = Σ Wc dx dzᵀ
        for j in range(m):
            acc = 0.0
            for s in range(ns):
                acc += (dX[s, i] * Wc[s]) * Z[s, j]
            Pxz[i, j] = acc
    for j in range(m):
        nu[j] = y[j] - zh[j]
        if rows[j] == THETA_ROW or rows[j] == MAP_THETA_ROW:
            nu[j] = wrap(nu[j])
    if not inverse(S, SI, lu, perm):
        return np.nan
    nis = 0.0
    for j in range(m):
        acc = 0.0
        for k in range(m):
            acc += SI[j, k] * nu[k]
        w[j] = acc
        nis += nu[j] * acc
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                acc += Pxz[i, k] * SI[k, j]
            K[i, j] = acc
        acc = 0.0
        for k in range(m):
            acc += Pxz[i, k] * w[k]
        xo[i] = x[i] + acc
    for i in range(n):  # P − (K S) Kᵀ, with K S = Pxz (S⁻¹ S) taken as the product
        for k in range(m):
            acc = 0.0
            for j in range(m):
                acc += K[i, j] * S[j, k]
            lu[0, k] = acc  # (a row of K S; lu is free after the inverse)
        for j in range(n):
            acc = 0.0
            for k in range(m):
                acc += lu[0, k] * K[j, k]
            Po[i, j] = P[i, j] - acc
    if bounds[0] != 0.0:
        project_slip(xo, Po, bounds[1], bounds[2])
    for i in range(n):
        if not math.isfinite(xo[i]):
            return np.nan
    return nis


@njit
def predict(x, P, tau, dt, consts, lay, Q):
    """Predict of N filters (``x`` (N, n), ``P`` (N, n, n), ``tau`` (N, 2), ``Q`` (n, n)):
    ``(x̄, P̄, sigmas_f, ok)``."""
    N, n = x.shape
    ns = 2 * n + 1
    xo, Po, sigf = np.empty((N, n)), np.empty((N, n, n)), np.empty((N, ns, n))
    A, L, sig, d = np.empty((n, n)), np.empty((n, n)), np.empty((ns, n)), np.empty((ns, n))
    ok = True
    for k in range(N):
        ok = (
            predict_into(x[k], P[k], tau[k, 0], tau[k, 1], dt, consts, lay, Q, xo[k], Po[k], sigf[k], A, L, sig, d)
            and ok
        )
    return xo, Po, sigf, ok


@njit
def update(x, P, y, rows, R, consts, lay, bounds):
    """Update of N filters with the ``rows`` of ``y`` (N, m) and ``R`` (m, m):
    ``(x, P, S, K, ν, NIS, ok)``, the slip bounds applied."""
    N, n = x.shape
    m = rows.shape[0]
    xo, Po = np.empty((N, n)), np.empty((N, n, n))
    S, K, nu, nis = np.empty((N, m, m)), np.empty((N, n, m)), np.empty((N, m)), np.empty(N)
    work = update_work(n, m)
    ok = True
    for k in range(N):
        nis[k] = update_into(x[k], P[k], y[k], rows, R, consts, lay, bounds, xo[k], Po[k], S[k], K[k], nu[k], work)
        ok = ok and not math.isnan(nis[k])
    return xo, Po, S, K, nu, nis, ok
