"""One draw in-process, inside a long-lived worker: import and compile once, then draw after draw.

A worker (a process of the local pool, or a Dask worker) calls :func:`init_worker` once: it
imports the simulator and runs a few steps of the base experiment, which loads every compiled
kernel the draws use. :func:`run_draw` then runs one draw through
:func:`slip_ukf_ros.app.sim.run_experiment` (no bag unless asked) and returns its row: the draw's
index, ``status`` (``ok``, ``diverged``, ``error``, ``timeout``), ``error`` (one line), ``wall_s``
(s, the whole draw: configuration, run and scoring) and every figure of metrics.json flattened to
dotted columns (``tracking_error.mean``, ``consistency.nis_bounds[0]``; ``timing.*`` are the loop's
wall-clock figures; ``params``, ``status`` and ``reason`` left out: the drawn parameters are
columns of their own, the outcome is ``status`` and ``error``).
A run that diverges (:mod:`slip_ukf_ros.core.divergence`) is stopped there by the simulator: its
row is ``diverged``, ``error`` says where and why, ``divergence.t`` and ``divergence.step`` where,
and its figures are those of the run up to it. A draw that raises becomes a row with its error;
one that runs past its timeout is stopped at its next plant step (the per-step loop; the ODE
plant's one compiled call is checked when it returns).
"""

from __future__ import annotations

import json
import os
import socket
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slip_ukf_ros.app.campaign.spec import BaseFile, CampaignSpec

STATUSES = ("ok", "diverged", "error", "timeout")
#: metrics.json entries that are not figures of the draw (see the module docstring)
NOT_FIGURES = ("params", "status", "reason")
WARMUP_S = 0.05  # s of the base experiment the initializer runs (loads the kernels)

_initialised: set[str] = set()  # the base files this process has warmed up with
_bases: dict[tuple[str, tuple[str, ...]], BaseFile] = {}


class DrawTimeoutError(Exception):
    """A draw ran longer than the campaign's ``timeout``."""


@dataclass(frozen=True)
class DrawTask:
    """What a worker needs for one draw: the base file and the SPEC's fixed overrides, the draw's
    settings (:class:`~.spec.Draw`) and its timeout (s); ``bag_dir``: also write ``run.mcap`` and
    ``metrics.json`` there (a kept bag)."""

    index: int
    base: str
    fixed: tuple[str, ...]
    settings: tuple[tuple[str, Any], ...]
    timeout: float
    bag_dir: str | None = None

    @classmethod
    def of(cls, spec: CampaignSpec, k: int, bag_dir: str | None = None) -> DrawTask:
        return cls(k, str(spec.base), spec.fixed, spec.draw(k).settings, spec.timeout, bag_dir)


def base_file(base: str, fixed: tuple[str, ...]) -> BaseFile:
    """The base file of a draw, read once per worker process."""
    key = (base, fixed)
    if key not in _bases:
        _bases[key] = BaseFile(base, fixed)
    return _bases[key]


def init_worker(task: DrawTask, ignore_sigint: bool = False) -> None:
    """Import the simulator and load its compiled kernels by running :data:`WARMUP_S` of
    ``task``'s draw (once per process and base file). ``ignore_sigint``: a pool worker leaves
    Ctrl-C to the command that owns it."""
    if ignore_sigint:
        import signal

        signal.signal(signal.SIGINT, signal.SIG_IGN)
    if task.base in _initialised:
        return
    from slip_ukf_ros.app.sim import run_experiment

    try:
        run_experiment(base_file(task.base, task.fixed).config((*task.settings, ("duration", WARMUP_S))))
    except Exception:  # noqa: BLE001, S110 - a failing draw shows in its row, with its error
        pass
    _initialised.add(task.base)


def run_draw(task: DrawTask) -> dict[str, Any]:
    """Run one draw; its row (never raises for a failing draw)."""
    from slip_ukf_ros.app.sim import run_experiment

    init_worker(task)
    tic = time.monotonic()
    deadline = tic + task.timeout
    row: dict[str, Any] = {"draw": task.index, "status": "ok", "error": None}
    try:
        config = base_file(task.base, task.fixed).config(task.settings)
        log, metrics = run_experiment(config, plant_wrapper=lambda plant: DeadlinePlant(plant, deadline, task.timeout))
        if time.monotonic() > deadline:
            took = time.monotonic() - tic
            raise DrawTimeoutError(f"the draw took {took:.1f} s, more than the timeout {task.timeout:g} s")
        if task.bag_dir:
            write_bag(task, config, log, metrics)
        if metrics.get("status") == "diverged":
            row.update(status="diverged", error=metrics["reason"])
        row.update(flatten({k: v for k, v in metrics.items() if k not in NOT_FIGURES}))
    except DrawTimeoutError as exc:
        row.update(status="timeout", error=str(exc))
    except Exception as exc:  # noqa: BLE001 - a failing draw is a row with its error; the campaign goes on
        row.update(status="error", error=f"{type(exc).__name__}: {' '.join(str(exc).split())}"[:500])
    row["wall_s"] = time.monotonic() - tic
    row["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    return row


class DeadlinePlant:
    """A plant whose ``step`` raises :class:`DrawTimeoutError` once ``deadline`` (time.monotonic) is past."""

    def __init__(self, plant: Any, deadline: float, timeout: float):
        self._plant, self._deadline, self._timeout = plant, deadline, timeout

    def __getattr__(self, name: str) -> Any:
        return getattr(self._plant, name)

    def step(self, *args: Any, **kwargs: Any) -> Any:
        if time.monotonic() > self._deadline:
            raise DrawTimeoutError(
                f"stopped at t = {getattr(self._plant, 't', float('nan')):.2f} s of simulated time: "
                f"more than the timeout {self._timeout:g} s of wall time"
            )
        return self._plant.step(*args, **kwargs)


def write_bag(task: DrawTask, config: Any, log: Any, metrics: dict[str, Any]) -> None:
    """``run.mcap`` and ``metrics.json`` of a draw in ``task.bag_dir`` (as ``slip-ukf-sim`` writes them)."""
    from slip_ukf_ros.bag.runlog import write_run_mcap
    from slip_ukf_ros.compose.factory import robot_params

    out = Path(task.bag_dir)  # type: ignore[arg-type]
    out.mkdir(parents=True, exist_ok=True)
    write_run_mcap(log, out / "run.mcap", config, robot_params(config.shared), overwrite=True)
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")


def flatten(tree: Any, prefix: str = "") -> dict[str, Any]:
    """Nested dicts and lists → ``{"a.b": x, "a.c[0]": y}`` (leaves: numbers, strings, booleans, None)."""
    if isinstance(tree, dict):
        out: dict[str, Any] = {}
        for key, value in tree.items():
            out.update(flatten(value, f"{prefix}.{key}" if prefix else str(key)))
        return out
    if isinstance(tree, (list, tuple)):
        out = {}
        for i, value in enumerate(tree):
            out.update(flatten(value, f"{prefix}[{i}]"))
        return out
    return {prefix: tree}
