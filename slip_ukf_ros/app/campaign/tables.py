"""A campaign's outputs: the Parquet table, the summary and the figures.

- ``draws.parquet`` (pyarrow): one row per draw in draw order: ``draw``, the drawn parameters
  (lists as JSON text), ``status``, ``error``, ``wall_s``, ``worker``, then every figure of
  metrics.json flattened (``tracking_error.mean``, ``slip_rmse.left``, ...; null for a failed draw);
- ``summary.md`` / ``summary.json``: the success rate, quantiles of every numeric figure over the
  successful draws, the worst draws (failed first, then by the SPEC's ``rank_by``, largest first)
  each with the ``slip-ukf-sim`` command that reproduces it;
- ``figures.png``: each figure of merit (:data:`FIGURES_OF_MERIT`) against each drawn parameter
  (:mod:`.figures`).
"""

from __future__ import annotations

import json
import math
import os
import shlex
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.app.campaign.spec import DEFAULT_RANK_BY, CampaignSpec, Draw
from slip_ukf_ros.app.campaign.worker import STATUSES

FIXED_COLUMNS = ("draw",)
STATUS_COLUMNS = ("status", "error", "wall_s", "worker")
#: the figures plotted against every drawn parameter (those present in the table)
FIGURES_OF_MERIT = (
    "tracking_error.mean",
    "tracking_error.max",
    "slip_rmse.left",
    "slip_rmse.right",
    "consistency.anis",
    "consistency.anees",
)
QUANTILES = (0.0, 0.05, 0.25, 0.5, 0.75, 0.95, 1.0)
WORST = 10


def table_rows(spec: CampaignSpec, results: dict[int, dict[str, Any]]) -> list[dict[str, Any]]:
    """The finished draws' rows in draw order: drawn values first (lists as JSON text), then the
    worker's row (status, error, wall time, figures)."""
    out = []
    for k in sorted(results):
        drawn = {c: json.dumps(v) if isinstance(v, (list, dict)) else v for c, v in spec.draw(k).values.items()}
        row = {"draw": k, **drawn}
        for key, value in results[k].items():
            row[key if key not in drawn else f"metrics.{key}"] = value
        out.append(row)
    return out


def write_parquet(rows: list[dict[str, Any]], path: Path) -> None:
    """``rows`` as a Parquet file, written to a temporary name and renamed (atomic)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    columns: dict[str, None] = {}
    for row in rows:
        columns.update(dict.fromkeys(row))
    table = pa.table({c: pa.array([r.get(c) for r in rows]) for c in columns})
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)


def reproduce_command(spec: CampaignSpec, draw: Draw, out: str) -> str:
    """The one ``slip-ukf-sim`` command that runs ``draw`` again (writing its bag to ``out``)."""
    parts = ["slip-ukf-sim", str(spec.base)]
    for text in draw.overrides:
        parts += ["--set", text]
    return shlex.join([*parts, "--out", out])


def numeric_columns(rows: list[dict[str, Any]], skip: set[str]) -> list[str]:
    """Columns whose values (where not None) are all real numbers (booleans excluded)."""
    cols: dict[str, bool] = {}
    for row in rows:
        for c, v in row.items():
            if c in skip or v is None:
                continue
            ok = isinstance(v, (int, float)) and not isinstance(v, bool)
            cols[c] = cols.get(c, True) and ok
    return [c for c, ok in cols.items() if ok]


def summary(spec: CampaignSpec, rows: list[dict[str, Any]], rank_by: str, out: Path) -> dict[str, Any]:
    """Success rate, quantiles of every numeric figure, the worst draws with their commands."""
    ok = [r for r in rows if r["status"] == "ok"]
    figures = numeric_columns(ok, {"draw", *STATUS_COLUMNS, *spec.columns})
    quantiles = {}
    for c in figures:
        x = np.array([r[c] for r in ok if r.get(c) is not None], dtype=float)
        x = x[np.isfinite(x)]
        quantiles[c] = {
            "n": int(x.size),
            "mean": float(x.mean()) if x.size else None,
            **{f"q{round(q * 100):02d}": float(np.quantile(x, q)) if x.size else None for q in QUANTILES},
        }
    if rank_by not in figures:
        rank_by = DEFAULT_RANK_BY
    worst = sorted(rows, key=lambda r: (r["status"] == "ok", -_finite(r.get(rank_by))))[:WORST]
    counts = {s: sum(r["status"] == s for r in rows) for s in STATUSES}
    return {
        "draws": spec.total,
        "done": len(rows),
        **counts,
        "success_rate": counts["ok"] / len(rows) if rows else None,
        "rank_by": rank_by,
        "quantiles": quantiles,
        "worst": [
            {
                "draw": r["draw"],
                "status": r["status"],
                "error": r["error"],
                rank_by: r.get(rank_by),
                "values": spec.draw(r["draw"]).values,
                "command": reproduce_command(spec, spec.draw(r["draw"]), str(out / "worst" / f"draw_{r['draw']:06d}")),
            }
            for r in worst
        ],
    }


def _finite(x: Any) -> float:
    """A ranking key: NaN and None rank as worst (inf)."""
    return math.inf if x is None or not math.isfinite(x) else float(x)


def summary_markdown(s: dict[str, Any], wall_s: float | None) -> str:
    """summary.md of :func:`summary`'s result."""
    rate = "n/a" if s["success_rate"] is None else f"{100 * s['success_rate']:.1f} %"
    took = f"; {wall_s:.1f} s wall" if wall_s else ""
    lines = [
        "# Campaign summary\n",
        f"{s['done']}/{s['draws']} draws done: {s['ok']} ok, {s['diverged']} diverged, "
        f"{s['error']} error, {s['timeout']} timeout (success rate {rate}){took}.\n",
        "| figure | n | mean | min | 5 % | 25 % | median | 75 % | 95 % | max |",
        "|---" * 10 + "|",
    ]
    for c, q in s["quantiles"].items():
        vals = [q["mean"], *(q[f"q{round(p * 100):02d}"] for p in QUANTILES)]
        lines.append(f"| {c} | {q['n']} | " + " | ".join("–" if v is None else f"{v:.4g}" for v in vals) + " |")
    lines += ["", f"## The {len(s['worst'])} worst draws (failed first, then by {s['rank_by']}, largest first)", ""]
    for w in s["worst"]:
        what = w["error"] if w["status"] != "ok" else f"{s['rank_by']} = {w[s['rank_by']]:.4g}"
        lines += [f"- draw {w['draw']} ({w['status']}): {what}", f"  `{w['command']}`"]
    return "\n".join(lines) + "\n"


def write_summary(
    spec: CampaignSpec, rows: list[dict[str, Any]], rank_by: str, out: Path, wall_s: float | None = None
) -> dict[str, Any]:
    s = summary(spec, rows, rank_by, out)
    (out / "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    (out / "summary.md").write_text(summary_markdown(s, wall_s))
    return s
