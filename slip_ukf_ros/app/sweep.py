"""``slip-ukf-sweep``: one run per point of a parameter grid, in parallel, with one table and figures.

    slip-ukf-sweep PARAMS.yaml --set-grid plant.mu=1.0,0.3,0.15 [--zip plant.mu2=0.5,0.15,0.075]
        [--set-grid ...] [--set NODE.PARAM=VALUE ...] --out DIR [--jobs N] [--via sim|launch]
        [--scheduler ADDRESS] [--no-progress]

Every grid point (the cartesian product of all ``--set-grid`` lists) runs as its own process
(``slip-ukf-sim`` or ``slip-ukf-launch``; every launch picks its own ``ROS_DOMAIN_ID``) in
``DIR/runs/NNN_<point>/``. ``--zip NODE.PARAM=V1,V2,...`` ties a parameter to the ``--set-grid``
before it (same number of values, varied together, not a new axis), e.g. Gazebo's μ2 = μ/2 with μ.

A run is finished when its ``metrics.json`` exists: interrupting a sweep (Ctrl-C, SIGINT or SIGTERM)
stops the running children (SIGINT, then SIGTERM, then SIGKILL), keeps the finished runs and writes
the tables of those; running the same command again skips them (a finished run made with another
parameter file or other overrides is refused, not silently reused). At the end ``DIR/sweep.csv``,
``DIR/sweep.md`` and ``DIR/sweep.png`` are written: slip (true and estimated; whole run, and the
steady part with the estimate's ±2σ) and tracking error against the first grid parameter, one curve
per combination of the other grid axes. ``*_run_*`` columns are whole-run means (start-up included),
``*_steady_*`` columns means over the steady part (metrics.json ``steady``).

Parallelism (``--jobs`` at a time): ``--via sim`` runs go through the campaign engine of
``slip-ukf-campaign`` (:mod:`slip_ukf_ros.app.campaign.engine`): in-process, on a local pool of worker
processes that import and compile once, or with ``--scheduler ADDRESS`` on a Dask distributed
cluster. ``--via launch`` runs are node suites: a thread pool supervises one launch per run.
"""

from __future__ import annotations

import argparse
import hashlib
import itertools
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slip_ukf_ros.analysis.tables import plot_sweep, summary_row, write_tables
from slip_ukf_ros.app import domains
from slip_ukf_ros.app.processes import stop_processes
from slip_ukf_ros.base.cli import UserError, run_cli
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.base.param_file import ConfigError, parse_override

VIAS = {"sim": "slip_ukf_ros.app.sim", "launch": "slip_ukf_ros.app.launch"}
STAMP = "sweep_point.json"  # what a run directory was made with: params file digest, overrides, via
STOP_GRACE = 15.0  # s per escalation step when stopping a child (a launch needs up to 3 × 5 s itself)
EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class GridPoint:
    """One run of the sweep: its index, its overrides (``NODE.PARAM=VALUE``) and its directory name."""

    index: int
    overrides: tuple[str, ...]

    @property
    def name(self) -> str:
        label = "_".join(o.replace("=", "-") for o in self.overrides)
        return f"{self.index:03d}_" + re.sub(r"[^A-Za-z0-9._-]+", "", label)[:120]


# A grid axis: the keys varied together (the --set-grid key, then its --zip keys) and one tuple of
# raw values per step.
Axis = tuple[list[str], list[tuple[str, ...]]]


def parse_grid(specs: list[str], zips: list[tuple[int, str]] | None = None) -> list[Axis]:
    """``--set-grid NODE.PARAM=V1,V2,...`` specs → axes; ``zips`` = (index of the --set-grid it follows,
    ``NODE.PARAM=V1,V2,...``). Values stay YAML text for ``--set``."""
    axes: list[Axis] = []
    for spec in specs:
        key, values = _parse_spec(spec, "--set-grid")
        axes.append(([key], [(v,) for v in values]))
    for index, spec in zips or []:
        key, values = _parse_spec(spec, "--zip")
        if index < 0:
            raise ConfigError(f"--zip {spec!r}: must follow a --set-grid")
        keys, steps = axes[index]
        if len(values) != len(steps):
            raise ConfigError(f"--zip {spec!r}: {len(values)} values, but --set-grid {keys[0]} has {len(steps)}")
        axes[index] = ([*keys, key], [(*s, v) for s, v in zip(steps, values, strict=True)])
    seen: set[str] = set()
    for keys, _ in axes:
        for key in keys:
            if key in seen:
                raise ConfigError(f"--set-grid/--zip: {key} is given twice")
            seen.add(key)
    return axes


def _parse_spec(spec: str, option: str) -> tuple[str, list[str]]:
    if "=" not in spec:
        raise ConfigError(f"{option} {spec!r}: expected NODE.PARAM=V1,V2,...")
    key, raw = spec.split("=", 1)
    values = _split_values(raw)
    if not values:
        raise ConfigError(f"{option} {spec!r}: no values")
    return key.strip(), values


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


def grid_points(axes: list[Axis]) -> list[GridPoint]:
    per_axis = [[tuple(f"{k}={v}" for k, v in zip(keys, step, strict=True)) for step in steps] for keys, steps in axes]
    return [GridPoint(k, tuple(itertools.chain(*combo))) for k, combo in enumerate(itertools.product(*per_axis))]


# --- running one point ------------------------------------------------------------------------------

_children: set[subprocess.Popen] = set()
_children_lock = threading.Lock()
_stopping = threading.Event()


def point_stamp(params: str, overrides: list[str], via: str) -> dict[str, Any]:
    """What makes a run directory reusable: the parameter file's content, the overrides, the runner."""
    digest = hashlib.sha256(Path(params).read_bytes()).hexdigest()
    return {"params": str(params), "params_sha256": digest, "overrides": list(overrides), "via": via}


def finished_metrics(run_dir: Path) -> dict | None:
    """The metrics of a finished run, or None: no or unreadable metrics.json, or one that
    ``slip-ukf-launch`` wrote for an interrupted or failed run (``status`` other than ``completed``)."""
    try:
        metrics = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(metrics, dict) or metrics.get("status", "completed") != "completed":
        return None
    return metrics


def stamp_mismatch(run_dir: Path, stamp: dict[str, Any]) -> str | None:
    """Why a finished run directory does not belong to this grid point (None: it does)."""
    try:
        old = json.loads((run_dir / STAMP).read_text())
    except (OSError, ValueError):
        return None  # made by hand or by an older sweep: trusted
    for key, what in (("params_sha256", "another parameter file"), ("overrides", "other overrides"), ("via", "--via")):
        if old.get(key) != stamp[key]:
            return f"made with {what} ({old.get(key)!r})" if key != "params_sha256" else f"made with {what}"
    return None


def run_point(params: str, overrides: list[str], out: str, via: str, env: dict[str, str] | None = None) -> dict:
    """Run one grid point as a subprocess; return its metrics (raises RuntimeError on failure).

    A module-level function so that Dask can ship it to a worker. The child runs in a session of its
    own, so that a Ctrl-C reaches it only through :func:`stop_children` (a launch then stops its nodes).
    """
    run_dir = Path(out)
    metrics = finished_metrics(run_dir)
    if metrics is not None:
        return metrics
    if _stopping.is_set():
        raise RuntimeError(f"{run_dir.name}: not started (interrupted)")
    if run_dir.exists():
        shutil.rmtree(run_dir)  # an interrupted run: start it again
    run_dir.mkdir(parents=True)
    (run_dir / STAMP).write_text(json.dumps(point_stamp(params, overrides, via), indent=2) + "\n")
    cmd = [sys.executable, "-m", VIAS[via], params, "--out", str(run_dir), "--overwrite"]
    for o in overrides:
        cmd += ["--set", o]
    child_env = {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", **(env or {})}
    user = child_env.pop("ROS_DOMAIN_ID", None)  # every launched run picks a free domain of its own
    if user and domains.USER_ENV not in child_env:
        child_env[domains.USER_ENV] = user  # ... never the user's own (slip_ukf_ros.app.domains)
    with _children_lock:
        if _stopping.is_set():
            raise RuntimeError(f"{run_dir.name}: not started (interrupted)")
        proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=child_env, start_new_session=True
        )
        _children.add(proc)
    try:
        _, stderr = proc.communicate()
    finally:
        with _children_lock:
            _children.discard(proc)
    if proc.returncode != 0:
        last = stderr.strip().splitlines()[-1:] or [""]
        raise RuntimeError(f"{run_dir.name}: exit {proc.returncode}: {last[0]}")
    metrics = finished_metrics(run_dir)
    if metrics is None:
        raise RuntimeError(f"{run_dir.name}: exit 0 but no readable metrics.json")
    return metrics


def stop_children(grace: float = STOP_GRACE) -> None:
    """Stop every running child of this process: SIGINT, then SIGTERM, then SIGKILL (each after ``grace``)."""
    with _children_lock:
        _stopping.set()
        procs = list(_children)
    stop_processes(procs, grace, tick=0.05)


# --- command line -----------------------------------------------------------------------------------


class _GridAction(argparse.Action):
    """``--set-grid`` and ``--zip`` in the order given: a --zip belongs to the --set-grid before it."""

    def __call__(self, parser: Any, namespace: argparse.Namespace, value: Any, option_string: Any = None) -> None:
        grid = getattr(namespace, "set_grid", None) or []
        if self.dest == "set_grid":
            namespace.set_grid = [*grid, value]
        else:
            namespace.zip = [*(getattr(namespace, "zip", None) or []), (len(grid) - 1, value)]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slip-ukf-sweep", description=__doc__.splitlines()[0])
    parser.add_argument("params")
    parser.add_argument(
        "--set-grid", action=_GridAction, dest="set_grid", default=[], required=True, metavar="NODE.PARAM=V1,V2,..."
    )
    parser.add_argument(
        "--zip",
        action=_GridAction,
        dest="zip",
        default=[],
        metavar="NODE.PARAM=V1,V2,...",
        help="vary this parameter together with the --set-grid before it (same number of values)",
    )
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
    axes = parse_grid(args.set_grid, args.zip)
    points = grid_points(axes)
    for keys, _ in axes:
        for key in keys:
            parse_override(f"{key}=0")
    for point in points:  # validate every point before anything runs
        load_config(args.params, [*args.set, *point.overrides])
    if args.scheduler and args.via != "sim":
        raise UserError("--scheduler: only --via sim runs on a Dask cluster (launch runs need a local ROS graph)")
    if args.jobs < 1:
        raise UserError(f"--jobs {args.jobs}: must be at least 1")
    if args.via == "launch":
        try:
            domains.pool()  # a bad SLIP_UKF_DOMAIN_RANGE stops the sweep, not each of its runs
        except domains.DomainError as exc:
            raise UserError(str(exc)) from None
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    params = str(Path(args.params).resolve())
    reused = 0
    for p in points:  # a finished run of another sweep in the same directory is never reused
        run_dir = out / "runs" / p.name
        if finished_metrics(run_dir) is not None:
            why = stamp_mismatch(run_dir, point_stamp(params, [*args.set, *p.overrides], args.via))
            if why:
                raise UserError(f"--out {out}: runs/{p.name} is a finished run {why}; use another --out or delete it")
            reused += 1
    previous = signal.signal(signal.SIGTERM, _raise_interrupt) if _main_thread() else None
    interrupted = False
    try:
        results, failures, interrupted = _execute(args, params, points, out)
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    rows = [summary_row(p, results[p.index]) for p in points if p.index in results]
    if rows:
        write_tables(rows, out, [key for keys, _ in axes for key in keys])
        plot_sweep(rows, [keys for keys, _ in axes], out)
    if interrupted:
        print(
            f"slip-ukf-sweep: interrupted; {len(rows)}/{len(points)} runs finished (kept in {out / 'runs'})",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    for message in failures:
        print(f"slip-ukf-sweep: run failed: {message}", file=sys.stderr)
    print(f"{len(rows)}/{len(points)} runs finished ({reused} reused from an earlier sweep) -> {out / 'sweep.md'}")
    return 0 if not failures else 1


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _raise_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


def _execute(args: argparse.Namespace, params: str, points: list[GridPoint], out: Path) -> tuple[dict, list[str], bool]:
    """Run the points; return (metrics by index, failure messages, interrupted)."""
    if args.via == "sim":
        return _execute_sim(args, params, points, out)
    from tqdm import tqdm

    overrides = {p.index: [*args.set, *p.overrides] for p in points}
    dirs = {p.index: str(out / "runs" / p.name) for p in points}
    results: dict[int, dict] = {}
    failures: list[str] = []
    bar = tqdm(total=len(points), desc="sweep", unit="run", disable=args.no_progress, file=sys.stderr)
    _stopping.clear()
    pool = ThreadPoolExecutor(max_workers=args.jobs)
    futures = {pool.submit(run_point, params, overrides[k], dirs[k], args.via): k for k in overrides}
    try:
        for fut in as_completed(futures):
            _collect(fut, futures[fut], results, failures, bar)
    except KeyboardInterrupt:
        pool.shutdown(wait=False, cancel_futures=True)
        stop_children()
        pool.shutdown(wait=True)
        for fut, k in futures.items():  # runs that finished while stopping are kept too
            if not fut.cancelled() and fut.exception() is None:
                results[k] = fut.result()
        bar.close()
        return results, failures, True
    finally:
        pool.shutdown(wait=True)
    bar.close()
    return results, failures, False


def _execute_sim(
    args: argparse.Namespace, params: str, points: list[GridPoint], out: Path
) -> tuple[dict, list[str], bool]:
    """``--via sim``: the points run in-process on the campaign engine (:mod:`slip_ukf_ros.app.campaign.engine`:
    a local pool of ``--jobs`` worker processes, or the Dask cluster at ``--scheduler``), each writing
    its ``run.mcap`` and ``metrics.json`` as ``slip-ukf-sim`` does; nothing per run starts a process."""
    from tqdm import tqdm

    from slip_ukf_ros.app.campaign import engine
    from slip_ukf_ros.app.campaign.worker import DrawTask

    results: dict[int, dict] = {}
    failures: list[str] = []
    names = {p.index: p.name for p in points}
    tasks = []
    for p in points:
        run_dir = out / "runs" / p.name
        overrides = [*args.set, *p.overrides]
        metrics = finished_metrics(run_dir)
        if metrics is not None:
            results[p.index] = metrics
            continue
        if run_dir.exists():
            shutil.rmtree(run_dir)  # an interrupted run: start it again
        run_dir.mkdir(parents=True)
        (run_dir / STAMP).write_text(json.dumps(point_stamp(params, overrides, "sim"), indent=2) + "\n")
        tasks.append(DrawTask(p.index, params, tuple(overrides), (), math.inf, str(run_dir)))
    bar = tqdm(
        total=len(points), initial=len(results), desc="sweep", unit="run", disable=args.no_progress, file=sys.stderr
    )

    def on_row(row: dict) -> None:
        k = row["draw"]
        metrics = finished_metrics(out / "runs" / names[k]) if row["status"] == "ok" else None
        if metrics is None:
            failures.append(f"{names[k]}: {row['error'] or 'no readable metrics.json'}")
        else:
            results[k] = metrics
        bar.update(1)

    try:
        if args.scheduler:
            engine.run_dask(tasks, args.scheduler, on_row, option="--scheduler")
        else:
            engine.run_local(tasks, args.jobs, on_row)
    except KeyboardInterrupt:
        return results, failures, True
    finally:
        bar.close()
    return results, failures, False


def _collect(fut: Any, index: int, results: dict, failures: list[str], bar: Any) -> None:
    try:
        results[index] = fut.result()
    except Exception as exc:  # noqa: BLE001 - a failed run is reported, the sweep goes on
        failures.append(str(exc))
    bar.update(1)


if __name__ == "__main__":
    sys.exit(main())
