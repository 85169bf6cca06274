"""``controller.output``: effort arrays for ros2_control, TwistStamped for diff_drive_controller.

A real ``controller`` process per output, fed the estimate and the reference by a test peer
(test/faults_peer.py); what it commands is compared with the core controller run in the test
on the same input: ``effort`` must carry its axle torques, ``cmd_vel`` the no-slip body twist of
its slip-compensated desired wheel speeds ξ_d (1e-12: the same arithmetic in another process).
"""

from __future__ import annotations

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh
from faults_peer import Peer, start_node, stop_node
from rclpy.qos import QoSProfile

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_controller, robot_params
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.nodes.messaging import STEP_QOS
from slip_ukf_ros.wire import msgs, robot_msgs

DT = 0.01
#: s (wall) the controller waits for an estimate before its watchdog (test_watchdog_on_the_wall_clock_...)
WATCHDOG_S = 2.0
IN = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/reference", "/clock")


def _listen(peer: Peer, topic: str) -> None:
    typename, store = robot_msgs.topic_type(topic), peer.T.typestore

    def on_raw(raw: bytes) -> None:
        peer.got[topic].append(store.deserialize_cdr(raw, typename))

    qos: QoSProfile = STEP_QOS
    peer.subs[topic].append(peer.node.create_subscription(peer._types(typename), topic, on_raw, qos, raw=True))


def _twist_of(params: RobotParams, xi_d: np.ndarray) -> np.ndarray:
    """The body twist diff_drive_controller turns into wheel speeds ξ_d (no slip in its model)."""
    return np.array([params.r * (xi_d[0] + xi_d[1]) / 2, params.r * (xi_d[1] - xi_d[0]) / params.b])


@pytest.mark.parametrize("output", ["effort", "cmd_vel"])
def test_controller_outputs_for_robot_controllers(tmp_path, output) -> None:
    domain = fp.domain(0)
    peer = Peer(domain, name="robot_base")
    topic = robot_msgs.EFFORT_TOPIC if output == "effort" else robot_msgs.CMD_VEL_TOPIC
    for t in IN:
        peer.publisher(t)
    _listen(peer, topic)
    log = tmp_path / "controller.log"
    proc = start_node(
        "controller",
        domain,
        log,
        "-p",
        f"controller:output:={output}",
        "-p",
        "base_frame_id:=base_footprint",
        "-p",
        "controller:torque_limit:=1000000.0",
    )  # E2's, as load_config resolves it below
    try:
        peer.wait(
            lambda: peer.subs[topic][0].get_publisher_count() > 0 and peer.matched(list(IN), []),
            rh.HANG_GUARD,
            "controller endpoints",
        )
        config = load_config(rh.E2)
        params = robot_params(config.shared)
        core = make_controller(config.node("controller"))
        T = peer.T
        slip = np.array([0.1, 0.2])
        for k in range(30):
            t = k * DT
            pose = np.array([1.0 + 0.2 * t, 1.0, 0.0])
            omega = np.array([2.0, 2.1])
            q_r, v_r, w_r = np.array([1.05 + 0.3 * t, 1.02, 0.0]), 0.3, 0.05
            peer.send("/reference", msgs.odometry(T, t, q_r, (v_r, w_r)))
            peer.send("/slip_ukf/odom", msgs.odometry(T, t, pose, (0.0, 0.0)))
            peer.send("/slip_ukf/joint_states", msgs.measured_joint_states(T, t, omega))
            peer.send("/slip_ukf/slip", msgs.slip_estimate(T, t, slip, (0.0, 0.0)))
            peer.send("/clock", msgs.clock(T, t))
            peer.wait(lambda n=k + 1: len(peer.got[topic]) >= n, rh.HANG_GUARD, f"{output} command {k}")
            out = core.compute(params, pose, omega, slip, q_r, v_r, w_r)
            got = peer.got[topic][k]
            if output == "effort":
                np.testing.assert_allclose(np.asarray(got.data), out.axle, rtol=1e-12, atol=1e-12)
                assert list(got.layout.dim) == []
            else:
                assert msgs.stamp_to_ns(got.header.stamp) == msgs.to_ns(t) and got.header.frame_id == "base_footprint"
                tw = np.array([got.twist.linear.x, got.twist.angular.z])
                np.testing.assert_allclose(tw, _twist_of(params, out.xi_d), rtol=1e-12, atol=1e-12)
                # the base's own inverse kinematics of that twist gives back the slip-compensated ξ_d
                wheels = (tw[0] + np.array([-1.0, 1.0]) * tw[1] * params.b / 2) / params.r
                np.testing.assert_allclose(wheels, out.xi_d, rtol=1e-12)
    finally:
        assert stop_node(proc, log) == 0
        peer.close()


def test_watchdog_on_the_wall_clock_without_clock_topic(tmp_path) -> None:
    """A robot has no /clock: estimates stamped with its wall clock stop coming, so after
    ``estimate_timeout`` (:data:`WATCHDOG_S`, measured on the node's clock from the last estimate's
    arrival) the controller sends zero torques, about once per dt, with an ERROR status; estimates
    end it. The timeout is a wall one: 2 s, so that the test process taking its time between two
    estimates on a loaded machine does not fire it before the silence (0.2 s did)."""
    import time

    domain = fp.domain(0)
    peer = Peer(domain, name="robot_base")
    for t in IN[:4]:
        peer.publisher(t)
    for t in (*msgs.TORQUE_TOPICS, "/diagnostics", msgs.RUN_CONTROL):
        peer.subscriber(t, copies=3 if t in msgs.TORQUE_TOPICS else 2)
    log = tmp_path / "controller.log"
    proc = start_node("controller", domain, log, "-p", f"controller:estimate_timeout:={WATCHDOG_S}")
    try:
        peer.wait(lambda: peer.matched(list(IN[:4]), list(msgs.TORQUE_TOPICS)), rh.HANG_GUARD, "controller endpoints")
        T, base = peer.T, float(int(time.time()))

        def send(k: int) -> None:
            t = msgs.Nanoseconds(int(base * 1e9) + k * 10_000_000)
            peer.send("/reference", msgs.odometry(T, t, np.array([1.0, 1.0, 0.0]), (0.3, 0.0)))
            peer.send("/slip_ukf/odom", msgs.odometry(T, t, np.array([1.0, 1.0, 0.0]), (0.0, 0.0)))
            peer.send("/slip_ukf/joint_states", msgs.measured_joint_states(T, t, np.array([3.0, 3.0])))
            peer.send("/slip_ukf/slip", msgs.slip_estimate(T, t, np.zeros(2), (0.0, 0.0)))

        for k in range(5):
            send(k)
            peer.wait(lambda n=k + 1: len(peer.got[msgs.TORQUE_TOPICS[0]]) >= n, rh.HANG_GUARD, f"torques {k}")
        assert all(msgs.wrench_axle_torque(m) != 0.0 for m in peer.got[msgs.TORQUE_TOPICS[0]])
        peer.wait(lambda: len(peer.got[msgs.TORQUE_TOPICS[0]]) >= 15, rh.HANG_GUARD, "watchdog zero torques")
        zeros = peer.got[msgs.TORQUE_TOPICS[0]][5:]
        assert all(msgs.wrench_axle_torque(m) == 0.0 for m in zeros)
        stamps = [msgs.stamp_to_ns(m.header.stamp) for m in zeros]
        assert stamps[0] > int(base * 1e9) + msgs.to_ns(WATCHDOG_S)  # the node's clock
        assert np.all(np.diff(stamps) >= 10_000_000)  # at most one per dt
        errors = peer.statuses("controller", "no estimate")
        assert errors and errors[0]["level"] == 2
        send(100)
        peer.wait(lambda: bool(peer.statuses("controller", "estimates back")), rh.HANG_GUARD, "estimates back")
    finally:
        assert stop_node(proc, log) == 0
        peer.close()
