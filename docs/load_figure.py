"""Draw the README's load figure: ‖e‖ of E9, E10 and E11 with the load model and its feed-forward
(the ``*_load.yaml`` files) beside today's slip compensation (the files without ``_load``).

python docs/load_figure.py [OUT.png]   # default docs/figures/load_e9_e11.png; in-process, seed 1

Each panel is one scenario: the distance of the true base position from the reference's (the
position part of ‖e‖).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("e9_creep_incline_circle", "e10_creep_patch_line", "e11_creep_towing_circle")


def error_norm(name: str) -> tuple[np.ndarray, np.ndarray]:
    """Time (s) and ‖e‖ (m) of one in-process run of ``params/NAME.yaml``."""
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config

    log, _ = run_experiment(load_config(ROOT / "params" / f"{name}.yaml"))
    return log.t, np.hypot(*(log.pose[:, :2] - log.reference[:, :2]).T)


def main(argv: list[str]) -> int:
    from matplotlib.figure import Figure

    out = Path(argv[0]) if argv else ROOT / "docs" / "figures" / "load_e9_e11.png"
    fig = Figure(figsize=(10, 7.5))
    for ax, name in zip(fig.subplots(len(SCENARIOS), 1), SCENARIOS, strict=True):
        for label, file, color in (
            ("slip compensation (today)", name, "tab:gray"),
            ("+ load states and feed-forward", f"{name}_load", "tab:green"),
        ):
            t, e = error_norm(file)
            ax.plot(t, e, color=color, lw=1.0, label=f"{label}: mean {e.mean():.3f} m, max {e.max():.3f} m")
        ax.set_title(name, fontsize=9)
        ax.set_ylabel("position error (m)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    ax.set_xlabel("t (s)")
    fig.suptitle("PyBullet creep plant, slip-ukf-sim in-process, seed 1")
    fig.tight_layout()
    fig.savefig(out, dpi=100)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
