"""Re-estimation of a fused run's bag (analysis/reestimate_fused.py) reproduces the recorded estimate.

The run: the ODE plant (E2) with the gyro at 200 Hz and a localization pose in ``map`` at 5 Hz,
0.15 s late (every pose rewinds the estimator), the right wheel slipping from 1 s and the left from
1.5 s, and the localization 1 m off for 0.6 s from 2.5 s (the NIS gate rejects those poses). Its bag is
read back and the fusion estimator run again on the recorded inputs:

- a ``slip-ukf-sim`` bag, in process (default suite) and through the command (slow);
- a ``slip-ukf-launch`` bag (real nodes over DDS, slow), stepped in the order the node published.

The re-estimate equals the recorded one to a tolerance on every step (measured: 7e-9 on the
simulator's bag, where the pose's yaw is decoded from its quaternion; 0 on the node's), with the
slip onsets, the late poses (rewinds) and the gated ones all in it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros.analysis import reestimate_fused as rf
from slip_ukf_ros.app.sim import applied_messages, run_experiment
from slip_ukf_ros.bag.runlog import write_run_mcap
from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import robot_params

E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"
IMU0 = "[" + ",".join(["false"] * 11 + ["true"] + ["false"] * 3) + "]"
POSE0 = "[true,true,false,false,false,true," + ",".join(["false"] * 9) + "]"
FUSED = [
    "plant.imu_rate=200",
    "plant.localization_rate=5",
    "plant.localization_delay=0.15",
    "plant.localization_jump=[2.5,0.6,1.0,0.0,0.0]",
    "plant.slip_right.times=[0.0,1.0,1.0,10.0]",
    "plant.slip_right.values=[0.0,0.0,0.3,0.3]",
    "plant.slip_left.times=[0.0,1.5,1.5,10.0]",
    "plant.slip_left.values=[0.0,0.0,0.1,0.1]",
    "estimator.imu0=imu",
    f"estimator.imu0_config={IMU0}",
    "estimator.pose0=localization_pose",
    f"estimator.pose0_config={POSE0}",
    "estimator.pose0_rejection_threshold=4.0",
]


def _check(inputs, est, seconds: float, atol: float) -> dict:
    """The re-estimate against the recorded one, and the run's events in it."""
    m = rf.metrics(inputs, est)
    x_rec, P_rec = inputs.recorded
    assert np.isfinite(est.x).all() and inputs.steps == int(round(seconds / 0.01)) + 1
    np.testing.assert_allclose(est.x, x_rec, rtol=0, atol=atol)
    np.testing.assert_allclose(est.P, P_rec, rtol=0, atol=atol)
    poses = m["updates"]["3"]
    assert m["engine"]["rewinds"] >= poses > 0  # every pose came late: merged by rewinding
    expected = int(seconds * 5)  # 5 Hz; those of the jump (2.5–3.1 s) gated, one still in flight at the end
    assert expected - 5 <= poses <= expected - 2, m["updates"]
    assert m["slip_rmse"]["right_after_onset"] < 0.06 and est.x[-1, 6] > 0.15, m["slip_rmse"]  # the slips moved
    return m


def test_a_simulator_bag_is_reestimated_as_recorded(tmp_path) -> None:
    seconds = 3.5
    config = load_config(E2, [*FUSED, f"duration={seconds}"])
    log, _ = run_experiment(config)
    write_run_mcap(log, tmp_path / "run.mcap", config, robot_params(config.shared), extra=applied_messages(log))
    inputs, est = rf.reestimate_bag(tmp_path, config)
    _check(inputs, est, seconds, 1e-6)


@pytest.mark.slow
def test_the_command_reestimates_a_simulator_bag(tmp_path) -> None:
    sets = [a for s in [*FUSED, "duration=4"] for a in ("--set", s)]
    subprocess.run(
        [sys.executable, "-m", "slip_ukf_ros.app.sim", str(E2), "--out", str(tmp_path / "run"), "--quiet", *sets],
        check=True,
        timeout=600,
    )
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "slip_ukf_ros.analysis.reestimate",
            str(tmp_path / "run"),
            str(E2),
            *sets,
            "--out",
            str(tmp_path / "re"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr
    got = json.loads((tmp_path / "re" / "metrics.json").read_text())
    assert got["fused"] and got["recorded_max_abs_diff"]["x"] < 1e-6 and got["recorded_max_abs_diff"]["steps"] == 401
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "slip_ukf_ros.analysis.reestimate",
            str(tmp_path / "run"),
            str(E2),
            *sets,
            "--set-grid",
            "estimator.alpha=0.001,0.01",
            "--out",
            str(tmp_path / "grid"),
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "--set-grid" in bad.stderr, bad.stderr


@pytest.mark.slow
def test_a_node_suite_bag_is_reestimated_as_the_node_published_it(tmp_path) -> None:
    seconds = 4.0
    sets = [a for s in [*FUSED, f"duration={seconds}"] for a in ("--set", s)]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    run = subprocess.run(
        [sys.executable, "-m", "slip_ukf_ros.app.launch", str(E2), "--out", str(tmp_path / "run"), "--quiet", *sets],
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    config = load_config(tmp_path / "run" / "params.yaml", [])
    inputs, est = rf.reestimate_bag(tmp_path / "run", config)
    m = _check(inputs, est, seconds, 1e-6)
    print(json.dumps({"recorded_max_abs_diff": m["recorded_max_abs_diff"], "engine": m["engine"]}))
