"""Slip bounds as a state constraint: projected estimate, covariance of the truncated posterior.

The filter's slips must stay in ``[lo, hi]`` (``estimator.slip_bounds``). Where an update leaves a
slip ``s_j`` (mean μ, variance σ² = P_jj) outside, say below ``lo``, the filter's Gaussian is
conditioned on the bound being true, i.e. truncated to ``lo ≤ s_j ≤ hi`` (D. Simon and D. L. Simon,
"Constrained Kalman filtering via density function truncation for turbofan engine health
estimation", Int. J. Systems Science 41(2):159–171, 2010; D. Simon, "Kalman filtering with state
constraints: a survey of linear and nonlinear algorithms", IET Control Theory & Applications
4(8):1303–1318, 2010), and:

- the **estimate** is the most probable point of that posterior: ``s_j = lo``, and every other
  state at its conditional mean given it, ``x̃ = x̂ + P_{·j} (lo − μ)/σ²`` (Simon's estimate
  projection with weight W = P⁻¹ for the one active bound). Unlike clipping ``s_j`` alone, the
  states correlated with it (the wheel speeds, chiefly) move with it;
- the **covariance** is the expected squared error about that estimate under the truncated
  posterior, ``P̃ = P − P_{·j} P_{j·} (1 − m₂)/σ²``, with ``m₂ = E[(s_j − lo)²]/σ²`` of the
  truncated normal (:func:`truncated_second_moment`): 1 when the mean sits on the bound (nothing
  is learnt), → 2σ²/(lo − μ)² when it is far beyond it (the bound says much). So P stays the MSE
  of the reported estimate, it shrinks where the bound informs, and a bound that holds step after
  step does not push the correlated states again and again through a covariance that ignored it.

Clipping alone (the former rule) moved the slip and kept P: neither the estimate nor the
covariance of the conditioned posterior. Simon's equality-constraint covariance
``P − P Dᵀ(DPDᵀ)⁻¹DP`` (m₂ = 0) would claim zero variance at the bound, which an inequality does
not give, and makes P singular. The two slips are treated one at a time (left, then right, twice:
Simon & Simon's sequential constraints), then kept exactly inside the bounds; where σ² is not
positive and finite the slip is clipped as before. Inside the bounds nothing changes, bit for bit.

:func:`project_one` is the scalar body; the numpy reference (:func:`project_slip`) and the
compiled kernels (``core/jit/constraints.py`` compiles this very function) both run it.
"""

from __future__ import annotations

import math

import numpy as np

SLIP = slice(5, 7)
_SQRT2 = math.sqrt(2.0)
_INV_SQRT_2PI = 1.0 / math.sqrt(2.0 * math.pi)
_CF_FROM = 3.0  # from this α on, Mills' ratio by its continued fraction (erfc loses accuracy)
_CF_TERMS = 60
#: bounds closer than this many σ: the truncated density is taken as flat (E[(z − a)²] = w²/3)
_NARROW = 1e-6


def continued_fraction(a: float, first: int) -> float:
    """Tail ``first/(a + (first+1)/(a + (first+2)/(a + …)))`` of Laplace's continued fraction for
    Mills' ratio, ``Q(a)/φ(a) = 1/(a + continued_fraction(a, 1))``; a ≥ 3, where it converges fast."""
    t = 0.0
    for k in range(first + _CF_TERMS, first - 1, -1):
        t = k / (a + t)
    return t


def mills(a: float) -> float:
    """Mills' ratio ``Q(a)/φ(a)`` (Q the standard normal upper tail), a ≥ 0."""
    if a < _CF_FROM:
        return 0.5 * math.erfc(a / _SQRT2) / (_INV_SQRT_2PI * math.exp(-0.5 * a * a))
    return 1.0 / (a + continued_fraction(a, 1))


def truncated_second_moment(a: float, b: float, width: float) -> float:
    """``E[(z − a)²]`` for a standard normal z truncated to ``[a, b]``, 0 ≤ a < b (b may be inf),
    ``width`` = b − a computed apart (the bounds' distance in σ); in [0, 1]. Written without
    cancellation where the far bound does not matter. With the mean ~10²⁰ σ beyond a bound (a
    1e20 m pose fed to the filter) a and b round to one float and ``b − a`` is 0, not the width:
    the width given is used there (everywhere else ``b − a``, as it always was)."""
    w = b - a
    if not w > 0.5 * width:  # the width lost to rounding: a and b of 1e20 or so
        w = width
    if w < _NARROW:  # the bounds a sliver of σ apart (a diverged P): the density is flat over [a, b]
        return min(1.0, w * w / 3.0)
    rho = math.exp(-0.5 * w * (a + b)) if math.isfinite(b) else 0.0  # φ(b)/φ(a)
    if rho == 0.0 and a >= _CF_FROM:
        r = continued_fraction(a, 2)  # E[(z − a)²] = 1 + a² − a/M(a) = r/(a + r) exactly, no cancellation
        return r / (a + r)
    # 1 + a² − (a·φ(a) + (b − 2a)·φ(b))/Z, scaled by φ(a); Z = Q(a) − Q(b)
    z = mills(a) - (mills(b) * rho if rho > 0.0 else 0.0)
    if not z > 0.0:  # Z lost to cancellation: as narrow as above
        return min(1.0, w * w / 3.0)
    m2 = 1.0 + a * a - (a + ((b - 2.0 * a) * rho if rho > 0.0 else 0.0)) / z
    return min(1.0, max(0.0, m2))


def project_one(x: np.ndarray, P: np.ndarray, lo: float, hi: float) -> None:
    """Impose ``lo ≤ x[5], x[6] ≤ hi`` on one state ``x`` (n,) and covariance ``P`` (n×n), in place
    (module docstring). NaN slips are left as they are (the callers detect a diverged filter)."""
    for _ in range(2):
        for j in (5, 6):
            mu = x[j]
            if (mu >= lo and mu <= hi) or not math.isfinite(mu):
                continue
            var = P[j, j]
            if not (var > 0.0 and math.isfinite(var)):
                x[j] = min(max(mu, lo), hi)
                continue
            sd = math.sqrt(var)
            if mu < lo:
                bound, a, b = lo, (lo - mu) / sd, (hi - mu) / sd
            else:
                bound, a, b = hi, (mu - hi) / sd, (mu - lo) / sd
            keep = truncated_second_moment(a, b, (hi - lo) / sd)
            gain = (bound - mu) / var
            shrink = (1.0 - keep) / var
            col = P[j].copy()  # P_{j·} = P_{·j}ᵀ before the change
            n = len(x)  # 7, or with further states (load, fusion) that move with the slip too
            for i in range(n):
                x[i] = x[i] + col[i] * gain
            for i in range(n):  # P − P_{·j} P_{j·} (1 − m₂)/σ²
                pij = col[i] * shrink
                for k in range(n):
                    P[i, k] = P[i, k] - pij * col[k]
            x[j] = bound
    for j in (5, 6):
        if math.isfinite(x[j]):
            x[j] = min(max(x[j], lo), hi)


def project_slip(x: np.ndarray, P: np.ndarray, bounds: tuple[float, float] | None) -> tuple[np.ndarray, np.ndarray]:
    """``(x, P)`` of N filters (``(N, 7)``, ``(N, 7, 7)``) with the slip bounds imposed on each that
    left them (:func:`project_one`); the same arrays when nothing moved, else new ones."""
    if bounds is None:
        return x, P
    lo, hi = float(bounds[0]), float(bounds[1])
    s = x[:, SLIP]
    out = np.flatnonzero(~((s >= lo) & (s <= hi)).all(axis=1) & np.isfinite(s).all(axis=1))
    if not out.size:
        return x, P
    x, P = x.copy(), P.copy()
    for n in out.tolist():
        project_one(x[n], P[n], lo, hi)
    return x, P
