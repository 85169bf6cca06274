"""The README's two E8 tables, in-process (60 s runs, coulomb then creep contact).

python docs/e8_table.py
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor

KNEE_OFF = ["controller.compensation_knee=1.0", "seed=2"]  # the knife-edge row: a seed lost in every arithmetic
CREEP = ["plant.contact_model=creep", "plant.physics_rate=0"]
ROWS: list[tuple[str, str, list[str]]] = [
    ("ours, report's settings, high μ", "e8_bullet_high_friction", []),
    ("ours, report's settings, low μ, knee 1.0, seed 2", "e8_bullet_low_friction", KNEE_OFF),
    ("ours, tuned, high μ", "e8_bullet_high_friction_tuned", []),
    ("ours, tuned, low μ", "e8_bullet_low_friction_tuned", []),
    ("creep, report's settings, high μ", "e8_bullet_high_friction", CREEP),
    ("creep, report's settings, low μ", "e8_bullet_low_friction", CREEP),
    ("creep, tuned, high μ", "e8_bullet_high_friction_tuned", CREEP),
    ("creep, tuned, low μ", "e8_bullet_low_friction_tuned", CREEP),
]


def pair(d: dict, a: str, b: str) -> str:
    return " / ".join("–" if d.get(k) is None else f"{d[k]:.3f}" for k in (a, b))


def run(row: tuple[str, str, list[str]]) -> str:
    from slip_ukf_ros.app.sim import run_experiment
    from slip_ukf_ros.base.config import load_config

    name, stem, sets = row
    _, m = run_experiment(load_config(f"params/{stem}.yaml", sets))
    te = m["tracking_error"]
    cells = [
        f"{te['mean']:.3f} / {te['max']:.3f} / {te['final']:.3f}",
        pair(m["true_slip_mean"], "left", "right"),
        pair(m["slip_estimate_mean"], "left", "right"),
        pair(m["slip_rmse"], "left", "right"),
    ]
    return f"| {name} | " + " | ".join(cells) + " |"


if __name__ == "__main__":
    with ProcessPoolExecutor(2) as pool:
        for line in pool.map(run, ROWS):
            print(line)
