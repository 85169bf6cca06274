"""Compile (or load from the cache) every kernel by calling it once on small arrays."""

from __future__ import annotations

import numpy as np


def _filter_kernels() -> list[str]:
    from slip_ukf_ros.core.ekf import BatchedSlipEKF
    from slip_ukf_ros.core.jit import filters
    from slip_ukf_ros.core.model import RobotParams
    from slip_ukf_ros.core.ukf import BatchedSlipUKF, FilterSettings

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
            f.predict(np.ones(2), 0.01)
            f.update(np.zeros(5))
            done.append(f"{cls.__name__}[{n}{', per-filter Q, R' if per_filter else ''}]")
    return done


def _loop_kernels() -> list[str]:
    from slip_ukf_ros.core.control import LAWS, BacksteppingController, Gains
    from slip_ukf_ros.core.model import RobotParams
    from slip_ukf_ros.core.profiles import PiecewiseLinear
    from slip_ukf_ros.plants.ode import OdePlant

    params = RobotParams(0.1, 0.4, 30.0, 1.5)
    plant = OdePlant(params, 0.01, PiecewiseLinear((0.0,), (0.0,)), PiecewiseLinear((0.0,), (0.0,)),
                     np.zeros(5), np.random.default_rng(0), np.zeros(3))
    plant.compiled = True
    plant.step(np.ones(2))
    for law in LAWS:
        c = BacksteppingController(Gains(), law)
        c.compiled = True
        c.compute(params, np.zeros(3), np.zeros(2), np.zeros(2), np.ones(3), 0.5, 0.1)
    return ["OdePlant", "BacksteppingController"]


def compile_all() -> list[str]:
    """Names of what was compiled; every kernel's signature used at run time is covered."""
    return _filter_kernels() + _loop_kernels()
