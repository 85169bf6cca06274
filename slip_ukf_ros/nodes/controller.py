"""``controller`` node: the backstepping torque controller of :mod:`slip_ukf_ros.core.control`.

Step k: the estimate stamped t_k (``/slip_ukf/odom`` pose, ``/slip_ukf/joint_states`` ω̂,
``/slip_ukf/slip`` î; with ``load_compensation``, ``/slip_ukf/load`` F and M, low-passed by
``load_filter_tau`` and fed forward as in ``slip-ukf-sim``) and ``/reference`` stamped t_k (q_r,
v_r, ω_r), paired by header stamp; the
torso height for the model comes with the estimate (``/slip_ukf/joint_states``, the height the estimator used), so a
measurement the plant lost does not hold the controller up; ``/odom`` and ``/joint_states``
stamped t_k with ``feedback: measurement``; ``/ground_truth/slip`` when ``slip_compensation`` is
``truth``. The step is the in-process :class:`~slip_ukf_ros.core.loop.ControllerStep` with the
reference taken from the wire; it publishes ``/wheel_left/torque`` and ``/wheel_right/torque``
stamped t_k (axle torques, N·m).

Faults (docs/faults.md), each counted in the ``running`` and ``final`` statuses:
- torques are saturated at ``torque_limit`` (``saturated_steps``) and slip estimates clamped to
  ``[0, slip_clamp]`` before ``1/(1 − i)`` (the core does both); a reference jump gives a bounded
  demand (filtered ξ̇_d) and in any case no torque beyond the limit;
- an input with NaN/inf, or a non-finite torque out of the law, gives zero torques for that step
  and an ERROR status (``rejected_nonfinite``, ``nonfinite_torques``);
- watchdog, on any clock: with no estimate for ``estimate_timeout`` seconds it sends zero
  torques stamped with the current time (``watchdog_zero_torques``) and an ERROR status (message
  ``no estimate``), repeated every second, until estimates return (an OK status ``estimates
  back``). Where ``/clock`` is published (lock-step, a replay) time is its value and an estimate's
  age is measured from its stamp, as in ``slip-ukf-sim``; without ``/clock`` (a real robot) time is
  the node's clock (wall, or ROS time with ``use_sim_time``) and the age is measured from the
  estimate's arrival, so stamps of another clock never matter; zero torques then go out every dt.
- each stamp is answered once: a torque pair for a stamp at or before the newest one already
  answered (an estimate step, or on ``/clock`` a watchdog zero) is never sent; such an estimate
  (the backlog of a stalled estimator) is counted in ``stale_estimates``. While the watchdog is
  on, only a *fresh* estimate ends it — stamped within ``estimate_timeout`` of the newest stamp
  seen (``/clock``, the reference, the measurements): a stale one is counted and not answered; a
  fresh one for a stamp the watchdog answered ends it without being sent (in lock-step the
  plant took that step on the zeros: the estimate of the next stamp answers it). On ``/clock``,
  a new stamp that comes after estimates did (a stalled estimator's backlog draining) gets no
  zeros: the plant holds the zeros it has (its ``step_timeout``) instead of running ahead on
  ours, so the estimates catch up with its clock and are fresh again, whatever the load.
"""

from __future__ import annotations

import copy
import math
import sys
from typing import Any

import numpy as np

from slip_ukf_ros.compose.factory import make_controller_step
from slip_ukf_ros.compose.model_tracker import ModelTracker
from slip_ukf_ros.core.loop import ControllerStep
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.reference_limit import ReferenceLimiter
from slip_ukf_ros.nodes.common import SlipNode
from slip_ukf_ros.nodes.messaging import cdr_stamp_ns
from slip_ukf_ros.nodes.runner import run
from slip_ukf_ros.nodes.validation import InputChecks
from slip_ukf_ros.wire import msgs, robot_msgs


def _reference(msg: Any, _joints: tuple[str, str]) -> tuple[np.ndarray, float, float]:
    _, q_r, eta_r, _ = msgs.odometry_to_arrays(msg)
    return q_r, float(eta_r[0]), float(eta_r[1])


def _wheels(msg: Any, joints: tuple[str, str]) -> tuple[np.ndarray, float]:
    torso = msgs.joint_state_to_dict(msg).get(msgs.TORSO_JOINT, (np.nan,))[0]
    return msgs.wheel_arrays(msg, "velocity", joints), torso


def _pose(msg: Any, _joints: tuple[str, str]) -> np.ndarray:
    return msgs.odometry_to_arrays(msg)[1]


POSE_TOPICS = ("/slip_ukf/odom", "/reference", "/odom")  # their orientation is checked (nodes/validation.py)
JOINT_TOPICS = ("/slip_ukf/joint_states", "/slip_ukf/slip", "/joint_states", "/ground_truth/slip")
ESTIMATE_TOPICS = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", robot_msgs.LOAD_TOPIC)
MAX_SLOTS = 1000  # incomplete steps kept (an input that stopped must not make the others pile up)
#: what the controller takes from each input message (given the wheel joint names)
READERS = {
    "/slip_ukf/odom": _pose,
    "/slip_ukf/joint_states": _wheels,  # estimated wheel speeds and the torso height the estimator used
    "/slip_ukf/slip": lambda m, j: msgs.wheel_arrays(m, "position", j),
    "/reference": _reference,
    "/joint_states": _wheels,  # measured wheel speeds and the torso height (model)
    "/odom": _pose,
    "/ground_truth/slip": lambda m, j: np.nan_to_num(msgs.wheel_arrays(m, "position", j)),  # masked wheel → 0
    robot_msgs.LOAD_TOPIC: lambda m, _j: robot_msgs.load_from_wrench(m),  # (F, M) estimated (estimator.model: load)
}


class WireReference:
    """A :class:`~slip_ukf_ros.core.trajectory.Reference` stand-in holding the received sample."""

    def __init__(self) -> None:
        self.sample: tuple[np.ndarray, float, float] = (np.zeros(3), 0.0, 0.0)

    def at(self, _t: float) -> tuple[np.ndarray, float, float]:
        return self.sample


class ControllerNode(SlipNode):
    NAME = "controller"

    def __init__(self) -> None:
        super().__init__()
        c = self.section
        self.model = ModelTracker(self.shared)
        self.reference = WireReference()
        self.ctl: ControllerStep = make_controller_step(c, self.reference)
        self.estimate_timeout_ns = int(c["estimate_timeout"] * 1e9)
        self.output = c["output"]
        if self.output == "wrench":
            for topic in msgs.TORQUE_TOPICS:
                self.publisher(topic, 3)  # plant, estimator, recorder
        else:  # a robot's controller: readiness does not wait for it
            self.publisher(robot_msgs.EFFORT_TOPIC if self.output == "effort" else robot_msgs.CMD_VEL_TOPIC, 0)
        self.parts = {"/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/reference"}
        if c["feedback"] == "measurement":
            self.parts |= {"/odom", "/joint_states"}
        if c["slip_compensation"] == "truth":
            self.parts.add("/ground_truth/slip")
        if c["load_compensation"]:  # the estimator's load (F, M), fed forward by the ControllerStep
            self.parts.add(robot_msgs.LOAD_TOPIC)
        self.checks = InputChecks(self, c)  # bad stamps, quaternions, joint names, second writers
        self.limiter = ReferenceLimiter(c["reference_jump_speed"], c["reference_jump_yaw_rate"])
        for topic in sorted(self.parts):
            self.subscribe(topic, lambda m, topic=topic: self.on_part(topic, m), checked=True)
        self.subscribe("/clock", self.on_clock, publishers=0, decode=False)  # the watchdog's time, if any
        self.clock_ns: int | None = None
        self.last_rx_ns = 0  # the watchdog's time when the last estimate came
        self.dt_ns = int(round(self.dt * 1e9))
        self.slots: dict[int, dict[str, Any]] = {}
        self.part_ns: dict[str, int] = {}  # the newest stamp of each input (what the watchdog names)
        self.last_ns: int | None = None  # the last estimate stamp answered
        self.answered_ns = -1  # the newest stamp a torque pair went out for (estimates; zeros on /clock)
        self.newest_ns = -1  # the newest stamp seen (/clock, reference, measurements, estimates)
        self.stale = 0
        self.k = -1
        self.t_last = 0.0
        self.saturated = 0
        self.dropped = 0
        self.rejected = 0
        self.watchdog = 0
        self.nonfinite_inputs = 0
        self.nonfinite_torques = 0
        self.timed_out_since: int | None = None  # sim ns of the last estimate when the watchdog fired
        self._next_watchdog_status = 0
        self._zero_sent_ns = -1
        self._estimates_came = False  # an estimate was admitted since the watchdog's last answer
        self.warm_up()

    def warm_up(self) -> None:
        """Load the compiled control step now (~1 s under load), not at the run's step 0: a copy
        of the step (its derivative filter is state) answers zero inputs once."""
        truth = np.zeros(2) if self.section["slip_compensation"] == "truth" else None
        load = np.zeros(2) if self.section["load_compensation"] else None
        copy.deepcopy(self.ctl)(0.0, np.zeros(7), np.zeros(5), truth, self.model.base, load=load)

    def sim_time(self) -> float:
        return self.t_last

    def on_clock(self, raw: bytes) -> None:
        t = cdr_stamp_ns(raw)
        if self.clock_ns is not None and t < self.clock_ns - self.checks.time.threshold:
            self.checks.reset()
            self.checks.rejections.jump("clock", t - self.clock_ns, "/clock", followed=True)
            self.restart(t)
        self.clock_ns = t
        self.newest_ns = max(self.newest_ns, self.clock_ns)
        self.check_watchdog()

    def restart(self, stamp: int) -> None:
        """Time jumped to ``stamp`` (ns): forget the steps of the old time and the law's memory
        (its filtered derivative), answer from ``stamp`` on; the watchdog keeps its watch."""
        self.slots.clear()
        self.part_ns.clear()
        self.ctl = make_controller_step(self.section, self.reference)
        self.limiter.reset()
        self.last_ns = self.answered_ns = stamp - 1
        self._zero_sent_ns = -1
        self.newest_ns = stamp
        self.last_rx_ns = self.now_ns()

    def admit(self, topic: str, msg: Any, stamp: int) -> Any:
        """What the controller takes from ``msg`` (READERS), or None: a stamp off the stream's
        time, an orientation that is no unit quaternion, a malformed JointState (all counted)."""
        verdict = self.checks.stamp(topic, stamp, self.clock_ns)
        if verdict == "rejected" or (topic in JOINT_TOPICS and not self.checks.joint_state(topic, msg)):
            return None
        if verdict == "jump":
            self.restart(stamp)
        value = READERS[topic](msg, self.joints)
        if topic in POSE_TOPICS:
            yaw = self.checks.orientation(topic, msg.pose.pose.orientation)
            if yaw is None:
                return None
            (value[0] if topic == "/reference" else value)[2] = yaw
        return value

    def now_ns(self) -> int:
        """The watchdog's time: the latest ``/clock`` if there is one, else the node's clock."""
        return self.clock_ns if self.clock_ns is not None else self.get_clock().now().nanoseconds

    def on_part(self, topic: str, msg: Any) -> None:
        self.running = True
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        value = self.admit(topic, msg, stamp)
        if value is None:
            return
        self.newest_ns = max(self.newest_ns, stamp)
        self.part_ns[topic] = max(stamp, self.part_ns.get(topic, stamp))
        self._estimates_came |= topic in ESTIMATE_TOPICS
        if self.last_ns is not None and stamp <= self.last_ns:
            self.rejected += 1
            return
        slot = self.slots.setdefault(stamp, {})
        slot[topic] = value  # read on arrival: only the last part is on the critical path
        if len(self.slots) > MAX_SLOTS:
            del self.slots[min(self.slots)]
            self.dropped += 1
        if len(slot) == len(self.parts):
            for old in [s for s in self.slots if s < stamp]:
                del self.slots[old]
                self.dropped += 1  # an older step never completed
            parts = self.slots.pop(stamp)
            fresh = stamp >= self.newest_ns - self.estimate_timeout_ns
            if stamp <= self.answered_ns or (self.timed_out_since is not None and not fresh):
                self.stale += 1  # answered by the watchdog already, or a stalled estimator's stale backlog
                if fresh:
                    self.back(stamp)  # not sent again, but the estimator is back: it answers the next stamp
                return
            self.step(stamp, parts)

    def back(self, stamp: int) -> None:
        """A fresh estimate stamped ``stamp`` came: the watchdog's clock restarts from it."""
        if self.timed_out_since is not None:
            self.log.info(f"estimates back at t = {stamp * 1e-9:.3f} s")
            self.diagnose(stamp * 1e-9, 0, "estimates back", {"after_s": (stamp - self.timed_out_since) * 1e-9})
            self.timed_out_since = None
        self.last_ns = stamp
        self.last_rx_ns = self.now_ns()

    def step(self, stamp: int, m: dict[str, Any]) -> None:
        t = stamp * 1e-9
        omega_hat, torso = m["/slip_ukf/joint_states"]
        x_hat = np.concatenate([m["/slip_ukf/odom"], omega_hat, m["/slip_ukf/slip"]])
        q_r, v_r, w_r = m["/reference"]
        self.reference.sample = (self.limiter(stamp, q_r, v_r, w_r), v_r, w_r)  # a jump: approached at a bounded speed
        params = self.model.at(torso)
        y = np.concatenate([m["/odom"], m["/joint_states"][0]]) if "/odom" in m else x_hat[:5]
        slip_true = m.get("/ground_truth/slip")
        load = m.get(robot_msgs.LOAD_TOPIC)  # None without load_compensation
        q_r = self.reference.sample[0]
        if self.timed_out_since is not None:
            self.back(stamp)
        finite_in = (
            np.all(np.isfinite(x_hat))
            and np.all(np.isfinite(y))
            and np.all(np.isfinite(q_r))
            and (math.isfinite(v_r) and math.isfinite(w_r))
            and (slip_true is None or np.all(np.isfinite(slip_true)))
            and (load is None or np.all(np.isfinite(load)))
        )
        if not finite_in:
            self.nonfinite_inputs += 1
            self.diagnose(t, 2, "non-finite input: zero torques", self.final_values())
            axle, saturated, xi_d = np.zeros(2), False, np.zeros(2)
        else:
            out = self.ctl(t, x_hat, y, slip_true, params, load=load)
            axle, saturated, xi_d = out.axle, bool(out.saturated), out.xi_d
            if not (np.all(np.isfinite(axle)) and np.all(np.isfinite(xi_d))):
                self.nonfinite_torques += 1
                self.diagnose(t, 2, "non-finite torque: zero torques", self.final_values())
                axle, xi_d = np.zeros(2), np.zeros(2)
        self.publish_torques(msgs.Nanoseconds(stamp), axle, xi_d, params)
        self.last_ns = stamp
        self.answered_ns = max(self.answered_ns, stamp)
        self.last_rx_ns = self.now_ns()
        self.t_last = t
        self.k += 1
        self.saturated += saturated

    def publish_torques(
        self, t: float, axle: np.ndarray, xi_d: np.ndarray | None = None, params: RobotParams | None = None
    ) -> None:
        """The command of ``controller.output``: axle torques (N·m) as two WrenchStamped or one
        effort array, or (``cmd_vel``) the no-slip body twist ``v = r(ξ_L + ξ_R)/2``,
        ``ω = r(ξ_R − ξ_L)/b`` of the slip-compensated desired wheel speeds ``ξ_d`` (rad/s), which
        a velocity-controlled base (diff_drive_controller) turns back into exactly ``ξ_d``. Zero
        torques (watchdog, bad input) are a zero twist."""
        if self.output == "wrench":
            left, right = self.wire.wheel_torques(t, axle)
            self.send(msgs.TORQUE_TOPICS[0], left)
            self.send(msgs.TORQUE_TOPICS[1], right)
        elif self.output == "effort":
            self.send(robot_msgs.EFFORT_TOPIC, robot_msgs.effort_commands(self.T, axle))
        else:
            xi = np.zeros(2) if xi_d is None else xi_d
            p = params or self.model.base
            v, w = p.r * (xi[0] + xi[1]) / 2.0, p.r * (xi[1] - xi[0]) / p.b
            self.send(robot_msgs.CMD_VEL_TOPIC, robot_msgs.twist_stamped(self.T, t, v, w, self.frames["child"]))

    def on_poll(self, now: float) -> None:
        super().on_poll(now)
        self.check_watchdog()

    def check_watchdog(self) -> None:
        """Zero torques once the last estimate is older than ``estimate_timeout`` (on every
        ``/clock`` value where there is one, so no step time is skipped under load; else on the
        node's clock every poll, at most once per dt)."""
        if self.last_ns is None or self.done or self.finishing:
            return
        sim_ns = self.now_ns()
        on_clock = self.clock_ns is not None
        since = sim_ns - (self.last_ns if on_clock else self.last_rx_ns)
        again = (
            sim_ns > max(self.answered_ns, self._zero_sent_ns)
            if on_clock
            else sim_ns - self._zero_sent_ns >= self.dt_ns
        )
        if since > self.estimate_timeout_ns and again:
            came, self._estimates_came = self._estimates_came, False
            self._zero_sent_ns = sim_ns  # (on /clock: this stamp decided, zeros or none)
            if on_clock and came and self.timed_out_since is not None:
                return  # estimates come, behind the clock: the plant waits for them (module notes)
            self.watchdog += 1
            first = self.timed_out_since is None
            if first:
                self.timed_out_since = self.last_ns
                self.log.error(f"no {self.missing()} for {since * 1e-9:.3f} s: zero torques")
            self.publish_torques(msgs.Nanoseconds(sim_ns), np.zeros(2))
            if on_clock:  # the step clock: this stamp is answered (another clock's stamps never compare)
                self.answered_ns = max(self.answered_ns, sim_ns)
            if first or sim_ns >= self._next_watchdog_status:
                self._next_watchdog_status = sim_ns + 1_000_000_000
                self.diagnose(
                    sim_ns * 1e-9,
                    2,
                    f"no {self.missing()}",
                    {"since_s": since * 1e-9, "timeout_s": self.estimate_timeout_ns * 1e-9, **self.final_values()},
                )

    def missing(self) -> str:
        """What the watchdog waits for: ``estimate`` unless the estimates come and another input
        (``/reference``, the measurements) is what lags behind the newest input stamp."""
        newest = max(self.part_ns.values(), default=-1)
        late = sorted(t for t in self.parts if self.part_ns.get(t, -1) < newest)
        if not late or any(t in ESTIMATE_TOPICS for t in late):
            return "estimate"
        return ", ".join(t.lstrip("/") for t in late)

    def summary(self) -> tuple[int, str, dict[str, Any]]:
        """ERROR while the watchdog holds zero torques; WARN once the newest estimate is older
        than half ``estimate_timeout`` (sim time on /clock, else the node's clock)."""
        values = self.final_values()
        if self.timed_out_since is not None:
            return 2, f"no {self.missing()}: zero torques (watchdog)", values
        if self.last_ns is not None and self.clock_ns is not None:
            age = self.clock_ns - self.last_ns
        elif self.last_ns is not None:
            age = self.get_clock().now().nanoseconds - self.last_rx_ns
        else:
            age = 0
        values["estimate_age_s"] = age * 1e-9
        if 2 * age > self.estimate_timeout_ns:
            return 1, "estimate late", values
        return 0, "running", values

    def final_values(self) -> dict[str, Any]:
        return {
            "steps": self.k + 1,
            "saturated_steps": self.saturated,
            "dropped": self.dropped,
            "rejected": self.rejected,
            "stale_estimates": self.stale,
            "watchdog_zero_torques": self.watchdog,
            "rejected_nonfinite": self.nonfinite_inputs,
            "nonfinite_torques": self.nonfinite_torques,
            "reference_limited": self.limiter.limited,
            **self.checks.figures(),
        }


def main(args: list[str] | None = None) -> int:
    return run(ControllerNode, args)


if __name__ == "__main__":
    sys.exit(main())
