"""Figures of a recorded run (matplotlib, Agg, no pyplot state): one code path for bags and sim runs.

Every ``figure_*`` function takes an :class:`~slip_ukf_ros.analysis.series.AlignedRun` (or, for
the comparison figures, a list of them) and returns ``(figure, data)``: ``data`` holds exactly the
arrays drawn, so tests check numbers, not pixels. Figures are :data:`SIZE` inches at :data:`DPI`
(800 x 500 px); :func:`save` writes PNG, SVG or PDF.

- :func:`figure_xy`: xy trajectory, reference / true / estimated;
- :func:`figure_error`: ‖e‖ of the true pose against the reference over time;
- :func:`figure_slip`: each wheel's slip estimate with its ±2σ band (σ² the diagonal of P) and the
  true slip (gaps where the plant masked it);
- :func:`figure_torques`: the axle torques τ_L, τ_R;
- :func:`figure_wheel_speeds`: measured, estimated and true ω_L, ω_R;
- :func:`figure_nis`: NIS per step against the per-step 95 % band of χ²(m), m its update's rows (only with NIS).

:func:`plot_bag` draws them all for one bag; :func:`plot_runs` overlays several runs.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.analysis.series import AlignedRun, load_run, locate
from slip_ukf_ros.core import metrics
from slip_ukf_ros.core.control import tracking_error

SIZE = (8.0, 5.0)
DPI = 100
FORMATS = ("png", "svg", "pdf")
WHEELS = ("left", "right")


def new_figure(rows: int = 1, sharex: bool = True) -> tuple[Any, list[Any]]:
    """A fixed-size Figure (no pyplot) and its axes list."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=SIZE, dpi=DPI, layout="constrained")
    axes = fig.subplots(rows, 1, sharex=sharex, squeeze=False)[:, 0]
    return fig, list(axes)


def save(fig: Any, path: str | Path, fmt: str = "png") -> Path:
    if fmt not in FORMATS:
        raise ValueError(f"format must be one of {', '.join(FORMATS)}, not {fmt!r}")
    path = Path(path).with_suffix("." + fmt)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, format=fmt, dpi=DPI)
    return path


def _title(ax: Any, text: str | None, what: str) -> None:
    ax.set_title(f"{text}: {what}" if text else what, fontsize=10)


def _rel_t(s: AlignedRun) -> np.ndarray:
    return s.t - s.t[0] if len(s.t) else s.t


# --------------------------------------------------------------------------- one run


def figure_xy(s: AlignedRun, title: str | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    data = {"reference": s.reference_pose[:, :2], "true": s.pose[:, :2], "estimate": s.x_hat[:, :2]}
    fig, (ax,) = new_figure()
    ax.plot(*data["reference"].T, "k--", lw=1.2, label="reference")
    ax.plot(*data["true"].T, color="C0", lw=1.5, label="true")
    ax.plot(*data["estimate"].T, color="C1", lw=1.0, label="estimate")
    ax.plot(*data["true"][0], "o", color="C0", ms=4)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    _title(ax, title, "trajectory")
    return fig, data


def figure_error(s: AlignedRun, title: str | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    e = tracking_error(s.pose, s.reference_pose)
    data = {"t": _rel_t(s), "error_norm": np.linalg.norm(e, axis=1), "e": e}
    fig, (ax,) = new_figure()
    ax.plot(data["t"], data["error_norm"], color="C3", lw=1.2)
    ax.set_xlabel("t (s)")
    ax.set_ylabel("‖e‖")
    ax.grid(alpha=0.3)
    _title(ax, title, "tracking error ‖e‖ (true pose vs reference)")
    return fig, data


def figure_slip(s: AlignedRun, title: str | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    est = s.x_hat[:, 5:7]
    sigma = np.sqrt(np.maximum(np.diagonal(s.P, axis1=1, axis2=2)[:, 5:7], 0.0))
    data = {
        "t": _rel_t(s),
        "estimate": est,
        "sigma": sigma,
        "lower": est - 2 * sigma,
        "upper": est + 2 * sigma,
        "true": s.x_true[:, 5:7],
    }
    fig, axes = new_figure(2)
    for k, ax in enumerate(axes):
        t = data["t"]
        ax.fill_between(t, data["lower"][:, k], data["upper"][:, k], color="C1", alpha=0.25, lw=0, label="±2σ")
        ax.plot(t, est[:, k], color="C1", lw=1.2, label="estimate")
        ax.plot(t, data["true"][:, k], "k--", lw=1.0, label="true")
        ax.set_ylabel(f"i_{WHEELS[k][0].upper()}")
        ax.grid(alpha=0.3)
        ax.set_ylim(*_slip_limits(est[:, k], data["true"][:, k]))
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    _title(axes[0], title, "slip ratio per wheel, estimate ±2σ vs truth")
    return fig, data


def _slip_limits(est: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """y range of a slip axis: what estimate and truth span (the start-up band may leave it)."""
    v = np.concatenate([est[np.isfinite(est)], true[np.isfinite(true)]])
    if not v.size:
        return -0.1, 1.0
    lo, hi = float(np.percentile(v, 0.5)), float(np.percentile(v, 99.5))
    pad = max(0.05, 0.15 * (hi - lo))
    return lo - pad, hi + pad


def figure_torques(s: AlignedRun, title: str | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    data = {"t": _rel_t(s), "axle": s.axle}
    fig, (ax,) = new_figure()
    for k in range(2):
        ax.plot(data["t"], s.axle[:, k], lw=1.0, label=f"τ_{WHEELS[k][0].upper()}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("axle torque (N·m)")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    _title(ax, title, "wheel torques")
    return fig, data


def figure_wheel_speeds(s: AlignedRun, title: str | None = None) -> tuple[Any, dict[str, np.ndarray]]:
    data = {"t": _rel_t(s), "measured": s.measurement[:, 3:5], "estimate": s.x_hat[:, 3:5], "true": s.x_true[:, 3:5]}
    fig, axes = new_figure(2)
    for k, ax in enumerate(axes):
        ax.plot(data["t"], data["measured"][:, k], ".", color="0.6", ms=1.5, label="measured")
        ax.plot(data["t"], data["estimate"][:, k], color="C1", lw=1.2, label="estimate")
        ax.plot(data["t"], data["true"][:, k], "k--", lw=1.0, label="true")
        ax.set_ylabel(f"ω_{WHEELS[k][0].upper()} (rad/s)")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("t (s)")
    _title(axes[0], title, "wheel speeds")
    return fig, data


def figure_nis(s: AlignedRun, title: str | None = None) -> tuple[Any, dict[str, Any]] | None:
    """NIS per step and the per-step 95 % χ²(m) band, m the rows of the run's most frequent update
    (5 in lock-step; steps of other m are counted against their own band); None without NIS."""
    ok = np.isfinite(s.nis)
    if not ok.any():
        return None
    dof = np.full(len(s.nis), 5) if s.nis_dof is None else np.asarray(s.nis_dof)
    kinds, counts = np.unique(dof[ok], return_counts=True)
    m = int(kinds[np.argmax(counts)])
    lo = metrics.chi2_quantile(-metrics.Z_975, m)
    hi = metrics.chi2_quantile(metrics.Z_975, m)
    t = _rel_t(s)[ok]
    nis = s.nis[ok]
    inside = metrics.consistency(np.zeros(0), s.nis, nis_dof=dof)["nis_fraction_in_step_bounds"]
    data = {"t": t, "nis": nis, "band": (lo, hi), "fraction_in_band": inside, "source": s.nis_source}
    fig, (ax,) = new_figure()
    ax.axhspan(lo, hi, color="C2", alpha=0.15, label=f"95 % band of χ²({m})")
    ax.plot(t, nis, "." if ok.sum() < 200 else "-", color="C0", ms=3, lw=0.6, label="NIS")
    ax.axhline(float(m), color="C2", lw=0.8, ls=":")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("NIS")
    ax.grid(alpha=0.3, which="both")
    ax.legend(loc="best", fontsize=8)
    _title(ax, title, f"NIS per step ({data['fraction_in_band']:.0%} in band; {s.nis_source})")
    return fig, data


FIGURES = {
    "xy": figure_xy,
    "error": figure_error,
    "slip": figure_slip,
    "torques": figure_torques,
    "wheel_speeds": figure_wheel_speeds,
    "nis": figure_nis,
}


def plot_series(
    s: AlignedRun, out_dir: str | Path, fmt: str = "png", title: str | None = None, prefix: str = ""
) -> dict[str, Path]:
    """Every figure of :data:`FIGURES` for one aligned run; returns {name: file}."""
    out: dict[str, Path] = {}
    for name, fn in FIGURES.items():
        made = fn(s, title)
        if made is None:
            continue
        out[name] = save(made[0], Path(out_dir) / f"{prefix}{name}", fmt)
    return out


def plot_bag(path: str | Path, out_dir: str | Path, fmt: str = "png", title: str | None = None) -> dict[str, Path]:
    """Figures of a bag, a bare .mcap or a run directory into ``out_dir``; returns {name: file}."""
    s, _ = load_run(path)
    return plot_series(s, out_dir, fmt, title if title is not None else locate(path).label)


# --------------------------------------------------------------------------- several runs


def _overlay(runs: Sequence[AlignedRun], labels: Sequence[str], what: str, rows: int, draw) -> tuple[Any, dict]:
    fig, axes = new_figure(rows, sharex=what != "xy")
    data: dict[str, Any] = {}
    for n, (s, label) in enumerate(zip(runs, labels, strict=True)):
        data[label] = draw(axes, s, label, f"C{n % 10}")
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best", fontsize=7)
    _title(axes[0], None, what)
    return fig, data


def compare_xy(runs, labels):
    def draw(axes, s, label, c):
        axes[0].plot(*s.pose[:, :2].T, color=c, lw=1.2, label=f"{label} (true)")
        return {"true": s.pose[:, :2], "reference": s.reference_pose[:, :2]}

    fig, data = _overlay(runs, labels, "trajectories (true pose; reference dashed)", 1, draw)
    ax = fig.axes[0]
    for s in runs:
        ax.plot(*s.reference_pose[:, :2].T, "k--", lw=0.8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return fig, data


def compare_error(runs, labels):
    def draw(axes, s, label, c):
        e = np.linalg.norm(tracking_error(s.pose, s.reference_pose), axis=1)
        axes[0].plot(_rel_t(s), e, color=c, lw=1.0, label=label)
        return {"t": _rel_t(s), "error_norm": e}

    fig, data = _overlay(runs, labels, "tracking error ‖e‖", 1, draw)
    fig.axes[0].set_xlabel("t (s)")
    fig.axes[0].set_ylabel("‖e‖")
    return fig, data


def compare_slip(runs, labels):
    def draw(axes, s, label, c):
        for k, ax in enumerate(axes):
            ax.plot(_rel_t(s), s.x_hat[:, 5 + k], color=c, lw=1.0, label=label)
            ax.plot(_rel_t(s), s.x_true[:, 5 + k], color=c, lw=0.8, ls="--")
            ax.set_ylabel(f"i_{WHEELS[k][0].upper()}")
        return {"t": _rel_t(s), "estimate": s.x_hat[:, 5:7], "true": s.x_true[:, 5:7]}

    fig, data = _overlay(runs, labels, "slip estimates (truth dashed)", 2, draw)
    fig.axes[-1].set_xlabel("t (s)")
    return fig, data


def compare_torques(runs, labels):
    def draw(axes, s, label, c):
        for k, ax in enumerate(axes):
            ax.plot(_rel_t(s), s.axle[:, k], color=c, lw=0.8, label=label)
            ax.set_ylabel(f"τ_{WHEELS[k][0].upper()} (N·m)")
        return {"t": _rel_t(s), "axle": s.axle}

    fig, data = _overlay(runs, labels, "axle torques", 2, draw)
    fig.axes[-1].set_xlabel("t (s)")
    return fig, data


COMPARISONS = {"xy": compare_xy, "error": compare_error, "slip": compare_slip, "torques": compare_torques}


def plot_runs(
    paths: Sequence[str | Path],
    out_dir: str | Path,
    labels: Sequence[str] | None = None,
    fmt: str = "png",
    runs: Sequence[AlignedRun] | None = None,
) -> dict[str, Path]:
    """Overlaid comparison figures of several runs (``compare_<name>.<fmt>``); {name: file}."""
    if runs is None:
        runs = [load_run(p)[0] for p in paths]
    if labels is None:
        labels = [locate(p).label for p in paths]
    labels = unique_labels(labels)
    return {name: save(fn(runs, labels)[0], Path(out_dir) / f"compare_{name}", fmt) for name, fn in COMPARISONS.items()}


def unique_labels(labels: Sequence[str]) -> list[str]:
    """The labels in order, a repeated one suffixed `` (2)``, `` (3)`` ... so that every run's is its own."""
    out: list[str] = []
    for lab in labels:
        name, n = lab, 2
        while name in out:
            name, n = f"{lab} ({n})", n + 1
        out.append(name)
    return out
