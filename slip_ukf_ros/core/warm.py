"""Compile (or load from the cache) every kernel of core/jit by calling it once on small arrays,
through the filters, controller and loops that call them (so with the argument types they pass).
``python -m slip_ukf_ros.core.jit`` runs it."""

from __future__ import annotations

import numpy as np


def defer_filter_warmup() -> None:
    """For a command that steps its filters through whole-run kernels (core/series.py,
    core/closed_loop.py): building a filter then does not load the per-step filter kernels
    (``CompiledFilter`` loads them with its first filter of a class, ~0.3 s at start-up); a fall-back
    to the per-step path loads them at its first step instead."""
    from slip_ukf_ros.core.compiled import CompiledFilter
    from slip_ukf_ros.core.ekf import BatchedSlipEKF
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    CompiledFilter.defer_warmup((BatchedSlipUKF, BatchedSlipEKF))


def _batches():
    """``(name, batch)`` for every batch shape whose kernels run: N = 1; a few filters sharing Q, R
    (a non-contiguous broadcast: another signature); the parallel kernels with shared and with
    per-filter Q, R (re-estimation grids); each for the UKF and the EKF, compiled, not yet stepped."""
    from slip_ukf_ros.core.ekf import BatchedSlipEKF
    from slip_ukf_ros.core.jit import filters
    from slip_ukf_ros.core.kalman import FilterSettings
    from slip_ukf_ros.core.model import RobotParams
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    params = RobotParams(0.1, 0.4, 30.0, 1.5)
    for n, per_filter in ((1, False), (2, False), (filters.PARALLEL_FROM, False), (filters.PARALLEL_FROM, True)):
        for cls in (BatchedSlipUKF, BatchedSlipEKF):
            f = cls(params, FilterSettings(), np.zeros((n, 7)), np.tile(np.eye(7), (n, 1, 1)))
            f.compiled = True
            if per_filter:
                f.Q, f.R = np.tile(f.Q, (n, 1, 1)), np.tile(f.R, (n, 1, 1))
            yield f"{cls.__name__}[{n}{', per-filter Q, R' if per_filter else ''}]", f


def _step_kernels() -> list[str]:
    """The per-step filter kernels (predict, update, the fused step) of every batch shape."""
    done = []
    for name, f in _batches():
        f.update(np.zeros(5))  # the update alone (a first step)
        f.predict(np.ones(2), 0.01)
        f.update(np.zeros(5))  # predict and update fused
        f.predict(np.ones(2), 0.01)
        f.x  # noqa: B018 - reading the state runs the deferred predict alone
        done.append(name)
    from slip_ukf_ros.core.fusion import warm_kernels
    from slip_ukf_ros.core.model import RobotParams

    return done + warm_kernels(RobotParams(0.1, 0.4, 30.0, 1.5))


def _whole_run_kernels() -> list[str]:
    """The kernels that run a whole series or loop in one call (re-estimation series of every batch
    shape, the fused closed loop) and the plant's and controller's step; no per-step filter kernel
    (their warm-up deferred), so this group and :func:`_step_kernels` compile apart."""
    defer_filter_warmup()
    done = []
    for name, f in _batches():
        _series(f)
        done.append(f"series of {name}")
    return done + _loop_kernels() + _fused_kernel()


def _series(f) -> None:
    """The whole-series kernel (core/series.py) on the filter's own Q, R (shared or per filter)."""
    from slip_ukf_ros.core.series import run_series, schedule

    plan = schedule(np.array([0, 10_000_000]), np.array([0]), np.ones((1, 2)), 0.01, 0.1)
    run_series(f, np.zeros((2, 5)), *plan)


def _loop_kernels() -> list[str]:
    """The plant's RK4 with the argument types plants/ode.py passes (no import of plants/:
    core/ sits below it), and the controller through BacksteppingController."""
    from slip_ukf_ros.core.control import LAWS, BacksteppingController, Gains
    from slip_ukf_ros.core.jit.plant import rk4
    from slip_ukf_ros.core.model import RobotParams

    params = RobotParams(0.1, 0.4, 30.0, 1.5)
    rk4(np.zeros(5), 1.0, 1.0, 0.0, 0.0, 0.01, np.ones(6))  # (state, τ, slip, dt, model constants)
    for law in LAWS:
        c = BacksteppingController(Gains(), law)
        c.compiled = True
        c.compute(params, np.zeros(3), np.zeros(2), np.zeros(2), np.ones(3), 0.5, 0.1)
    return ["rk4 (OdePlant)", "BacksteppingController"]


def _fused_kernel() -> list[str]:
    """The fused closed loop of ``slip-ukf-sim`` (core/closed_loop.py) through ``run_fused``,
    so with the argument types it passes (one signature for the UKF and the EKF)."""
    from slip_ukf_ros.core.closed_loop import OdeInputs, run_fused
    from slip_ukf_ros.core.control import BacksteppingController, Gains
    from slip_ukf_ros.core.kalman import FilterSettings
    from slip_ukf_ros.core.loop import ControllerStep, EstimatorStep
    from slip_ukf_ros.core.model import RobotParams
    from slip_ukf_ros.core.profiles import PiecewiseLinear
    from slip_ukf_ros.core.trajectory import make_reference
    from slip_ukf_ros.core.ukf import SlipUKF

    params = RobotParams(0.1, 0.4, 30.0, 1.5)
    still = PiecewiseLinear((0.0,), (0.0,))
    plant = OdeInputs(params, 0.01, np.zeros(5), np.zeros(5), np.random.default_rng(0), still, still, np.inf)
    control = ControllerStep(BacksteppingController(Gains()), make_reference("line", 0.1, 0.0, 1.0, np.zeros(3)))
    run_fused(plant, EstimatorStep(SlipUKF(params, FilterSettings(), np.zeros(7), np.eye(7)), 0.01), control, 2)
    return ["closed loop (slip-ukf-sim)"]


#: two groups that share only callees (each about half of the 49 s serial compile here)
GROUPS = (_step_kernels, _whole_run_kernels)


def compile_all() -> list[str]:
    """Names of what was compiled; every kernel's signature used at run time is covered."""
    return [name for group in GROUPS for name in group()]


def compile_group(index: int, lock: str) -> list[str]:
    """``GROUPS[index]`` in a process of its own, numba's cache updates serialised by ``lock``
    (:func:`lock_cache_saves`); what ``python -m slip_ukf_ros.core.jit`` runs in each worker."""
    if not lock_cache_saves(lock):
        raise RuntimeError("numba's cache index cannot be locked here: compile serially")
    return GROUPS[index]()


def lock_cache_saves(lock: str) -> bool:
    """Make numba's cache writes safe for processes compiling at once: an ``flock`` on the file
    ``lock`` around ``IndexDataCacheFile.save``, whose read-modify-write of a function's index is not
    atomic (two processes saving different signatures of one function at once could leave one key
    pointing at the other's machine code). False, nothing changed, without flock or that method."""
    from slip_ukf_ros.core import jit

    try:
        import fcntl

        jit.numba_module()
        from numba.core import caching

        save = caching.IndexDataCacheFile.save
    except (ImportError, AttributeError):
        return False

    def locked_save(self, key, data) -> None:
        with open(lock, "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)  # released when the file closes
            save(self, key, data)

    caching.IndexDataCacheFile.save = locked_save
    return True
