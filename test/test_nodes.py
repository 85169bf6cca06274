"""The ROS 2 node suite with real processes and real DDS.

(a) ``slip-ukf-launch`` reproduces ``slip-ukf-sim`` on the E2 file (5 s); (b) the bag holds every
topic with the expected counts, for rosbags' AnyReader and the ``mcap`` reader alike, and its
series equal what the nodes published; (c) each node starts alone, resolved the way ``ros2 run``
does it from a colcon install, and stops cleanly on SIGINT; (d) a node killed mid-run ends the
run with a message naming it and a readable bag (test_faults_launch.py); (e) E8 low friction on
PyBullet runs with no missed step. Every process has ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and its own domain.
"""

from __future__ import annotations

import os
import signal
import subprocess
import time

import numpy as np
import pytest
import ros_helpers as rh
import yaml
from tolerance import assert_same_decoded

from slip_ukf_ros.bag.viewer import VIEWER_TOPICS
from slip_ukf_ros.nodes.common import START_LINE
from slip_ukf_ros.nodes.runner import UP_LINE
from slip_ukf_ros.wire import msgs

DURATION = rh.E2_SUITE_DURATION  # s (no slip in E2 before 10 s: what is compared needs no length)
STEPS = int(DURATION / 0.01)
APPLIED = "/slip_ukf/applied_torque"  # one per plant step taken: STEPS (the torque of t_K is never applied)
STEP_TOPICS = [t for t in msgs.TOPICS if t not in ("/reference_path", "/diagnostics", msgs.RUN_CONTROL, APPLIED)]
REL = 1e-6


def rel_diff(a: float, b: float) -> float:
    return abs(a - b) / max(abs(a), abs(b), 1e-300)


@pytest.fixture(scope="module")
def e2_runs(e2_suite_run):
    """The E2 file shortened to DURATION, once in-process and once through the node suite (the
    suite's shared run, conftest.py)."""
    return e2_suite_run


# --------------------------------------------------------------------------- (a)


def test_launch_reproduces_sim(e2_runs):
    sim, launch = e2_runs["sim"], e2_runs["launch"]
    assert launch["steps"] == sim["steps"] == STEPS
    assert launch["recorded_steps"] == STEPS + 1
    assert launch["missed_steps"] == 0
    for key in ("mean", "max", "final", "rms"):
        assert rel_diff(sim["tracking_error"][key], launch["tracking_error"][key]) < REL, key
    for key, value in sim["slip_rmse"].items():
        if value is None:
            assert launch["slip_rmse"][key] is None
        else:
            assert rel_diff(value, launch["slip_rmse"][key]) < REL, key
    assert rel_diff(sim["consistency"]["anis"], launch["consistency"]["anis"]) < REL
    assert rel_diff(sim["torque"]["peak"], launch["torque"]["peak"]) < REL
    for key in ("timing", "params", "missed_steps", "steps"):
        assert key in launch
    assert launch["params"]["plant"]["backend"] == "ode"


def test_launch_writes_run_directory(e2_runs):
    out = e2_runs["dir"]
    assert sorted(p.name for p in (out / "logs").glob("*.log")) == sorted(f"{n}.log" for n in rh.NODES)
    params = yaml.safe_load((out / "params.yaml").read_text())
    assert set(params) == {"/**", *rh.NODES}
    assert params["recorder"]["ros__parameters"]["out"] == str(out / "bag")
    assert (out / "bag" / "metadata.yaml").exists()
    assert START_LINE in (out / "logs" / "plant.log").read_text()


# --------------------------------------------------------------------------- (b)


def test_bag_counts_equal_published(e2_runs):
    m = e2_runs["launch"]["messages"]
    assert set(m) == set(msgs.TOPICS) | set(VIEWER_TOPICS)  # + /tf & co. derived by the recorder
    for topic in STEP_TOPICS:
        assert m[topic] == {"published": STEPS + 1, "recorded": STEPS + 1}, topic
    assert m[APPLIED] == {"published": STEPS, "recorded": STEPS}
    assert m["/reference_path"] == {"published": 1, "recorded": 1}
    # the 1 Hz summaries (the per-step statuses are on /slip_ukf/step_status, a step topic): each of
    # the four loop nodes at every whole second of sim time from 1 to at least DURATION - 1
    assert m["/diagnostics"]["published"] == m["/diagnostics"]["recorded"] >= 4 * (DURATION - 1)
    assert m["/diagnostics"]["published"] < STEPS
    # ready (repeated until the run starts), final and recorded statuses of the run protocol
    assert m[msgs.RUN_CONTROL]["published"] == m[msgs.RUN_CONTROL]["recorded"] >= 2 * len(rh.NODES)
    assert e2_runs["launch"]["messages_complete"]
    assert e2_runs["launch"]["nodes_final"] == sorted(rh.NODES)


def test_bag_read_by_anyreader(e2_runs):
    from rosbags.highlevel import AnyReader

    bag = e2_runs["dir"] / "bag"
    counts: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == {**msgs.TOPICS, **VIEWER_TOPICS}
        for conn, t_ns, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/slip_ukf/odom" and counts[conn.topic] in (1, STEPS + 1):
                msg = reader.deserialize(raw, conn.msgtype)
                assert msgs.stamp_to_ns(msg.header.stamp) == t_ns  # log time = header stamp
    for topic in STEP_TOPICS:
        assert counts[topic] == STEPS + 1, topic
    assert counts[APPLIED] == STEPS
    assert counts["/reference_path"] == 1


def test_bag_read_by_mcap_reader_equals_published(e2_runs):
    """The independent ``mcap`` reader (with mcap_ros2 decoding) sees the same messages, stamped
    at their log time, and the series equal what the in-process run published (sim's run.mcap)."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    from slip_ukf_ros.bag.reader import read_series

    mcap_file = next((e2_runs["dir"] / "bag").glob("*.mcap"))
    counts: dict[str, int] = {}
    poses, slips, taus = [], [], []
    with mcap_file.open("rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
        assert {s.encoding for s in summary.schemas.values()} == {"ros2msg"}
        assert {c.message_encoding for c in summary.channels.values()} == {"cdr"}
        wanted = {"/ground_truth/odom", "/slip_ukf/slip", "/wheel_left/torque"}
        for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=sorted(wanted)):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            assert msgs.stamp_to_ns(decoded.header.stamp) == message.log_time
            if channel.topic == "/ground_truth/odom":
                poses.append(msgs.odometry_to_arrays(decoded)[1])
            elif channel.topic == "/slip_ukf/slip":
                slips.append(msgs.wheel_arrays(decoded, "position"))
            else:
                taus.append(msgs.wrench_axle_torque(decoded))
        raw_counts: dict[str, int] = {}
        for _schema, channel, _message in reader.iter_messages():
            raw_counts[channel.topic] = raw_counts.get(channel.topic, 0) + 1
    assert all(counts[t] == STEPS + 1 for t in wanted)
    assert raw_counts == {t: v["recorded"] for t, v in e2_runs["launch"]["messages"].items()}

    ours = read_series(e2_runs["dir"] / "bag")  # rosbags path
    ref = read_series(e2_runs["sim_dir"] / "run.mcap")  # published in-process
    # two independent decoders of the same bytes (test/tolerance.py: a few ulp, not bit-equality)
    assert_same_decoded(np.asarray(poses), ours["/ground_truth/odom"]["pose"], "/ground_truth/odom pose")
    assert_same_decoded(np.asarray(slips), ours["/slip_ukf/slip"]["i"], "/slip_ukf/slip i")
    assert_same_decoded(np.asarray(taus), ours["/wheel_left/torque"]["tau"], "/wheel_left/torque tau")
    for topic, field in (
        ("/ground_truth/odom", "pose"),
        ("/slip_ukf/slip", "i"),
        ("/wheel_left/torque", "tau"),
        ("/slip_ukf/covariance", "P"),
        ("/reference", "pose"),
        ("/slip_ukf/odom", "twist_cov"),
    ):  # one estimate-message content
        np.testing.assert_array_equal(ours[topic]["t"], ref[topic]["t"])
        scale = float(np.abs(ref[topic][field]).max())  # 1e-6 of the series' scale
        np.testing.assert_allclose(ours[topic][field], ref[topic][field], rtol=0, atol=1e-6 * scale, err_msg=topic)


# --------------------------------------------------------------------------- (c)


def test_each_node_starts_alone_and_stops_on_sigint(tmp_path_factory):
    prefix = rh.colcon_install(tmp_path_factory.mktemp("colcon"))
    base = tmp_path_factory.mktemp("alone")
    procs = {}
    for name in rh.NODES:
        env = rh.installed_env(prefix)  # a domain of its own: the node is alone
        exe = rh.ros2_run_path("slip_ukf_ros", name, env)
        assert exe.is_file() and os.access(exe, os.X_OK), exe
        cmd = [str(exe), "--ros-args", "--params-file", str(rh.E2)]
        if name == "recorder":
            cmd += ["-p", f"out:={base / 'bag'}"]
        log = base / f"{name}.log"
        proc = subprocess.Popen(cmd, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT, cwd=base)
        procs[name] = (proc, log)
    try:
        for name, (proc, log) in procs.items():
            assert rh.wait_for_text(log, UP_LINE, 600, proc), f"{name} did not come up:\n{log.read_text()}"
        time.sleep(0.5)  # a little time to do something wrong (start a run alone); asserts nothing about speed
        for name, (_, log) in procs.items():
            assert START_LINE not in log.read_text(), name
        for proc, _ in procs.values():  # SIGINT to all at once: their drains overlap
            proc.send_signal(signal.SIGINT)
        for name, (proc, log) in procs.items():
            rc = proc.wait(timeout=rh.HANG_GUARD)
            assert rc == 0, f"{name} exited {rc}:\n{log.read_text()}"
            assert "Traceback" not in log.read_text(), log.read_text()
    finally:
        for proc, _ in procs.values():
            if proc.poll() is None:
                proc.kill()
    assert (base / "bag" / "metadata.yaml").exists()  # the recorder closed its (empty) bag


# --------------------------------------------------------------------------- (d)
# A node killed mid-run: test_faults_launch.py::test_killed_child_leaves_a_readable_bag_with_everything_...
# (one launch checks both: the run ends naming the node, no node is left, the bag reads).


# --------------------------------------------------------------------------- (e)


E8 = {
    "/**": {"ros__parameters": {"dt": 0.01, "duration": 4.0, "seed": 1}},
    "plant": {
        "ros__parameters": {
            "backend": "pybullet",
            "initial_pose": [0.0, 0.0, 0.0],
            "lateral_friction": 0.5,
            "measurement_noise_std": [0.01] * 5,
        }
    },
    "estimator": {"ros__parameters": {"alpha": 0.001, "r_diag": [1e-4] * 5, "x0": [0.0] * 7}},
    "controller": {"ros__parameters": {"k1": 1.0, "k2": 8.0, "k3": 2.0, "k4": 3.0, "k5": 3.0}},
    "trajectory": {
        "ros__parameters": {
            "shape": "circle",
            "v": 0.8,
            "omega": 0.2,
            "ramp": "none",
            "initial_pose": [0.0, 0.0, 0.0],
        }
    },
}


def test_e8_low_friction_pybullet_through_nodes(tmp_path):
    pytest.importorskip("pybullet")
    got, ref = rh.launch_and_sim(rh.PARAMS / "e8_bullet_low_friction_tuned.yaml", tmp_path, "duration=4.0")
    assert got["backend"] == "pybullet"
    # The in-process run feeds its estimator what /odom carries: the suite repeats it (measured
    # ≈ 4e-9 relative; the model parameters reach the nodes through the URDF, not the plant).
    rh.assert_suite_reproduces_sim(got, ref)


# --------------------------------------------------------------------------- user errors


def test_launch_rejects_bad_parameter_before_starting(tmp_path):
    run = rh.launch(rh.E2, tmp_path / "out", "plant.backend=gazebo", timeout=rh.HANG_GUARD)
    assert run.returncode == 2
    lines = [ln for ln in run.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "plant.backend" in lines[0], run.stderr
    assert not (tmp_path / "out" / "logs").exists()
