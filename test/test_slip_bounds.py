"""The slip bounds (core/constraints.py): estimate and covariance of the posterior truncated to them.

- the covariance returned is the second moment of the error about the returned estimate under the
  filter's Gaussian conditioned on the bounds (Monte Carlo, rejection sampling);
- the estimate is the bound for the violating slip and the conditional mean for the others;
- P stays symmetric positive definite and shrinks only along what the bound informs;
- inside the bounds nothing changes, and the compiled kernel (the same source compiled) equals
  the numpy reference to 1e-12.
"""

from __future__ import annotations

import numpy as np
import pytest

from slip_ukf_ros.core import jit
from slip_ukf_ros.core.constraints import project_slip

BOUNDS = (-0.5, 0.95)


def random_problem(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``n`` states whose slips are mostly outside the bounds and random 7×7 covariances."""
    L = rng.normal(size=(n, 7, 7)) * rng.uniform(0.02, 0.6, size=(n, 7, 1))
    P = L @ np.swapaxes(L, 1, 2) + 1e-3 * np.eye(7)
    x = rng.normal(size=(n, 7))
    x[:, 5:7] = rng.uniform(-2.0, 2.5, size=(n, 2))
    return x, P


@pytest.mark.parametrize("violation", [0.05, 0.4, 1.5])
def test_covariance_is_the_error_moment_of_the_conditioned_posterior(violation: float) -> None:
    """One slip below the lower bound by ``violation`` standard deviations (0.05: barely, 1.5: far),
    the other well inside: E[(x − x̃)(x − x̃)ᵀ | bounds] = P̃ within Monte Carlo error."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(7, 7))
    P = A @ A.T * 0.01 + np.diag([1e-3] * 5 + [4e-2, 1e-4])
    x = rng.normal(size=7) * 0.1
    sd = np.sqrt(P[5, 5])
    x[5], x[6] = BOUNDS[0] - violation * sd, 0.3
    xt, Pt = project_slip(x[None].copy(), P[None].copy(), BOUNDS)
    xt, Pt = xt[0], Pt[0]
    assert xt[5] == BOUNDS[0]
    np.testing.assert_allclose(xt[:5], x[:5] + P[:5, 5] * (BOUNDS[0] - x[5]) / P[5, 5], rtol=1e-12)
    draws = rng.multivariate_normal(x, P, size=2_000_000)
    inside = np.all((draws[:, 5:7] >= BOUNDS[0]) & (draws[:, 5:7] <= BOUNDS[1]), axis=1)
    d = draws[inside] - xt
    moment = d.T @ d / len(d)
    scale = np.sqrt(np.outer(np.diag(moment), np.diag(moment)))
    np.testing.assert_allclose(moment / scale, Pt / scale, atol=0.01)
    np.testing.assert_allclose(np.diag(moment), np.diag(Pt), rtol=0.02)


def test_estimate_in_bounds_and_covariance_positive_definite() -> None:
    rng = np.random.default_rng(7)
    x, P = random_problem(rng, 500)
    xt, Pt = project_slip(x.copy(), P.copy(), BOUNDS)
    assert np.all((xt[:, 5:7] >= BOUNDS[0]) & (xt[:, 5:7] <= BOUNDS[1]))
    np.testing.assert_allclose(Pt, np.swapaxes(Pt, 1, 2), atol=1e-14)
    assert np.all(np.linalg.eigvalsh(Pt) > 0)
    assert np.all(np.linalg.eigvalsh(P - Pt) > -1e-12)  # P̃ ≤ P: the bounds only inform
    moved = ~np.all((x[:, 5:7] >= BOUNDS[0]) & (x[:, 5:7] <= BOUNDS[1]), axis=1)
    assert moved.sum() > 400 and np.all(np.abs(xt[~moved] - x[~moved]) == 0)


def test_inside_the_bounds_nothing_changes() -> None:
    rng = np.random.default_rng(3)
    x, P = random_problem(rng, 50)
    x[:, 5:7] = rng.uniform(*BOUNDS, size=(50, 2))
    got = project_slip(x, P, BOUNDS)
    assert got[0] is x and got[1] is P
    assert project_slip(x, P, None)[0] is x


@pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")
def test_compiled_projection_equals_the_reference() -> None:
    from slip_ukf_ros.core.jit.constraints import project_slip as project_one

    rng = np.random.default_rng(5)
    x, P = random_problem(rng, 500)
    x[1, 5] = BOUNDS[0] - 200.0 * np.sqrt(P[1, 5, 5])  # far beyond: the continued fraction's range
    x[0, 5], P[0, 5, 5] = -0.9, -1.0  # not a variance: both clip
    ref_x, ref_P = project_slip(x, P, BOUNDS)
    for n in range(len(x)):
        gx, gP = x[n].copy(), P[n].copy()
        project_one(gx, gP, *BOUNDS)
        np.testing.assert_allclose(gx, ref_x[n], rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(gP, ref_P[n], rtol=1e-12, atol=1e-14)
    assert ref_x[0, 5] == BOUNDS[0]


def test_a_diverged_covariance_projects_without_dividing_by_zero() -> None:
    """A measurement of 1e20 m makes P absurd: the bounds are then a sliver of σ apart, where the
    truncated normal's Z cancels to 0; the projection takes the flat-density limit instead of
    raising (the compiled kernel raised ZeroDivisionError and stopped the estimator node)."""
    x = np.zeros((1, 7))
    x[0, 5], x[0, 6] = 1e18, -3e17
    P = np.eye(7)[None] * 1e40
    xt, Pt = project_slip(x.copy(), P.copy(), BOUNDS)
    assert np.all(np.isfinite(xt)) and np.all(np.isfinite(Pt))
    assert BOUNDS[0] <= xt[0, 5] <= BOUNDS[1] and BOUNDS[0] <= xt[0, 6] <= BOUNDS[1]
    if jit.HAVE_NUMBA:
        from slip_ukf_ros.core.jit.constraints import project_slip as project_one

        gx, gP = x[0].copy(), P[0].copy()
        project_one(gx, gP, *BOUNDS)
        np.testing.assert_allclose(gx, xt[0], rtol=1e-12)
        np.testing.assert_allclose(gP, Pt[0], rtol=1e-12)


def test_a_mean_far_beyond_a_bound_keeps_the_bounds_width() -> None:
    """What a 1e20 m pose makes of the filter: a slip mean ~7e20 beyond the lower bound with a
    modest σ (0.29), the bounds 3.3 σ apart. The standardised bounds a and b round to one float
    there, so the width is passed apart, not taken as b − a (which was 0: the truncated normal's Z
    cancelled to 0, and the compiled kernel raised ZeroDivisionError in the estimator node). m₂ is
    then the far-tail value 2/a², and the compiled projection equals the reference."""
    from slip_ukf_ros.core.constraints import truncated_second_moment

    var, mu = 0.08397630671411146, -7.063498910859936e20  # the node's slip i_L after the 1e20 m pose
    a, w = (0.0 - mu) / np.sqrt(var), 0.95 / np.sqrt(var)
    b = (0.95 - mu) / np.sqrt(var)
    assert b - a == 0.0  # a and b round to one float: b − a is not the width
    assert truncated_second_moment(a, b, w) == pytest.approx(2.0 / a**2, rel=1e-9)
    x, P = np.zeros((1, 7)), np.eye(7)[None] * 0.05
    x[0, 5], P[0, 5, 5] = mu, var
    P[0, 0, 5] = P[0, 5, 0] = 0.01  # a correlated state moves with the projected slip
    xt, Pt = project_slip(x.copy(), P.copy(), (0.0, 0.95))
    assert xt[0, 5] == 0.0 and np.all(np.isfinite(xt)) and np.all(np.isfinite(Pt))
    if jit.HAVE_NUMBA:
        from slip_ukf_ros.core.jit.constraints import project_slip as project_one
        from slip_ukf_ros.core.jit.constraints import truncated_second_moment as compiled_moment

        assert compiled_moment(a, b, w) == pytest.approx(2.0 / a**2, rel=1e-9)
        gx, gP = x[0].copy(), P[0].copy()
        project_one(gx, gP, 0.0, 0.95)
        np.testing.assert_allclose(gx, xt[0], rtol=1e-12)
        np.testing.assert_allclose(gP, Pt[0], rtol=1e-12)
