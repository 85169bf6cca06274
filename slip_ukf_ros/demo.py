"""``make demo``: the default experiment through the ROS 2 node suite on the PyBullet plant.

Runs ``slip-ukf-launch params/e8_bullet_low_friction_tuned.yaml`` (plant, estimator, controller,
trajectory and recorder as separate processes, recorded to MCAP), prints the figures of merit and
writes the figures, all under ``runs/demo-<time>/``.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "params" / "e8_bullet_low_friction_tuned.yaml"


def main(argv: list[str] | None = None) -> int:
    from slip_ukf_ros import launch
    from slip_ukf_ros.analysis import analyze

    params = Path(argv[0]) if argv else DEFAULT
    out = ROOT / "runs" / f"demo-{time.strftime('%Y%m%d-%H%M%S')}"
    print(f"demo: {params.name} through the node suite -> {out}", flush=True)
    status = launch.main([str(params), "--out", str(out)])
    if status != 0:
        return status
    return analyze.main([str(out), "--plots", str(out / "plots")])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
