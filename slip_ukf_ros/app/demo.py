"""``make demo``: a robot whose wheels really slip, the estimate following the slip, and tracking
with slip compensation beside tracking without.

E9 (``params/e9_creep_incline_circle.yaml``: a circle on a 2.5° incline, creep contact on a soft floor)
runs through the ROS 2 node suite (plant, estimator, controller, trajectory and recorder as separate
processes, recorded to MCAP) with the estimated slip compensated; the same file runs in-process
(``slip-ukf-sim``) without compensation, and on the rigid coulomb plant (same load, no slip) as the
slip-free reference. Prints the true slip against the estimate and the tracking error of the three,
writes the suite run's figures and ``demo.png`` (slip truth vs estimate, ‖e‖ of the three) under
``runs/demo-<time>/``. A parameter file given as the argument replaces E9.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]  # app/ -> package -> source tree
DEFAULT = ROOT / "params" / "e9_creep_incline_circle.yaml"
RUNS = {  # name: (how, extra --set overrides)
    "compensated (node suite)": ("launch", []),
    "not compensated": ("sim", ["controller.slip_compensation=none"]),
    "slip-free (coulomb, same load)": ("sim", ["plant.contact_model=coulomb", "controller.slip_compensation=none"]),
}


def _series(out: Path):
    """The run's aligned series (bag of a launch, run.mcap of a sim)."""
    from slip_ukf_ros.analysis.series import scoring_series
    from slip_ukf_ros.bag.columns import read_run

    mcaps = sorted((out / "bag").glob("*.mcap")) if (out / "bag").is_dir() else [out / "run.mcap"]
    return scoring_series(read_run(mcaps[0]))


def _report(series: dict) -> None:
    """Print true slip vs estimate (suite run) and ‖e‖ of every run."""
    first = next(iter(series.values()))
    slip_true, slip_est = first.x_true[:, 5:7], first.x_hat[:, 5:7]
    ok = np.isfinite(slip_true)
    print("\nslip, compensated run (|slip| means; + traction, − braking):")
    for k, side in enumerate(("left", "right")):
        err = slip_est[ok[:, k], k] - slip_true[ok[:, k], k]
        print(
            f"  {side:5s}  true {np.mean(np.abs(slip_true[ok[:, k], k])):.4f}  "
            f"estimate {np.mean(np.abs(slip_est[ok[:, k], k])):.4f}  RMSE {np.sqrt(np.mean(err**2)):.4f}  "
            f"true range [{np.min(slip_true[ok[:, k], k]):+.3f}, {np.max(slip_true[ok[:, k], k]):+.3f}]"
        )
    print("\ntracking error ‖e‖ of the true pose (m):")
    for name, s in series.items():
        e = np.hypot(*(s.pose[:, :2] - s.reference_pose[:, :2]).T)
        print(f"  {name:32s} mean {e.mean():.4f}  max {e.max():.4f}  final {e[-1]:.4f}")


def _figure(series: dict, path: Path, title: str = "") -> None:
    """Slip truth vs estimate (first run) above ‖e‖ of every run, saved to ``path``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(10, 6.5))
    ax_slip, ax_e = fig.subplots(2, 1, sharex=True)
    first = next(iter(series.values()))
    for k, (side, color) in enumerate((("left", "tab:blue"), ("right", "tab:orange"))):
        ax_slip.plot(first.t, first.x_true[:, 5 + k], color=color, lw=2.0, alpha=0.5, label=f"true slip {side}")
        ax_slip.plot(first.t, first.x_hat[:, 5 + k], color=color, lw=0.8, label=f"UKF estimate {side}")
    ax_slip.set_ylabel("slip")
    ax_slip.legend(ncol=2, fontsize=8)
    ax_slip.grid(alpha=0.3)
    for name, s in series.items():
        ax_e.plot(s.t, np.hypot(*(s.pose[:, :2] - s.reference_pose[:, :2]).T), label=name)
    ax_e.set_ylabel("‖e‖ (m)")
    ax_e.set_xlabel("t (s)")
    ax_e.legend(fontsize=8)
    ax_e.grid(alpha=0.3)
    fig.suptitle(title or path.stem)
    fig.savefig(path, dpi=110)


def main(argv: list[str] | None = None) -> int:
    from slip_ukf_ros.analysis import analyze
    from slip_ukf_ros.app import launch, sim

    params = Path(argv[0]) if argv else DEFAULT
    out = ROOT / "runs" / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    print(
        f"demo: {params.name}: node suite with compensation, in-process without, coulomb reference -> {out}", flush=True
    )
    dirs = {}
    for k, (name, (how, sets)) in enumerate(RUNS.items()):
        dirs[name] = out / f"{k}_{how}"
        args = [str(params), "--out", str(dirs[name])] + [a for s in sets for a in ("--set", s)]
        status = (launch.main if how == "launch" else sim.main)(args)
        if status != 0:
            return status
    first = dirs[next(iter(RUNS))]
    status = analyze.main([str(first), "--plots", str(first / "plots")])
    if status != 0:
        return status
    series = {name: _series(d) for name, d in dirs.items()}
    _report(series)
    _figure(series, out / "demo.png", f"{params.stem}: {out.name}")
    print(f"\nfigures: {first / 'plots'}/ and {out / 'demo.png'}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
