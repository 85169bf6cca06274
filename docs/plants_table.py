"""Regenerate the README's plant-comparison table: E8 (high / low μ), E9, E10, E11 on PyBullet creep,
PyBullet coulomb and MuJoCo, each with the estimator settings the project ships for the physics
plants, compensated and not.

python docs/plants_table.py [--json OUT.json] [scenario ...]   # default: every scenario, 2 processes

Per row: the slipping wheel's true slip (mean |i| after onset, onset = the first step with
|i| > 0.01, valid steps only), the estimate over the same steps (mean |î|), the slip RMSE there,
and ‖e‖ mean with the estimate compensated (the file as it is) and without compensation
(``controller.slip_compensation=none``). E8 uses the tuned files (``*_tuned.yaml``).
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

PARAMS = Path(__file__).resolve().parents[1] / "params"
ONSET = 0.01
#: scenario → (file per plant, wheels to score). None: the plant does not apply.
SCENARIOS: dict[str, tuple[dict[str, tuple[str, list[str]]], tuple[int, ...]]] = {
    "E8 high μ": (
        {
            "PyBullet creep": ("e8_bullet_high_friction_tuned", ["plant.contact_model=creep", "plant.physics_rate=0"]),
            "PyBullet coulomb": ("e8_bullet_high_friction_tuned", []),
            "MuJoCo": (
                "e8_bullet_high_friction_tuned",
                ["plant.backend=mujoco", "plant.contact_model=creep", "plant.mu2=-1", "plant.physics_rate=0"],
            ),
        },
        (0, 1),
    ),
    "E8 low μ": (
        {
            "PyBullet creep": ("e8_bullet_low_friction_tuned", ["plant.contact_model=creep", "plant.physics_rate=0"]),
            "PyBullet coulomb": ("e8_bullet_low_friction_tuned", []),
            "MuJoCo": (
                "e8_bullet_low_friction_tuned",
                ["plant.backend=mujoco", "plant.contact_model=creep", "plant.mu2=-1", "plant.physics_rate=0"],
            ),
        },
        (0, 1),
    ),
    "E9": (
        {
            "PyBullet creep": ("e9_creep_incline_circle", []),
            "PyBullet coulomb": ("e9_creep_incline_circle", ["plant.contact_model=coulomb"]),
            "MuJoCo": ("e9_mujoco_incline_circle", []),
        },
        (0, 1),
    ),
    "E10": (
        {
            "PyBullet creep": ("e10_creep_patch_line", []),
            "PyBullet coulomb": ("e10_creep_patch_line", ["plant.contact_model=coulomb"]),
            "MuJoCo": ("e10_mujoco_patch_line", []),
        },
        (0,),
    ),
    "E11": (
        {
            "PyBullet creep": ("e11_creep_towing_circle", []),
            "PyBullet coulomb": ("e11_creep_towing_circle", ["plant.contact_model=coulomb"]),
            "MuJoCo": ("e11_mujoco_towing_circle", []),
        },
        (0, 1),
    ),
}


def after_onset(slip: np.ndarray, valid: np.ndarray, estimate: np.ndarray) -> dict[str, float | None]:
    """Mean |true slip|, mean |estimate| and the slip RMSE over the valid steps from the first
    |slip| > ONSET on (None where the slip never reaches it)."""
    true = np.where(valid, slip, 0.0)
    over = np.flatnonzero(np.abs(true) > ONSET)
    if over.size == 0:
        return {
            "true": float(np.mean(np.abs(slip[valid]))),
            "estimate": float(np.mean(np.abs(estimate[valid]))),
            "rmse": None,
            "onset_s": None,
        }
    sel = valid & (np.arange(len(slip)) >= over[0])
    return {
        "true": float(np.mean(np.abs(slip[sel]))),
        "estimate": float(np.mean(np.abs(estimate[sel]))),
        "rmse": float(np.sqrt(np.mean((estimate[sel] - slip[sel]) ** 2))),
        "onset_s": int(over[0]),
    }


def run(job: tuple[str, str, str, list[str], tuple[int, ...]]) -> tuple[str, str, dict]:
    """One row: the file with its overrides, compensated and not."""
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config

    scenario, plant, stem, sets, wheels = job
    log, metrics = run_experiment(load_config(PARAMS / f"{stem}.yaml", sets))
    _, plain = run_experiment(load_config(PARAMS / f"{stem}.yaml", [*sets, "controller.slip_compensation=none"]))
    dt = float(log.t[1] - log.t[0])
    wheels_out = {}
    for k in wheels:
        stats = after_onset(log.slip[:, k], log.slip_valid[:, k], log.x_hat[:, 5 + k])
        if stats["onset_s"] is not None:
            stats["onset_s"] *= dt
        wheels_out["LR"[k]] = stats
    return (
        scenario,
        plant,
        {
            "file": stem,
            "set": sets,
            "wheels": wheels_out,
            "e_compensated": metrics["tracking_error"]["mean"],
            "e_not": plain["tracking_error"]["mean"],
            "e_max": metrics["tracking_error"]["max"],
        },
    )


def fmt(x: float | None, digits: int = 4) -> str:
    return "–" if x is None else f"{x:.{digits}f}"


def print_table(results: dict[str, dict[str, dict]]) -> None:
    print(
        "| scenario | plant | true slip (mean \\|i\\| after onset) | estimate (mean \\|î\\|) "
        "| slip RMSE after onset | ‖e‖ mean compensated / not (m) |"
    )
    print("|---|---|---|---|---|---|")
    for scenario, plants in results.items():
        for plant, r in plants.items():
            w = r["wheels"]
            sides = " / ".join(w)
            cols = [
                " / ".join(fmt(w[s][key], 4 if key != "rmse" else 4) for s in w) for key in ("true", "estimate", "rmse")
            ]
            print(
                f"| {scenario} | {plant} | {cols[0]} ({sides}) | {cols[1]} | {cols[2]} | "
                f"{fmt(r['e_compensated'], 3)} / {fmt(r['e_not'], 3)} |"
            )


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenarios", nargs="*", help="scenario names (default: all)")
    parser.add_argument("--json", type=Path, help="write the numbers there")
    args = parser.parse_args(argv)
    jobs = [
        (s, plant, stem, sets, wheels)
        for s, (plants, wheels) in SCENARIOS.items()
        if not args.scenarios or s in args.scenarios
        for plant, (stem, sets) in plants.items()
    ]
    results: dict[str, dict[str, dict]] = {s: {} for s, *_ in jobs}
    with ProcessPoolExecutor(max_workers=2) as pool:
        for scenario, plant, row in pool.map(run, jobs):
            results[scenario][plant] = row
    print_table(results)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main(sys.argv[1:])
