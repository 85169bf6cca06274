"""Estimator node faults: bad input is rejected and counted, the filter keeps going.

Each test starts one real ``estimator`` process and feeds it, over real DDS, the measurements,
torques and ``/clock`` of a robot driving straight at 0.2 m/s without slip (see :class:`Rig`);
what it publishes is compared with the same core filter run in the test (:class:`Replica`), so
"rejected" means *exactly* "as if the message had not been there", and "predicted through" means
exactly n predictions of dt.
"""

from __future__ import annotations

import math

import faults_peer as fp
import numpy as np
import pytest
import ros_helpers as rh
from faults_peer import Peer, start_node, stop_node

from slip_ukf_ros.base.config import load_config
from slip_ukf_ros.compose.factory import make_ukf, random_streams, robot_params
from slip_ukf_ros.core import angles
from slip_ukf_ros.core.model import model_force
from slip_ukf_ros.wire import msgs

DT = 0.01
V = 0.2  # m/s along θ0
POSE0 = np.array([1.0, 1.0, math.pi / 4])
OUT = rh.ESTIMATOR_OUTPUTS
IN = ("/odom", "/joint_states", "/clock", *msgs.TORQUE_TOPICS)


def t_ns(k: int) -> int:
    return msgs.to_ns(k * DT)


class Replica:
    """The node's filter, run in the test: make_ukf from the same file, seed and overrides."""

    def __init__(self, **estimator: object):
        config = load_config(rh.E2, [f"estimator.{k}={v}" for k, v in estimator.items()])
        self.params = robot_params(config.shared)
        self.section, self.seed = config.node("estimator"), config.shared["seed"]
        self.reset()

    def reset(self) -> None:
        self.ukf = make_ukf(self.section, self.params, random_streams(self.seed)[1])
        self.started = False

    def step(self, y: np.ndarray | None, predictions: int = 1, tau=(0.0, 0.0)) -> np.ndarray:
        if self.started:
            for _ in range(predictions):
                self.ukf.predict(model_force(self.params, np.asarray(tau, dtype=float)), DT)
        self.started = True
        if y is not None:
            y = np.array(y, dtype=float)
            y[2] = angles.wire_yaw(float(y[2]))
            self.ukf.update(y)
        return self.ukf.x.copy()


class Rig:
    """One estimator process and a peer playing plant and controller."""

    def __init__(self, tmp_path, slot: int = 0, **estimator: object):
        self.domain = fp.domain(slot)
        self.peer = Peer(self.domain)
        for topic in IN:
            self.peer.publisher(topic)
        for topic in OUT:
            self.peer.subscriber(topic, copies=1 if topic == "/slip_ukf/covariance" else 2)  # as the node waits for
        self.log = tmp_path / "estimator.log"
        args = [a for k, v in estimator.items() for a in ("-p", f"estimator:{k}:={v}")]
        self.proc = start_node("estimator", self.domain, self.log, *args)
        self.peer.watch(self.proc, self.log)  # a wait fails at once if the node exits (with its log)
        self.peer.wait(lambda: self.peer.matched(list(IN), list(OUT[:3])), rh.HANG_GUARD, "estimator endpoints")
        self.peer.wait_ready("estimator")  # matched from the node's side too: nothing sent is late
        self.rng = np.random.default_rng(7)
        self.T = self.peer.T

    def truth(self, k: int) -> np.ndarray:
        """(x, y, θ, ω_L, ω_R) of the straight run at step k, with a little noise."""
        s = V * k * DT
        c, n = math.cos(POSE0[2]), math.sin(POSE0[2])
        y = np.array([POSE0[0] + s * c, POSE0[1] + s * n, POSE0[2], V / 0.0985, V / 0.0985])
        return y + 1e-3 * self.rng.standard_normal(5)

    def odom(self, k: int, y: np.ndarray) -> object:
        return msgs.odometry(self.T, k * DT, y[:3], (0.0, 0.0))

    def joints(self, k: int, y: np.ndarray) -> object:
        return msgs.measured_joint_states(self.T, k * DT, y[3:5])

    def send_measurement(self, k: int, y: np.ndarray, odom: object | None = None, joints: object | None = None) -> None:
        self.peer.send("/odom", odom if odom is not None else self.odom(k, y))
        self.peer.send("/joint_states", joints if joints is not None else self.joints(k, y))

    def clock(self, k: int) -> None:
        self.peer.send("/clock", msgs.clock(self.T, k * DT))

    def torques(self, k: int, tau=(0.0, 0.0)) -> None:
        left, right = msgs.wheel_torques(self.T, k * DT, np.asarray(tau, dtype=float))
        self.peer.send(msgs.TORQUE_TOPICS[0], left)
        self.peer.send(msgs.TORQUE_TOPICS[1], right)

    def estimate(self, k: int, timeout: float = rh.HANG_GUARD) -> np.ndarray:
        """Wait for the estimate stamped t_k; the 7-state."""
        stamp = t_ns(k)
        parts = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip")  # three topics: any order
        self.peer.wait(
            lambda: all(stamp in self.peer.stamps(t) for t in parts) and self.step_status(k) is not None,
            timeout,
            f"estimate at step {k}",
        )
        i = self.peer.stamps("/slip_ukf/odom").index(stamp)
        j = self.peer.stamps("/slip_ukf/joint_states").index(stamp)
        n = self.peer.stamps("/slip_ukf/slip").index(stamp)
        pose = msgs.odometry_to_arrays(self.peer.got["/slip_ukf/odom"][i])[1]
        omega = msgs.wheel_arrays(self.peer.got["/slip_ukf/joint_states"][j], "velocity")
        slip = msgs.wheel_arrays(self.peer.got["/slip_ukf/slip"][n], "position")
        return np.concatenate([pose, omega, slip])

    def step_status(self, k: int) -> dict | None:
        stamp = t_ns(k)
        for m in self.peer.got["/slip_ukf/step_status"]:
            s = msgs.diagnostics_to_dict(m).get("estimator")
            if s is not None and s["message"] == "step" and msgs.stamp_to_ns(m.header.stamp) == stamp:
                return s
        return None

    def values(self, k: int) -> dict[str, float]:
        return {key: float(v) for key, v in self.step_status(k)["values"].items() if _number(v)}

    def step(self, k: int, y: np.ndarray | None = None, tau=(0.0, 0.0)) -> np.ndarray:
        """One normal step: y_k, wait for the estimate, then /clock t_k and torques t_k.

        /clock t_k goes out only once the step is taken: a /clock ahead of its measurement starts
        the node's ``measurement_timeout`` (10 ms of wall time), which a loaded machine can let
        expire before y_k is delivered, turning the step into a prediction. Sent after the
        estimate, it cannot: the counts do not depend on the machine's load."""
        y = self.truth(k) if y is None else y
        self.send_measurement(k, y)
        return self.finish(k, tau)

    def finish(self, k: int, tau=(0.0, 0.0)) -> np.ndarray:
        """Wait for the estimate of step k, then send /clock t_k and the torques t_k."""
        x = self.estimate(k)
        self.clock(k)
        self.torques(k, tau)
        return x

    def close(self) -> None:
        try:
            assert stop_node(self.proc, self.log) == 0
        finally:
            self.peer.close()


def _number(v: str) -> bool:
    try:
        float(v)
    except ValueError:
        return False
    return True


@pytest.fixture
def rig(tmp_path):
    rigs = []

    def make(**estimator):
        path = tmp_path / f"rig{len(rigs)}"
        path.mkdir()
        rigs.append(Rig(path, len(rigs), **estimator))  # rigs of one test run side by side
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def _close(a: np.ndarray, b: np.ndarray) -> None:
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- tests


def test_nonfinite_measurement_rejected_counted_and_filter_keeps_predicting(rig):
    r, rep = rig(), Replica()
    bad = {}
    for k in range(30):
        y = r.truth(k)
        odom, joints = r.odom(k, y), r.joints(k, y)
        if k == 8:
            odom.pose.pose.position.x = math.nan
        elif k == 10:
            joints.velocity[1] = math.inf
        elif k == 12:
            odom.pose.pose.orientation.w = math.nan
        elif k == 14:
            odom.pose.pose.position.z = -math.inf  # not used by the filter, still a broken message
        elif k == 16:
            joints = msgs.joint_state(r.T, k * DT, msgs.WHEEL_JOINTS[:1], velocity=y[3:4])  # a wheel missing
        bad[k] = k in (8, 10, 12, 14, 16)
        r.send_measurement(k, y, odom, joints)
        x = r.finish(k)  # a broken measurement is a prediction at once, without waiting for /clock
        _close(x, rep.step(None if bad[k] else y))
        status = r.step_status(k)
        assert status["values"]["updated"] == ("0" if bad[k] else "1")
        assert math.isnan(float(status["values"]["nis"])) == bad[k]
        assert status["level"] == (1 if bad[k] else 0)
    v = r.values(29)
    assert v["rejected_nonfinite"] == 5 and v["predicted_only"] == 5 and v["rejected_incomplete"] == 0
    assert r.peer.stamps("/slip_ukf/slip") == [t_ns(k) for k in range(30)]  # every step, none twice


def test_stale_and_duplicate_stamps_rejected_and_counted(rig):
    r, rep = rig(), Replica()
    for k in range(20):
        y = r.truth(k)
        if k == 15:  # the same /odom twice before the step is taken: the first one is used
            r.peer.send("/odom", r.odom(k, y))
            r.peer.send("/odom", r.odom(k, y + 0.05))
            r.peer.send("/joint_states", r.joints(k, y))
            x = r.finish(k)
        else:
            x = r.step(k, y)
        _close(x, rep.step(y))
        if k == 10:  # after step 10: its measurement again, and one of step 5
            r.send_measurement(10, r.truth(10))
            r.send_measurement(5, r.truth(5))
    v = r.values(19)
    assert v["rejected_duplicate"] == 3  # /odom and /joint_states of step 10 again, /odom of 15
    assert v["rejected_old"] == 2  # both messages of step 5
    assert r.peer.stamps("/slip_ukf/slip") == [t_ns(k) for k in range(20)]


def test_lost_measurements_are_predicted_when_the_clock_moves_on(rig):
    """Default ``measurement_timeout``: /clock t_k without y_k gives a prediction of t_k."""
    r, rep = rig(), Replica()
    for k in range(40):
        y = r.truth(k)
        if 20 <= k < 25:
            r.clock(k)  # the plant lost y_k: the only /clock ahead of nothing, the timeout fires
            x = r.estimate(k)
            r.torques(k)
            _close(x, rep.step(None))
            assert r.step_status(k)["values"]["updated"] == "0"
        else:
            _close(r.step(k, y), rep.step(y))
    v = r.values(39)
    assert v["predicted_only"] == 5 and v["gap_steps"] == 0
    assert np.abs(r.estimate(39)[:2] - r.truth(39)[:2]).max() < 0.01  # caught up


def test_gap_without_clock_is_predicted_through_in_steps_of_dt(rig):
    """``measurement_timeout: 0``: nothing is published in the gap; the next measurement is
    preceded by one prediction of dt per missing step (with the newest torques), and the filter
    catches up."""
    r, rep = rig(measurement_timeout=0.0), Replica(measurement_timeout=0.0)
    tau = (0.02, -0.01)
    for k in range(40):
        if 20 <= k < 26:
            continue  # nothing at all: no measurement, no clock, no torques
        y = r.truth(k)
        x = r.step(k, y, tau)
        _close(x, rep.step(y, predictions=7 if k == 26 else 1, tau=tau))
    v = r.values(39)
    assert v["gap_steps"] == 6 and v["missing_torques"] == 6 and v["predicted_only"] == 0
    assert t_ns(22) not in r.peer.stamps("/slip_ukf/slip")
    assert r.values(26)["updated"] == 1 and r.step_status(26)["level"] == 1  # WARN: a gap


def test_covariance_repaired_and_counted_filter_recovers(rig):
    """A finite but absurd measurement (x = 1e20 m) wrecks P: repaired (eigenvalue clipping) and
    counted; one at 1e200 makes the state non-finite: re-initialised (ERROR), never published."""
    r, rep = rig(), Replica()
    for k in range(40):
        y = r.truth(k)
        if k == 10:
            y = y.copy()
            y[0] = 1e20
        x, ref = r.step(k, y), rep.step(y)
        keep = [0, 1, 3, 4, 5, 6]  # θ is published wrapped (a quaternion): compared apart
        np.testing.assert_allclose(x[keep], ref[keep], rtol=1e-12, atol=1e-9)  # the same arithmetic
        if abs(ref[2]) < 1e6:
            assert abs(angles.wire_yaw(float(ref[2])) - x[2]) < 1e-9
        assert np.all(np.isfinite(x))
    assert r.values(39)["repairs"] >= 1 and r.values(39)["repairs"] == rep.ukf.repairs
    assert np.abs(r.estimate(39)[:2] - r.truth(39)[:2]).max() < 0.05  # recovered
    for k in range(40, 50):
        y = r.truth(k)
        if k == 42:
            y = y.copy()
            y[1] = 1e200
        x = r.step(k, y)
        assert np.all(np.isfinite(x))
    assert r.values(49)["resets"] >= 1
    assert any(s["level"] == 2 for s in r.peer.statuses("estimator", "reset"))
    assert np.all(np.isfinite([float(m.data[0]) for m in r.peer.got["/slip_ukf/covariance"]]))


def test_slip_estimates_held_inside_bounds(rig):
    """Wheels spinning on the spot push i → 1, a robot sliding on slowly turning wheels pushes
    i → −4: the published estimates stay in ``slip_bounds`` [0, 0.95] and reach both ends, where
    the same filter without bounds goes well outside."""
    r = rig()
    free = Replica(slip_bounds="[-1.0, 0.999]")
    slips, unbounded = [], []
    for k in range(120):
        if k == 60:
            _reset(r)  # the second case from a fresh filter (P of the slips has collapsed at 0.95)
            free.reset()
        s = 0.005 * max(0, k - 60)  # from step 60 on: 0.5 m/s on wheels turning at 1 rad/s
        y = (
            np.array([*POSE0, 20.0, 20.0])
            if k < 60
            else np.array([POSE0[0] + s * math.cos(POSE0[2]), POSE0[1] + s * math.sin(POSE0[2]), POSE0[2], 1.0, 1.0])
        )
        slips.append(r.step(k, y)[5:7])
        unbounded.append(free.step(y)[5:7])
    slips, unbounded = np.asarray(slips), np.asarray(unbounded)
    assert slips.min() >= 0.0 and slips.max() <= 0.95
    assert np.isclose(slips[:60].max(), 0.95) and np.isclose(slips[60:].min(), 0.0)
    assert unbounded[:60].max() > 0.99 and unbounded[60:].min() < -0.9


def _reset(r: Rig) -> None:
    from std_srvs.srv import Trigger

    client = r.peer.node.create_client(Trigger, "/estimator/reset")
    assert client.wait_for_service(timeout_sec=rh.HANG_GUARD)
    future = client.call_async(Trigger.Request())
    r.peer.wait(future.done, rh.HANG_GUARD, "the reset service")
    assert future.result().success, future.result().message


def test_reset_service_reinitialises_the_filter(rig):
    r, rep = rig(), Replica()
    for k in range(20):
        y = r.truth(k)
        _close(r.step(k, y), rep.step(y))
    _reset(r)
    rep.reset()
    for k in range(20, 30):
        y = r.truth(k)
        _close(r.step(k, y), rep.step(y))  # step 20 is a first step again: update only
    assert r.values(29)["resets"] == 1
    assert r.peer.statuses("estimator", "reset")


def test_nis_gate_rejects_outliers_and_counts_them(rig):
    """``nis_gate: 0.999`` (χ²(5) quantile 20.5): a 0.5 m outlier is not used and is counted;
    with the gate off (the default, as in the report) the same outlier is taken in. A lasting
    change (the pose jumps 0.3 m for good at step 25: a relocalisation, or a slip step) is
    rejected 10 times (``nis_gate_max_rejects``), then the gate is suspended until the filter
    has followed: it cannot lock itself out."""
    gate, open_ = rig(nis_gate=0.999), rig()
    rep_gate, rep_open = Replica(nis_gate=0.999), Replica()
    for k in range(60):
        y = gate.truth(k)
        if k == 15:
            y = y.copy()
            y[0] += 0.5
        elif k >= 25:
            y = y.copy()
            y[0] += 0.3
        _close(gate.step(k, y), rep_gate.step(y))  # the core gate, run in the test
        _close(open_.step(k, y), rep_open.step(y))
        if k == 15:
            g, o = gate.values(15), open_.values(15)
            assert g["updated"] == 0 and g["gated"] == 1 and g["nis_rejected"] > 20.5 and math.isnan(g["nis"])
            assert o["updated"] == 1 and o["gated"] == 0 and o["nis"] > 1000
            assert abs(gate.estimate(15)[0] - y[0] + 0.5) < 0.02 < abs(open_.estimate(15)[0] - y[0] + 0.5)
    rejected = [k for k in range(25, 60) if gate.values(k)["updated"] == 0]
    assert rejected == list(range(25, 35))  # 10 in a row, then suspended
    v = gate.values(59)
    assert v["gated"] == 11 and v["gate_suspensions"] == 1 and open_.values(59)["gated"] == 0
    assert abs(gate.estimate(59)[0] - (gate.truth(59)[0] + 0.3)) < 0.02  # followed the change
