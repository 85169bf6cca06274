"""Where the draws run, and the journal that makes a campaign resumable.

- **Local pool** (default): :class:`concurrent.futures.ProcessPoolExecutor` with ``workers``
  processes (``spawn``), each initialised once by :func:`~.worker.init_worker` (imports, compiled
  kernels), then fed draw after draw; nothing per draw starts a process. A worker that dies (a
  crash inside a physics engine) breaks the pool: a new pool takes the remaining draws, up to
  :data:`MAX_POOL_RESTARTS` times.
- **Dask distributed** (``--cluster tcp://HOST:PORT``): the draws are tasks of a Dask scheduler's
  workers (``dask-scheduler`` / ``dask-worker``, or a ``LocalCluster``); each worker process
  initialises itself at its first draw. docs/campaign.md says why Dask and not Ray.

Either way the results come back to this process, which appends each finished draw to the
:class:`Journal` at once: a campaign killed at any instant (SIGKILL included) keeps every draw
journaled before it, and the same command runs only the others.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import get_context
from pathlib import Path
from typing import Any

from slip_ukf_ros.app.campaign.worker import DrawTask, init_worker, run_draw
from slip_ukf_ros.base.cli import UserError

MAX_POOL_RESTARTS = 3
JOURNAL = "journal.jsonl"


class Journal:
    """Append-only record of finished draws: one JSON line per draw (its row), each written by one
    ``write(2)`` on an ``O_APPEND`` descriptor, so a killed campaign leaves whole lines (a line
    torn by a machine crash is dropped when the journal is opened again). Floats are written with
    ``repr`` (JSON), so they read back bit for bit."""

    def __init__(self, path: Path):
        self.path = path
        self.rows: dict[int, dict[str, Any]] = {}
        if path.exists():
            self._read()
        self._fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)

    def _read(self) -> None:
        data = self.path.read_bytes()
        whole = data[: data.rfind(b"\n") + 1]
        if len(whole) != len(data):  # a torn last line: cut it so the next line starts clean
            os.truncate(self.path, len(whole))
        for line in whole.splitlines():
            try:
                row = json.loads(line)
            except ValueError:
                continue
            self.rows.setdefault(int(row["draw"]), row)

    def append(self, row: dict[str, Any]) -> None:
        os.write(self._fd, (json.dumps(row) + "\n").encode())
        self.rows.setdefault(int(row["draw"]), row)

    def close(self) -> None:
        os.fsync(self._fd)
        os.close(self._fd)


def _pool_initializer(first: DrawTask) -> None:
    """A pool worker: dies with the command (Linux: PR_SET_PDEATHSIG), leaves Ctrl-C to it, warms up."""
    _die_with_parent()
    init_worker(first, ignore_sigint=True)


def _die_with_parent() -> None:
    if not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass


def run_local(tasks: Iterable[DrawTask], workers: int, on_row: Callable[[dict[str, Any]], None]) -> None:
    """Run ``tasks`` on a local pool of ``workers`` processes; ``on_row`` gets each row as it finishes."""
    pending = {t.index: t for t in tasks}
    if not pending:
        return
    restarts = 0
    while pending:
        pool = ProcessPoolExecutor(
            max_workers=workers,
            mp_context=get_context("spawn"),
            initializer=_pool_initializer,
            initargs=(next(iter(pending.values())),),
        )
        futures = {pool.submit(run_draw, t): t.index for t in pending.values()}
        try:
            for fut in as_completed(futures):
                row = fut.result()
                del pending[futures[fut]]
                on_row(row)
        except BrokenProcessPool:
            restarts += 1
            if restarts > MAX_POOL_RESTARTS:
                raise UserError(
                    f"worker processes died {restarts} times; {len(pending)} draws not run "
                    "(the finished ones are journaled: run the same command again)"
                ) from None
            print(f"slip-ukf-campaign: a worker process died; {len(pending)} draws go to a new pool", file=sys.stderr)
        except BaseException:
            pool.shutdown(wait=False, cancel_futures=True)
            _kill_workers(pool)
            raise
        finally:
            pool.shutdown(wait=True, cancel_futures=True)


def _kill_workers(pool: ProcessPoolExecutor) -> None:
    """Stop the pool's workers now (an interrupted campaign: their draws are not journaled)."""
    for proc in list((getattr(pool, "_processes", None) or {}).values()):
        if proc.is_alive():
            proc.kill()


def run_dask(
    tasks: Iterable[DrawTask], address: str, on_row: Callable[[dict[str, Any]], None], option: str = "--cluster"
) -> None:
    """Run ``tasks`` on the Dask scheduler at ``address`` (given by ``option``, for errors); ``on_row``
    gets each row as it finishes."""
    try:
        from dask.distributed import Client
        from dask.distributed import as_completed as dask_completed
    except ImportError:
        raise UserError(f"{option} needs Dask distributed: pip install 'slip_ukf_ros[cluster]'") from None
    try:
        client = Client(address, timeout=30)
    except (OSError, TimeoutError) as exc:
        raise UserError(f"{option} {address}: cannot connect ({' '.join(str(exc).split())})") from None
    with client:
        tasks = list(tasks)
        if not tasks:
            return
        futures = client.map(run_draw, tasks, key=[f"slip-ukf-draw-{t.index}-{id(tasks)}" for t in tasks], pure=False)
        try:
            for fut in dask_completed(futures):
                on_row(fut.result())
        except BaseException:
            client.cancel(futures)  # a draw already running on a worker finishes there, unrecorded
            raise
