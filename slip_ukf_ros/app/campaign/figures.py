"""Figures of a campaign: each figure of merit against each drawn parameter (matplotlib, Agg).

``figures.png``: a grid of panels, one row per figure of merit and one column per drawn
parameter, one point per successful draw; a parameter drawn log-uniformly gets a logarithmic
axis, one with text or list values one column of points per value (in order of first appearance).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.app.campaign.spec import CampaignSpec


def _positions(values: list[Any]) -> tuple[np.ndarray, list[str] | None]:
    """x positions of ``values``: the numbers themselves, or category indices and their labels."""
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float), None
    labels: list[str] = []
    for v in map(str, values):
        if v not in labels:
            labels.append(v)
    return np.array([labels.index(str(v)) for v in values], dtype=float), labels


def plot_figures(spec: CampaignSpec, rows: list[dict[str, Any]], figures: list[str], path: Path) -> Path:
    """Write ``path`` (PNG): one row of panels per figure of merit, one column per drawn parameter,
    a point per successful draw (one figure: one layout and one save however many panels)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["status"] == "ok"]
    params = spec.columns
    log_axes = {p.target.column for p in spec.random if p.kind == "log_uniform"}
    fig, axes = plt.subplots(
        len(figures),
        len(params),
        figsize=(2.6 * len(params) + 0.8, 2.0 * len(figures) + 0.8),
        squeeze=False,
        sharex="col",
        sharey="row",
    )
    for j, param in enumerate(params):
        x, labels = _positions([r[param] for r in ok])
        for i, figure in enumerate(figures):
            ax = axes[i, j]
            ax.plot(x, [np.nan if r.get(figure) is None else r[figure] for r in ok], ".", ms=2.5, alpha=0.6)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_ylabel(figure, fontsize=7)
        bottom = axes[-1, j]
        if labels is not None:
            bottom.set_xticks(range(len(labels)), [lb[:14] for lb in labels], rotation=30, fontsize=6)
        elif param in log_axes:
            bottom.set_xscale("log")
        bottom.set_xlabel(param, fontsize=7)
    failed = len(rows) - len(ok)
    fig.suptitle(f"{len(ok)} draws" + (f" ({failed} failed, not shown)" if failed else ""), fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.12, top=0.93, wspace=0.12, hspace=0.12)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path
