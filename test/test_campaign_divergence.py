"""A run that diverges is a named outcome (core/divergence.py): ``slip-ukf-sim`` stops it there,
says so in metrics.json and on one stderr line, exits 3, and keeps the run up to it in run.mcap;
the rule on a real run's log; the early stop of the per-step loop (PyBullet)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.app.sim import EXIT_DIVERGED, run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core import divergence

E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
E9 = PARAMS / "e9_creep_incline_circle.yaml"
#: gains of 1e300 with the torque limits at 1e300: the first step's torque is 8.7e297 N·m
BLOW_UP = ["controller.k4=1e300", "controller.k5=1e300", "controller.torque_limit=1e300", "plant.effort_limit=1e300"]


def test_sim_stops_a_diverged_run_with_one_line_and_exit_3(tmp_path) -> None:
    from mcap.reader import make_reader

    out = tmp_path / "run"
    sets = [x for s in ["duration=4.0", *BLOW_UP] for x in ("--set", s)]
    proc = subprocess.run(
        [sys.executable, "-m", "slip_ukf_ros.app.sim", str(E2), *sets, "--out", str(out), "--quiet"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == EXIT_DIVERGED == 3, proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.startswith("slip-ukf-sim")]
    assert len(lines) == 1 and "warning" not in proc.stderr, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and lines[0].startswith(f"slip-ukf-sim: {metrics['reason']}")
    assert metrics["reason"].startswith("diverged at t = 0.010 s (step 1): true position ran away: 4.19e+292 m")
    assert metrics["divergence"]["step"] == 1 and metrics["divergence"]["t"] == pytest.approx(0.01)
    assert all(math.isfinite(v) for v in metrics["tracking_error"].values())  # row 0 only: nothing inf scored
    assert not proc.stdout
    with (out / "run.mcap").open("rb") as f:
        odom = [m for _, _, m in make_reader(f).iter_messages(topics=["/odom"])]
    assert len(odom) == 1 and odom[0].log_time == 0  # the steps before the divergence: step 0


def test_a_run_that_completes_says_so_and_is_not_cut() -> None:
    log, metrics = run_experiment(load_config(E2, ["duration=1.0"]))
    assert metrics["status"] == "completed" and "divergence" not in metrics and "reason" not in metrics
    assert len(log.t) == 101 and metrics["steps"] == 100


def test_the_rule_on_a_real_log() -> None:
    """Non-finite or runaway rows of a real run's log: the first one decides, the log is cut
    before it; a heading beyond the bound alone is no divergence (θ is continuous)."""
    log, _ = run_experiment(load_config(E2, ["duration=1.0"]))
    assert divergence.first_bad_row(log) is None
    log.pose[:, 2] += 1.0e7  # θ: not a runaway
    log.x_hat[60, 5] = np.nan
    log.wheel_speed[40, 1] = -2.0e6
    assert divergence.first_bad_row(log) == (40, "true wheel speed ran away: 2e+06 rad/s, beyond the bound 1e+06")
    cut, found = divergence.settle(log, divergence.Divergence(101, 1.01, "the guard's"))
    assert found == divergence.Divergence(40, pytest.approx(0.40), found.reason)
    assert len(cut.t) == 40 and cut.P.shape == (40, 7, 7) and cut.x_hat.shape == (40, 7)
    assert divergence.first_bad_row(cut) is None


def test_the_per_step_loop_stops_where_the_estimate_diverges() -> None:
    """PyBullet (the per-step loop) with the blow-up gains: the plant holds up (its contact bounds
    the wheels), the estimate is NaN at step 1; the guard stops the run at the next plant step, not
    60 s later."""
    steps = []

    def count(plant):
        class Counted:
            def __getattr__(self, name):
                return getattr(plant, name)

            def step(self, *args):
                steps.append(1)
                return plant.step(*args)

        return Counted()

    log, metrics = run_experiment(load_config(E9, ["duration=60.0", *BLOW_UP]), plant_wrapper=count)
    assert metrics["status"] == "diverged" and metrics["divergence"]["step"] == 1, metrics.get("reason")
    assert "estimate x̂ not finite" in metrics["reason"]
    assert len(steps) == 2 and len(log.t) == 1  # stepped to t = 0.01 s, stopped before the next step
    assert metrics["timing"]["real_time_factor"] is not None


def test_a_run_diverged_at_its_first_step_publishes_no_nan() -> None:
    """Gains k1 = k3 = 1e300 (the torque limits as E2's): the first command is NaN, the plant holds
    zero torque; the run diverges at step 0 and its metrics.json has null where nothing is finite."""
    log, metrics = run_experiment(load_config(E2, ["duration=1.0", "controller.k1=1e300", "controller.k3=1e300"]))
    assert metrics["status"] == "diverged" and metrics["divergence"]["step"] == 0
    assert "commanded axle torque not finite" in metrics["reason"] and len(log.t) == 1
    assert metrics["torque"]["peak"] is None
    json.dumps({k: v for k, v in metrics.items() if k != "params"}, allow_nan=False)  # no NaN, no inf
