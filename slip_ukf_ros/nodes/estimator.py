"""``estimator`` node: the slip UKF of :mod:`slip_ukf_ros.core.ukf` behind ROS 2 topics.

Step k: ``/odom`` and ``/joint_states`` stamped t_k give y_k = (x, y, θ, ω_L, ω_R); the
torques stamped t_{k−1} are the ones applied over [t_{k−1}, t_k]: ``estimator.torque_source``
``applied`` takes the plant's ``/slip_ukf/applied_torque`` (what it integrated: the held pair on a
late step; step k waits for it), ``wrench`` the commands (``/wheel_left/torque``,
``/wheel_right/torque``), ``joint_states`` the wheels' effort; ``auto`` (default) is ``applied``
when a publisher of the applied topic is matched at the first measurement, else ``wrench``.
Messages are paired by header stamp only. The step is what the in-process
:class:`~slip_ukf_ros.core.loop.EstimatorStep` does (predict with τ_{k−1} except at k = 0, update
with y_k), with the filter built by :func:`factory.make_ukf` from the *second* random stream of
:func:`factory.random_streams` (the plant draws its noise from the first), so the numbers equal
``slip-ukf-sim``'s. If the torques of t_{k−1} never come (the plant timed out and moved on, seen
as something later arriving first) the newest torque pair up to t_{k−1} is used and counted.

Faults and bad input (rejected, gated, predicted-only measurements; gaps; torque faults; repairs
and re-initialisations; the ``~/reset`` service): the estimator rows of docs/faults.md, each case
counted in the step status and the final one.

Publishes, stamped t_k: ``/slip_ukf/odom`` (pose, body twist and their covariances),
``/slip_ukf/joint_states`` (ω̂; and the torso height the model used, for the controller),
``/slip_ukf/slip`` (î and variances), ``/slip_ukf/covariance`` (full P: 9 × 9 with the load
states, which go to ``/slip_ukf/load``) and ``/slip_ukf/nis``
(geometry_msgs/Vector3Stamped: x the NIS, NaN when not updated; y the measured rows; z 1 when
gated): the NIS series of the run is in the bag; ``/slip_ukf/step_status`` one status per step
(message ``step``; values ``step``, ``nis``, ``updated``, the counters above, ``ukf_step_us``; level
WARN on a step with a fault). ``/diagnostics``: the 1 Hz summary (the counters
above, ``ukf_step_us`` median of the last second; WARN while measurements are missing, ERROR
after a re-initialisation of a diverged filter) and event statuses (reset, measurements back).
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np

from slip_ukf_ros.compose.factory import nis_gate_threshold, random_streams
from slip_ukf_ros.compose.model_tracker import ModelTracker
from slip_ukf_ros.core.engine import ALL_ROWS, POSE_ROWS, WHEEL_ROWS, Measurement, StepEngine
from slip_ukf_ros.nodes import estimator_inputs, tf_live
from slip_ukf_ros.nodes.common import SlipNode
from slip_ukf_ros.nodes.estimator_guard import GuardedInputs
from slip_ukf_ros.nodes.estimator_health import EstimatorHealth
from slip_ukf_ros.nodes.estimator_outputs import STEP_STATUS, EstimatorOutputs
from slip_ukf_ros.nodes.estimator_torques import TorqueInputs
from slip_ukf_ros.nodes.messaging import cdr_stamp_ns
from slip_ukf_ros.nodes.runner import run
from slip_ukf_ros.nodes.summaries import Cadence, RunningMean, StepTimes
from slip_ukf_ros.nodes.validation import InputChecks
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC, msgs

OUTPUTS = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip")
MAX_GAP_STEPS = 1000  # a longer gap between two processed stamps re-initialises the filter
COUNTERS = (
    "rejected_nonfinite",
    "rejected_old",
    "rejected_duplicate",
    "rejected_incomplete",
    "gated",
    "predicted_only",
    "missing_torques",
    "rejected_torques",
    "resets",
    "gap_steps",
    "partial_updates",
    "sensor_timeouts",
    "merged_late",
)


def _finite_pose(msg: Any) -> bool:
    p = msg.pose.pose
    return all(
        math.isfinite(v)
        for v in (
            p.position.x,
            p.position.y,
            p.position.z,
            p.orientation.x,
            p.orientation.y,
            p.orientation.z,
            p.orientation.w,
        )
    )


class EstimatorNode(GuardedInputs, TorqueInputs, EstimatorOutputs, SlipNode):
    NAME = "estimator"

    def __init__(self) -> None:
        super().__init__()
        from std_srvs.srv import Trigger

        self.model = ModelTracker(self.shared)
        self.ukf = self.new_filter()
        history_ns = msgs.to_ns(self.section["history_length"])
        gates = {m: nis_gate_threshold(self.section["nis_gate"], m) for m in (2, 3)}
        # the predictions, updates, torques in force and late input
        self.engine = StepEngine(self.ukf.batch, self.dt, history_ns, gates)
        self.dt_ns = msgs.to_ns(self.dt)
        self.timeout = float(self.section["measurement_timeout"])
        self.sensor_timeout = float(self.section["sensor_timeout"])
        self.torque_source = self.section["torque_source"]  # auto: resolved at the first measurement
        self.paired: bool | None = None  # measurements come in halves sharing a stamp (lock-step); None: not known yet
        self.last_rx = time.monotonic()  # wall time the last measurement came
        self.rx_stamp = 0  # ... and the newest measurement stamp then
        self.silent = False  # sensor_timeout passed: predicting only
        for topic in OUTPUTS:
            self.publisher(topic, 2)  # controller, recorder
        self.publisher("/slip_ukf/covariance", 1)
        self.publisher("/slip_ukf/nis", 1)  # recorder (and viewers)
        self.publisher(STEP_STATUS, 1)  # recorder
        self.load_where = self.load_output()  # estimator.model: load: /slip_ukf/load (nodes/estimator_outputs.py)
        self.checks = InputChecks(self, self.section, history_ns)  # bad stamps, quaternions, names, writers
        if not estimator_inputs.is_fused(self.ukf):  # fused inputs: a pose only as a declared pose0
            self.subscribe("/odom", self.on_odom, checked=True)
        else:  # not read, but matched: the lock-step plant's readiness waits for three /odom readers
            self.subscribe("/odom", lambda _raw: None, publishers=0, decode=False)
        self.subscribe("/joint_states", self.on_joints, checked=True)
        if self.torque_source != "joint_states":  # applied: kept for readiness (the controller waits for 3)
            self.subscribe(msgs.TORQUE_TOPICS[0], lambda m: self.on_torque(0, m), checked=True)
            self.subscribe(msgs.TORQUE_TOPICS[1], lambda m: self.on_torque(1, m), checked=True)
        if self.torque_source in ("auto", "applied"):
            self.subscribe(APPLIED_TORQUE_TOPIC, self.on_applied, int(self.torque_source == "applied"), checked=True)
        # lock-step: /clock says a step is due (readiness waits for it); a robot's drivers have none
        self.subscribe("/clock", self.on_clock, publishers=int(self.torque_source != "joint_states"), decode=False)
        self.create_service(Trigger, "~/reset", self.on_reset)
        self.meas: dict[int, dict[str, Any]] = {}  # stamp → {'pose': , 'omega': , 'bad': }
        self.torques: dict[int, list[float | None]] = {}
        self.applied_ns = -1  # the newest applied torque stamp received
        self.due: dict[int, float] = {}  # stamp seen on /clock → wall time to predict without y
        self.clock_ns: int | None = None
        self.last_ns: int | None = None  # stamp of the last processed step
        self.last_updated = False  # ... and whether it had a measurement
        self.last_torso = math.nan
        self.t_last = 0.0
        self.k = -1
        self.count = dict.fromkeys(COUNTERS, 0)
        self.repairs_before = 0  # repairs of filters replaced by a reset
        self.openings_before = 0  # ... and their gate suspensions
        self.nis, self.step_times, self.cadence = RunningMean(), StepTimes(), Cadence()  # nodes/summaries.py
        self.health = EstimatorHealth(self.section, self.log)  # the running NIS check
        self._summary_at = (0, 0)  # (step times, predicted_only) at the last summary
        self.live_tf = tf_live.attach(self)
        self.fusion = estimator_inputs.attach(self)  # declared odom0/imu0/pose0: fused (None: none; see there)

    def new_filter(self) -> Any:
        """The filter as at the start: x0 offset drawn from a fresh second stream of the seed."""
        _, filter_rng = random_streams(self.shared["seed"])
        return estimator_inputs.new_filter(self.config, self.section, self.model.base, filter_rng)

    @property
    def repairs(self) -> int:
        return self.repairs_before + self.ukf.repairs

    def reinitialise(self, reason: str, level: int = 1) -> None:
        self.repairs_before += self.ukf.repairs
        self.openings_before += int(self.ukf.batch.gate_openings[0])
        self.ukf = self.new_filter()
        self.engine.reset(self.ukf.batch)
        self.health.clear()
        self.count["resets"] += 1
        self.log.warning(f"filter re-initialised: {reason}")
        self.diagnose(self.sim_time(), level, "reset", {"reason": reason, "resets": self.count["resets"]})

    def sim_time(self) -> float:
        return self.t_last

    # ---- inputs
    def on_odom(self, msg: Any) -> None:
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        if not self.admit("/odom", stamp):
            return
        if not _finite_pose(msg):
            self.add_measurement(stamp, "pose", None)
            return
        _t, pose, _tw, _cov = msgs.odometry_to_arrays(msg)
        pose[2] = self.checks.yaw("/odom", msg.pose.pose.orientation)  # NaN: not a unit quaternion (counted)
        self.add_measurement(stamp, "pose", pose if math.isfinite(pose[2]) else None, counted=True)

    def on_joints(self, msg: Any) -> None:
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        if not self.admit("/joint_states", stamp) or not self.checks.joint_state("/joint_states", msg):
            return self.add_measurement(stamp, "omega", None, counted=True) if self.checks.admitted else None
        joints = msgs.joint_state_to_dict(msg)
        omega = msgs.wheel_arrays(msg, "velocity", self.joints)
        torso = joints[msgs.TORSO_JOINT][0] if msgs.TORSO_JOINT in joints else math.nan
        ok = bool(np.all(np.isfinite(omega))) and (msgs.TORSO_JOINT not in joints or math.isfinite(torso))
        if self.torque_source == "joint_states":  # the wheels' effort: axle torque in force from this stamp on
            effort = msgs.wheel_arrays(msg, "effort", self.joints)
            if np.all(np.isfinite(effort)):
                self.engine.add_torque(stamp, effort)
            else:
                self.count["rejected_torques"] += 1
        self.add_measurement(stamp, "omega", (omega, torso) if ok else None)

    def add_measurement(self, stamp: int, part: str, value: Any, counted: bool = False) -> None:
        self.resolve_source()
        self.running = True
        self.last_rx = time.monotonic()
        self.rx_stamp = max(stamp, self.rx_stamp)
        if self.paired is False:
            self.add_async(stamp, part, value, counted=counted)
            return
        if self.paired is None and self.learn_pairing(stamp, part):
            self.add_async(stamp, part, value, counted=counted)
            return
        if self.last_ns is not None and stamp <= self.last_ns and self.engine.history_ns > 0 and value is not None:
            self.add_async(stamp, part, value)  # late: the engine rewinds to it (or rejects and counts it)
            return
        if self.last_ns is not None and stamp <= self.last_ns:
            # the step of this stamp was taken already: a repeat, or a measurement that came late
            late = stamp < self.last_ns or not self.last_updated
            self.count["rejected_old" if late else "rejected_duplicate"] += 1
            return
        m = self.meas.setdefault(stamp, {})
        if part in m:
            self.count["rejected_duplicate"] += 1  # the first one of the stamp is kept
            return
        if value is None:
            self.count["rejected_nonfinite"] += not counted  # (the input checks count their own)
            m["bad"] = True
        m[part] = value
        self.process()

    def learn_pairing(self, stamp: int, part: str) -> bool:
        """While it is not known whether measurements come in halves sharing a stamp: True (and
        from now on asynchronous) when this half has no partner at its stamp but a half of the
        other kind waits at another stamp; True as well once a pair was complete (lock-step)."""
        other = "omega" if part == "pose" else "pose"
        if other in self.meas.get(stamp, {}):
            self.paired = True
            return False
        if not any(other in m and part not in m for s, m in self.meas.items() if s != stamp):
            return False
        self.paired = False
        self.log.info("measurements are not paired by stamp: each message is a step of its own")
        held, self.meas = self.meas, {}
        for s in sorted(held):
            for k, v in held[s].items():
                if k in ("pose", "omega"):
                    self.add_async(s, k, v, process=False)
        return True

    def add_async(self, stamp: int, part: str, value: Any, process: bool = True, counted: bool = False) -> None:
        """A measurement that is a step of its own (asynchronous sensors): its rows only."""
        if value is None:
            self.count["rejected_nonfinite"] += not counted
            return
        if self.engine.stamp_ns is not None and stamp - self.engine.stamp_ns > MAX_GAP_STEPS * self.dt_ns:
            self.reinitialise(f"{(stamp - self.engine.stamp_ns) * 1e-9:.3f} s without a measurement")
        if part == "pose":
            self.engine.add(Measurement(stamp, POSE_ROWS, value))
        else:
            omega, torso = value
            self.engine.add(Measurement(stamp, WHEEL_ROWS, omega, self.model.at(torso)))
            self.last_torso = torso
        if process:
            late = self.last_ns is not None and stamp <= self.last_ns
            refused = self.engine.count["rejected_old"] + self.engine.count["rejected_duplicate"]
            self.run_engine()
            if late and refused == self.engine.count["rejected_old"] + self.engine.count["rejected_duplicate"]:
                self.count["merged_late"] += 1  # came after a newer one: in the estimate by rewinding

    def run_engine(self) -> None:
        """Process the engine's queue; publish each step newer than the last one published."""
        for result in self.engine.process():
            if self.last_ns is None or result.stamp_ns > self.last_ns:
                self.count["partial_updates"] += 0 < len(result.rows) < len(ALL_ROWS)
                self.publish_step(result, time.perf_counter(), self.repairs)

    def on_clock(self, raw: bytes) -> None:
        t = cdr_stamp_ns(raw)
        if self.clock_ns is not None and t < self.clock_ns:
            self.clock_back(t)
        self.clock_ns = t
        lockstep = self.paired is not False  # asynchronous sensors: their stamps, not /clock, make the steps
        if lockstep and self.timeout > 0 and (self.last_ns is None or t > self.last_ns) and t not in self.due:
            self.running = True
            self.due[t] = time.monotonic() + self.timeout
        self.process()

    # ---- the step
    def poll(self) -> None:
        if self.due and not self.finishing:
            self.process()
        if self.sensor_timeout > 0 and self.engine.started and not self.finishing:
            self.check_sensors()
        super().poll()

    def check_sensors(self) -> None:
        """``sensor_timeout`` wall seconds without a measurement: publish predictions, stamped on
        the measurements' clock (the newest stamp plus the wall time since) in whole steps of dt,
        and say so; measurements end it."""
        now = time.monotonic()
        quiet = now - self.last_rx
        if quiet < self.sensor_timeout:
            if self.silent:
                self.silent = False
                self.diagnose(self.t_last, 0, "measurements back", {"sensor_timeouts": self.count["sensor_timeouts"]})
            return
        assert self.last_ns is not None
        if not self.silent:
            self.silent = True
            self.count["sensor_timeouts"] += 1
            self.log.warning(f"no measurement for {quiet:.2f} s: publishing predictions")
            self.diagnose(
                self.t_last,
                1,
                "no measurements: predicting",
                {"since_s": quiet, "sensor_timeout_s": self.sensor_timeout, **self.figures()},
            )
        n = (self.rx_stamp + msgs.to_ns(quiet) - self.last_ns) // self.dt_ns
        if n >= 1:
            stamp = self.last_ns + n * self.dt_ns
            self.count["predicted_only"] += 1
            self.ukf.params = self.model.at(self.last_torso)
            self.publish_step(self.engine.apply(stamp, []), time.perf_counter(), self.repairs)

    def spin_timeout(self) -> float:
        if self.due:
            return min(0.05, max(0.0, min(self.due.values()) - time.monotonic()))
        return 0.05

    def process(self) -> None:
        while not self.finishing:
            now = time.monotonic()
            complete = [s for s, m in self.meas.items() if "pose" in m and "omega" in m]
            expired = [s for s, deadline in self.due.items() if deadline <= now]
            if not complete and not expired:
                return
            stamp = min(complete + expired)
            m = self.meas.get(stamp, {})
            valid = "pose" in m and "omega" in m and not m.get("bad")
            if self.last_ns is not None and self.engine.started:
                gap = stamp - self.last_ns
                n = max(1, round(gap / self.dt_ns))
                if n > MAX_GAP_STEPS:
                    self.reinitialise(f"{gap * 1e-9:.3f} s without a step")
                else:
                    if not self.torques_ready(stamp, gap, n, stamp in expired):
                        return
                    stamps = [self.last_ns + round(j * gap / n) for j in range(n)]
                    self.count["missing_torques"] += sum(not self.engine.has_torque(s) for s in stamps)
                    self.count["gap_steps"] += n - 1
            if m and not ("pose" in m and "omega" in m):
                self.count["rejected_incomplete"] += 1  # half a measurement, the other half never came
            self.meas.pop(stamp, None)
            self.step(stamp, m if valid else None)
            for s in [s for s in self.meas if s < stamp]:
                del self.meas[s]
                self.count["rejected_incomplete"] += 1
            for s in [s for s in self.due if s <= stamp]:
                del self.due[s]
            for s in [s for s in self.torques if s < stamp - 10 * self.dt_ns]:
                del self.torques[s]

    def step(self, stamp: int, m: dict[str, Any] | None) -> None:
        tic = time.perf_counter()
        ukf = self.ukf
        repairs = self.repairs
        group = []
        if m is not None:
            omega, torso = m["omega"]
            self.last_torso = torso
            group = [Measurement(stamp, ALL_ROWS, np.concatenate([m["pose"], omega]))]
        ukf.params = self.model.at(self.last_torso)
        result = self.engine.apply(stamp, group)
        if m is None:
            self.count["predicted_only"] += 1
        self.publish_step(result, tic, repairs)


def main(args: list[str] | None = None) -> int:
    return run(EstimatorNode, args)


if __name__ == "__main__":
    sys.exit(main())
