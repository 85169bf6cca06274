"""A diverged filter in a batch: its singular innovation covariance must not raise for the batch.

Seen in the node suite (test_faults_launch's physics blow-up): the estimator fed by an unstable
loop reached an exactly singular S and numpy's ``inv`` raised LinAlgError, killing the node
before the plant reported its blow-up. Now that filter's update is NaN (the node re-initialises
on a non-finite state and says so) while every other filter of the batch updates as before.
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.kalman import N_MEAS, N_STATE, FilterSettings
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.ukf import BatchedSlipUKF


def test_singular_innovation_covariance_gives_nan_for_that_filter_only() -> None:
    params = RobotParams(r=0.0985, b=0.2022, m=62.758, I=1.6434)
    settings = FilterSettings(R=np.zeros((N_MEAS, N_MEAS)))  # no measurement noise: S = H P Hᵀ
    x0 = np.tile(np.array([1.0, 1.0, 0.5, 0.1, 0.1, 0.0, 0.0]), (2, 1))
    P0 = np.stack([np.eye(N_STATE), np.zeros((N_STATE, N_STATE))])  # filter 1: S = 0, singular
    batch = BatchedSlipUKF(params, settings, x0, P0)
    alone = BatchedSlipUKF(params, settings, x0[:1], P0[:1])
    y = np.array([1.01, 0.99, 0.52, 0.12, 0.09])
    nis = batch.update(np.tile(y, (2, 1)))
    nis_alone = alone.update(y[None])
    assert np.isnan(nis[1]) and not np.all(np.isfinite(batch.x[1]))
    np.testing.assert_allclose(batch.x[0], alone.x[0], rtol=1e-12, atol=1e-15)  # the healthy one
    np.testing.assert_allclose(nis[0], nis_alone[0], rtol=1e-12)
