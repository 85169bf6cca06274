"""Real inputs: the estimator node on asynchronous, wall-clock-stamped robot topics.

One real ``estimator`` process (``torque_source: joint_states``, ``sensor_timeout``) fed by a test
peer playing a robot's drivers: odometry at 50 Hz, joint states 3 ms later at 100 Hz with the
wheels' efforts and joints the estimator does not use, stamped with the wall clock (t ≈ 1.8e9 s),
no ``/clock``. Every estimate is compared with :class:`~slip_ukf_ros.core.engine.StepEngine` run
in the test on the same messages (1e-9: the same arithmetic in another process).
"""

from __future__ import annotations

import math
import time

import faults_peer as fp
import numpy as np
import ros_helpers as rh
from faults_peer import Peer, start_node, stop_node

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_ukf, random_streams, robot_params
from slip_ukf_ros.core.engine import POSE_ROWS, WHEEL_ROWS, Measurement, StepEngine
from slip_ukf_ros.wire import msgs

DT = 0.01
#: s (wall) without a measurement before the estimator predicts: long enough that the test process,
#: waiting for each estimate before it sends the next message, never leaves such a gap by accident
#: on a loaded machine (0.3 s did: predictions between two sent messages)
SENSOR_TIMEOUT_S = 2.0
OUT = rh.ESTIMATOR_OUTPUTS
JOINTS = ("caster_left_joint", "wheel_right_joint", "arm_1_joint", "wheel_left_joint")  # a robot's order


def _estimate(peer: Peer, stamp: int) -> np.ndarray:
    def at(topic: str):
        return peer.got[topic][peer.stamps(topic).index(stamp)]

    pose = msgs.odometry_to_arrays(at("/slip_ukf/odom"))[1]
    om = msgs.wheel_arrays(at("/slip_ukf/joint_states"), "velocity")
    sl = msgs.wheel_arrays(at("/slip_ukf/slip"), "position")
    return np.concatenate([pose, om, sl])


def test_async_wall_clock_robot_topics_estimate_per_message_and_predict_on_silence(tmp_path) -> None:
    domain = fp.domain(0)
    peer = Peer(domain, name="robot_drivers")
    for topic in ("/odom", "/joint_states"):
        peer.publisher(topic)
    for topic in OUT:
        peer.subscriber(topic, copies=1 if topic == "/slip_ukf/covariance" else 2)
    log = tmp_path / "estimator.log"
    proc = start_node(
        "estimator",
        domain,
        log,
        "-p",
        "estimator:torque_source:=joint_states",
        "-p",
        f"estimator:sensor_timeout:={SENSOR_TIMEOUT_S}",
        "-p",
        "estimator:history_length:=0.1",
    )
    try:
        peer.wait(lambda: peer.matched(["/odom", "/joint_states"], list(OUT[:3])), rh.HANG_GUARD, "estimator endpoints")
        peer.wait_ready("estimator")
        config = load_config(rh.E2)
        ukf = make_ukf(config.node("estimator"), robot_params(config.shared), random_streams(config.shared["seed"])[1])
        replica = StepEngine(ukf.batch, DT, history_ns=msgs.to_ns(0.1))
        rng = np.random.default_rng(5)
        base = math.floor(time.time())  # a robot's stamps: its wall clock
        T, sent, expected = peer.T, [], {}
        omega, theta = 0.3 / 0.0985, math.pi / 4
        for k in range(40):
            t = base + k * DT
            if k % 2 == 0:
                s = 0.3 * k * DT
                pose = np.array([1.0 + s * math.cos(theta), 1.0 + s * math.sin(theta), theta])
                pose += 1e-3 * rng.standard_normal(3)
                msg = msgs.odometry(T, t + 1e-4 * rng.uniform(), pose, (0.0, 0.0), frame="odom", child="base_footprint")
                stamp = msgs.stamp_to_ns(msg.header.stamp)
                replica.add(Measurement(stamp, POSE_ROWS, msgs.odometry_to_arrays(msg)[1]))
                peer.send("/odom", msg)
            else:
                w = omega + 1e-2 * rng.standard_normal(2)
                effort = np.array([0.4, 0.5])
                msg = msgs.joint_state(
                    T,
                    t + 0.003 + 1e-4 * rng.uniform(),
                    JOINTS,
                    position=(0.0, 1.0, 0.2, 2.0),
                    velocity=(0.0, w[1], 0.0, w[0]),
                    effort=(0.0, effort[1], 3.0, effort[0]),
                )
                stamp = msgs.stamp_to_ns(msg.header.stamp)
                replica.add_torque(stamp, effort)
                replica.add(Measurement(stamp, WHEEL_ROWS, w))
                peer.send("/joint_states", msg)
            (step,) = replica.process()
            sent.append(stamp)
            expected[stamp] = step.x[0]
            if k == 0:
                continue  # the first message waits for the second: are they halves of one stamp?
            for s in sent:
                peer.wait(
                    lambda s=s: (
                        s in peer.stamps("/slip_ukf/slip")
                        and s in peer.stamps("/slip_ukf/odom")
                        and s in peer.stamps("/slip_ukf/joint_states")
                    ),
                    rh.HANG_GUARD,
                    f"estimate of message {k}",
                )
                np.testing.assert_allclose(_estimate(peer, s), expected[s], rtol=0, atol=1e-9)
        assert peer.stamps("/slip_ukf/slip") == sent  # one estimate per message, in order
        assert peer.got["/slip_ukf/odom"][-1].child_frame_id == "base_link"  # the estimator's own frames
        # silence: after sensor_timeout (SENSOR_TIMEOUT_S) predictions in steps of dt, a WARN status saying so.
        # Only the silence after the last message counts: under load the wall-clock gap between the
        # node's start and the first message can pass the timeout too (a WARN then, and no estimate).
        before = len(peer.statuses("estimator", "no measurements: predicting"))  # event + 1 Hz summaries
        peer.wait(lambda: len(peer.stamps("/slip_ukf/slip")) >= len(sent) + 5, rh.HANG_GUARD, "predictions")
        warned = peer.statuses("estimator", "no measurements: predicting")[before:]
        events = [s for s in warned if "period_s" not in s["values"]]  # not the 1 Hz summaries (WARN too)
        assert len(events) == 1 and all(s["level"] == 1 for s in warned)
        extra = np.diff([sent[-1], *peer.stamps("/slip_ukf/slip")[len(sent) :]])
        assert np.all(extra > 0) and np.all(extra % msgs.to_ns(DT) == 0)
        peer.wait(lambda: len(peer.statuses("estimator", "step")) >= len(sent) + 5, rh.HANG_GUARD, "their statuses")
        last = peer.statuses("estimator", "step")[len(sent) + 4]["values"]
        assert last["updated"] == "0" and int(last["predicted_only"]) >= 5 and last["rejected_old"] == "0"
        assert int(last["partial_updates"]) == 40
    finally:
        assert stop_node(proc, log) == 0
        peer.close()


def test_lockstep_late_measurement_within_history_is_rewound_into_the_estimate(tmp_path) -> None:
    """Lock-step with ``history_length``: step 11's measurement is predicted through when /clock
    moves on without it, then arrives after step 12: the filter rewinds, so step 13's estimate is
    exactly the in-order one with every measurement (where history 0 rejects it, test_faults_estimator)."""
    from test_faults_estimator import Replica, Rig

    r, rep = Rig(tmp_path, history_length=0.5), Replica()
    try:
        ys = {k: r.truth(k) for k in range(14)}
        for k in range(11):
            r.step(k, ys[k])
        r.clock(11)  # no measurement: the estimate of t_11 is a prediction
        r.estimate(11)
        r.torques(11)
        r.step(12, ys[12])
        r.send_measurement(11, ys[11])  # late, within the history
        x13 = r.step(13, ys[13])
        for k in range(14):
            want = rep.step(ys[k])
        np.testing.assert_allclose(x13, want, rtol=0, atol=1e-9)
        v = r.values(13)
        assert v["merged_late"] == 2 and v["rejected_old"] == 0  # its /odom and its /joint_states
        assert v["predicted_only"] == 1 and v["rewinds"] >= 1
    finally:
        r.close()
