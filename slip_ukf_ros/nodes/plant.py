"""``plant`` node: owns the simulated robot (ODE or PyBullet) and the simulated time.

At step k it publishes ``/odom`` and ``/joint_states`` (measured), then ``/ground_truth/odom``,
``/ground_truth/slip`` and ``/ground_truth/joint_states``, then ``/clock`` = t_k, all stamped t_k.
(The measurement goes first because estimator and trajectory are on the critical path of the
lock-step loop; ``/clock`` wakes every node's time source, so it goes last. Nothing depends on the
order: every consumer pairs messages by header stamp.)
It waits (see :mod:`.common`) until every other node reported ready before step 0.

- lock-step (``clock_mode: lockstep``): the plant applies τ_k over [t_k, t_{k+1}] as soon as both
  ``/wheel_left/torque`` and ``/wheel_right/torque`` stamped t_k arrived. If they do not arrive
  within ``step_timeout`` wall seconds the step is *missed*: counted, reported (WARN status) and
  taken with the last complete torque pair held.
- free-run (``clock_mode: freerun``): step k+1 is taken one period dt/real_time_factor after
  step k was due, with the newest complete torque pair; if the pair stamped t_k is not there by
  then it is a deadline miss (counted, reported). A step that starts more than half a period late
  (an overrun: the plant itself was late) restarts the schedule from now instead of catching up
  with back-to-back steps; overruns are counted too.

TIAGo-shaped publishing (``interface: tiago``; the real-robot case): free-run on the wall clock,
no ``/clock``; stamps are the wall-clock time of the run's start plus the step time, odometry on
``mobile_base_controller/odom`` every second step (50 Hz at dt = 10 ms), ``joint_states`` every
step 3 ms later with every movable joint of the URDF (wheels: measured velocity, the axle torque
in force at the stamp as effort, i.e. the one applied over [t_k, t_{k+1}]: that message goes out
when the step is taken, one period after its odometry, as a driver's does once its effort sample is
there; the torso only with the pybullet backend, which simulates it), each stamp
jittered by up to ±0.5 ms (the plant's first random stream after the noise, so the noise is
unchanged); torques are taken as they come (the newest pair is held). Ground truth keeps the
unjittered step stamps. The plant waits for estimator, controller and trajectory, not a recorder.

The base's sensors that are on (plants/sensors.py, docs/sensors.md) go out with each step's
measurement: ``wheel_odom``, ``imu``, ``localization_pose`` (tiago: the encoder odometry on
``mobile_base_controller/odom`` instead of the mocap-like pose, ``base_imu``, ``amcl_pose``), stamped
within the step; a late localization pose at the first step after its arrival, with its own stamp.

Either way, once step k is integrated it publishes ``/slip_ukf/applied_torque`` stamped t_k
(JointState ``effort`` of the two wheel joints, N·m): the pair actually held over [t_k, t_{k+1}]
— the command of t_k, or on a late step the held pair, after the NaN/limit handling below — just
before the measurement of t_{k+1}, so the estimator (``torque_source: auto``/``applied``) and
re-estimation predict with what the plant did, not with a late command. One per step taken.

Either way the round trip (wall time from publishing y_k to having both torques stamped t_k) is
measured. After the last step (K = round(duration/dt)) it waits for τ_K, publishes its final
status (steps, missed steps, wall time, round trip) and exits; the other nodes follow.

Bad commands and faults (docs/faults.md), counted in the ``running`` and ``final`` statuses:
- a torque that is NaN/inf is ignored: that wheel keeps the last torque applied
  (``rejected_torques``); a torque beyond ``effort_limit`` is clamped to it (``clamped_torques``);
- a physics blow-up (a non-finite state, or the backend raising FloatingPointError) is never
  published: the plant sends an ERROR status, its final status (reason ``error: ...``), waits for
  the recorder and exits 1, which stops the run;
- fault injection (all off by default; :mod:`.plant_faults`), drawn per step from a third child of the seed's
  SeedSequence (:func:`factory.fault_stream`, so the plant noise and the filter do not change):
  ``fault_drop_fraction`` of the measurements (``/odom`` and ``/joint_states`` of a step) are not
  published; ``fault_delay_fraction`` go out ``fault_delay_steps`` steps late with their own
  stamp (the ones still held at the end go out before the final status);
  ``fault_outlier_fraction`` get N(0, ``fault_outlier_std``²) added to each of the five values;
  ``fault_nonfinite_fraction`` get one value replaced by NaN, +inf or −inf (at most one fault per
  measurement: drop, delay, non-finite, outlier, in that order). Counted as
  ``fault_dropped``, ``fault_delayed``, ``fault_outliers``, ``fault_nonfinite``.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from typing import Any

import numpy as np

from slip_ukf_ros.compose.factory import make_plant, random_streams, robot_params, step_count
from slip_ukf_ros.core.torques import wheel_torque
from slip_ukf_ros.nodes.common import RUN_CONTROL, RUN_NODES, START_LINE, SlipNode, percentiles_ms, yield_cpu
from slip_ukf_ros.nodes.plant_faults import MeasurementFaults, break_value
from slip_ukf_ros.nodes.runner import run
from slip_ukf_ros.plants.sensors import SensorSuite
from slip_ukf_ros.wire import APPLIED_TORQUE_TOPIC, TIAGO_ODOM, msgs, reading_message, sensor_topics

JOINT_STATES_OFFSET_NS = 3_000_000  # joint_states stamped 3 ms after the odometry of a step (tiago)


def movable_joints(urdf: str, torso: bool) -> list[str]:
    """Names of the URDF's movable (non-fixed) joints in file order; the torso only if ``torso``."""
    import xml.etree.ElementTree as ET

    from slip_ukf_ros.base.resources import default_urdf_path

    root = ET.parse(urdf or default_urdf_path()).getroot()
    names = [j.get("name", "") for j in root.iter("joint") if j.get("type") != "fixed"]
    return [n for n in names if torso or n != msgs.TORSO_JOINT]


class PlantNode(SlipNode):
    NAME = "plant"

    def __init__(self) -> None:
        super().__init__()
        p = self.section
        self.interface = p["interface"]
        self.mode = "freerun" if self.interface == "tiago" else p["clock_mode"]
        self.stamp0 = 0  # ns added to every stamp (tiago: the wall clock at the start)
        self.rtf = float(p["real_time_factor"])
        self.step_timeout = float(p["step_timeout"])
        self.steps = step_count(self.config)
        plant_rng, _ = random_streams(self.shared["seed"])
        self.plant = make_plant(self.config, robot_params(self.shared), plant_rng)
        self.has_torso = p["backend"] in ("pybullet", "mujoco")
        var = np.asarray(p["measurement_noise_std"], dtype=float) ** 2
        self.odom_cov = np.diag(var[:3])
        # subscribers (time sources aside): recorder on /clock, estimator + trajectory + recorder on
        # /odom, estimator + controller + recorder on /joint_states. The applied torque is created
        # first: an estimator that matched /odom has seen it (estimator.torque_source: auto)
        self.publisher(APPLIED_TORQUE_TOPIC, 0)
        if self.interface == "tiago":
            self.publisher(TIAGO_ODOM, 1)
            self.publisher("/joint_states", 1)
            self.jitter_rng = np.random.default_rng(np.random.SeedSequence(self.shared["seed"]).spawn(4)[3])
            self.urdf_joints = movable_joints(self.shared.get("urdf") or "", self.has_torso)
        else:
            self.publisher("/clock", 1)
            self.publisher("/odom", 3)
            self.publisher("/joint_states", 2)
        for topic in ("/ground_truth/odom", "/ground_truth/slip", "/ground_truth/joint_states"):
            self.publisher(topic, 1)
        self.sensor_topics = sensor_topics(p)  # the base's sensors that are on: {reading kind: topic}
        self.sensors = SensorSuite(p, robot_params(self.shared), self.shared["seed"]) if self.sensor_topics else None
        for topic in set(self.sensor_topics.values()) - set(self._pubs):
            self.publisher(topic, 1 if self.interface == "suite" else 0)  # suite: the recorder
        self.subscribe(msgs.TORQUE_TOPICS[0], lambda m: self.on_torque(0, m))
        self.subscribe(msgs.TORQUE_TOPICS[1], lambda m: self.on_torque(1, m))
        self.wait_for = RUN_NODES if self.interface == "suite" else tuple(n for n in RUN_NODES if n != "recorder")
        self._want_publishers[RUN_CONTROL] = 1 + len(self.wait_for)  # readiness: the nodes' ready statuses
        self.ready_nodes: set[str] = set()
        self.sample = self.plant.reset()
        self.k = 0
        self.t_ns = msgs.to_ns(self.sample.t)
        self.pending: dict[int, list[float | None]] = {}
        self.held = np.zeros(2)  # newest complete torque pair
        self.held_ns = -1
        self.got_current = False
        self.sent_at = 0.0  # wall time y_k was published
        self.sent_times: dict[int, float] = {}  # stamp → wall time its measurement went out
        self.wall_t0: float | None = None
        self.next_deadline = 0.0
        self.overruns = 0
        self.wall_end: float | None = None
        self.round_trip: list[float] = []
        self.missed = 0
        self.deadline_misses = 0
        self.late_torques = 0
        self.rejected = 0
        self.rejected_torques = 0
        self.clamped_torques = 0
        self.effort_limit = float(p["effort_limit"])
        self.faults = MeasurementFaults(p, self.shared["seed"])
        self.applied = np.zeros(2)  # the axle torques of the last step taken
        self.pending_js: tuple[Any, np.ndarray, float] | None = None  # tiago: joint_states waiting for its effort
        self._summary_misses = 0  # missed steps + deadline misses at the last summary
        self._next_wait_log = 0.0
        percentiles_ms([0.0])  # numpy's first percentile costs ~14 ms: not at step 100
        if p["backend"] == "ode":  # load the compiled RK4 step now (~1.5 s under load), not at step 0: on a copy
            copy.deepcopy(self.plant).step(np.zeros(2))

    # ---- readiness
    def on_run_control(self, raw: bytes) -> None:
        if self.running or b"ready" not in raw:
            return
        for status in self._deser(raw, msgs.TOPICS[RUN_CONTROL]).status:
            if status.message == "ready" and status.name in self.wait_for:
                self.ready_nodes.add(status.name)

    def on_poll(self, now: float) -> None:
        if self.running:
            return
        missing = [n for n in self.wait_for if n not in self.ready_nodes]
        if not missing and self.endpoints_matched():
            self.start()
        elif now >= self._next_wait_log:
            self._next_wait_log = now + 5.0
            self.log.info(f"waiting for: {', '.join(missing + self.unmatched()) or 'nothing'}")

    def start(self) -> None:
        self.settle()
        self.running = True
        print(f"plant: {START_LINE} ({self.mode}, {self.steps} steps of {self.dt} s)", flush=True)
        self.wall_t0 = time.perf_counter()
        if self.interface == "tiago":
            self.stamp0 = time.time_ns()
        self.period = self.dt / self.rtf
        self.next_deadline = self.wall_t0 + self.period
        self.publish_sample()

    # ---- stepping
    def sim_time(self) -> float:
        return self.t_ns * 1e-9

    def release_delayed(self, everything: bool = False) -> None:
        """Publish the delayed measurements due now (all of them: ``everything``)."""
        for odom, joints in self.faults.due(self.k, everything):
            self.send("/odom", odom)
            self.send("/joint_states", joints)

    def publish_sample(self) -> None:
        if self.interface == "tiago":
            self.publish_tiago()
            return
        s = self.sample
        t = s.t
        T, W = self.T, self.wire
        y = s.measurement
        fault, broken = None, None
        if self.faults.on:
            y, fault, broken = self.faults.draw(y)
            self.release_delayed()
        torso = float(s.extra.get("torso_height", 0.0)) if self.has_torso else None
        if fault != "drop":
            if broken is None:
                odom = W.odometry(t, y[:3], (0.0, 0.0), self.odom_cov, **self.frames)
                joints = W.measured_joint_states(t, y[3:5], torso, self.joints)
            else:  # a message field broken by hand: rosbags dataclasses
                odom = msgs.odometry(T, t, y[:3], (0.0, 0.0), self.odom_cov, **self.frames)
                joints = msgs.measured_joint_states(T, t, y[3:5], torso, self.joints)
                break_value(odom, joints, broken)
            if fault == "delay":
                self.faults.hold(self.k, odom, joints)
            else:
                self.send("/odom", odom)
                self.send("/joint_states", joints)
        self.publish_readings()
        self.sent_at = time.perf_counter()
        self.sent_times[self.t_ns] = self.sent_at
        self.got_current = False
        yield_cpu()  # estimator and trajectory first, then the ground truth and /clock
        self.send("/ground_truth/odom", W.odometry(t, s.pose, s.twist, **self.frames))
        self.send("/ground_truth/slip", W.true_slip(t, s.slip, s.slip_valid, self.joints))
        self.send(
            "/ground_truth/joint_states", W.joint_state(t, self.joints, velocity=s.wheel_speed, effort=s.slip_velocity)
        )
        self.send("/clock", W.clock(t))

    def publish_tiago(self) -> None:
        """One step as a TIAGo's drivers publish it (see the module notes)."""
        s, T = self.sample, self.T
        base = self.stamp0 + self.t_ns
        jitter = np.round(self.jitter_rng.uniform(-5e5, 5e5, 2)).astype(int)
        y = s.measurement
        self.flush_joint_states(self.applied)  # the previous step's (older stamp): its torque is known now
        if "encoder_odom" in self.sensor_topics:  # diff_drive_controller's odometry, as on a TIAGo
            self.publish_readings(self.stamp0, int(jitter[0]))
        else:
            self.publish_readings(self.stamp0)
            if self.k % 2 == 0:  # the mocap-like pose on the odometry topic (before the base's sensors)
                t = msgs.Nanoseconds(base + int(jitter[0]))
                self.send(TIAGO_ODOM, msgs.odometry(T, t, y[:3], (0.0, 0.0), self.odom_cov, **self.frames))
        t = msgs.Nanoseconds(base + JOINT_STATES_OFFSET_NS + int(jitter[1]))
        self.pending_js = (t, y[3:5].copy(), float(s.extra.get("torso_height", 0.0)))
        self.sent_at = time.perf_counter()
        self.got_current = True  # torques are taken as they come: no deadline of their own
        truth = msgs.Nanoseconds(base)
        self.send("/ground_truth/odom", msgs.odometry(T, truth, s.pose, s.twist, **self.frames))
        self.send("/ground_truth/slip", msgs.true_slip(T, truth, s.slip, s.slip_valid, self.joints))
        self.send(
            "/ground_truth/joint_states",
            msgs.joint_state(T, truth, self.joints, velocity=s.wheel_speed, effort=s.slip_velocity),
        )

    def publish_readings(self, offset_ns: int = 0, odom_jitter_ns: int = 0) -> None:
        """This sample's sensor readings in arrival order, stamped ``offset_ns`` (tiago: the start's
        wall clock) + their stamp (+ ``odom_jitter_ns``: encoder odometry); mocap, wheels: the caller's."""
        for reading in self.sensors.readings(self.sample) if self.sensors is not None else ():
            topic = self.sensor_topics.get(reading.kind)
            if topic is None:
                continue
            shift = offset_ns + (odom_jitter_ns if reading.kind == "encoder_odom" else 0)
            self.send(topic, reading_message(self.T, reading, shift, self.frames))

    def flush_joint_states(self, effort: np.ndarray) -> None:
        """Publish the held joint_states (tiago) with ``effort``, the axle torques of its step."""
        if self.pending_js is None:
            return
        t, omega, torso = self.pending_js
        self.pending_js = None
        values = {
            self.joints[0]: (0.0, omega[0], effort[0]),
            self.joints[1]: (0.0, omega[1], effort[1]),
            msgs.TORSO_JOINT: (torso, 0.0, 0.0),
        }
        rows = [values.get(name, (0.0, 0.0, 0.0)) for name in self.urdf_joints]
        pos, vel, eff = ([float(r[i]) for r in rows] for i in range(3))
        msg = msgs.joint_state(self.T, t, self.urdf_joints, position=pos, velocity=vel, effort=eff)
        self.send("/joint_states", msg)

    def on_torque(self, side: int, msg: Any) -> None:
        stamp = msgs.stamp_to_ns(msg.header.stamp)
        pair = self.pending.setdefault(stamp, [None, None])
        if pair[side] is not None:
            self.rejected += 1  # a second torque for the same stamp and wheel: the newer wins
        # core/torques.py, the in-process loops' rule: NaN/inf keeps the wheel's torque, beyond the limit clamped
        value, rejected, clamped = wheel_torque(msgs.wrench_axle_torque(msg), float(self.held[side]), self.effort_limit)
        self.rejected_torques += rejected
        self.clamped_torques += clamped
        pair[side] = value
        if pair[0] is None or pair[1] is None:
            return
        del self.pending[stamp]
        sent = self.sent_times.pop(stamp, None)
        if sent is not None:  # measurement-to-torque latency, late pairs included
            self.round_trip.append(time.perf_counter() - sent)
        for old in [s for s in self.sent_times if s < stamp]:
            del self.sent_times[old]
        if stamp < self.t_ns:
            self.late_torques += 1  # the plant has moved past this stamp already
        if stamp > self.held_ns:
            self.held, self.held_ns = np.array(pair, dtype=float), stamp
        for old in [s for s in self.pending if s < self.held_ns]:
            del self.pending[old]
        if stamp == self.t_ns and self.running and not self.got_current:
            self.got_current = True
            if self.mode == "lockstep":
                self.advance(self.held)

    def advance(self, axle: np.ndarray) -> None:
        """Apply ``axle`` over [t_k, t_{k+1}] and publish sample k+1 (or end after step K)."""
        if self.finishing:
            return
        if self.k >= self.steps:
            self.end()
            return
        t_next = (self.k + 1) * self.dt
        try:
            sample = self.plant.step(axle)
        except FloatingPointError as exc:
            self.blow_up(t_next, str(exc))
            return
        bad = [
            name
            for name in ("measurement", "pose", "twist", "wheel_speed")
            if not np.all(np.isfinite(getattr(sample, name)))
        ]
        if bad:
            self.blow_up(t_next, f"non-finite {', '.join(bad)}")
            return
        self.sample = sample
        self.applied = np.array(axle, dtype=float)
        self.publish_applied()
        self.k += 1
        self.t_ns = msgs.to_ns(self.sample.t)
        self.publish_sample()

    def publish_applied(self) -> None:
        """The axle torques just integrated over [t_k, t_{k+1}], stamped t_k (tiago: its truth stamp),
        before the measurement of t_{k+1}: what the estimator predicts with (robot_msgs.applied_torque)."""
        stamp = msgs.Nanoseconds(self.stamp0 + self.t_ns)
        self.send(APPLIED_TORQUE_TOPIC, self.wire.joint_state(stamp, self.joints, effort=self.applied))

    def blow_up(self, t: float, what: str) -> None:
        """Physics blow-up: nothing of it is published; ERROR status, final status, exit 1."""
        self.wall_end = time.perf_counter()
        applied = ", ".join(f"{v:.6g}" for v in self.held)
        self.fail(
            f"physics blow-up at t = {t:.3f} s ({what}; torques {applied} N m): run stopped", {"step": self.k, "t": t}
        )

    def end(self) -> None:
        if self.wall_end is None:
            self.wall_end = time.perf_counter()
            if self.faults.delayed:
                self.release_delayed(everything=True)
            if self.interface == "tiago":
                self.flush_joint_states(self.held)  # the last step's torque is the one held
            self.finish("run complete")

    def spin_timeout(self) -> float:
        if not self.running or self.done:
            return 0.05
        if self.mode == "freerun":
            return min(0.05, max(0.0, self.next_deadline - time.perf_counter()))
        return min(0.05, max(0.0, self.sent_at + self.step_timeout - time.perf_counter()))

    def poll(self) -> None:  # timing-critical: checked after every event, not on the slow poll
        if self.running and not self.done and not self.finishing:
            now = time.perf_counter()
            if self.mode == "freerun":
                if now >= self.next_deadline:
                    self.next_deadline += self.period
                    if now > self.next_deadline - 0.5 * self.period:
                        self.overruns += 1
                        if self.trace is not None:
                            self.trace.event("overrun", self.t_ns)
                        self.next_deadline = now + self.period
                    miss = None
                    if not self.got_current:
                        self.deadline_misses += 1
                        if self.trace is not None:
                            self.trace.event("deadline_miss", self.t_ns)
                        if self.deadline_misses <= 10:  # logged after the step (a log line costs ~1 ms)
                            miss = (
                                f"deadline miss at step {self.k} (t = {self.sample.t:.3f} s), "
                                f"{(now - self.sent_at) * 1e3:.2f} ms after the measurement"
                            )
                    if self.k >= self.steps:
                        self.end()
                    else:
                        self.advance(self.held)
                    if miss is not None:
                        self.log.warning(miss)
            elif now >= self.sent_at + self.step_timeout and not self.got_current:
                self.missed += 1
                self.log.warning(
                    f"step {self.k} (t = {self.sample.t:.3f} s): no torques within {self.step_timeout} s, "
                    f"holding the last pair ({self.missed} missed)"
                )
                self.diagnose(self.sample.t, 1, "missed step", self.figures())
                self.got_current = True
                self.advance(self.held)
        super().poll()

    # ---- reporting
    def figures(self) -> dict[str, Any]:
        wall = (self.wall_end or time.perf_counter()) - (self.wall_t0 or time.perf_counter())
        rt = percentiles_ms(self.round_trip)
        sim = self.k * self.dt
        return {
            "step": self.k,
            "steps": self.steps,
            "clock_mode": self.mode,
            "backend": self.section["backend"],
            "missed_steps": self.missed,
            "deadline_misses": self.deadline_misses,
            "late_torques": self.late_torques,
            "overruns": self.overruns,
            "rejected": self.rejected,
            "rejected_torques": self.rejected_torques,
            "clamped_torques": self.clamped_torques,
            **self.faults.counts,
            "wall_s": wall,
            "sim_s": sim,
            "real_time_factor": sim / wall if wall > 0 else math.nan,
            "steps_per_s": self.k / wall if wall > 0 else math.nan,
            "round_trip_ms_median": rt["median"],
            "round_trip_ms_p99": rt["p99"],
            "round_trip_ms_max": rt["max"],
        }

    def summary(self) -> tuple[int, str, dict[str, Any]]:
        """WARN when torques were missing past their timeout since the last summary (lock-step:
        ``step_timeout``; free-run: the step's deadline)."""
        values = self.figures()
        misses = self.missed + self.deadline_misses
        new, self._summary_misses = misses - self._summary_misses, misses
        if new:
            return 1, f"torques missing: {new} step(s) without torques in time", values
        return 0, "running", values

    def final_values(self) -> dict[str, Any]:
        return self.figures()

    def close(self) -> None:
        self.plant.close()


def main(args: list[str] | None = None) -> int:
    return run(PlantNode, args)


if __name__ == "__main__":
    sys.exit(main())
