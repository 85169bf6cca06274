"""Regenerate the README's results tables: run every experiment file in-process and print markdown.

python docs/experiments.py [e1 e2 ...]   # default: all params/e*.yaml, in parallel processes
"""

from __future__ import annotations

import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

PARAMS = Path(__file__).resolve().parents[1] / "params"


def run(path: Path) -> tuple[str, dict]:
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config

    _, metrics = run_experiment(load_config(path))
    metrics.pop("params")
    return path.stem, metrics


def fmt(x: float | None, digits: int = 4) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def main(names: list[str]) -> None:
    files = sorted(p for p in PARAMS.glob("e*.yaml") if not names or any(p.stem.startswith(n) for n in names))
    with ProcessPoolExecutor(max_workers=2) as pool:
        results = dict(pool.map(run, files))
    print(
        "| run | ‖e‖ mean | ‖e‖ max | ‖e‖ final | slip RMSE L / R (after onset) | est. slip mean L / R "
        "| true slip mean L / R | τ peak / start-up (N·m) | ANIS [95 % band] | repairs |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for name, m in results.items():
        te, sr, c = m["tracking_error"], m["slip_rmse"], m["consistency"]
        band = "[" + ", ".join(f"{b:.2f}" for b in c["nis_bounds"]) + "]"
        print(
            f"| {name} | {fmt(te['mean'])} | {fmt(te['max'])} | {fmt(te['final'])} | "
            f"{fmt(sr['left_after_onset'])} / {fmt(sr['right_after_onset'])} | "
            f"{fmt(m['slip_estimate_mean']['left'], 3)} / {fmt(m['slip_estimate_mean']['right'], 3)} | "
            f"{fmt(m['true_slip_mean']['left'], 3)} / {fmt(m['true_slip_mean']['right'], 3)} | "
            f"{m['torque']['peak']:.2f} / {m['torque']['startup_peak']:.2f} | "
            f"{fmt(c['anis'], 2)} {band} | {m['repairs']} |"
        )
    Path("/tmp/slip_ukf_experiments.json").write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
