"""The metrics.json figures of merit (CONTRACT.md) from the time series of one run."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from slip_ukf_ros.core import metrics
from slip_ukf_ros.core.control import tracking_error


@dataclass
class RunSeries:
    """Aligned time series, one row per control step (what a bag or an in-process log holds).

    ``x_true`` is the true 7-state (pose, wheel speeds, slip) with NaN where the slip is masked;
    its slip is the estimator's i = (rω − v)/(rω) (core/slip.py), as every plant reports it.
    ``nis_dof`` the rows each step's update measured (None: all five at every step).
    ``update_nis``: (NIS, rows) of every update where a step makes several (the fused estimator:
    each reading its own update); None: ``nis`` and ``nis_dof``, one per step.
    """

    t: np.ndarray
    reference_pose: np.ndarray
    pose: np.ndarray
    x_hat: np.ndarray
    P: np.ndarray
    x_true: np.ndarray
    nis: np.ndarray
    axle: np.ndarray
    nis_dof: np.ndarray | None = None
    update_nis: tuple[np.ndarray, np.ndarray] | None = None


def score(series: RunSeries, startup_window: float = 2.0, steady_from: float | None = None) -> dict:
    """Tracking error of the TRUE pose against the reference, slip scores, torque peaks, NEES/NIS.

    ``steady_from`` (s), if given, adds slip means over ``t ≥ steady_from`` ("steady part").
    """
    e = tracking_error(series.pose, series.reference_pose)
    slip_true = series.x_true[:, 5:7]
    valid = np.isfinite(slip_true)
    out = {"tracking_error": metrics.error_norm_stats(e)}
    out.update(metrics.slip_scores(series.x_hat[:, 5:7], np.nan_to_num(slip_true), valid))
    out["torque"] = metrics.torque_peaks(series.t, series.axle, startup_window)
    nis, dof = series.update_nis or (series.nis, series.nis_dof)
    out["consistency"] = metrics.consistency(metrics.nees(series.x_hat, series.P, series.x_true), nis, nis_dof=dof)
    if steady_from is not None:
        steady = series.t >= steady_from
        out["steady"] = {
            "from_s": steady_from,
            "slip_estimate_mean": _side_means(series.x_hat[steady, 5:7], np.ones_like(valid[steady])),
            "slip_estimate_sigma": _side_means(
                np.sqrt(np.maximum(series.P[steady][:, [5, 6], [5, 6]], 0.0)), np.ones_like(valid[steady])
            ),
            "true_slip_mean": _side_means(slip_true[steady], valid[steady]),
        }
    return out


def _side_means(values: np.ndarray, valid: np.ndarray) -> dict[str, float | None]:
    return {
        side: (float(values[valid[:, k], k].mean()) if valid[:, k].any() else None)
        for k, side in enumerate(("left", "right"))
    }
