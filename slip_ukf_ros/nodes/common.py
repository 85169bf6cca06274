"""What every node shares: parameters from the schema, raw (CDR) messaging, the run protocol on
``/slip_ukf/run_control``, the 1 Hz ``/diagnostics`` summary, the end of a node process.

The notes (parameters, messages, the run protocol, diagnostics levels, spinning and teardown, the
teardown-hang investigation) are in docs/nodes.md."""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.clock_type import ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.time import Time

from slip_ukf_ros.nodes.memory_trace import open_memory_trace
from slip_ukf_ros.nodes.messaging import cdr_stamp_ns, qos_for
from slip_ukf_ros.nodes.parameters import declare_schema_parameters, node_config
from slip_ukf_ros.nodes.runner import settle_heap
from slip_ukf_ros.nodes.trace import PUBLISHED, open_trace
from slip_ukf_ros.wire import Encoder, decoder, msgs, robot_msgs

READY_PERIOD = 0.5  # s (wall) between repeated 'ready' announcements
POLL_PERIOD = 0.02  # s (wall) between graph/readiness checks
DRAIN_TIME = 0.2  # s (wall) of spinning between 'plant gone' and the final status
ACK_TIMEOUT = 5.0  # s (wall) to wait for subscribers to acknowledge at the end
RECORDED_TIMEOUT = 60.0  # s (wall) to wait for the recorder to confirm a node's messages are in the bag
INTERRUPT_RECORDED_TIMEOUT = 4.0  # s (wall): the same after SIGINT/SIGTERM (shorter than the launcher's STOP_GRACE)
RECORDED_MESSAGE = "recorded"  # the recorder's status message naming the nodes fully recorded
RUN_CONTROL = msgs.RUN_CONTROL  # the run protocol (ready / final / recorded), kept off /diagnostics
SUMMARY_PERIOD_NS = 1_000_000_000  # the /diagnostics summary: once a second of the node's clock (sim time on /clock)
PUBLISH_RETRY_TIME = 30.0  # s (wall) a publish may be retried while a reader is full
RUN_NODES = ("estimator", "controller", "trajectory", "recorder")  # the plant waits for these
START_LINE = "all nodes matched, stepping"  # printed by the plant when the run starts


def percentiles_ms(samples_s: list[float]) -> dict[str, float]:
    """median / p99 / max of wall-time samples (s) in ms; NaN when empty."""
    if not samples_s:
        return {"median": math.nan, "p99": math.nan, "max": math.nan}
    a = np.asarray(samples_s) * 1e3
    return {"median": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


def yield_cpu() -> None:
    """Give this CPU to a process of the same SCHED_FIFO priority that is waiting for one (the
    reader just woken by the messages of the step's critical path) before publishing what only
    the recorder reads; a no-op when nobody waits. On 2 cores the estimator, trajectory, recorder
    and controller otherwise queue behind the publisher (docs/performance.md §6)."""
    os.sched_yield()


def _from_writer(checks: Any, topic: str, handler: Callable[[bytes], None]) -> Callable[[bytes], None]:
    """``handler`` for the messages of ``topic`` while it has one writer only."""

    def checked(raw: bytes) -> None:
        if checks.writer(topic):
            handler(raw)

    return checked


# --------------------------------------------------------------------------- the node base


class SlipNode(Node):
    """Base of the five nodes: parameters, raw publishers/subscriptions, readiness, the end."""

    NAME = ""
    #: step inputs are ignored once the node is finishing (its final status counts are final)
    GUARD_INPUTS = True
    #: the node waits, after its final status, for the recorder's ``recorded`` (all but the recorder)
    CONFIRMED = True

    def __init__(self) -> None:
        super().__init__(self.NAME)
        self.params = declare_schema_parameters(self, self.NAME)
        self.config = node_config(self.NAME, self.params)
        self.shared = self.config.shared
        self.section = self.config.node(self.NAME)
        self.dt = float(self.shared["dt"])
        self.joints = (str(self.shared["left_wheel_joint"]), str(self.shared["right_wheel_joint"]))
        self.frames = {"frame": str(self.shared["odom_frame_id"]), "child": str(self.shared["base_frame_id"])}
        self.T = msgs.rosbags_resolver()
        self._ser = self.T.typestore.serialize_cdr
        self._deser = self.T.typestore.deserialize_cdr
        self._rclpy_types = msgs.rclpy_resolver()

        self.wire = Encoder(self.T)  # the step messages' bytes without rosbags dataclasses
        self._decoder = decoder
        self.published: dict[str, int] = {}
        self._feeds_clock = False  # this node publishes /clock and sets its own sim time from it
        self._pubs: dict[str, Any] = {}
        self._want_subscribers: dict[str, int] = {}
        self._subs: dict[str, Any] = {}
        self._want_publishers: dict[str, int] = {}
        self.done = False
        self.finishing = False
        self._recorded_deadline = math.inf
        self._recorded_timeout = RECORDED_TIMEOUT
        self.publish_retries = 0
        self.exit_code = 0
        self.stop_reason: str | None = None  # set by a signal or a failure: step inputs are ignored
        self.ready = False
        self.running = False  # the first step input arrived
        self._ready_sent = -math.inf
        self._next_poll = 0.0
        self._plant_seen = False
        self._finish_at: float | None = None
        self._summary_due_ns = 0  # node clock (ns) of the next /diagnostics summary
        self._period_worst: tuple[int, str] = (0, "")  # the worst event status since the last summary
        self.final_published = False  # nothing but the run protocol after the final status
        self.log = self.get_logger()
        self.checks: Any = None  # the estimator's and controller's InputChecks (nodes/validation.py)
        self.trace = open_trace(self.NAME)  # None unless SLIP_UKF_TRACE_DIR is set
        self.memory_trace = open_memory_trace(self.NAME)  # None unless SLIP_UKF_MEMORY_TRACE_DIR is set
        self.clock_topic = self.resolve_topic_name(msgs.relative("/clock"))  # remaps applied
        # recorder and plant read the run control statuses (the plant only until the run starts);
        # /diagnostics is for whoever listens (the recorder subscribes; readiness does not wait for it)
        self.publisher(RUN_CONTROL, subscribers=2)
        self.publisher("/diagnostics", subscribers=0)
        if self.CONFIRMED:  # from the start: a subscription made at the end may match too late
            self.subscribe(RUN_CONTROL, self._on_control, publishers=0, decode=False)

    # ---- endpoints
    def publisher(self, topic: str, subscribers: int = 1) -> Any:
        """Raw publisher of ``topic`` (type from msgs.TOPICS); readiness wants ``subscribers``."""
        typename = robot_msgs.topic_type(topic)
        self.T.typestore.get_msgdef(typename)  # generate the serialiser now, not at step 0
        pub = self.create_publisher(self._rclpy_types(typename), msgs.relative(topic), qos_for(topic))
        self._pubs[topic] = pub
        if topic == "/clock":
            self._feeds_clock = self.own_clock()
        self._want_subscribers[topic] = subscribers
        self.published.setdefault(topic, 0)
        return pub

    def subscribe(
        self,
        topic: str,
        callback: Callable[[Any], None],
        publishers: int = 1,
        decode: bool = True,
        qos: QoSProfile | None = None,
        checked: bool = False,
    ) -> Any:
        """Raw subscription; ``callback`` gets the rosbags-deserialised message (or the bytes).
        ``checked``: only messages of the topic's writer (:meth:`InputChecks.writer`) get through."""
        typename = robot_msgs.topic_type(topic)
        self.T.typestore.get_msgdef(typename)  # generate the deserialiser now, not at step 0
        guard = self.GUARD_INPUTS and topic not in (RUN_CONTROL, "/diagnostics")
        if decode:
            deser = self._decoder(self.T.typestore, typename)

            def handler(raw: bytes) -> None:
                if guard and self.finishing:
                    return  # the final status is out: nothing more is stepped or published
                callback(deser(raw))
        elif guard:

            def handler(raw: bytes) -> None:
                if not self.finishing:
                    callback(raw)
        else:
            handler = callback
        if topic == "/clock" and self.own_clock():
            guarded = handler

            def handler(raw: bytes) -> None:
                self.set_sim_time(raw)
                guarded(raw)

        if self.trace is not None:
            handler = self.trace.wrap(topic, handler)
        if checked and self.checks is not None:
            handler = _from_writer(self.checks, topic, handler)
        sub = self.create_subscription(
            self._rclpy_types(typename), msgs.relative(topic), handler, qos or qos_for(topic), raw=True
        )
        self._subs[topic] = sub
        self._want_publishers[topic] = publishers
        return sub

    def own_clock(self) -> bool:
        """Whether this node's sim time may come from its own ``/clock`` traffic (a subscription
        or the plant's publisher): with ``use_sim_time`` and ``/clock`` resolving to the root topic,
        which is the one rclpy's TimeSource reads. Then that TimeSource subscription goes (one
        delivery a step less per node, docs/performance.md §6) and :meth:`set_sim_time` takes its
        place; elsewhere (a namespace, a remap) the TimeSource stays as it is."""
        if not self.params["use_sim_time"] or self.clock_topic != "/clock":
            return False
        source = self._time_source
        if source._clock_sub is not None:
            self.destroy_subscription(source._clock_sub)
            source._clock_sub = None
        return True

    def set_sim_time(self, raw: bytes) -> None:
        """The node's ROS time := the stamp of a CDR ``rosgraph_msgs/Clock`` (what TimeSource does)."""
        self.get_clock().set_ros_time_override(Time(nanoseconds=cdr_stamp_ns(raw), clock_type=ClockType.ROS_TIME))

    def unsubscribe(self, topic: str) -> None:
        sub = self._subs.pop(topic, None)
        self._want_publishers.pop(topic, None)
        if sub is not None:
            self.destroy_subscription(sub)

    def send(self, topic: str, msg: Any) -> None:
        """Publish CDR bytes (a :class:`~slip_ukf_ros.wire.Encoder`'s) or a rosbags message; count it.

        A keep-all reader that is far behind (10,000 unread samples in Fast DDS) makes ``publish``
        fail after blocking 100 ms: the message is then offered again (backpressure, counted in
        ``publish_retries``) for up to :data:`PUBLISH_RETRY_TIME` before the error is raised.
        """
        data = msg if isinstance(msg, bytes) else bytes(self._ser(msg, robot_msgs.topic_type(topic)))
        pub = self._pubs[topic]
        if self.trace is not None:
            self.trace.message(PUBLISHED, topic, data)
        if self._feeds_clock and topic == "/clock":
            self.set_sim_time(data)
        try:
            pub.publish(data)
        except RuntimeError:
            deadline = time.monotonic() + PUBLISH_RETRY_TIME
            while True:
                self.publish_retries += 1
                time.sleep(0.01)
                try:
                    pub.publish(data)
                    break
                except RuntimeError:
                    if time.monotonic() > deadline:
                        raise
        self.published[topic] += 1

    @property
    def status_name(self) -> str:
        """The name of this node's /diagnostics statuses: ``slip_ukf/<node name>``."""
        return f"slip_ukf/{self.get_name()}"

    def diagnose(self, t: float, level: int, message: str, values: dict[str, Any] | None = None) -> None:
        """An event status on /diagnostics (a fault, a recovery), stamped ``t`` (sim time, s); the
        next summary reports at least its level."""
        if level > self._period_worst[0]:
            self._period_worst = (level, message)
        self.send("/diagnostics", msgs.diagnostics(self.T, t, self.status_name, level, message, values))

    def summary(self) -> tuple[int, str, dict[str, Any]]:
        """Level, message and values of this node's condition now, for the 1 Hz summary
        (subclasses: WARN on a missing input, ERROR on a watchdog stop)."""
        return 0, "running", self.final_values()

    def publish_summary(self) -> None:
        """The 1 Hz /diagnostics summary (:data:`SUMMARY_PERIOD_NS` of the node's clock: sim time
        where /clock runs, else wall time): one status, the worse of :meth:`summary` and the worst
        event status since the last summary."""
        now_ns = self.get_clock().now().nanoseconds
        if now_ns + 2 * SUMMARY_PERIOD_NS < self._summary_due_ns:
            self._summary_due_ns = 0  # the node's clock went back (a replay restarted, an NTP step): start again
        if now_ns < self._summary_due_ns or (now_ns == 0 and self.params["use_sim_time"]):
            return  # not due, or sim time without a /clock yet
        first = self._summary_due_ns == 0
        self._summary_due_ns = (now_ns // SUMMARY_PERIOD_NS + 1) * SUMMARY_PERIOD_NS
        if first:
            return  # the first whole second from now is the first summary
        level, message, values = self.summary()
        rejecting = self.checks.summary() if self.checks is not None else None
        if rejecting is not None and rejecting[0] > level:
            level, message = rejecting
        values["period_s"] = SUMMARY_PERIOD_NS * 1e-9  # marks a summary (event statuses have no period)
        worst, self._period_worst = self._period_worst, (0, "")
        if worst[0] > level:
            level, message = worst
        self.send("/diagnostics", msgs.diagnostics(self.T, now_ns * 1e-9, self.status_name, level, message, values))

    def control(self, message: str, values: dict[str, Any] | None = None) -> None:
        """One run-control status (``ready``, ``final``, ``recorded``) on :data:`RUN_CONTROL`."""
        self.send(RUN_CONTROL, msgs.diagnostics(self.T, self.sim_time(), self.NAME, 0, message, values))

    def endpoints_matched(self) -> bool:
        for topic, n in self._want_subscribers.items():
            if self._pubs[topic].get_subscription_count() < n:
                return False
        for topic, n in self._want_publishers.items():
            if self._subs[topic].get_publisher_count() < n:
                return False
        return True

    def unmatched(self) -> list[str]:
        """What readiness still waits for (for logs)."""
        out = []
        for topic, n in self._want_subscribers.items():
            got = self._pubs[topic].get_subscription_count()
            if got < n:
                out.append(f"{topic} subscribers {got}/{n}")
        for topic, n in self._want_publishers.items():
            got = self._subs[topic].get_publisher_count()
            if got < n:
                out.append(f"{topic} publishers {got}/{n}")
        return out

    # ---- life cycle hooks
    def sim_time(self) -> float:
        """Latest sim time seen (s) for stamping statuses outside a step; subclasses refine."""
        return 0.0

    def on_ready(self) -> None:
        """Called once when every endpoint is matched."""

    def settle(self) -> None:
        """Once, when the node is about to take part in the run (ready; the plant: before step 0):
        one log line, so that rclpy's logger pays its first-call cost now (30-80 ms: its caller
        lookup reads source files), not at a step; then :func:`settle_heap`."""
        self.log.info("endpoints matched: ready")
        settle_heap()

    def final_values(self) -> dict[str, Any]:
        """Node-specific figures for the final status."""
        return {}

    def spin_timeout(self) -> float:
        return 0.05

    def poll(self) -> None:
        """Wall-clock duties between events: readiness, 'plant gone', the end."""
        now = time.monotonic()
        if now < self._next_poll:
            return
        self._next_poll = now + POLL_PERIOD
        if (self.ready or self.running) and not (self.finishing or self.final_published):
            self.publish_summary()
        if self.finishing:
            if not self.done and now > self._recorded_deadline:
                self.log.warning(f"the recorder did not confirm within {self._recorded_timeout:g} s; leaving")
                self.done = True
            return
        self.on_poll(now)

    def on_poll(self, now: float) -> None:
        if not self.running and self.endpoints_matched():
            if not self.ready:
                self.ready = True
                self.settle()
                self.on_ready()
            if now - self._ready_sent >= READY_PERIOD:
                self._ready_sent = now
                self.control("ready", {"node": self.NAME})
        # lock-step: the plant's final status (or, a replay, its /clock leaving) ends the run; the
        # final status comes at once, a publisher leaving the graph may take a DDS lease (seconds)
        if self._finish_at is None and self.params["use_sim_time"]:
            if self.count_publishers(self.clock_topic) > 0:
                self._plant_seen = True
            elif self._plant_seen:
                self._finish_at = now + DRAIN_TIME
        elif self._finish_at is not None and now >= self._finish_at:
            self.finish("plant finished")

    def finish(self, reason: str, recorded_timeout: float = RECORDED_TIMEOUT) -> None:
        """Publish the final status; end the spin loop once the recorder has everything."""
        if self.finishing:
            return
        self.finishing = True
        self.publish_final(reason)
        if ("recorder", self.get_namespace()) in self.get_node_names_and_namespaces():
            self._recorded_timeout = recorded_timeout
            self._recorded_deadline = time.monotonic() + recorded_timeout
        else:
            self.done = True

    def interrupt(self, reason: str) -> None:
        """SIGINT/SIGTERM (``reason`` names it) or a failure: stop stepping, publish the final
        status, wait for the recorder as at the end (a shorter while)."""
        self.stop_reason = self.stop_reason or reason
        self.finish(reason, INTERRUPT_RECORDED_TIMEOUT)

    def fail(self, message: str, values: dict[str, Any] | None = None) -> None:
        """A fault that ends this node's run: ERROR status, then :meth:`interrupt`; exit 1."""
        self.log.error(message)
        self.exit_code = 1
        if not self.finishing:
            self.diagnose(self.sim_time(), 2, message, values)
        self.interrupt(f"error: {message}")

    def publish_final(self, reason: str) -> None:
        """The final status (figures and published counts); waits for the DDS acknowledgements."""
        values = {"reason": reason, "publish_retries": self.publish_retries, **self.final_values()}
        counts = dict(self.published)
        counts[RUN_CONTROL] += 1  # this final status
        values.update({f"published:{k}": v for k, v in counts.items()})
        self.final_published = True
        self.control("final", values)
        self.wait_acked()
        self.log.info(f"{reason}; published {counts}")
        self.log.info(f"final values {json.dumps(values, default=str)}")  # for metrics.json without a recorder

    def on_run_control(self, raw: bytes) -> None:
        """A run control status (CDR) before this node finishes (the plant reads ``ready``)."""

    def _on_control(self, raw: bytes) -> None:
        if not self.finishing:
            if b"final" in raw and self._finish_at is None and self.params["use_sim_time"]:
                if any(
                    s.name == "plant" and s.message == "final"
                    for s in self._deser(raw, msgs.TOPICS[RUN_CONTROL]).status
                ):
                    self._finish_at = time.monotonic() + DRAIN_TIME  # the plant's last step is out
            self.on_run_control(raw)
        elif RECORDED_MESSAGE.encode() in raw:  # cheap filter before decoding
            self._on_recorded(raw)

    def _on_recorded(self, raw: bytes) -> None:
        for s in self._deser(raw, msgs.TOPICS[RUN_CONTROL]).status:
            if s.name == "recorder" and s.message == RECORDED_MESSAGE:
                nodes = next((kv.value for kv in s.values if kv.key == "nodes"), "")
                if self.NAME in nodes.split(","):
                    self.done = True

    def wait_acked(self, timeout: float = ACK_TIMEOUT) -> None:
        deadline = time.monotonic() + timeout
        for pub in self._pubs.values():
            left = max(0.0, deadline - time.monotonic())
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def close(self) -> None:
        """Release resources (bag, physics) before the process exits."""
