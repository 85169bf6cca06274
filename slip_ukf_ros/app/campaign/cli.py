"""``slip-ukf-campaign``: many draws of one experiment, one table, resumable.

    slip-ukf-campaign SPEC.yaml --out DIR [--workers N | --cluster tcp://HOST:PORT]
        [--keep-bags worst:N] [--limit N] [--quiet] [--debug]

SPEC (:mod:`slip_ukf_ros.app.campaign.spec`) names a base parameter file, distributions or grids per
parameter, the number of draws and a seed; every draw is validated before anything runs. The
draws run in-process on a local pool of ``--workers`` processes (default: one per core) or on a
Dask distributed cluster (``--cluster``). Every finished draw is journaled at once
(``DIR/journal.jsonl``): the same command after an interruption (Ctrl-C, SIGTERM, SIGKILL) runs
only the draws not journaled. At the end, and after an interruption, ``DIR/draws.parquet``,
``DIR/summary.md``, ``DIR/summary.json`` and ``DIR/figures.png`` are written. No draw writes a
bag; ``--keep-bags worst:N`` runs the N worst successful draws again afterwards with their bag
(``DIR/bags/draw_NNNNNN/run.mcap`` and ``metrics.json``, as ``slip-ukf-sim`` writes them).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import re
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from slip_ukf_ros.app.campaign import engine
from slip_ukf_ros.app.campaign.figures import plot_figures
from slip_ukf_ros.app.campaign.spec import CampaignSpec, load_spec
from slip_ukf_ros.app.campaign.tables import FIGURES_OF_MERIT, numeric_columns, table_rows, write_parquet, write_summary
from slip_ukf_ros.app.campaign.worker import DrawTask
from slip_ukf_ros.base import progress
from slip_ukf_ros.base.cli import UserError, add_tail_args, run_cli

STAMP = "campaign.json"
EXIT_INTERRUPTED = 130
LOG_EVERY_S = 10.0  # s between progress lines on stderr when it is not a terminal


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="slip-ukf-campaign", description=__doc__.splitlines()[0])
    parser.add_argument("spec", help="campaign spec (params/campaign_*.yaml)")
    parser.add_argument("--out", required=True, help="campaign directory (a campaign there is resumed)")
    parser.add_argument("--workers", type=int, help=f"local worker processes (default {os.cpu_count() or 1})")
    parser.add_argument("--cluster", metavar="ADDRESS", help="Dask scheduler address tcp://HOST:PORT")
    parser.add_argument("--keep-bags", metavar="worst:N", help="write the bags of the N worst successful draws")
    parser.add_argument("--limit", type=int, metavar="N", help="run only the first N draws (the others stay to do)")
    return add_tail_args(parser)


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def parse_keep(text: str | None) -> int:
    """``--keep-bags worst:N`` → N (0 without the option)."""
    if text is None:
        return 0
    match = re.fullmatch(r"worst:(\d+)", text.strip())
    if not match or int(match[1]) < 1:
        raise UserError(f"--keep-bags {text!r}: expected worst:N with N >= 1")
    return int(match[1])


def stamp(spec: CampaignSpec) -> dict[str, Any]:
    """What a campaign directory was made with (a resumed campaign must match it)."""

    def digest(path: Path) -> str:
        return hashlib.sha256(path.read_bytes()).hexdigest()

    return {
        "spec": str(spec.path),
        "spec_sha256": digest(spec.path),
        "base": str(spec.base),
        "base_sha256": digest(spec.base),
        "draws": spec.total,
        "columns": spec.columns,
    }


def prepare(out: Path, spec: CampaignSpec) -> None:
    """Create ``out`` or check that the campaign in it is this one."""
    if out.exists() and not out.is_dir():
        raise UserError(f"--out {out}: exists and is not a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"--out {out}: cannot create directory ({exc.strerror})") from None
    mine = stamp(spec)
    path = out / STAMP
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except ValueError:
            old = {}
        for key, what in (("spec_sha256", "another SPEC"), ("base_sha256", "another base parameter file")):
            if old.get(key) != mine[key]:
                raise UserError(
                    f"--out {out}: holds a campaign of {what} ({old.get('spec')}); use another --out or delete it"
                )
    elif any(out.iterdir()):
        raise UserError(f"--out {out}: directory is not empty and holds no campaign")
    path.write_text(json.dumps(mine, indent=2) + "\n")


def _main(args: argparse.Namespace) -> int:
    if args.workers is not None and args.cluster:
        raise UserError("--workers and --cluster: the cluster's workers run the draws; give one of them")
    workers = args.workers if args.workers is not None else (os.cpu_count() or 1)
    if workers < 1:
        raise UserError(f"--workers {workers}: must be at least 1")
    if args.limit is not None and args.limit < 1:
        raise UserError(f"--limit {args.limit}: must be at least 1")
    keep = parse_keep(args.keep_bags)
    spec = load_spec(args.spec)
    out = Path(args.out)
    prepare(out, spec)
    journal = engine.Journal(out / engine.JOURNAL)
    before = len(journal.rows)
    tic = time.monotonic()
    try:
        interrupted = _run(spec, journal, args, workers)
    finally:
        journal.close()
    wall = time.monotonic() - tic
    rows = table_rows(spec, journal.rows)
    done = len(journal.rows) - before
    if done or not (out / "draws.parquet").exists():  # nothing new: the outputs are up to date
        write_outputs(spec, rows, out, wall)
    failed = sum(r["status"] != "ok" for r in rows)
    if interrupted:
        print(
            f"slip-ukf-campaign: interrupted; {len(rows)}/{spec.total} draws done (journaled in {out}; "
            "the same command goes on)",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    if keep:
        keep_bags(spec, rows, keep, out, args, workers)
    rate = f", {done / wall:.1f} draws/s" if done and wall > 0 else ""
    print(
        f"{len(rows)}/{spec.total} draws ({failed} failed; {done} run now in {wall:.1f} s{rate}, "
        f"{before} from before) -> {out / 'summary.md'}"
    )
    return 0


def _run(spec: CampaignSpec, journal: engine.Journal, args: argparse.Namespace, workers: int) -> bool:
    """Run the draws not journaled; True if interrupted (SIGINT, SIGTERM)."""
    last = spec.total if args.limit is None else min(args.limit, spec.total)
    todo = [DrawTask.of(spec, k) for k in range(last) if k not in journal.rows]
    if not todo:
        return False
    done = sum(k < last for k in journal.rows)
    meter = Meter(last, done, sum(r["status"] != "ok" for r in journal.rows.values()), args.quiet)

    def on_row(row: dict[str, Any]) -> None:
        journal.append(row)
        meter.update(row["status"] != "ok")

    main_thread = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _raise_interrupt) if main_thread else None
    try:
        if args.cluster:
            engine.run_dask(todo, args.cluster, on_row)
        else:
            engine.run_local(todo, workers, on_row)
    except KeyboardInterrupt:
        return True
    finally:
        meter.close()
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)
    return False


def _raise_interrupt(_signum: int, _frame: Any) -> None:
    raise KeyboardInterrupt


class Meter:
    """Progress: a tqdm bar on a terminal (draws done, rate, ETA, failures); elsewhere a line on
    stderr every :data:`LOG_EVERY_S` seconds (unless quiet)."""

    def __init__(self, total: int, done: int, failed: int, quiet: bool):
        self.total, self.done, self.failed, self.quiet = total, done, failed, quiet
        self.start_done, self.tic, self.last = done, time.monotonic(), time.monotonic()
        self.bar = progress.bar(total, "campaign", unit="draw", quiet=quiet, initial=done)
        self.bar.set_postfix(failed=failed)

    def update(self, failed: bool) -> None:
        self.done += 1
        self.failed += failed
        self.bar.update(1)
        if failed:
            self.bar.set_postfix(failed=self.failed)
        now = time.monotonic()
        if self.bar.disable and not self.quiet and now - self.last >= LOG_EVERY_S:
            self.last = now
            rate = (self.done - self.start_done) / (now - self.tic)
            eta = (self.total - self.done) / rate if rate > 0 else float("inf")
            print(
                f"slip-ukf-campaign: {self.done}/{self.total} draws, {rate:.1f} draws/s, ETA {eta:.0f} s, "
                f"{self.failed} failed",
                file=sys.stderr,
            )

    def close(self) -> None:
        self.bar.close()


def write_outputs(spec: CampaignSpec, rows: list[dict[str, Any]], out: Path, wall_s: float | None) -> None:
    """draws.parquet, summary.md/json and the figures of the finished draws."""
    if not rows:
        return
    write_parquet(rows, out / "draws.parquet")
    s = write_summary(spec, rows, spec.rank_by, out, wall_s)
    present = set(numeric_columns([r for r in rows if r["status"] == "ok"], set()))
    figures = [f for f in dict.fromkeys((*FIGURES_OF_MERIT, s["rank_by"])) if f in present]
    plot_figures(spec, rows, figures, out / "figures.png")


def keep_bags(
    spec: CampaignSpec, rows: list[dict[str, Any]], n: int, out: Path, args: argparse.Namespace, workers: int
) -> None:
    """Run the ``n`` worst successful draws again with their bag in ``out/bags/draw_NNNNNN``; warn
    where a re-run's figures differ from the journaled ones (they should not: a draw is a function
    of the SPEC and its index)."""
    rank = spec.rank_by if any(spec.rank_by in r for r in rows) else "tracking_error.mean"
    ok = sorted((r for r in rows if r["status"] == "ok"), key=lambda r: -(r.get(rank) or 0.0))[:n]
    tasks = [DrawTask.of(spec, r["draw"], str(out / "bags" / f"draw_{r['draw']:06d}")) for r in ok]
    tasks = [t for t in tasks if not (Path(t.bag_dir) / "metrics.json").exists()]  # type: ignore[arg-type]
    by_draw = {r["draw"]: r for r in rows}
    skip = {"draw", "status", "error", "wall_s", "worker", *spec.columns}

    def check(row: dict[str, Any]) -> None:
        old = by_draw[row["draw"]]
        diff = [
            k
            for k, v in row.items()
            if k not in skip
            and not k.startswith("timing.")
            and k in old
            and old[k] != v
            and not (v != v and old[k] != old[k])
        ]  # NaN is NaN
        if row["status"] != "ok" or diff:
            print(
                f"slip-ukf-campaign: warning: draw {row['draw']} re-run with its bag differs "
                f"({row['error'] or ', '.join(diff[:5])})",
                file=sys.stderr,
            )

    if tasks and args.cluster:
        engine.run_dask(tasks, args.cluster, check)
    elif tasks:
        engine.run_local(tasks, min(workers, len(tasks)), check)


if __name__ == "__main__":
    sys.exit(main())
