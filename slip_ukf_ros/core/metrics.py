"""Figures of merit of a run (SPEC §8), computed from plain arrays so that in-process runs and
recorded bags are scored by the same code.

- ``‖e‖`` is the Euclidean norm of the robot-frame tracking error ``(e1, e2, e3)`` (m and rad mixed,
  as in the report's ``‖e_d‖``);
- slip RMSE per wheel is taken where the true slip ratio is defined, over the whole run and from
  the first onset of slip (the first time the true |slip| exceeds ``onset_threshold``: traction or
  braking);
- NEES/NIS averages come with the two-sided 95 % band of the χ² distribution of the average. Each
  NIS has the degrees of freedom of its own update (the rows it measured: 3 for a pose, 2 for wheel
  speeds, 5 for both), so the sum of n NIS values with m_k rows each is χ²(Σm_k) and the band of
  the average is that of the sum divided by n (Wilson–Hilferty approximation of the χ² quantiles,
  accurate to < 1 % for ν ≥ 5, i.e. any run of more than two updates). With every update of 5
  rows this is the band of the average of n χ²(5) values, as before.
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
    """Slip RMSE per wheel (whole run and after onset: the first |true slip| > ``onset_threshold``,
    so a wheel that only brakes has an onset too), mean estimate, mean and RMS of the truth (the
    latter is the slip RMSE of assuming no slip, i_e = 0)."""
    rmse: dict[str, float | None] = {}
    est_mean: dict[str, float | None] = {}
    true_mean: dict[str, float | None] = {}
    true_rms: dict[str, float | None] = {}
    for k, side in enumerate(("left", "right")):
        ok = valid[:, k] & np.isfinite(slip_true[:, k])
        err = slip_est[ok, k] - slip_true[ok, k]
        rmse[side] = _rmse(err)
        onset = np.flatnonzero(ok & (np.abs(slip_true[:, k]) > onset_threshold))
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


def sum_chi2_band(total_dof: float, samples: int) -> tuple[float, float]:
    """95 % band of the average of ``samples`` independent χ² values whose dof add up to
    ``total_dof`` (their sum is χ²(total_dof))."""
    n = max(int(samples), 1)
    total = max(float(total_dof), 1.0)
    return chi2_quantile(-Z_975, total) / n, chi2_quantile(Z_975, total) / n


def consistency(
    nees_values: np.ndarray,
    nis_values: np.ndarray,
    n_state: int = 7,
    n_meas: int = 5,
    nis_dof: np.ndarray | int | None = None,
) -> dict:
    """ANEES, ANIS and the 95 % bands of their averages (finite samples only).

    ``nis_dof``: the rows each NIS's update measured (per sample, or one number; None: ``n_meas``
    for all). The ANIS band is that of Σ NIS ~ χ²(Σ m_k) over the samples; ``nis_dof_mean`` is
    the mean m_k (the ANIS expected of a consistent filter), ``nis_dof_counts`` {m: samples}. The
    per-step band (``nis_step_bounds``, the fraction inside it) uses each sample's own χ²(m_k)
    quantiles; ``nis_step_bounds`` lists the bounds of the most frequent m. NEES is over the
    whole 7-state at every step where the truth is defined, so its dof is ``n_state`` always.
    """
    nees_ok = nees_values[np.isfinite(nees_values)]
    nis_values = np.asarray(nis_values, dtype=float)
    finite = np.isfinite(nis_values)
    nis_ok = nis_values[finite]
    dof_all = np.broadcast_to(np.asarray(n_meas if nis_dof is None else nis_dof, dtype=float), nis_values.shape)
    dof = dof_all[finite]
    kinds, counts = np.unique(dof, return_counts=True)
    main_dof = float(kinds[np.argmax(counts)]) if kinds.size else float(n_meas)
    lo_k = np.array([chi2_quantile(-Z_975, m) for m in kinds])
    hi_k = np.array([chi2_quantile(Z_975, m) for m in kinds])
    where = np.searchsorted(kinds, dof)
    return {
        "anees": float(nees_ok.mean()) if nees_ok.size else None,
        "anis": float(nis_ok.mean()) if nis_ok.size else None,
        "nees_bounds": list(average_chi2_band(n_state, max(nees_ok.size, 1))),
        "nis_bounds": list(sum_chi2_band(dof.sum() if dof.size else n_meas, nis_ok.size)),
        "nis_dof_mean": float(dof.mean()) if dof.size else float(n_meas),
        "nis_dof_counts": {str(int(m)): int(c) for m, c in zip(kinds, counts, strict=True)},
        "nis_step_bounds": [chi2_quantile(-Z_975, main_dof), chi2_quantile(Z_975, main_dof)],
        "nis_fraction_in_step_bounds": float(np.mean((nis_ok >= lo_k[where]) & (nis_ok <= hi_k[where])))
        if nis_ok.size
        else None,
    }
