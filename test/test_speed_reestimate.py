"""reestimated.mcap from byte templates (analysis/reestimate.write_estimate_mcap) against the
message-by-message writer it replaced (kept here as the reference): the same file, byte for byte,
and the hand-made /diagnostics CDR against rosbags'."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from conftest import PARAMS

from slip_ukf_ros import msgs
from slip_ukf_ros.analysis import reestimate as re
from slip_ukf_ros.bag.cdr_template import diagnostic_array_cdr
from slip_ukf_ros.config import load_config

E2 = PARAMS / "e2_ode_alpha0001_bezier.yaml"


def reference_write_estimate_mcap(path: Path, run_path: Path, inputs, est, config) -> dict[str, int]:
    """The per-message writer (rosbags dataclasses and serialize_cdr), as it was before."""
    from slip_ukf_ros.bag.reader import iter_raw
    from slip_ukf_ros.bag.writer import McapFileWriter

    T = msgs.rosbags_resolver()
    twists, twist_covs = re.estimated_twists(re._Models(config.shared, inputs.torso), est.x, est.P)
    skip = {'/slip_ukf/odom', '/slip_ukf/joint_states', '/slip_ukf/slip', '/slip_ukf/covariance', '/diagnostics'}
    with McapFileWriter(path) as bag:
        for topic, typename in msgs.TOPICS.items():
            bag.add_topic(topic, typename)
        for topic, t_ns, data in iter_raw(run_path):
            if topic not in skip and topic in msgs.TOPICS:
                bag.write(topic, t_ns, data, trusted=True)
        for k, stamp in enumerate(inputs.stamp_ns.tolist()):
            t = stamp * 1e-9
            x, P = est.x[k], est.P[k]
            odom = msgs.odometry(T, t, x[:3], twists[k], P[:3, :3], twist_covs[k])  # as the estimator node sends it
            bag.write('/slip_ukf/odom', stamp, odom)
            bag.write('/slip_ukf/joint_states', stamp, msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=x[3:5]))
            bag.write('/slip_ukf/slip', stamp, msgs.slip_estimate(T, t, x[5:7], np.diag(P)[5:7]))
            bag.write('/slip_ukf/covariance', stamp, msgs.covariance_array(T, P))
            bag.write('/diagnostics', stamp, msgs.diagnostics(T, t, 'reestimate', 0, 'step', {
                'step': k, 'nis': float(est.nis[k]), 'repairs': est.repairs}))
        return bag.message_counts()


def test_estimate_file_is_byte_identical_to_reference(tmp_path):
    from slip_ukf_ros.sim import main

    run_dir = tmp_path / "run"
    assert main([str(E2), "--set", "duration=3.0", "--out", str(run_dir)]) == 0
    config = load_config(E2, ["duration=3.0"])
    inputs, _ = re.load_inputs(run_dir / "run.mcap")
    est = re.reestimate(inputs, [config], keep_P=True)[0]
    est.nis[4] = np.nan  # a NaN NIS is written as the reference writes it
    ref, new = tmp_path / "ref.mcap", tmp_path / "new.mcap"
    counts_ref = reference_write_estimate_mcap(ref, run_dir / "run.mcap", inputs, est, config)
    counts_new = re.write_estimate_mcap(new, run_dir / "run.mcap", inputs, est, config)
    assert counts_new == counts_ref and counts_new["/slip_ukf/odom"] == 301
    assert new.read_bytes() == ref.read_bytes()


@pytest.mark.parametrize("values", [{}, {"step": 12345, "nis": 2.5e-7, "repairs": 0}, {"ä": "ünïcode", "x": True}])
def test_diagnostic_cdr_equals_rosbags(values):
    T = msgs.rosbags_resolver()
    for level in (0, 2):
        m = msgs.diagnostics(T, 12.345, "node", level, "message", values)
        want = bytes(T.typestore.serialize_cdr(m, "diagnostic_msgs/msg/DiagnosticArray"))
        got = diagnostic_array_cdr(msgs.to_ns(12.345), "", [
            (level, "node", "message", msgs.HARDWARE_ID, [(k, msgs._value_str(v)) for k, v in values.items()])])
        assert got == want
