"""The chaos run of benchmarks/bench_soak.py, shortened: the estimator and controller as real
processes over DDS, fed robot-style by the robot of benchmarks/soak_robot.py for 60 s of
simulated time at 100 Hz, with a fault every 1–2 s from t = 10 s to 40 s: 20 faults, every kind
of the issue at least once (a stamp an hour ahead, the clock stepped back and forward, zero
stamps, zero and ×10 quaternions, a zero quaternion on the reference, a wheel named twice, a
short array, NaN, a second /odom writer, a flood, a dropout, the reference 10 m ahead); then the
same run without faults. The hour is the benchmark (``python benchmarks/bench_soak.py chaos``).
The robot is paced by the nodes' answers, never by the wall clock."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


@pytest.mark.slow
def test_chaos_no_crash_no_nan_and_the_slip_recovers():
    import bench_soak
    import soak_robot

    result = bench_soak.chaos(60.0, seed=3, gap_s=(1.0, 2.0), parallel=True)
    chaos, clean = result["chaos"], result["clean"]
    assert chaos["fault_kinds"] == sorted(soak_robot.FAULTS) and clean["faults"] == 0
    assert chaos["exit_codes"] == {"estimator": 0, "controller": 0} == clean["exit_codes"]
    assert chaos["all_finite"] and clean["all_finite"], (chaos["nonfinite"], clean["nonfinite"])
    assert 0.0 < chaos["peak_torque"] <= chaos["torque_limit"] == 6.0  # the 10 m jump included
    for run in (chaos, clean):  # the 10 s after the last fault (a NaN wheel speed): every step estimated
        assert run["estimates_in_window"] == run["window_steps"] == 1000
        # ... and from 3 s of stamps after it every step answered with torques: the robot's flow
        # control holds its stamps within 0.1 s of the answers from 2 s after a fault on
        # (bench_soak.SETTLE_STEPS), so from then on no estimate is stale against the reference
        # however long a node was starved (before: the watchdog, without /clock, on a starved
        # second; the steps in the unpaced 2 s answered from 1.62 s on at load 30, measured)
        assert run["torques_after_recovery"] == run["steps_after_recovery"] == 700, run["answered_from_s"]
    assert result["rmse_ratio"] <= 1.2, result
