"""Figures of merit of a run (SPEC §8), computed from plain arrays so that in-process runs and
recorded bags are scored by the same code.

- ``‖e‖`` is the Euclidean norm of the robot-frame tracking error ``(e1, e2, e3)`` (m and rad mixed,
  as in the report's ``‖e_d‖``);
- slip RMSE per wheel is taken where the true slip ratio is defined, over the whole run and from
  the first onset of slip (the first time the true slip exceeds ``onset_threshold``);
- NEES/NIS averages come with the two-sided 95 % band of the χ² distribution of the average
  (Wilson–Hilferty approximation of the χ² quantiles, accurate to < 1 % for ν ≥ 5).
"""

from __future__ import annotations

import numpy as np

from slip_ukf_ros.core.angles import wrap_angle

Z_975 = 1.959963984540054  # standard normal 97.5 % quantile


def chi2_quantile(p_z: float, dof: float) -> float:
    """χ² quantile for the standard-normal quantile ``p_z`` (e.g. ±1.96) by Wilson–Hilferty."""
    c = 2.0 / (9.0 * dof)
    return float(dof * (1.0 - c + p_z * np.sqrt(c)) ** 3)


def average_chi2_band(dof: int, samples: int) -> tuple[float, float]:
    """95 % band of the average of ``samples`` independent χ²(dof) values."""
    total = dof * samples
    return chi2_quantile(-Z_975, total) / samples, chi2_quantile(Z_975, total) / samples


def error_norm_stats(e: np.ndarray) -> dict[str, float]:
    """Mean, max, final and RMS of ``‖e‖`` over the rows of ``e`` ``(N, 3)``."""
    norm = np.linalg.norm(e, axis=1)
    return {
        "mean": float(norm.mean()),
        "max": float(norm.max()),
        "final": float(norm[-1]),
        "rms": float(np.sqrt(np.mean(norm**2))),
    }


def _rmse(err: np.ndarray) -> float | None:
    return float(np.sqrt(np.mean(err**2))) if err.size else None


def slip_scores(
    slip_est: np.ndarray, slip_true: np.ndarray, valid: np.ndarray, onset_threshold: float = 0.01
) -> dict[str, dict[str, float | None]]:
    """Slip RMSE per wheel (whole run and after onset), mean estimate, mean and RMS of the truth
    (the latter is the slip RMSE of assuming no slip, i_e = 0)."""
    rmse: dict[str, float | None] = {}
    est_mean: dict[str, float | None] = {}
    true_mean: dict[str, float | None] = {}
    true_rms: dict[str, float | None] = {}
    for k, side in enumerate(("left", "right")):
        ok = valid[:, k] & np.isfinite(slip_true[:, k])
        err = slip_est[ok, k] - slip_true[ok, k]
        rmse[side] = _rmse(err)
        onset = np.flatnonzero(ok & (slip_true[:, k] > onset_threshold))
        after = ok & (np.arange(len(ok)) >= (onset[0] if onset.size else len(ok)))
        rmse[f"{side}_after_onset"] = _rmse(slip_est[after, k] - slip_true[after, k]) if after.sum() > 1 else None
        est_mean[side] = float(slip_est[:, k].mean())
        true_mean[side] = float(slip_true[ok, k].mean()) if ok.any() else None
        true_rms[side] = _rmse(slip_true[ok, k])
    return {"slip_rmse": rmse, "slip_estimate_mean": est_mean, "true_slip_mean": true_mean, "true_slip_rms": true_rms}


def torque_peaks(t: np.ndarray, axle: np.ndarray, startup_window: float = 2.0) -> dict[str, float]:
    """Peak ``|τ|`` (axle, N·m) over the run and over the first ``startup_window`` seconds."""
    mag = np.abs(axle).max(axis=1)
    start = t <= t[0] + startup_window
    return {"peak": float(mag.max()), "startup_peak": float(mag[start].max())}


def nees(x_est: np.ndarray, P: np.ndarray, x_true: np.ndarray, theta_index: int = 2) -> np.ndarray:
    """Normalised estimation error squared per row; NaN where the truth has NaN."""
    d = x_est - x_true
    d[:, theta_index] = wrap_angle(d[:, theta_index])
    ok = np.all(np.isfinite(d), axis=1)
    out = np.full(len(d), np.nan)
    out[ok] = np.einsum("ni,ni->n", d[ok], np.linalg.solve(P[ok], d[ok][..., None])[..., 0])
    return out


def consistency(nees_values: np.ndarray, nis_values: np.ndarray, n_state: int = 7, n_meas: int = 5) -> dict:
    """ANEES, ANIS and the 95 % bands of their averages (finite samples only)."""
    nees_ok = nees_values[np.isfinite(nees_values)]
    nis_ok = nis_values[np.isfinite(nis_values)]
    return {
        "anees": float(nees_ok.mean()) if nees_ok.size else None,
        "anis": float(nis_ok.mean()) if nis_ok.size else None,
        "nees_bounds": list(average_chi2_band(n_state, max(nees_ok.size, 1))),
        "nis_bounds": list(average_chi2_band(n_meas, max(nis_ok.size, 1))),
        "nis_step_bounds": [chi2_quantile(-Z_975, n_meas), chi2_quantile(Z_975, n_meas)],
        "nis_fraction_in_step_bounds": float(
            np.mean((nis_ok >= chi2_quantile(-Z_975, n_meas)) & (nis_ok <= chi2_quantile(Z_975, n_meas)))
        )
        if nis_ok.size
        else None,
    }
