"""The robot of the chaos run (benchmarks/bench_soak.py): plant, base controller and drivers in this
process, the estimator and controller nodes as real processes over DDS.

The robot is an ODE base (E2's model and noise; a prescribed slip of 0.15 / 0.05 from t = 5 s)
driven around E2's circle by a base controller of its own: the suite's backstepping law in
process, on the true slip and the measurement, with the node's default torque limit (the URDF's
6 N m). Its trajectory therefore does not depend on what the nodes answer, nor on when: a run
with faults and one without drive exactly the same robot, so the slip RMSE of the two compares
the estimator alone. It publishes, robot-style (no /clock), per step k of 10 ms: the axle torques
it applied over the last step (``/slip_ukf/applied_torque``, stamped t_{k−1}; the estimator's
``applied`` source), ``/odom`` and ``/joint_states`` stamped t_k, and ``/reference`` stamped t_k.
The controller node's torques are read, checked (finite, within the limit) and counted, not
applied.

Faults (:data:`FAULTS`, each for :data:`FAULT_S` seconds): an /odom and /joint_states stamped an
hour ahead, zero stamps, the robot's clock stepped back ~1 s or forward ~5 s for good (each jump
a few µs off a multiple of 10 ms, so that no stamp is ever used twice), zero and ×10
quaternions on /odom, a zero quaternion on /reference, a wheel named twice, a short velocity
array, a NaN wheel speed, a second /odom writer with its own stamps, a flood (every driver
message sent 10 times: 4000 messages/s), a dropout (nothing sent), the reference 10 m ahead.
"""

from __future__ import annotations

import math
import time
from collections import deque

import numpy as np

DT = 0.01
STEP_NS = 10_000_000
HOUR_NS = 3_600_000_000_000
FAULTS = (
    "future",
    "zero_stamps",
    "clock_back",
    "clock_forward",
    "zero_quat",
    "scaled_quat",
    "ref_quat",
    "duplicate_joint",
    "short_array",
    "nan",
    "rogue",
    "flood",
    "dropout",
    "ref_jump",
)
FAULT_S = {
    "future": 0.01,
    "zero_stamps": 0.5,
    "clock_back": 0.01,
    "clock_forward": 0.01,
    "zero_quat": 0.3,
    "scaled_quat": 0.3,
    "ref_quat": 0.2,
    "duplicate_joint": 0.3,
    "short_array": 0.3,
    "nan": 0.2,
    "rogue": 0.5,
    "flood": 0.5,
    "dropout": 0.5,
    "ref_jump": 0.5,
}
CLOCK_STEP_NS = {"clock_back": -1_000_000_000, "clock_forward": 5_000_000_000}
SLIP_TRUE = (0.15, 0.05)
FLOOD_COPIES = 10
REF_JUMP_M = 10.0
PACE_LIMIT_S = 5.0  # wall s the robot waits for the nodes' answers before it goes on (liveness only)
KEEP_STEPS = 3000  # steps whose stamps the robot remembers (to tell which step an answer is of)


def schedule(
    sim_s: float, rng: np.random.Generator, gap_s: tuple[float, float] = (2.0, 8.0)
) -> list[tuple[float, str]]:
    """(start s, fault) from t = 10 s until 20 s before the end, ``gap_s`` apart (uniform); the
    kinds in rounds of a random permutation of :data:`FAULTS`, so that every kind comes as often."""
    out, t, order = [], 10.0, []
    while t < sim_s - 20.0:
        if not order:
            order = [str(f) for f in rng.permutation(FAULTS)]
        out.append((t, order.pop()))
        t += rng.uniform(*gap_s)
    return out


def last_fault_end(plan: list[tuple[float, str]], sim_s: float) -> float:
    """Sim time (s) the last fault of ``plan`` ends (20 s before the end without faults)."""
    return max((t + FAULT_S[f] for t, f in plan), default=sim_s - 20.0)


class Received:
    """What the nodes publish, kept as numbers (an hour of messages decoded would be GBs)."""

    def __init__(self) -> None:
        self.slip: dict[int, np.ndarray] = {}  # stamp → (i_L, i_R), the newest estimate of a stamp
        self.estimates = 0
        self.torque: dict[int, list[float]] = {}  # stamp → [left, right] (commands)
        self.torques = 0
        self.nonfinite: dict[str, int] = {}
        self.peak_torque = 0.0
        self.step_of: dict[int, int] = {}  # stamp → step k, of the recent steps sent
        self.newest = [-1, -1]  # newest step k with an estimate, with a torque pair

    def answered(self, stamp: int, which: int) -> None:
        k = self.step_of.get(stamp)
        if k is not None and k > self.newest[which]:
            self.newest[which] = k

    def bad(self, topic: str) -> None:
        self.nonfinite[topic] = self.nonfinite.get(topic, 0) + 1


class Robot:
    """Plant, base controller and drivers; one :class:`faults_peer.Peer` on DDS."""

    def __init__(self, domain: int, seed: int) -> None:
        import ros_helpers as rh
        from faults_peer import Peer

        from slip_ukf_ros.base.config import load_config
        from slip_ukf_ros.compose.factory import make_controller_step, make_reference_from, robot_params
        from slip_ukf_ros.core.profiles import PiecewiseLinear
        from slip_ukf_ros.nodes.parameters import default_torque_limit
        from slip_ukf_ros.plants.ode import OdePlant
        from slip_ukf_ros.wire import msgs, robot_msgs

        config = load_config(rh.E2)
        self.msgs, self.robot_msgs, self.T = msgs, robot_msgs, msgs.rosbags_resolver()
        self.params = robot_params(config.shared)
        self.limit = default_torque_limit(config.shared)  # what the controller node takes
        self.reference = make_reference_from(config.node("trajectory"))
        base = dict(
            config.node("controller"), slip_compensation="truth", feedback="measurement", torque_limit=self.limit
        )
        self.base = make_controller_step(base, self.reference)
        self.truth = tuple(PiecewiseLinear((0.0, 5.0, 5.5), (0.0, 0.0, s)) for s in SLIP_TRUE)
        noise = np.asarray(config.node("plant")["measurement_noise_std"])
        self.plant = OdePlant(
            self.params,
            DT,
            *self.truth,
            noise,
            np.random.default_rng(seed),
            np.asarray(config.node("plant")["initial_pose"]),
            self.limit,
        )
        self.peer = Peer(domain, "chaos_robot")
        self.topics = ("/odom", "/joint_states", "/reference", robot_msgs.APPLIED_TORQUE_TOPIC)
        for topic in self.topics:
            self.peer.publisher(topic)
        self.got = Received()
        self._subscribe()
        self.offset_ns = 0  # the robot clock's jumps so far
        self.jumps = 0
        self.rogue = None
        self.tau = np.zeros(2)
        self.prev_stamp: int | None = None
        self._sent: deque[int] = deque()
        self.pace_timeouts = 0

    # ---- what the nodes publish
    def _subscribe(self) -> None:
        from slip_ukf_ros.nodes.messaging import STEP_QOS

        msgs, store, got = self.msgs, self.T.typestore, self.got
        node, types = self.peer.node, msgs.rclpy_resolver()

        def on_slip(raw: bytes) -> None:
            m = store.deserialize_cdr(raw, msgs.TOPICS["/slip_ukf/slip"])
            s = msgs.wheel_arrays(m, "position")
            got.estimates += 1
            stamp = msgs.stamp_to_ns(m.header.stamp)
            got.slip[stamp] = s
            got.answered(stamp, 0)
            if not np.all(np.isfinite(s)) or not np.all(np.isfinite(m.velocity)):
                got.bad("/slip_ukf/slip")

        def on_odom(raw: bytes) -> None:
            m = store.deserialize_cdr(raw, msgs.TOPICS["/slip_ukf/odom"])
            p, v = m.pose.pose, m.twist.twist
            values = (p.position.x, p.position.y, p.orientation.z, p.orientation.w, v.linear.x, v.angular.z)
            if not all(math.isfinite(x) for x in values) or not np.all(np.isfinite(m.pose.covariance)):
                got.bad("/slip_ukf/odom")

        def on_torque(side: int, raw: bytes) -> None:
            topic = msgs.TORQUE_TOPICS[side]
            m = store.deserialize_cdr(raw, msgs.TOPICS[topic])
            value = msgs.wrench_axle_torque(m)
            if not math.isfinite(value):
                got.bad(topic)
                return
            got.peak_torque = max(got.peak_torque, abs(value))
            stamp = msgs.stamp_to_ns(m.header.stamp)
            pair = got.torque.setdefault(stamp, [math.nan, math.nan])
            was = math.isnan(pair[0]) or math.isnan(pair[1])
            pair[side] = value
            if was and not (math.isnan(pair[0]) or math.isnan(pair[1])):  # a pair completed
                got.torques += 1
                got.answered(stamp, 1)

        subs = [
            ("/slip_ukf/slip", on_slip),
            ("/slip_ukf/odom", on_odom),
            (msgs.TORQUE_TOPICS[0], lambda raw: on_torque(0, raw)),
            (msgs.TORQUE_TOPICS[1], lambda raw: on_torque(1, raw)),
        ]
        self.peer.subs.update(
            {t: [node.create_subscription(types(msgs.TOPICS[t]), t, cb, STEP_QOS, raw=True)] for t, cb in subs}
        )

    def answered(self, k: int) -> bool:
        """Both nodes have answered step ``k`` or a later one (an estimate, a torque pair)."""
        return min(self.got.newest) >= k

    def matched(self) -> bool:
        """Our endpoints matched, and the controller's readers of the estimates are in the graph."""
        node = self.peer.node
        return self.peer.matched(list(self.topics), ["/slip_ukf/slip", *self.msgs.TORQUE_TOPICS]) and all(
            node.count_subscribers(t) >= n
            for t, n in (("/slip_ukf/slip", 2), ("/slip_ukf/odom", 2), ("/slip_ukf/joint_states", 1))
        )

    # ---- one step
    def send(self, k: int, sample, fault: str | None) -> int:
        """The messages of step k with ``fault`` applied; the step's stamp (ns, robot clock)."""
        msgs, T = self.msgs, self.T
        stamp = k * STEP_NS + self.offset_ns
        self.got.step_of[stamp] = k
        self._sent.append(stamp)
        if len(self._sent) > KEEP_STEPS:
            self.got.step_of.pop(self._sent.popleft(), None)
        if self.prev_stamp is not None:  # what the base applied over [t_{k−1}, t_k]: the plant's own topic
            self.peer.send(
                self.robot_msgs.APPLIED_TORQUE_TOPIC,
                self.robot_msgs.applied_torque(T, msgs.Nanoseconds(self.prev_stamp), self.tau),
            )
        self.prev_stamp = stamp
        if fault == "dropout":
            return stamp
        wire = {"future": stamp + HOUR_NS, "zero_stamps": 0}.get(fault or "", stamp)
        y = sample.measurement
        odom = msgs.odometry(T, msgs.Nanoseconds(wire), y[:3], (0.0, 0.0))
        joints = msgs.measured_joint_states(T, msgs.Nanoseconds(wire), y[3:5])
        q_r, v_r, w_r = self.reference.at(k * DT)
        if fault == "ref_jump":
            q_r = q_r + np.array([REF_JUMP_M * math.cos(q_r[2]), REF_JUMP_M * math.sin(q_r[2]), 0.0])
        ref = msgs.odometry(T, msgs.Nanoseconds(stamp), q_r, (v_r, w_r))
        _corrupt(fault, odom, joints, ref)
        for _ in range(FLOOD_COPIES if fault == "flood" else 1):
            self.peer.send("/reference", ref)
            self.peer.send("/odom", odom)
            self.peer.send("/joint_states", joints)
        if fault == "rogue" and self.rogue is not None:
            self.rogue.send("/odom", msgs.odometry(T, msgs.Nanoseconds(stamp + 3_000_000), y[:3] + 0.3, (0.0, 0.0)))
        return stamp

    def control(self, k: int, sample) -> None:
        """The base's torque for [t_k, t_{k+1}] (in process, on the truth: the nodes never steer it)."""
        slip = np.array([self.truth[0](k * DT), self.truth[1](k * DT)])
        y = sample.measurement
        self.tau = self.base(k * DT, np.concatenate([y, slip]), y, slip, self.params).axle

    def jump_clock(self, fault: str) -> None:
        self.jumps += 1
        self.offset_ns += CLOCK_STEP_NS[fault] + 1000 * self.jumps  # never a stamp used before

    def start_rogue(self, domain: int) -> None:
        from faults_peer import Peer

        self.rogue = Peer(domain, "rogue_odom")
        self.rogue.publisher("/odom")

    def stop_rogue(self) -> None:
        if self.rogue is not None:
            self.rogue.close()
            self.rogue = None

    def wait_for(self, predicate, what: str, timeout: float = 600.0) -> None:
        """Spin until ``predicate()`` (fails at once if a watched node exits; ``timeout`` a hang guard)."""
        if not predicate():
            self.peer.wait(predicate, timeout, what)

    def pace(self, predicate, limit_s: float = PACE_LIMIT_S) -> bool:
        """Spin until ``predicate()``, at most ``limit_s`` wall seconds (then go on: the nodes'
        input does not depend on when it is sent, only the lag does); False if it ran out."""
        end = time.monotonic() + limit_s
        while not predicate():
            if time.monotonic() > end:
                self.pace_timeouts += 1
                return False
            self.peer.executor.spin_once(timeout_sec=0.01)
        return True

    def spin_some(self) -> None:
        self.peer.executor.spin_once(timeout_sec=0.0)

    def close(self) -> None:
        self.stop_rogue()
        self.peer.close()


def _corrupt(fault: str | None, odom, joints, ref) -> None:
    scale = {"zero_quat": 0.0, "scaled_quat": 10.0}.get(fault or "")
    if scale is not None:
        q = odom.pose.pose.orientation
        q.x, q.y, q.z, q.w = q.x * scale, q.y * scale, q.z * scale, q.w * scale
    if fault == "ref_quat":
        q = ref.pose.pose.orientation
        q.x = q.y = q.z = q.w = 0.0
    if fault == "duplicate_joint":
        joints.name = [joints.name[0], *joints.name]
        joints.velocity = np.array([99.0, *joints.velocity])
    elif fault == "short_array":
        joints.velocity = np.asarray(joints.velocity)[:1]
    elif fault == "nan":
        joints.velocity = np.array([math.nan, joints.velocity[1]])


def rss_mb(pid: int | str = "self") -> float:
    """Resident set size of process ``pid`` (MB), from /proc."""
    for line in open(f"/proc/{pid}/status").read().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return math.nan
