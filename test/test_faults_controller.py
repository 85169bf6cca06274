"""Controller node faults: no estimate → zero torque and an ERROR until estimates return;
torques saturated; slip clamped before 1/(1 − i); non-finite input → zero torque; a jumping
reference is followed without torques beyond the limit.

Each test starts one real ``controller`` process; the test plays estimator, trajectory and plant
over real DDS (:class:`Rig`). Expected torques come from the core controller run in the test.
"""

from __future__ import annotations

import math

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh
from faults_peer import Peer, start_node, stop_node

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_controller, robot_params
from slip_ukf_ros.core import angles
from slip_ukf_ros.core.control import tracking_error
from slip_ukf_ros.wire import msgs

DT = 0.01
IN = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/reference", "/clock")
OUT = (*msgs.TORQUE_TOPICS, "/diagnostics", msgs.RUN_CONTROL)


def t_ns(k: int) -> int:
    return msgs.to_ns(k * DT)


class Rig:
    def __init__(self, tmp_path, slot: int = 0, **controller: object):
        self.domain = fp.domain(slot)
        self.peer = Peer(self.domain)
        for topic in IN:
            self.peer.publisher(topic)
        for topic in OUT:
            self.peer.subscriber(topic, copies=3 if topic in msgs.TORQUE_TOPICS else 2)  # as the node waits for
        self.log = tmp_path / "controller.log"
        args = [a for k, v in controller.items() for a in ("-p", f"controller:{k}:={v}")]
        self.proc = start_node("controller", self.domain, self.log, *args)
        self.peer.watch(self.proc, self.log)  # a wait fails at once if the node exits (with its log)
        self.peer.wait(lambda: self.peer.matched(list(IN), list(OUT[:2])), rh.HANG_GUARD, "controller endpoints")
        self.peer.wait_ready("controller")
        config = load_config(rh.E2, [f"controller.{k}={v}" for k, v in controller.items()])
        self.params = robot_params(config.shared)
        self.core = make_controller(config.node("controller"))  # the same law, run in the test
        self.T = self.peer.T

    def send(
        self, k: int, pose, omega, slip, q_r, v_r: float, w_r: float, estimate: bool = True, clock: bool = True
    ) -> None:
        T, t = self.T, k * DT
        self.peer.send("/reference", msgs.odometry(T, t, q_r, (v_r, w_r)))
        if estimate:
            self.peer.send("/slip_ukf/odom", msgs.odometry(T, t, pose, (0.0, 0.0)))
            self.peer.send("/slip_ukf/joint_states", msgs.measured_joint_states(T, t, omega))
            self.peer.send("/slip_ukf/slip", msgs.slip_estimate(T, t, slip, (0.0, 0.0)))
        if clock:
            self.clock(k)

    def clock(self, k: int) -> None:
        self.peer.send("/clock", msgs.clock(self.T, k * DT))

    def torques(self, k: int, timeout: float = rh.HANG_GUARD) -> np.ndarray:
        stamp = t_ns(k)
        self.peer.wait(lambda: all(stamp in self.peer.stamps(t) for t in msgs.TORQUE_TOPICS), timeout, f"torques {k}")
        return np.array(
            [msgs.wrench_axle_torque(self.peer.got[t][self.peer.stamps(t).index(stamp)]) for t in msgs.TORQUE_TOPICS]
        )

    def expected(self, pose, omega, slip, q_r, v_r: float, w_r: float) -> np.ndarray:
        """The core controller on what the node decodes (θ after the quaternion round trip)."""
        wire = np.array(pose, dtype=float)
        wire[2] = angles.wire_yaw(float(wire[2]))
        ref = np.array(q_r, dtype=float)
        ref[2] = angles.wire_yaw(float(ref[2]))
        omega, slip = np.asarray(omega, float), np.asarray(slip, float)
        return self.core.compute(self.params, wire, omega, slip, ref, v_r, w_r).axle

    def statuses(self, message: str | None = None) -> list[dict]:
        return self.peer.statuses("controller", message)

    def close(self) -> None:
        try:
            assert stop_node(self.proc, self.log) == 0
        finally:
            self.peer.close()


@pytest.fixture
def rig(tmp_path):
    rigs = []

    def make(**controller):
        path = tmp_path / f"rig{len(rigs)}"
        path.mkdir()
        rigs.append(Rig(path, len(rigs), **controller))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


POSE = np.array([0.0, 0.0, 0.0])


def test_no_estimate_zero_torque_and_error_until_estimates_return(rig):
    """The watchdog counts sim time (/clock) but looks at it from a wall-clock poll (every 20 ms):
    the test drives the clock itself, one /clock at a time, waiting for the node's answer before the
    next, so that the node sees every instant and the steps with zero torques are the same however
    loaded the machine is: exactly the steps more than 0.05 s after the last estimate."""
    r = rig(estimate_timeout=0.05)
    omega, slip = np.array([3.0, 3.0]), np.zeros(2)

    def ref(k):
        return np.array([0.3 * k * DT + 0.05, 0.0, 0.0]), 0.3, 0.0

    for k in range(10):
        r.send(k, POSE, omega, slip, *ref(k))
        assert np.all(r.torques(k) != 0.0)
    for k in range(10, 15):  # the estimator is gone; the clock goes on, ≤ 0.05 s after step 9
        r.send(k, POSE, omega, slip, *ref(k), estimate=False)
    for k in range(15, 30):  # > 0.05 s: zero torques stamped t_k, each instant once
        r.send(k, POSE, omega, slip, *ref(k), estimate=False)
        assert np.all(r.torques(k) == 0.0), k
    r.peer.wait(lambda: bool(r.statuses("no estimate")), what="the 'no estimate' status")
    errors = r.statuses("no estimate")
    assert all(s["level"] == 2 for s in errors)
    for k in range(30, 40):  # estimates again; /clock t_k once the step is answered
        r.send(k, POSE, omega, slip, *ref(k), clock=False)
        assert np.all(r.torques(k) != 0.0)
        r.clock(k)
    r.peer.wait(lambda: bool(r.statuses("estimates back")), what="the 'estimates back' status")
    back = r.statuses("estimates back")
    assert len(back) == 1 and back[0]["level"] == 0
    assert r.peer.stamps(msgs.TORQUE_TOPICS[0]) == [t_ns(k) for k in (*range(10), *range(15, 40))]
    assert r.peer.stamps(msgs.TORQUE_TOPICS[1]) == r.peer.stamps(msgs.TORQUE_TOPICS[0])


def test_torques_saturated_slip_clamped_nonfinite_rejected(rig):
    r = rig(torque_limit=2.0)
    omega = np.array([0.0, 0.0])
    for k in range(110):
        slip = np.array([1.5, 0.9999]) if k % 2 else np.array([1.0, -0.5])  # beyond the clamp at 0.9 and 0
        q_r = np.array([1.0 + 0.3 * k * DT, 0.5, 0.0])  # far ahead: saturation
        if k == 60:
            slip = np.array([math.nan, 0.1])
        r.send(k, POSE, omega, slip, q_r, 0.3, 0.0)
        tau = r.torques(k)
        if k == 60:
            assert np.all(tau == 0.0)
            continue
        assert np.all(np.isfinite(tau)) and np.abs(tau).max() <= 2.0
        want = r.expected(POSE, omega, np.clip(slip, 0.0, 0.9), q_r, 0.3, 0.0)  # clamped first
        np.testing.assert_allclose(tau, want, rtol=1e-12, atol=1e-12)
    r.peer.wait(
        lambda: any(int(s["values"]["steps"]) >= 100 for s in r.statuses("running")),
        what="the running status after step 100",
    )  # /diagnostics is a topic of its own
    assert any(s["level"] == 2 for s in r.statuses("non-finite input: zero torques"))
    running = r.statuses("running")[-1]["values"]
    assert int(running["saturated_steps"]) >= 90 and int(running["rejected_nonfinite"]) == 1


def test_reference_jump_followed_without_torque_beyond_the_limit(rig):
    """Closed loop with an ODE robot in the test (true state as the estimate): the reference
    jumps 0.3 m ahead at t = 2 s (the law alone asks for 25 N·m there); the torques never exceed
    the 6 N·m wheel limit and the robot is back on the reference within 4 s."""
    from slip_ukf_ros.core.profiles import PiecewiseLinear
    from slip_ukf_ros.plants.ode import OdePlant

    r = rig(torque_limit=6.0)
    zero = PiecewiseLinear((0.0,), (0.0,))
    plant = OdePlant(r.params, DT, zero, zero, np.zeros(5), np.random.default_rng(0), np.zeros(3), 6.0)
    sample = plant.reset()
    peak, err = 0.0, []
    for k in range(600):
        t = k * DT
        q_r = np.array([0.3 * t + (0.3 if t >= 2.0 else 0.0), 0.0, 0.0])
        r.send(k, sample.pose, sample.wheel_speed, np.zeros(2), q_r, 0.3, 0.0)
        tau = r.torques(k)
        peak = max(peak, float(np.abs(tau).max()))
        err.append(float(np.linalg.norm(tracking_error(sample.pose, q_r))))
        sample = plant.step(tau)
    err = np.asarray(err)
    assert peak == 6.0  # reached, never exceeded
    assert err[199] < 0.01 and err[200] > 0.25  # on track, then the jump
    assert err[599] < 0.02  # followed
