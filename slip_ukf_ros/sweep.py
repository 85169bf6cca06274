"""``slip-ukf-sweep``: one run per point of a parameter grid, in parallel, with one table and figures.

    slip-ukf-sweep PARAMS.yaml --set-grid plant.lateral_friction=1.0,0.3,0.1 [--set-grid ...]
        [--set NODE.PARAM=VALUE ...] --out DIR [--jobs N] [--via sim|launch] [--scheduler ADDRESS]

Every grid point (the cartesian product of all ``--set-grid`` lists) runs as its own process
(``slip-ukf-sim`` or ``slip-ukf-launch``; every launch picks its own ``ROS_DOMAIN_ID``) in
``DIR/runs/NNN_<point>/``. A run is finished when its ``metrics.json`` exists: interrupting a sweep
keeps the finished runs, and running the same command again skips them. At the end ``DIR/sweep.csv``,
``DIR/sweep.md`` and ``DIR/sweep.png`` (true and estimated slip with ±2σ, and tracking error, against
the first grid parameter) are written.

Parallelism: local runs use a thread pool that supervises one subprocess per run (``--jobs``);
``--scheduler ADDRESS`` sends the runs of a ``--via sim`` sweep to a Dask distributed cluster instead.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import os
import re
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slip_ukf_ros.cli import UserError, run_cli
from slip_ukf_ros.config import ConfigError, load_config, parse_override

VIAS = {"sim": "slip_ukf_ros.sim", "launch": "slip_ukf_ros.launch"}


@dataclass(frozen=True)
class GridPoint:
    """One run of the sweep: its index, its overrides (``NODE.PARAM=VALUE``) and its directory name."""

    index: int
    overrides: tuple[str, ...]

    @property
    def name(self) -> str:
        label = "_".join(o.replace("=", "-") for o in self.overrides)
        return f"{self.index:03d}_" + re.sub(r"[^A-Za-z0-9._-]+", "", label)[:120]


def parse_grid(specs: list[str]) -> list[tuple[str, list[str]]]:
    """``NODE.PARAM=V1,V2,...`` → (key, [raw values]); values stay YAML text for ``--set``."""
    grid = []
    for spec in specs:
        if "=" not in spec:
            raise ConfigError(f"--set-grid {spec!r}: expected NODE.PARAM=V1,V2,...")
        key, raw = spec.split("=", 1)
        values = _split_values(raw)
        if not values:
            raise ConfigError(f"--set-grid {spec!r}: no values")
        grid.append((key, values))
    return grid


def _split_values(raw: str) -> list[str]:
    """Split on commas outside brackets, so list values like ``[0, 1]`` survive."""
    out, depth, cur = [], 0, ""
    for ch in raw:
        depth += ch in "[{"
        depth -= ch in "]}"
        if ch == "," and depth == 0:
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if cur.strip():
        out.append(cur.strip())
    return out


def grid_points(grid: list[tuple[str, list[str]]]) -> list[GridPoint]:
    combos = itertools.product(*[[f"{key}={v}" for v in values] for key, values in grid])
    return [GridPoint(k, tuple(c)) for k, c in enumerate(combos)]


def run_point(params: str, overrides: list[str], out: str, via: str, env: dict[str, str] | None = None) -> dict:
    """Run one grid point as a subprocess; return its metrics (raises RuntimeError on failure).

    A module-level function so that Dask can ship it to a worker.
    """
    run_dir = Path(out)
    if (run_dir / "metrics.json").exists():
        return json.loads((run_dir / "metrics.json").read_text())
    if run_dir.exists():
        shutil.rmtree(run_dir)  # an interrupted run: start it again
    cmd = [sys.executable, "-m", VIAS[via], params, "--out", str(run_dir)]
    for o in overrides:
        cmd += ["--set", o]
    child_env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **(env or {})}
    child_env.pop("ROS_DOMAIN_ID", None)  # every launched run picks a free domain of its own
    proc = subprocess.run(cmd, capture_output=True, text=True, env=child_env)
    if proc.returncode != 0:
        raise RuntimeError(f"{run_dir.name}: exit {proc.returncode}: {proc.stderr.strip().splitlines()[-1:] or ''}")
    return json.loads((run_dir / "metrics.json").read_text())


def summary_row(point: GridPoint, metrics: dict) -> dict[str, Any]:
    """The columns of sweep.csv for one finished run."""
    row: dict[str, Any] = {"run": point.name}
    for o in point.overrides:
        key, value = o.split("=", 1)
        row[key] = value
    te, sr = metrics["tracking_error"], metrics["slip_rmse"]
    steady = metrics.get("steady", {})
    row.update(
        {
            "e_mean": te["mean"],
            "e_max": te["max"],
            "e_final": te["final"],
            "slip_rmse_left": sr["left"],
            "slip_rmse_right": sr["right"],
            "true_slip_left": steady.get("true_slip_mean", {}).get("left"),
            "true_slip_right": steady.get("true_slip_mean", {}).get("right"),
            "est_slip_left": steady.get("slip_estimate_mean", {}).get("left"),
            "est_slip_right": steady.get("slip_estimate_mean", {}).get("right"),
            "est_sigma_left": steady.get("slip_estimate_sigma", {}).get("left"),
            "est_sigma_right": steady.get("slip_estimate_sigma", {}).get("right"),
            "anis": metrics["consistency"]["anis"],
            "nis_lo": metrics["consistency"]["nis_bounds"][0],
            "nis_hi": metrics["consistency"]["nis_bounds"][1],
            "missed_steps": metrics.get("missed_steps", 0),
            "wall_s": metrics.get("timing", {}).get("wall_s"),
        }
    )
    return row


def write_tables(rows: list[dict[str, Any]], out: Path) -> None:
    keys = list(dict.fromkeys(k for r in rows for k in r))
    with (out / "sweep.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| " + " | ".join(keys) + " |", "|" + "---|" * len(keys)]
    for r in rows:
        lines.append("| " + " | ".join(_cell(r.get(k)) for k in keys) + " |")
    (out / "sweep.md").write_text("\n".join(lines) + "\n")


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.4g}"
    return "–" if v is None else str(v)


def plot_sweep(rows: list[dict[str, Any]], keys: list[str], out: Path) -> Path:
    """True slip, estimated slip (±2σ) and ‖e‖ against the first grid parameter, one curve per
    combination of the other grid parameters (a non-numeric first parameter is plotted by index)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    key, others = keys[0], keys[1:]
    values = [str(r[key]) for r in rows]
    numeric = all(_is_number(v) for v in values)
    xs = [float(v) if numeric else float(sorted(set(values)).index(v)) for v in values]
    groups: dict[str, list[int]] = {}
    for k, r in enumerate(rows):
        groups.setdefault(", ".join(f"{o}={r[o]}" for o in others), []).append(k)
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5), dpi=100)
    for g, (label, members) in enumerate(groups.items()):
        members.sort(key=lambda k: xs[k])
        x = [xs[k] for k in members]
        for side, marker in (("left", "o"), ("right", "s")):
            true = [_num(rows[k][f"true_slip_{side}"]) for k in members]
            est = [_num(rows[k][f"est_slip_{side}"]) for k in members]
            sig = [2 * _num(rows[k][f"est_sigma_{side}"]) for k in members]
            tag = f"{side} {label}".strip()
            ax1.plot(x, true, marker + "-", color=f"C{2 * g}", label=f"true {tag}")
            ax1.errorbar(x, est, yerr=sig, fmt=marker + "--", color=f"C{2 * g + 1}", capsize=3, label=f"estimate ±2σ {tag}")
        ax2.plot(x, [rows[k]["e_mean"] for k in members], "o-", color=f"C{2 * g}", label=f"mean ‖e‖ {label}".strip())
        ax2.plot(x, [rows[k]["e_max"] for k in members], "s--", color=f"C{2 * g + 1}", label=f"max ‖e‖ {label}".strip())
    for ax in (ax1, ax2):
        ax.set_xlabel(key)
        if not numeric:
            ax.set_xticks(range(len(set(values))), sorted(set(values)), rotation=20, fontsize=7)
        ax.legend(fontsize=7)
    ax1.set_ylabel("slip ratio, steady part")
    ax2.set_ylabel("tracking error ‖e‖")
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


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slip-ukf-sweep", description=__doc__.splitlines()[0])
    parser.add_argument("params")
    parser.add_argument("--set-grid", action="append", default=[], required=True, metavar="NODE.PARAM=V1,V2,...")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
    parser.add_argument("--out", required=True)
    parser.add_argument("--jobs", type=int, default=max(1, (os.cpu_count() or 2) // 2))
    parser.add_argument("--via", choices=sorted(VIAS), default="sim")
    parser.add_argument("--scheduler", help="Dask scheduler address (tcp://HOST:PORT) for --via sim")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--debug", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def _main(args: argparse.Namespace) -> int:
    grid = parse_grid(args.set_grid)
    points = grid_points(grid)
    for point in points:  # validate every point before anything runs
        load_config(args.params, [*args.set, *point.overrides])
    for key, _ in grid:
        parse_override(f"{key}=0")
    if args.scheduler and args.via != "sim":
        raise UserError("--scheduler: only --via sim runs on a Dask cluster (launch runs need a local ROS graph)")
    if args.jobs < 1:
        raise UserError(f"--jobs {args.jobs}: must be at least 1")
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    params = str(Path(args.params).resolve())
    results, failures = _execute(args, params, points, out)
    rows = [summary_row(p, results[p.index]) for p in points if p.index in results]
    if rows:
        write_tables(rows, out)
        plot_sweep(rows, [key for key, _ in grid], out)
    for message in failures:
        print(f"slip-ukf-sweep: run failed: {message}", file=sys.stderr)
    print(f"{len(rows)}/{len(points)} runs finished -> {out / 'sweep.md'}")
    return 0 if not failures else 1


def _execute(args: argparse.Namespace, params: str, points: list[GridPoint], out: Path) -> tuple[dict, list[str]]:
    from tqdm import tqdm

    overrides = {p.index: [*args.set, *p.overrides] for p in points}
    dirs = {p.index: str(out / "runs" / p.name) for p in points}
    results: dict[int, dict] = {}
    failures: list[str] = []
    bar = tqdm(total=len(points), desc="sweep", unit="run", disable=args.no_progress, file=sys.stderr)
    if args.scheduler:
        from dask.distributed import Client, as_completed as dask_completed

        with Client(args.scheduler) as client:
            futures = {client.submit(run_point, params, overrides[k], dirs[k], "sim", pure=False): k for k in overrides}
            for fut in dask_completed(futures):
                _collect(fut, futures[fut], results, failures, bar)
    else:
        with ThreadPoolExecutor(max_workers=args.jobs) as pool:
            futures = {pool.submit(run_point, params, overrides[k], dirs[k], args.via): k for k in overrides}
            try:
                for fut in as_completed(futures):
                    _collect(fut, futures[fut], results, failures, bar)
            except KeyboardInterrupt:
                for fut in futures:
                    fut.cancel()
                raise
    bar.close()
    return results, failures


def _collect(fut: Any, index: int, results: dict, failures: list[str], bar: Any) -> None:
    try:
        results[index] = fut.result()
    except Exception as exc:  # noqa: BLE001 - a failed run is reported, the sweep goes on
        failures.append(str(exc))
    bar.update(1)


if __name__ == "__main__":
    sys.exit(main())
