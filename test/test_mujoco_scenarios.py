"""E9–E11 on the MuJoCo plant with the estimator settings shipped for the physics plants, unchanged:
the node suite reproduces the in-process run, re-estimation the node, the sweep runs on it, and
wherever MuJoCo's wheels slip (mean |true slip| after onset ≥ 0.02) the slip RMSE after onset is at
most 0.3× that slip. E10 (the one scenario where MuJoCo's own contact slips that much) runs in the
default suite; E9, E11, the 60 s node-suite run and the friction sweep in ``make test-slow``."""

from __future__ import annotations

import csv
import subprocess
import sys

import numpy as np
import pytest
import ros_helpers as rh
import yaml
from conftest import PARAMS

from slip_ukf_ros.analysis import reestimate as rees
from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config

pytest.importorskip("mujoco")

SLIP_FLOOR = 0.02  # the must-hold applies where the mean |true slip| after onset reaches it
ONSET = 0.01
FILES = {"e9": "e9_creep_incline_circle", "e10": "e10_creep_patch_line", "e11": "e11_creep_towing_circle"}
WHEELS = {"e9": (0, 1), "e10": (0,), "e11": (0, 1)}
LEVELS = [1.0, 0.3, 0.15, 0.08, 0.05]


def mujoco_file(name: str) -> str:
    return FILES[name].replace("creep", "mujoco")


def after_onset(log, k: int) -> tuple[float, float | None]:
    """(mean |true slip|, slip RMSE) of wheel ``k`` over the valid steps from the first |slip| > 0.01."""
    valid = log.slip_valid[:, k]
    true = np.where(valid, log.slip[:, k], 0.0)
    over = np.flatnonzero(np.abs(true) > ONSET)
    if over.size == 0:
        return float(np.mean(np.abs(log.slip[valid, k]))), None
    sel = valid & (np.arange(len(true)) >= over[0])
    err = log.x_hat[sel, 5 + k] - log.slip[sel, k]
    return float(np.mean(np.abs(log.slip[sel, k]))), float(np.sqrt(np.mean(err**2)))


def check_must_hold(name: str) -> list[tuple[int, float, float | None]]:
    log, metrics = run_experiment(load_config(PARAMS / f"{mujoco_file(name)}.yaml"))
    assert metrics["tracking_error"]["max"] < 1.0, metrics["tracking_error"]
    rows = []
    for k in WHEELS[name]:
        mean_true, rmse = after_onset(log, k)
        rows.append((k, mean_true, rmse))
        if mean_true >= SLIP_FLOOR:
            assert rmse <= 0.3 * mean_true, f"{name} wheel {k}: RMSE {rmse:.4f}, mean |slip| {mean_true:.4f}"
    print(name, "(wheel, mean |true slip| after onset, RMSE):", rows)
    return rows


def test_mujoco_files_change_only_the_plant() -> None:
    for name in FILES:
        creep = yaml.safe_load((PARAMS / f"{FILES[name]}.yaml").read_text())
        ours = yaml.safe_load((PARAMS / f"{mujoco_file(name)}.yaml").read_text())
        assert ours["plant"]["ros__parameters"]["backend"] == "mujoco"
        for section in ("/**", "estimator", "controller", "trajectory"):
            assert ours[section] == creep[section], (name, section)


def test_e10_on_mujoco_the_estimate_follows_the_wet_strip() -> None:
    """The left wheel brakes on the μ = 0.2 strip: measured mean |slip| 0.068 after onset, RMSE 0.0198."""
    rows = check_must_hold("e10")
    assert rows[0][1] >= SLIP_FLOOR  # MuJoCo's wheel really slips here


@pytest.mark.slow
@pytest.mark.parametrize("name", ["e9", "e11"])
def test_e9_e11_on_mujoco(name: str) -> None:
    """MuJoCo's default contact barely slips here (measured 0.002 on E9, 0.0056 on E11): the bound
    applies only where the slip reaches 0.02 (README: by how much, and what makes them slip)."""
    check_must_hold(name)


def suite_vs_sim(tmp_path, duration: str) -> tuple[dict, dict]:
    """E9 on MuJoCo through the node suite and in-process; re-estimation on the suite's bag
    reproduces the node's estimates (1e-9)."""
    got, ref = rh.launch_and_sim(PARAMS / "e9_mujoco_incline_circle.yaml", tmp_path, f"duration={duration}")
    assert got["params"]["plant"]["backend"] == "mujoco"
    configs, _ = rees.grid_configs(tmp_path / "launch" / "params.yaml", [], [])
    inputs, _ = rees.load_inputs(tmp_path / "launch" / "bag", applied=rees.uses_applied(configs[0]))
    est = rees.reestimate(inputs, configs)[0]
    agree = rees.agreement(est.x, est.P, *inputs.recorded)
    assert agree["steps"] >= 900 and agree["x"] <= 1e-9, agree
    return got, ref


def test_node_suite_reproduces_sim_and_reestimation_the_node_on_mujoco(tmp_path) -> None:
    got, ref = suite_vs_sim(tmp_path, "10.0")
    rh.assert_suite_reproduces_sim(got, ref)


@pytest.mark.slow
def test_node_suite_reproduces_sim_on_mujoco_e9_60s(tmp_path) -> None:
    """The whole of E9: every step's estimate and measurement within 1e-6 of the in-process run's.

    The two paths part by rounding, not by MuJoCo: the plant reproduces its inputs exactly, the
    first difference is 1.5e-16 in one torque (step 13, the node's and the in-process controller's
    arithmetic), which α = 0.001 amplifies to 1.7e-8 in the slip estimate and 8e-8 in the pose by
    60 s (measured). On the run's mean slip *estimate* (0.00126, a signed mean of slip both ways)
    that is 1.3e-6 relative, so the means are compared absolutely here (1e-6)."""
    got, ref = suite_vs_sim(tmp_path, "60.0")
    assert got["missed_steps"] == 0 and got["messages_complete"] and got["steps"] == ref["steps"] == 6000
    assert got["tracking_error"]["mean"] == pytest.approx(ref["tracking_error"]["mean"], rel=1e-6)
    for side in ("left", "right"):
        assert got["true_slip_mean"][side] == pytest.approx(ref["true_slip_mean"][side], rel=1e-6)
        assert got["slip_estimate_mean"][side] == pytest.approx(ref["slip_estimate_mean"][side], abs=1e-6)
    suite = rees.load_inputs(tmp_path / "launch" / "bag", applied=True)[0]
    sim = rees.load_inputs(tmp_path / "sim" / "run.mcap", applied=True)[0]
    assert np.abs(suite.recorded[0] - sim.recorded[0]).max() <= 1e-6
    assert np.abs(suite.y - sim.y).max() <= 1e-6


def test_the_sweep_runs_on_mujoco(tmp_path) -> None:
    args = [
        sys.executable,
        "-m",
        "slip_ukf_ros.app.sweep",
        str(PARAMS / "e9_mujoco_incline_circle.yaml"),
        "--set-grid",
        "plant.mu=1,0.05",
        "--set",
        "duration=3",
        "--via",
        "sim",
        "--no-progress",
        "--out",
        str(tmp_path / "sweep"),
    ]
    run = subprocess.run(args, capture_output=True, text=True, timeout=600, env=rh.ros_env())
    assert run.returncode == 0, run.stderr
    rows = list(csv.DictReader((tmp_path / "sweep" / "sweep.csv").open()))
    assert [float(r["plant.mu"]) for r in rows] == [1.0, 0.05]
    assert all(0 < float(r["e_max"]) < 1.0 for r in rows), rows


def sweep_row(mu: float) -> tuple[float, float, float, float]:
    """(μ, mean |true slip|, mean |estimate| from 5 s on, both wheels, valid steps; max ‖e‖)."""
    log, m = run_experiment(load_config(PARAMS / "e9_mujoco_incline_circle.yaml", [f"plant.mu={mu}"]))
    sel = (log.t >= 5.0)[:, None] & log.slip_valid
    return (
        mu,
        float(np.mean(np.abs(log.slip[sel]))),
        float(np.mean(np.abs(log.x_hat[:, 5:7][sel]))),
        m["tracking_error"]["max"],
    )


@pytest.mark.slow
def test_e9_friction_sweep_on_mujoco() -> None:
    """μ = 1 … 0.08 on MuJoCo's contact: no level loses the robot; truth and estimate do not fall
    as μ falls (measured: flat, 0.0019 true / 0.0029 estimated: inside the cone MuJoCo's creep does
    not depend on μ), the estimate within 0.01 of the truth."""
    rows = [sweep_row(mu) for mu in LEVELS[:-1]]
    print("\nμ, mean |true slip|, mean |estimate|, max ‖e‖:", rows)
    true, est, e_max = (np.array([r[k] for r in rows]) for k in (1, 2, 3))
    assert np.all(np.diff(true) >= -0.002), rows
    assert np.all(np.diff(est) >= -0.002), rows
    assert np.all(np.abs(est - true) <= 0.01), rows
    assert np.all(e_max < 1.0), rows


@pytest.mark.slow
@pytest.mark.xfail(
    strict=True,
    reason="measured: at μ = 0.05 on 2.5° MuJoCo loses the robot (mean |slip| 0.47, "
    "max ‖e‖ 24.7 m): μN ≈ 30 N against 27 N of slope, and the elliptic cone shares it with the "
    "side force (the creep plant's sideways grip is separate); README, docs/mujoco_plant.md",
)
def test_e9_on_mujoco_at_mu_005_keeps_the_robot() -> None:
    mu, true, est, e_max = sweep_row(0.05)
    print("\nμ = 0.05:", true, est, e_max)
    assert e_max < 1.0
