"""Compile (or load from the cache) every kernel by calling it once on small arrays."""

from __future__ import annotations

import numpy as np


def defer_filter_warmup() -> None:
    """For a command that steps its filters through whole-run kernels (core/jit/series.py,
    core/jit/closed_loop.py): building a filter then does not load the per-step filter kernels
    (``CompiledFilter`` loads them with its first filter of a class, ~0.3 s at start-up); a fall-back
    to the per-step path loads them at its first step instead."""
    from slip_ukf_ros.core.ekf import BatchedSlipEKF
    from slip_ukf_ros.core.kalman import CompiledFilter
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    CompiledFilter._warmed.update((BatchedSlipUKF, BatchedSlipEKF))


def _filter_kernels() -> list[str]:
    from slip_ukf_ros.core.ekf import BatchedSlipEKF
    from slip_ukf_ros.core.jit import filters
    from slip_ukf_ros.core.kalman import FilterSettings
    from slip_ukf_ros.core.model import RobotParams
    from slip_ukf_ros.core.ukf import BatchedSlipUKF

    params = RobotParams(0.1, 0.4, 30.0, 1.5)
    done = []
    # N = 1; a few filters sharing Q, R (a non-contiguous broadcast: another signature); the
    # parallel kernels with shared and with per-filter Q, R (re-estimation grids)
    for n, per_filter in ((1, False), (2, False), (filters.PARALLEL_FROM, False), (filters.PARALLEL_FROM, True)):
        for cls in (BatchedSlipUKF, BatchedSlipEKF):
            f = cls(params, FilterSettings(), np.zeros((n, 7)), np.tile(np.eye(7), (n, 1, 1)))
            f.compiled = True
            if per_filter:
                f.Q, f.R = np.tile(f.Q, (n, 1, 1)), np.tile(f.R, (n, 1, 1))
            f.update(np.zeros(5))  # the update alone (a first step)
            f.predict(np.ones(2), 0.01)
            f.update(np.zeros(5))  # predict and update fused
            f.predict(np.ones(2), 0.01)
            f.x  # noqa: B018 - reading the state runs the deferred predict alone
            _series(f)
            done.append(f"{cls.__name__}[{n}{', per-filter Q, R' if per_filter else ''}]")
    return done


def _series(f) -> None:
    """The whole-series kernel (core/jit/series.py) on the filter's own Q, R (shared or per filter)."""
    from slip_ukf_ros.core.jit.series import run_series, schedule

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
    """The fused closed loop of ``slip-ukf-sim`` (core/jit/closed_loop.py) through ``run_fused``,
    so with the argument types it passes (one signature for the UKF and the EKF)."""
    from slip_ukf_ros.core.control import BacksteppingController, Gains
    from slip_ukf_ros.core.jit.closed_loop import OdeInputs, run_fused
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


def compile_all() -> list[str]:
    """Names of what was compiled; every kernel's signature used at run time is covered."""
    return _filter_kernels() + _loop_kernels() + _fused_kernel()
