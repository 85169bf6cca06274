"""The report's ODE study (SPEC §7, E1–E7) reproduced in-process, with the issue's bounds."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import PARAMS
from rosbags.highlevel import AnyReader

from slip_ukf_ros.app.sim import run_experiment
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.core.control import tracking_error


@pytest.fixture(scope="module")
def runs() -> dict[str, dict]:
    names = ["e2_ode_alpha0001_bezier", "e1_ode_no_compensation", "e2_ode_truth_oracle"]
    return {name: run_experiment(load_config(PARAMS / f"{name}.yaml"))[1] for name in names}


def test_e2_tracks_and_estimates_slip(runs) -> None:
    m = runs["e2_ode_alpha0001_bezier"]
    assert m["steps"] == 10000
    assert m["slip_rmse"]["left_after_onset"] <= 0.03
    assert m["slip_rmse"]["right_after_onset"] <= 0.03
    assert m["tracking_error"]["final"] <= 0.02
    assert m["repairs"] == 0


def test_e1_without_compensation_tracks_at_least_ten_times_worse(runs) -> None:
    e1, e2 = runs["e1_ode_no_compensation"], runs["e2_ode_alpha0001_bezier"]
    assert e1["tracking_error"]["mean"] >= 10 * e2["tracking_error"]["mean"]
    # ... while the filter still estimates the slip (report Fig. 3).
    assert e1["slip_rmse"]["left_after_onset"] <= 0.03 and e1["slip_rmse"]["right_after_onset"] <= 0.03


def test_truth_oracle_is_at_least_as_good_as_the_estimate(runs) -> None:
    oracle, e2 = runs["e2_ode_truth_oracle"], runs["e2_ode_alpha0001_bezier"]
    assert oracle["tracking_error"]["mean"] <= e2["tracking_error"]["mean"]
    assert oracle["tracking_error"]["final"] <= e2["tracking_error"]["final"]


def test_one_seed_fixes_a_run_and_streams_are_separate() -> None:
    base = ["duration=5.0"]
    a = run_experiment(load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", base))[0]
    b = run_experiment(load_config(PARAMS / "e2_ode_alpha0001_bezier.yaml", base))[0]
    np.testing.assert_array_equal(a.x_hat, b.x_hat)
    # Another filter initialisation leaves the plant's noise stream untouched (first sample).
    c = run_experiment(
        load_config(
            PARAMS / "e2_ode_alpha0001_bezier.yaml", [*base, "estimator.x0_noise_std=[0.2, 0.2, 0.2, 0, 0, 0, 0]"]
        )
    )[0]
    np.testing.assert_array_equal(a.measurement[0], c.measurement[0])
    assert not np.array_equal(a.x_hat[0], c.x_hat[0]) or not np.array_equal(a.x_hat[1], c.x_hat[1])


def test_theta_crossing_pi_keeps_estimates_and_errors_continuous() -> None:
    config = load_config(
        PARAMS / "e2_ode_alpha0001_bezier.yaml",
        [
            "duration=40.0",
            "trajectory.omega=0.5",
            "trajectory.initial_pose=[1.0, 1.0, 3.0]",
            "plant.initial_pose=[1.0, 1.0, 3.0]",
            "estimator.x0=[1.0, 1.0, 3.0, 0, 0, 0, 0]",
        ],
    )
    log, metrics = run_experiment(config)
    laps = (log.pose[-1, 2] - log.pose[0, 2]) / (2 * np.pi)
    assert laps > 2.5
    assert np.sum(np.abs(np.diff(log.measurement[:, 2])) > np.pi) >= 2  # the sensor wraps at ±π ...
    assert np.abs(np.diff(log.x_hat[:, 2])).max() < 0.05  # ... the estimate does not jump
    err = np.linalg.norm(tracking_error(log.pose, log.reference[:, :3]), axis=1)
    assert np.abs(np.diff(err)).max() < 0.01
    assert metrics["tracking_error"]["final"] < 0.05


def run_sim(tmp_path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "slip_ukf_ros.app.sim", *args], capture_output=True, text=True, cwd=tmp_path, timeout=600
    )


def test_sim_writes_metrics_and_a_readable_mcap(tmp_path) -> None:
    out = tmp_path / "run"
    proc = run_sim(tmp_path, str(PARAMS / "e2_ode_alpha0001_bezier.yaml"), "--set", "duration=3.0", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["steps"] == 300 and metrics["params"]["/**"]["duration"] == 3.0
    with AnyReader([out / "run.mcap"]) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        odom = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages() if c.topic == "/slip_ukf/slip"]
    assert counts["/odom"] == counts["/slip_ukf/slip"] == counts["/wheel_left/torque"] == 301
    assert metrics["slip_estimate_mean"]["left"] == pytest.approx(np.mean([m.position[0] for m in odom]), rel=1e-12)


@pytest.mark.parametrize(
    "override,needle",
    [
        ("estimator.alpah=0.5", "alpha"),  # unknown name, nearest suggested
        ("estimator.alpha=abc", "estimator.alpha"),  # wrong type
        ("dt=-0.01", "dt"),  # negative period
        ("plant.slip_left.times=[0, 20, 20, 60, 50, 100]", "slip_left.times"),  # decreasing times
        ("plant.slip_right.values=[0.0, 1.2, 0.0, 0.0, 0.0, 0.0]", "slip_right.values"),  # leaves [0, 1)
        ("trajectory.shape=spiral", "trajectory.shape"),
    ],
)
def test_bad_input_exits_2_with_one_line_before_anything_runs(tmp_path, override: str, needle: str) -> None:
    out = tmp_path / "never"
    proc = run_sim(tmp_path, str(PARAMS / "e2_ode_alpha0001_bezier.yaml"), "--set", override, "--out", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in proc.stderr, proc.stderr
    assert not out.exists()


def test_malformed_parameter_file_exits_2(tmp_path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant:\n  ros__parameters:\n    backend: [ode\n")
    proc = run_sim(tmp_path, str(bad), "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "bad.yaml" in proc.stderr and len(proc.stderr.strip().splitlines()) == 1
