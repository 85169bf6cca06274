"""Run metrics (metrics.json) flattened into tables, in one place: the sweep's ``sweep.csv`` /
``sweep.md`` / ``sweep.png`` (one row per run) and re-estimation's ``grid.csv`` / ``grid.md`` (one
row per grid point). Column names are CONTRACT.md's; a missing figure is an empty CSV cell and
"–" / "n/a" in markdown.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

# --------------------------------------------------------------------------- sweep


def summary_row(point: Any, metrics: dict) -> dict[str, Any]:
    """The columns of sweep.csv for one finished run (``point``: a sweep GridPoint: ``name``, ``overrides``)."""
    row: dict[str, Any] = {"run": point.name}
    for o in point.overrides:
        key, value = o.split("=", 1)
        row[key] = value
    te, sr, cons = metrics["tracking_error"], metrics["slip_rmse"], metrics["consistency"]
    steady = metrics.get("steady", {})
    row.update(
        {
            "e_mean": te["mean"],
            "e_max": te["max"],
            "e_final": te["final"],
            "e_rms": te.get("rms"),
            "true_slip_run_left": metrics.get("true_slip_mean", {}).get("left"),
            "true_slip_run_right": metrics.get("true_slip_mean", {}).get("right"),
            "est_slip_run_left": metrics.get("slip_estimate_mean", {}).get("left"),
            "est_slip_run_right": metrics.get("slip_estimate_mean", {}).get("right"),
            "slip_rmse_left": sr["left"],
            "slip_rmse_right": sr["right"],
            "steady_from_s": steady.get("from_s"),
            "true_slip_steady_left": steady.get("true_slip_mean", {}).get("left"),
            "true_slip_steady_right": steady.get("true_slip_mean", {}).get("right"),
            "est_slip_steady_left": steady.get("slip_estimate_mean", {}).get("left"),
            "est_slip_steady_right": steady.get("slip_estimate_mean", {}).get("right"),
            "est_sigma_steady_left": steady.get("slip_estimate_sigma", {}).get("left"),
            "est_sigma_steady_right": steady.get("slip_estimate_sigma", {}).get("right"),
            "anis": cons["anis"],
            "nis_lo": cons["nis_bounds"][0],
            "nis_hi": cons["nis_bounds"][1],
            "nis_in_band": cons["nis_bounds"][0] <= cons["anis"] <= cons["nis_bounds"][1],
            "anees": cons.get("anees"),
            "nees_lo": (cons.get("nees_bounds") or [None, None])[0],
            "nees_hi": (cons.get("nees_bounds") or [None, None])[1],
            "torque_peak": metrics.get("torque", {}).get("peak"),
            "missed_steps": metrics.get("missed_steps", 0),
            "wall_s": metrics.get("timing", {}).get("wall_s"),
        }
    )
    return row


def write_tables(rows: list[dict[str, Any]], out: Path, grid_keys: list[str] | None = None) -> None:
    """``sweep.csv``: every column; ``sweep.md``: the grid parameters and the main figures of merit."""
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "sweep.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    grid_keys = grid_keys if grid_keys is not None else [k for k in keys if "." in k or k in ("seed", "duration", "dt")]
    columns = [
        ("‖e‖ mean / max (m)", ("e_mean", "e_max")),
        ("true slip, run L / R", ("true_slip_run_left", "true_slip_run_right")),
        ("estimate, run L / R", ("est_slip_run_left", "est_slip_run_right")),
        ("true slip, steady L / R", ("true_slip_steady_left", "true_slip_steady_right")),
        ("estimate ± 2σ, steady L / R", None),
        ("slip RMSE L / R", ("slip_rmse_left", "slip_rmse_right")),
        ("ANIS [95 % band]", None),
        ("missed", ("missed_steps",)),
    ]
    header = [*grid_keys, *(c for c, _ in columns)]
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    for r in rows:
        cells = [str(r.get(k, "–")) for k in grid_keys]
        for title, cols in columns:
            if title.startswith("estimate ± 2σ"):
                cells.append(
                    " / ".join(
                        f"{_cell3(r.get(f'est_slip_steady_{s}'))} ± {_cell3(_twice(r.get(f'est_sigma_steady_{s}')))}"
                        for s in ("left", "right")
                    )
                )
            elif title.startswith("ANIS"):
                cells.append(f"{_cell3(r.get('anis'))} [{_cell3(r.get('nis_lo'))}, {_cell3(r.get('nis_hi'))}]")
            else:
                cells.append(" / ".join(_cell3(r.get(c)) for c in cols))
        lines.append("| " + " | ".join(cells) + " |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")


def _cell3(v: Any) -> str:
    if isinstance(v, bool) or isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        text = f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
        return "0.000" if text == "-0.000" else text
    return "–" if v is None else str(v)


def _twice(v: Any) -> Any:
    return None if v is None else 2 * float(v)


def plot_sweep(rows: list[dict[str, Any]], axes: list[list[str]], out: Path) -> Path:
    """Slip (whole run; steady part with the estimate's ±2σ) and ‖e‖ against the first grid parameter,
    one curve per combination of the other axes. The levels are evenly spaced and labelled with their
    values; numeric ones fall from left to right (friction falls to the right).

    ``axes``: the keys of each grid axis (the first key names the axis; zipped keys follow it)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, others = axes[0][0], [a[0] for a in axes[1:]]
    values = [str(r[key]) for r in rows]
    levels = list(dict.fromkeys(values))
    if all(_is_number(v) for v in levels):
        levels.sort(key=lambda v: -float(v))
    xs = [levels.index(v) for v in values]
    groups: dict[str, list[int]] = {}
    for k, r in enumerate(rows):
        groups.setdefault(", ".join(f"{o}={r[o]}" for o in others), []).append(k)
    fig, (ax1, ax2, ax3) = plt.subplots(1, 3, figsize=(15, 4.8), dpi=100)
    ax3b = ax3.twinx()
    for g, (label, members) in enumerate(groups.items()):
        members.sort(key=lambda k: xs[k])
        x = [xs[k] for k in members]
        col = [f"C{2 * g}", f"C{2 * g + 1}"]
        for side, marker in (("left", "o"), ("right", "s")):
            tag = f"{side} {label}".strip()
            true = [_num(rows[k][f"true_slip_run_{side}"]) for k in members]
            est = [_num(rows[k][f"est_slip_run_{side}"]) for k in members]
            ax1.plot(x, true, marker + "-", color=col[0], label=f"true {tag}")
            ax1.plot(x, est, marker + "--", color=col[1], label=f"estimate {tag}")
            true = [_num(rows[k][f"true_slip_steady_{side}"]) for k in members]
            est = [_num(rows[k][f"est_slip_steady_{side}"]) for k in members]
            sig = [2 * _num(rows[k][f"est_sigma_steady_{side}"]) for k in members]
            ax2.plot(x, true, marker + "-", color=col[0], label=f"true {tag}")
            ax2.errorbar(x, est, yerr=sig, fmt=marker + "--", color=col[1], capsize=3, label=f"estimate ±2σ {tag}")
        ax3.plot(x, [_num(rows[k]["e_mean"]) for k in members], "o-", color=col[0], label=f"mean ‖e‖ {label}".strip())
        ax3b.plot(x, [_num(rows[k]["e_max"]) for k in members], "s:", color=col[1], label=f"max ‖e‖ {label}".strip())
    for ax in (ax1, ax2, ax3):
        ax.set_xlabel(key)
        ax.set_xticks(range(len(levels)), levels, fontsize=8, rotation=0 if len(levels) < 10 else 45)
        ax.grid(True, alpha=0.3)
    ax1.legend(fontsize=7)
    ax2.legend(fontsize=7)
    handles = ax3.get_legend_handles_labels()[0] + ax3b.get_legend_handles_labels()[0]
    ax3.legend(handles, [h.get_label() for h in handles], fontsize=7, loc="upper left")
    ax1.set_title("mean slip, whole run (start-up included)", fontsize=10)
    ax2.set_title("mean slip, steady part", fontsize=10)
    ax3.set_title("tracking error of the true pose", fontsize=10)
    ax1.set_ylabel("slip ratio")
    ax2.set_ylabel("slip ratio")
    ax3.set_ylabel("mean ‖e‖ (m)")
    ax3b.set_ylabel("max ‖e‖ (m)")
    fig.tight_layout()
    path = out / "sweep.png"
    fig.savefig(path)
    plt.close(fig)
    return path


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def _num(v: Any) -> float:
    return float("nan") if v is None else float(v)


# --------------------------------------------------------------------------- re-estimation grid


COLUMNS = (
    ("slip_rmse_left", lambda m: m["slip_rmse"]["left"]),
    ("slip_rmse_right", lambda m: m["slip_rmse"]["right"]),
    ("slip_rmse_left_after_onset", lambda m: m["slip_rmse"]["left_after_onset"]),
    ("slip_rmse_right_after_onset", lambda m: m["slip_rmse"]["right_after_onset"]),
    ("anis", lambda m: m["consistency"]["anis"]),
    ("nis_lo", lambda m: m["consistency"]["nis_bounds"][0]),
    ("nis_hi", lambda m: m["consistency"]["nis_bounds"][1]),
    ("anis_in_bounds", lambda m: m["consistency"]["anis_in_bounds"]),
    ("nis_in_step_band", lambda m: m["consistency"]["nis_fraction_in_step_bounds"]),
    ("anees", lambda m: m["consistency"]["anees"]),
    ("nees_lo", lambda m: m["consistency"]["nees_bounds"][0]),
    ("nees_hi", lambda m: m["consistency"]["nees_bounds"][1]),
    ("repairs", lambda m: m["repairs"]),
)


def _cell(v: Any) -> str:
    if v is None:
        return "n/a"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return f"{v:.4g}" if math.isfinite(v) else str(v)
    if isinstance(v, list):
        return "[" + " ".join(_cell(x) for x in v) + "]" if len(set(map(str, v))) > 1 else f"{_cell(v[0])}×{len(v)}"
    return str(v)


def grid_table(rows: list[dict], points: list[dict]) -> tuple[str, str]:
    """(CSV text, markdown text) of the grid: the grid values, then :data:`COLUMNS`."""
    keys = list(rows[0]) if rows else []
    head = ["point", *keys, *[c for c, _ in COLUMNS]]
    pairs = enumerate(zip(rows, points, strict=True))
    body = [[i, *[r[k] for k in keys], *[f(m) for _, f in COLUMNS]] for i, (r, m) in pairs]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(head)
    for row in body:
        w.writerow(["" if v is None else json.dumps(v) if isinstance(v, list) else v for v in row])
    md = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    md += ["| " + " | ".join(_cell(v) for v in row) + " |" for row in body]
    return buf.getvalue(), "\n".join(md) + "\n"
