"""The README's "Tuning Q and R" table: each scenario run with its hand-tuned file, tuned on that
run with ``slip-ukf-tune`` (Q and R, fit on the first 70 %), and run again closed-loop with the
tuned file (the controller then uses the tuned estimates).

    python docs/tuning_table.py OUT_DIR [--only NAME ...]

Prints a markdown table; every run stays in OUT_DIR (run directories, tune outputs).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from slip_ukf_ros.analysis.tune_cli import main as tune_main
from slip_ukf_ros.app.sim import main as sim_main
from slip_ukf_ros.base.schema import NODE_SCHEMA

PARAMS = Path(__file__).resolve().parents[1] / "params"
CREEP = ["plant.contact_model=creep", "plant.slip_compliance_longitudinal=1.0", "plant.tow_force=50.0"]
SCENARIOS = {
    "E2 (ODE, report settings)": ("e2_ode_alpha0001_bezier.yaml", [], []),
    "ODE, known noise, R 100x small": ("tune_ode_known_noise.yaml", [], []),
    "E8 high μ (report settings)": ("e8_bullet_high_friction.yaml", [], []),
    "E8 low μ (report settings)": ("e8_bullet_low_friction.yaml", [], []),
    "creep plant, 50 N tow (E8 report settings)": ("e8_bullet_high_friction.yaml", CREEP, ["contact_model"]),
}


def _sim(params: Path, out: Path, sets: list[str]) -> dict:
    if not (out / "metrics.json").exists():
        argv = [str(params), "--out", str(out), "--overwrite"]
        for s in sets:
            argv += ["--set", s]
        assert sim_main(argv) == 0
    return json.loads((out / "metrics.json").read_text())


def _row(label: str, m: dict) -> str:
    te, sr, c = m["tracking_error"], m["slip_rmse"], m["consistency"]
    lo, hi = c["nis_bounds"]
    inside = "in" if c["anis"] is not None and lo <= c["anis"] <= hi else "out"

    def f(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.4f}"

    return (
        f"| {label} | {f(te['mean'])} | {f(te['final'])} | {f(sr['left_after_onset'])} / "
        f"{f(sr['right_after_onset'])} | {f(sr['left'])} / {f(sr['right'])} | {c['anis']:.3g} [{lo:.3g}, {hi:.3g}] "
        f"{inside} |"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--only", action="append", default=[])
    args = parser.parse_args()
    base = Path(args.out)
    rows = [
        "| scenario | filter | ‖e‖ mean | ‖e‖ final | slip RMSE after onset L / R | slip RMSE L / R | "
        "ANIS [95 % band] |",
        "|---|---|---|---|---|---|---|",
    ]
    for k, (name, (file, sets, needs)) in enumerate(SCENARIOS.items()):
        if args.only and not any(o in name for o in args.only):
            continue
        if any(n not in NODE_SCHEMA["plant"] for n in needs):
            rows.append(f"| {name} | (needs plant.{needs[0]}: not merged here) | | | | | |")
            continue
        d = base / f"s{k}"
        hand = _sim(PARAMS / file, d / "hand", sets)
        tune_dir = d / "tune"
        if not (tune_dir / "metrics.json").exists():
            argv = [str(d / "hand"), str(PARAMS / file), "--out", str(tune_dir), "--overwrite", "--quiet"]
            for s in sets:
                argv += ["--set", s]
            assert tune_main(argv) == 0
        t = json.loads((tune_dir / "metrics.json").read_text())
        tuned = _sim(tune_dir / "tuned.yaml", d / "tuned", [])
        rows.append(_row(f"{name} | hand-tuned file", hand).replace("| hand", "| hand", 1))
        rows.append(_row(f"{name} | tuned ({t['search']['passes']} passes, {t['search']['wall_s']:.0f} s)", tuned))
        ho_b, ho_a = t["anis"]["before"]["held_out"], t["anis"]["after"]["held_out"]
        lo, hi = t["anis_band"]["after"]["held_out"]
        print(
            f"{name}: held-out ANIS (re-estimated) {ho_b:.3g} -> {ho_a:.3g} band [{lo:.3g}, {hi:.3g}]; "
            f"q {[f'{v:.2g}' for v in t['tuned'].get('estimator.q_diag', [])]} "
            f"r {[f'{v:.2g}' for v in t['tuned'].get('estimator.r_diag', [])]}",
            flush=True,
        )
    print("\n".join(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
