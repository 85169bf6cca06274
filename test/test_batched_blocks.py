"""The batch kernels cut the N filters into blocks (core/jit/filters.py ``BLOCK``, a prange over
blocks, work arrays made once per block) and, from ``PARALLEL_FROM`` filters on, run predict and
update fused in one parallel call. Every filter of such a batch must get what it gets alone
(N = 1: the serial kernels), whatever block it falls in, and a filter the kernel declines in any
block must send the whole step to the numpy reference, which repairs and counts that filter only.
Serial and parallel kernels compute the same arithmetic (no fastmath), so they are held to
1e-14 relative (measured: 0)."""

from __future__ import annotations

import numpy as np
import pytest

from slip_ukf_ros.core import jit
from slip_ukf_ros.core.ekf import BatchedSlipEKF
from slip_ukf_ros.core.kalman import UKFSettings
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.ukf import BatchedSlipUKF

pytestmark = pytest.mark.skipif(not jit.HAVE_NUMBA, reason="numba not installed")

PARAMS = RobotParams(0.0985, 0.2022, 62.758, 1.6434)


def _batch(cls, n: int, seed: int = 0):
    """N filters with different states, covariances, inputs and measurements (SI units)."""
    rng = np.random.default_rng(seed)
    x0 = np.tile([1.0, 1.0, 0.78, 3.0, 3.0, 0.1, 0.1], (n, 1)) + 0.05 * rng.standard_normal((n, 7))
    G = 0.03 * rng.standard_normal((n, 7, 7))
    P0 = G @ np.swapaxes(G, 1, 2) + 1e-3 * np.eye(7)
    f = cls(PARAMS, UKFSettings(alpha=0.5, slip_bounds=(0.0, 0.3)), x0, P0)
    tau = rng.normal(0.0, 5.0, (n, 2))
    y = x0[:, :5] + 0.01 * rng.standard_normal((n, 5))
    return f, x0, P0, tau, y


@pytest.mark.parametrize("cls", [BatchedSlipUKF, BatchedSlipEKF])
def test_every_filter_of_a_blocked_batch_gets_what_it_gets_alone(cls):
    """N = 97: not a multiple of the block size, above PARALLEL_FROM (parallel fused kernel)."""
    from slip_ukf_ros.core.jit import filters

    n = 97
    assert n >= filters.PARALLEL_FROM and n % filters.BLOCK
    batch, x0, P0, tau, y = _batch(cls, n)
    assert batch.compiled
    alone = [cls(PARAMS, batch.settings, x0[k], P0[k]) for k in range(n)]
    for _ in range(20):
        nis = batch.update(y)
        expect = np.array([a.update(y[k])[0] for k, a in enumerate(alone)])
        np.testing.assert_allclose(nis, expect, rtol=1e-14, atol=0)
        batch.predict(tau, 0.01)
        for k, a in enumerate(alone):
            a.predict(tau[k], 0.01)
    for k, a in enumerate(alone):
        np.testing.assert_allclose(batch.x[k], a.x[0], rtol=1e-14, atol=1e-300)
        np.testing.assert_allclose(batch.P[k], a.P[0], rtol=1e-14, atol=1e-300)
    assert batch.repairs.sum() == 0


@pytest.mark.parametrize("cls", [BatchedSlipUKF, BatchedSlipEKF])
def test_parallel_fused_step_equals_predict_then_update(cls, monkeypatch):
    """The fused parallel step never runs the predict alone; reading the state between predict
    and update (two parallel calls) gives the same numbers."""
    fused, *_ = _batch(cls, 80, seed=1)
    split, x0, P0, tau, y = _batch(cls, 80, seed=1)
    flushes = []
    original = cls._flush
    monkeypatch.setattr(cls, "_flush", lambda self: (flushes.append(self), original(self))[1])
    for step in range(30):
        for f in (fused, split):
            if step:
                f.predict(tau, 0.01)
            if f is split and step:
                split.x  # noqa: B018 - runs the deferred predict alone
            f.update(y)
        np.testing.assert_allclose(fused.x, split.x, rtol=1e-14, atol=0)
        np.testing.assert_allclose(fused.P, split.P, rtol=1e-14, atol=1e-300)
        for name in ("S", "K", "innovation", "nis"):
            np.testing.assert_allclose(getattr(fused, name), getattr(split, name), rtol=1e-14, atol=0)
    assert not any(f is fused for f in flushes) and sum(f is split for f in flushes) == 29


@pytest.mark.parametrize("cls", [BatchedSlipUKF, BatchedSlipEKF])
def test_a_declined_filter_in_a_late_block_falls_back_and_is_counted(cls):
    """Filter 90 (the third block) not positive definite: the parallel fused step declines, the
    reference runs the step, repairs that filter once and no other; the rest match the reference."""
    fast, x0, P0, tau, y = _batch(cls, 96, seed=2)
    ref, *_ = _batch(cls, 96, seed=2)
    ref.compiled = False
    for f in (fast, ref):
        f.update(y)
        P = f.P.copy()
        P[90] = -np.eye(7) if cls is BatchedSlipUKF else np.full((7, 7), np.nan)
        f.P = P
        f.predict(tau, 0.01)
        f.update(y)
    if cls is BatchedSlipUKF:
        assert fast.repairs[90] == ref.repairs[90] == 1 and fast.repairs.sum() == 1
    ok = np.ones(96, dtype=bool)
    ok[90] = False
    np.testing.assert_allclose(fast.x[ok], ref.x[ok], rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(fast.P[ok], ref.P[ok], rtol=1e-9, atol=1e-15 * np.abs(ref.P[ok]).max())
