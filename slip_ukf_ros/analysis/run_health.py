"""Health figures of a finished run for metrics.json: the running NIS check over its NIS series
(core/consistency.py, the same window and band as the estimator node's) and whether the ground
could carry what the robot was asked to do (core/traction.py); and the one line a command prints
on stderr when either went wrong."""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from slip_ukf_ros.core import consistency, traction

TUNE_FIX = "--tune estimator.q_diag,estimator.r_diag --out DIR"


def tune_hint(bag: str, params: str) -> str:
    """The ``slip-ukf-tune`` command that refits Q and R on ``bag`` with ``params``."""
    return f"slip-ukf-tune {bag} {params} {TUNE_FIX}"


def nis_check(est: dict[str, Any], t: np.ndarray, nis: np.ndarray, dof: np.ndarray | int, hint: str) -> dict:
    """``nis_check`` of metrics.json: :func:`core.consistency.scan` with the section's window and band."""
    monitor = consistency.monitor_from(est, hint)
    return {**consistency.scan(monitor, t, nis, dof), "probability": float(est.get("nis_check_probability", 0.99))}


def sim_figures(log: Any, config: Any, bag: str = "OUT/run.mcap", params: str | None = None) -> dict[str, Any]:
    """``nis_check`` and ``traction`` of an in-process run (a :class:`~slip_ukf_ros.core.loop.RunLog`)."""
    est, plant = config.node("estimator"), config.node("plant")
    hint = tune_hint(bag, params or config.source)
    dof = log.nis_dof if len(log.nis_dof) == len(log.t) else 5
    figures = {"nis_check": nis_check(est, log.t, log.nis, dof, hint)}
    r = float(config.shared["wheel_radius"])
    mass = float(np.median(log.mass)) if len(log.mass) else float(config.shared["mass"])
    figures["traction"] = traction.traction_check(
        log.t, log.applied, log.reference[:, 3], log.reference[:, 4], r, mass, traction.plant_mu(plant)
    )
    return figures


def warn(metrics: dict[str, Any], command: str) -> None:
    """Print on stderr what went wrong in the run (inconsistent filter, traction-limited ground)."""
    line = consistency.stderr_line(metrics.get("nis_check") or {}, command)
    if line:
        print(line, file=sys.stderr)
    tr = metrics.get("traction")
    if tr and tr["traction_limited"]:
        print(
            f"{command}: traction-limited: the run asked for up to {tr['requested_accel_max']:.2f} m/s², the "
            f"ground gives μ·g = {tr['available_accel']:.2f} m/s² (μ = {tr['mu']:g}) for {tr['limited_s']:.1f} s "
            f"in all ({tr['limited_longest_s']:.1f} s at most in a row): the wheels slide whatever the estimate",
            file=sys.stderr,
        )
