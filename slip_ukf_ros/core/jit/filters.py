"""Compiled predict and update of the slip UKF and EKF (numba), one filter or N of them.

The same mathematics as the numpy reference (``core/kalman.py``, ``core/ukf.py``,
``core/ekf.py``), written as loops over the 7 states, the 5 measurements and the 15 sigma points;
products are taken in the reference's order where it is cheap to do so, but sums (matrix
products, the 5×5 inverse by LU with partial pivoting instead of LAPACK's) round differently:
the tests hold the two paths to 1e-12 relative over whole runs (α = 0.1 and 1), and to
FilterPy's own spread at α = 0.001.

Units as in the reference: state ``(x, y, θ, ω_L, ω_R, i_L, i_R)`` (m, m, rad, rad/s, rad/s, 1,
1), input the model force τ (N), ``dt`` in s. Parameters of the model are passed as the floats
``m = (r, b, M̄₀⁻¹ row-major)``: wheel radius and track (m), inverse reduced inertia (1/(kg·m²)).

Q and R are given as ``(N, n, n)`` stacks, one per filter (a read-only broadcast view when
shared; re-estimation grids set them per filter). Every batch kernel returns an ``ok`` flag
last: False where, for any filter, a Cholesky or LU factorisation failed or produced non-finite
numbers (or the NIS is NaN). The caller then re-runs the step with the numpy reference, which
repairs and counts (``repairs``); the kernels never repair themselves.

Allocation: the per-filter bodies ``*_into`` allocate nothing; their work arrays come from
``*_work``. The batch kernels loop (``prange`` in the ``*_par`` ones) over blocks of
:data:`BLOCK` filters, each block making its work arrays once; ``*_one`` are the bodies with
work arrays of their own (for callers that loop themselves, core/jit/series.py). The loops are
ordered for speed without changing any sum's order: the kernels of d2c9956 (plain loop order)
and these gave identical bits on the batches compared (UKF at α = 0.001 and 1, EKF).
"""

from __future__ import annotations

import math

import numpy as np

from slip_ukf_ros.core.jit import HAVE_NUMBA, njit
from slip_ukf_ros.core.jit.constraints import project_slip
from slip_ukf_ros.core.jit.layout import (
    LIMIT_CLIP,
    LIMIT_LOWER,
    LIMIT_UPPER,
    MODEL_LEN,
    NS,
    NX,
    NY,
    UKF_LAM,
    UKF_LEN,
    UKF_WC,
    UKF_WM,
)

if HAVE_NUMBA:
    from numba import prange
else:  # pragma: no cover
    prange = range

__all__ = ["NS", "NX", "NY", "ekf_predict_one", "prange", "ukf_predict_one", "update_one"]


@njit
def cholesky(A: np.ndarray, L: np.ndarray) -> bool:
    """Lower factor ``L`` of symmetric ``A`` (n×n), zeros above; False if not positive definite
    or not finite (as ``numpy.linalg.cholesky`` raising, or its result holding NaN/inf)."""
    n = A.shape[0]
    for j in range(n):
        s = A[j, j]
        for k in range(j):
            s -= L[j, k] * L[j, k]
        if not s > 0.0:
            return False
        d = math.sqrt(s)
        L[j, j] = d
        for i in range(j + 1, n):
            t = A[i, j]
            for k in range(j):
                t -= L[i, k] * L[j, k]
            L[i, j] = t / d
        for i in range(j):
            L[i, j] = 0.0
    for i in range(n):
        for j in range(i + 1):
            if not math.isfinite(L[i, j]):
                return False
    return True


@njit
def inverse(A: np.ndarray, out: np.ndarray, lu: np.ndarray, perm: np.ndarray) -> bool:
    """``out = A⁻¹`` (n×n) by LU with partial pivoting; False if singular or not finite. Work
    arrays given: ``lu`` (n×n), ``perm`` (n,) int64."""
    n = A.shape[0]
    for i in range(n):
        perm[i] = i
        for j in range(n):
            lu[i, j] = A[i, j]
    for j in range(n):
        p = j
        for i in range(j + 1, n):
            if abs(lu[i, j]) > abs(lu[p, j]):
                p = i
        if not (abs(lu[p, j]) > 0.0 and math.isfinite(lu[p, j])):
            return False
        if p != j:
            for k in range(n):
                lu[j, k], lu[p, k] = lu[p, k], lu[j, k]
            perm[j], perm[p] = perm[p], perm[j]
        for i in range(j + 1, n):
            lu[i, j] /= lu[j, j]
            for k in range(j + 1, n):
                lu[i, k] -= lu[i, j] * lu[j, k]
    for c in range(n):  # solve A x = e_c: L y = P e_c, then U x = y
        for i in range(n):
            s = 1.0 if perm[i] == c else 0.0
            for k in range(i):
                s -= lu[i, k] * out[k, c]
            out[i, c] = s
        for i in range(n - 1, -1, -1):
            s = out[i, c]
            for k in range(i + 1, n):
                s -= lu[i, k] * out[k, c]
            out[i, c] = s / lu[i, i]
    return True


@njit
def process(X: np.ndarray, tau0: float, tau1: float, dt: float, m: np.ndarray, out: np.ndarray) -> None:
    """First-order process model f of one state ``X`` (7,) into ``out`` (kalman.process_model)."""
    process_cs(X, math.cos(X[2]), math.sin(X[2]), dt, input_terms(tau0, tau1, m), out)


@njit
def input_terms(tau0: float, tau1: float, m: np.ndarray) -> tuple:
    """What :func:`process_cs` needs of the model and input, the same for every state:
    ``(r, r/2, r/b, (M̄₀⁻¹τ)_L, (M̄₀⁻¹τ)_R)``."""
    r, b = m[0], m[1]
    return r, 0.5 * r, r / b, tau0 * m[2] + tau1 * m[4], tau0 * m[3] + tau1 * m[5]


@njit
def process_cs(X, cos_th, sin_th, dt, u, out) -> None:
    """:func:`process` given ``cos θ``, ``sin θ`` of ``X`` (sigma points sharing the centre's θ
    reuse its values: the same numbers, fewer calls) and ``u = input_terms(τ, m)``."""
    r, hr, rb, g0, g1 = u
    kl = (1.0 - X[5]) * X[3]
    kr = (1.0 - X[6]) * X[4]
    v = kl * hr + kr * hr
    om = kl * -rb + kr * rb  # (−r/b = −(r/b) exactly)
    out[0] = X[0] + dt * v * cos_th
    out[1] = X[1] + dt * v * sin_th
    out[2] = X[2] + dt * om
    out[3] = X[3] + dt * (g0 * (r / (1.0 - X[5])))
    out[4] = X[4] + dt * (g1 * (r / (1.0 - X[6])))
    out[5] = X[5]
    out[6] = X[6]


@njit
def ukf_work() -> tuple:
    """Work arrays of :func:`ukf_predict_into`: ``A``, ``L`` (7×7), ``sig`` (7,), ``d``, ``e`` (15×7)."""
    return np.empty((NX, NX)), np.empty((NX, NX)), np.empty(NX), np.empty((NS, NX)), np.empty((NS, NX))


@njit
def ukf_predict_one(x, P, tau0, tau1, dt, m, lam, Wm, Wc, Q, xo, Po, sigf) -> bool:
    """One UKF predict (ukf.BatchedSlipUKF.predict) of one filter into ``xo``, ``Po``, ``sigf``."""
    A, L, sig, d, e = ukf_work()
    return ukf_predict_into(x, P, tau0, tau1, dt, m, lam, Wm, Wc, Q, xo, Po, sigf, A, L, sig, d, e)


@njit
def ukf_predict_into(x, P, tau0, tau1, dt, m, lam, Wm, Wc, Q, xo, Po, sigf, A, L, sig, d, e) -> bool:
    """:func:`ukf_predict_one` with its work arrays given (:func:`ukf_work`): no allocation."""
    c = 0.5 * (NX + lam)
    for i in range(NX):
        for j in range(i + 1):  # (cholesky reads the lower triangle only)
            A[i, j] = c * (P[i, j] + P[j, i])
    if not cholesky(A, L):
        return False
    c0, s0 = math.cos(x[2]), math.sin(x[2])
    u = input_terms(tau0, tau1, m)
    for s in range(NS):
        for i in range(NX):
            if s == 0:
                sig[i] = x[i]
            elif s <= NX:
                sig[i] = x[i] + L[i, s - 1]
            else:
                sig[i] = x[i] - L[i, s - 1 - NX]
        if sig[2] == x[2]:  # (columns 3–6 of the lower factor L have no θ row)
            process_cs(sig, c0, s0, dt, u, sigf[s])
        else:
            process_cs(sig, math.cos(sig[2]), math.sin(sig[2]), dt, u, sigf[s])
    for i in range(NX):
        acc = 0.0
        for s in range(NS):
            acc += Wm[s] * (sigf[s, i] - sigf[0, i])
        xo[i] = sigf[0, i] + acc
    for s in range(NS):
        for i in range(NX):
            d[s, i] = sigf[s, i] - xo[i]
            e[s, i] = d[s, i] * Wc[s]
    for i in range(NX):  # Po[i, j] = Σ_s e[s, i] d[s, j] (s in order), then + Q: 7 sums in registers
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = 0.0
        for s in range(NS):
            a = e[s, i]
            a0 += a * d[s, 0]
            a1 += a * d[s, 1]
            a2 += a * d[s, 2]
            a3 += a * d[s, 3]
            a4 += a * d[s, 4]
            a5 += a * d[s, 5]
            a6 += a * d[s, 6]
        Po[i, 0], Po[i, 1], Po[i, 2], Po[i, 3] = a0 + Q[i, 0], a1 + Q[i, 1], a2 + Q[i, 2], a3 + Q[i, 3]
        Po[i, 4], Po[i, 5], Po[i, 6] = a4 + Q[i, 4], a5 + Q[i, 5], a6 + Q[i, 6]
    return True


@njit
def mul_abt(A: np.ndarray, B: np.ndarray, C: np.ndarray, out: np.ndarray, transpose_b: bool) -> None:
    """``out = A B + C`` (``transpose_b=False``) or ``A Bᵀ + C`` (True), n×n, sums in k order."""
    n = A.shape[0]
    for i in range(n):
        for j in range(n):
            a = 0.0
            for k in range(n):
                a += A[i, k] * (B[j, k] if transpose_b else B[k, j])
            out[i, j] = a + C[i, j]


@njit
def ekf_work() -> tuple:
    """Work arrays of :func:`ekf_predict_into`: ``F`` (I₇: the entries set are the same at each
    call, the others stay), ``FP``, ``T`` and a zero ``Z`` (7×7)."""
    return np.eye(NX), np.empty((NX, NX)), np.empty((NX, NX)), np.zeros((NX, NX))


@njit
def ekf_predict_one(x, P, tau0, tau1, dt, m, Q, xo, Po) -> bool:
    """One EKF predict (ekf.BatchedSlipEKF.predict): ``x̄ = f(x)``, ``P̄ = sym(F P Fᵀ + Q)``."""
    F, FP, T, Z = ekf_work()
    return ekf_predict_into(x, P, tau0, tau1, dt, m, Q, xo, Po, F, FP, T, Z)


@njit
def ekf_predict_into(x, P, tau0, tau1, dt, m, Q, xo, Po, F, FP, T, Z) -> bool:
    """:func:`ekf_predict_one` with its work arrays given (:func:`ekf_work`): no allocation."""
    r, b = m[0], m[1]
    th, wl, wr, il, ir = x[2], x[3], x[4], x[5], x[6]
    kl, kr = 1.0 - il, 1.0 - ir
    v = (kl * wl) * (0.5 * r) + (kr * wr) * (0.5 * r)
    c, s = math.cos(th), math.sin(th)
    dv = (0.5 * r * kl, 0.5 * r * kr, -0.5 * r * wl, -0.5 * r * wr)
    dw = (-r / b * kl, r / b * kr, r / b * wl, -r / b * wr)
    acc0 = (tau0 * m[2] + tau1 * m[4]) * (r / kl)
    acc1 = (tau0 * m[3] + tau1 * m[5]) * (r / kr)
    F[0, 2] = -dt * v * s
    F[1, 2] = dt * v * c
    for k in range(4):
        F[0, 3 + k] = dt * c * dv[k]
        F[1, 3 + k] = dt * s * dv[k]
        F[2, 3 + k] = dt * dw[k]
    F[3, 5] = dt * acc0 / kl
    F[4, 6] = dt * acc1 / kr
    process(x, tau0, tau1, dt, m, xo)
    mul_abt(F, P, Z, FP, False)  # F P
    mul_abt(FP, F, Q, T, True)  # (F P) Fᵀ + Q
    ok = True
    for i in range(NX):
        for j in range(NX):
            Po[i, j] = 0.5 * (T[i, j] + T[j, i])
            ok = ok and math.isfinite(Po[i, j])
    return ok


@njit
def update_work() -> tuple:
    """Work arrays of :func:`update_into`: ``SI``, ``lu`` (5×5), ``perm`` (5,) int64, ``w`` (5,)."""
    return np.empty((NY, NY)), np.empty((NY, NY)), np.empty(NY, dtype=np.int64), np.empty(NY)


@njit
def update_one(x, P, y, R, clip, lo, hi, xo, Po, S, K, nu) -> float:
    """Kalman update of the linear measurement model (kalman.BatchedFilter.update, gate off,
    no mask) into ``xo``, ``Po``, ``S``, ``K``, ``nu``; returns the NIS (NaN where S is singular)."""
    SI, lu, perm, w = update_work()
    return update_into(x, P, y, R, clip, lo, hi, xo, Po, S, K, nu, SI, lu, perm, w)


@njit
def update_into(x, P, y, R, clip, lo, hi, xo, Po, S, K, nu, SI, lu, perm, w) -> float:
    """:func:`update_one` with its work arrays given (:func:`update_work`): no allocation."""
    for i in range(NY):
        for j in range(NY):
            S[i, j] = P[i, j] + R[i, j]
    if not inverse(S, SI, lu, perm):
        return np.nan
    for i in range(NX):  # K = P Hᵀ S⁻¹, sums over m in order: j innermost
        for j in range(NY):
            K[i, j] = 0.0
        for m in range(NY):
            a = P[i, m]
            for j in range(NY):
                K[i, j] += a * SI[m, j]
    for m in range(NY):
        nu[m] = y[m] - x[m]
    nu[2] = math.pi - ((math.pi - nu[2]) % (2.0 * math.pi))  # model.wrap_angle
    nis = 0.0
    for m in range(NY):
        a = 0.0
        for j in range(NY):
            a += SI[m, j] * nu[j]
        w[m] = a
        nis += nu[m] * a
    for i in range(NX):
        a = 0.0
        for m in range(NY):
            a += P[i, m] * w[m]
        xo[i] = x[i] + a
        a0 = a1 = a2 = a3 = a4 = a5 = a6 = 0.0  # Po[i, j] = P[i, j] − Σ_m K[i, m] P[j, m] (m in order)
        for m in range(NY):
            a = K[i, m]
            a0 += a * P[0, m]
            a1 += a * P[1, m]
            a2 += a * P[2, m]
            a3 += a * P[3, m]
            a4 += a * P[4, m]
            a5 += a * P[5, m]
            a6 += a * P[6, m]
        Po[i, 0], Po[i, 1], Po[i, 2], Po[i, 3] = P[i, 0] - a0, P[i, 1] - a1, P[i, 2] - a2, P[i, 3] - a3
        Po[i, 4], Po[i, 5], Po[i, 6] = P[i, 4] - a4, P[i, 5] - a5, P[i, 6] - a6
    if clip:  # the slip bounds: estimate and covariance of the truncated posterior (core/constraints.py)
        project_slip(xo, Po, lo, hi)
    return nis


#: filters per block: the batch kernels loop over blocks (prange), each making its work arrays once
BLOCK = 32


@njit
def chunks(n: int) -> int:
    """How many blocks of about :data:`BLOCK` filters the N filters are cut into (≥ 1)."""
    return max(1, (n + BLOCK - 1) // BLOCK)


def _ukf_predict(x, P, tau, dt, consts, Q):
    """``consts``: the UKF constants (core/jit/layout.py): one array, one argument to dispatch."""
    m, lam, Wm, Wc = consts[0:MODEL_LEN], consts[UKF_LAM], consts[UKF_WM:UKF_WC], consts[UKF_WC:UKF_LEN]
    n = x.shape[0]
    xo, Po = np.empty((n, NX)), np.empty((n, NX, NX))
    sigf = np.empty((n, NS, NX))
    nc = chunks(n)
    bad = 0
    for c in prange(nc):
        A, L, sig, d, e = ukf_work()
        b = 0
        for k in range(c * n // nc, (c + 1) * n // nc):
            if not ukf_predict_into(
                x[k], P[k], tau[k, 0], tau[k, 1], dt, m, lam, Wm, Wc, Q[k], xo[k], Po[k], sigf[k], A, L, sig, d, e
            ):
                b += 1
        bad += b
    return xo, Po, sigf, bad == 0


def _ekf_predict(x, P, tau, dt, m, Q):
    n = x.shape[0]
    xo, Po = np.empty((n, NX)), np.empty((n, NX, NX))
    nc = chunks(n)
    bad = 0
    for c in prange(nc):
        F, FP, T, Z = ekf_work()
        b = 0
        for k in range(c * n // nc, (c + 1) * n // nc):
            if not ekf_predict_into(x[k], P[k], tau[k, 0], tau[k, 1], dt, m, Q[k], xo[k], Po[k], F, FP, T, Z):
                b += 1
        bad += b
    return xo, Po, bad == 0


def _update(x, P, y, R, bounds):
    """``bounds``: the slip limits (core/jit/layout.py): one array, one argument."""
    clip, lo, hi = bounds[LIMIT_CLIP] != 0.0, bounds[LIMIT_LOWER], bounds[LIMIT_UPPER]
    n = x.shape[0]
    xo, Po = np.empty((n, NX)), np.empty((n, NX, NX))
    S, K, nu = np.empty((n, NY, NY)), np.empty((n, NX, NY)), np.empty((n, NY))
    nis = np.empty(n)
    nc = chunks(n)
    bad = 0
    for c in prange(nc):
        SI, lu, perm, w = update_work()
        b = 0
        for k in range(c * n // nc, (c + 1) * n // nc):
            nis[k] = update_into(x[k], P[k], y[k], R[k], clip, lo, hi, xo[k], Po[k], S[k], K[k], nu[k], SI, lu, perm, w)
            if math.isnan(nis[k]):
                b += 1
        bad += b
    return xo, Po, S, K, nu, nis, bad == 0


def _ukf_step(x, P, tau, dt, consts, Q, y, R, bounds, S, K, nu):
    """One UKF predict then update (``_ukf_predict`` then ``_update``, the very same arithmetic)
    in one call: no Python between the two. ``S``, ``K``, ``nu`` (N, 5, 5), (N, 7, 5), (N, 5) are
    written in place (each array returned costs a boxing, ~0.4 µs); ``x``, ``P`` and the NIS are
    new arrays, as the callers may keep them; ``sigmas_f`` is not returned (the predicted
    ``x̄``, ``P̄`` and sigma points are per-block work arrays)."""
    m, lam, Wm, Wc = consts[0:MODEL_LEN], consts[UKF_LAM], consts[UKF_WM:UKF_WC], consts[UKF_WC:UKF_LEN]
    clip, lo, hi = bounds[LIMIT_CLIP] != 0.0, bounds[LIMIT_LOWER], bounds[LIMIT_UPPER]
    n = x.shape[0]
    xo, Po = np.empty((n, NX)), np.empty((n, NX, NX))
    nis = np.empty(n)
    nc = chunks(n)
    bad = 0
    for c in prange(nc):
        xp, Pp, sigf = np.empty(NX), np.empty((NX, NX)), np.empty((NS, NX))
        A, L, sig, d, e = ukf_work()
        SI, lu, perm, w = update_work()
        b = 0
        for k in range(c * n // nc, (c + 1) * n // nc):
            if ukf_predict_into(
                x[k], P[k], tau[k, 0], tau[k, 1], dt, m, lam, Wm, Wc, Q[k], xp, Pp, sigf, A, L, sig, d, e
            ):
                nis[k] = update_into(xp, Pp, y[k], R[k], clip, lo, hi, xo[k], Po[k], S[k], K[k], nu[k], SI, lu, perm, w)
            else:
                nis[k] = np.nan
            if math.isnan(nis[k]):
                b += 1
        bad += b
    return xo, Po, nis, bad == 0


def _ekf_step(x, P, tau, dt, m, Q, y, R, bounds, S, K, nu):
    """One EKF predict then update (``_ekf_predict`` then ``_update``) in one call (as ``_ukf_step``)."""
    clip, lo, hi = bounds[LIMIT_CLIP] != 0.0, bounds[LIMIT_LOWER], bounds[LIMIT_UPPER]
    n = x.shape[0]
    xo, Po = np.empty((n, NX)), np.empty((n, NX, NX))
    nis = np.empty(n)
    nc = chunks(n)
    bad = 0
    for c in prange(nc):
        xp, Pp = np.empty(NX), np.empty((NX, NX))
        F, FP, T, Z = ekf_work()
        SI, lu, perm, w = update_work()
        b = 0
        for k in range(c * n // nc, (c + 1) * n // nc):
            if ekf_predict_into(x[k], P[k], tau[k, 0], tau[k, 1], dt, m, Q[k], xp, Pp, F, FP, T, Z):
                nis[k] = update_into(xp, Pp, y[k], R[k], clip, lo, hi, xo[k], Po[k], S[k], K[k], nu[k], SI, lu, perm, w)
            else:
                nis[k] = np.nan
            if math.isnan(nis[k]):
                b += 1
        bad += b
    return xo, Po, nis, bad == 0


#: serial kernels (small N: no thread start-up) and parallel ones (prange over blocks of filters)
ukf_predict = njit(_ukf_predict)
ekf_predict = njit(_ekf_predict)
update = njit(_update)
ukf_step = njit(_ukf_step)
ekf_step = njit(_ekf_step)
ukf_predict_par = njit(parallel=True)(_ukf_predict)
ekf_predict_par = njit(parallel=True)(_ekf_predict)
update_par = njit(parallel=True)(_update)
ukf_step_par = njit(parallel=True)(_ukf_step)
ekf_step_par = njit(parallel=True)(_ekf_step)
#: from this many filters on, the parallel kernels are used
PARALLEL_FROM = 64
