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
    for n in (1, filters.PARALLEL_FROM):
        for cls in (BatchedSlipUKF, BatchedSlipEKF):
            f = cls(params, FilterSettings(), np.zeros((n, 7)), np.tile(np.eye(7), (n, 1, 1)))
            f.compiled = True
            f.predict(np.ones(2), 0.01)
            f.update(np.zeros(5))
            done.append(f"{cls.__name__}[{n}]")
    return done


def compile_all() -> list[str]:
    """Names of what was compiled; every kernel's signature used at run time is covered."""
    return _filter_kernels()
