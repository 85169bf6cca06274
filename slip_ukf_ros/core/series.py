"""A whole measurement series through N filters in one compiled call (re-estimation, tuning).

The :class:`~slip_ukf_ros.core.engine.StepEngine` fed in stamp order with one full measurement
per step (what ``analysis/reestimate.run_batch`` does) reduces, in the common case, to a fixed
schedule: step k predicts ``count[k]`` times by ``h[k]`` seconds under the model force ``tau[k]``
(N) in force since t_{k−1} (none at k = 0), then updates with all five rows of ``y[k]`` (slip
bounds imposed as core/constraints.py does).
:func:`schedule` derives that schedule from the stamps and torques exactly as the engine's
``_predict`` does (or says the series is not of that kind: a torque stamped strictly between
two steps splits the interval), and :func:`run_series` runs it in the kernel of
``core/jit/series.py`` — ``ukf_predict_one``/``ekf_predict_one`` then ``update_one``, the very
calls of the fused step — without Python between the steps (~30 µs of engine bookkeeping a step).

Where a kernel cannot decide (a covariance to repair, a singular S, NaN) :func:`run_series`
returns None and the caller runs the engine, which repairs and counts: the results are those of
the engine's compiled path (tests: test/test_speed_reestimate.py, to 1e-12 relative).
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.compiled import CompiledFilter
from slip_ukf_ros.core.engine import substeps


def schedule(
    stamp_ns: np.ndarray, torque_ns: np.ndarray, torques: np.ndarray, dt: float, r: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(tau (K, 2) N, count (K,), h (K,) s)`` of the measurement stamps ``stamp_ns`` (K,
    increasing, ns) with axle torque pairs ``torques`` (M, 2) N·m stamped ``torque_ns`` (M,
    sorted; the last of equal stamps wins, as ``StepEngine.add_torque`` replaces), wheel radius
    ``r`` (m); None where a torque is stamped strictly inside an interval."""
    stamp_ns = np.asarray(stamp_ns, dtype=np.int64)
    torque_ns = np.asarray(torque_ns, dtype=np.int64)
    a, b = stamp_ns[:-1], stamp_ns[1:]
    i = np.searchsorted(torque_ns, a, side="right")
    if np.any(np.searchsorted(torque_ns, b, side="left") > i):
        return None
    dt = float(dt)
    dt_ns = int(round(dt * 1e9))
    length = b - a
    plan = [substeps(int(n), dt_ns, dt) for n in length]  # the engine's rule, one interval at a time
    count = np.array([m for m, _ in plan], dtype=np.int64)
    h = np.array([step for _, step in plan], dtype=float)
    axle = np.zeros((len(a), 2))
    ok = i > 0
    axle[ok] = np.asarray(torques, dtype=float).reshape(-1, 2)[i[ok] - 1]
    K = len(stamp_ns)
    tau, counts, hs = np.zeros((K, 2)), np.zeros(K, dtype=np.int64), np.zeros(K)
    tau[1:], counts[1:], hs[1:] = axle / r, count, h  # = model.model_force(params, axle)
    return tau, counts, hs


def run_series(
    batch: CompiledFilter, y: np.ndarray, tau: np.ndarray, count: np.ndarray, h: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """``(x (K, N, 7), P (K, N, 7, 7), NIS (K, N))`` of the compiled UKF or EKF batch ``batch``
    (:class:`~slip_ukf_ros.core.kalman.CompiledFilter`, not yet stepped, ``compiled`` True, no NIS
    gate) over measurements ``y`` (K, 5) with the :func:`schedule` ``tau, count, h``; the batch is
    left at the last step. None where a kernel could not take a step (the batch is unchanged)."""
    from slip_ukf_ros.core.jit import series
    from slip_ukf_ros.core.jit.filters import PARALLEL_FROM
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    plan, upd = batch.predict_plan(), batch.update_plan()
    x0, P0 = np.ascontiguousarray(batch.x, dtype=float), np.ascontiguousarray(batch.P, dtype=float)
    K, N = len(y), len(x0)
    n = x0.shape[1]
    X, Ps, nis = np.empty((K, N, n)), np.empty((K, N, n, n)), np.empty((K, N))
    failed = np.empty(N, dtype=np.int64)
    kernel = series.series_par if N >= PARALLEL_FROM else series.series
    kernel(
        isinstance(batch, BatchedSlipUKF),
        x0,
        P0,
        np.ascontiguousarray(tau, dtype=float),
        np.ascontiguousarray(count, dtype=np.int64),
        np.ascontiguousarray(h, dtype=float),
        plan.consts,
        plan.Q,
        np.ascontiguousarray(y, dtype=float),
        upd.R,
        upd.limits,
        X,
        Ps,
        nis,
        failed,
    )
    if (failed < K).any():
        return None
    batch.x, batch.P = X[-1].copy(), Ps[-1].copy()
    return X, Ps, nis
