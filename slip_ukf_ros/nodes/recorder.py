"""``recorder`` node: every topic of :data:`slip_ukf_ros.wire.msgs.TOPICS` into a rosbag2 MCAP bag,
and the base's sensor topics the plant publishes (:data:`RECORDED_SENSOR_TOPICS`) and the load
estimate (``/slip_ukf/load``, ``estimator.model: load``), each added with its first message.

Subscriptions are serialized (``raw=True``): the CDR bytes go unchanged into
:class:`slip_ukf_ros.bag.writer.BagWriter` (rosbag2 directory, ``metadata.yaml`` + one ``.mcap``
with the full message definitions). QoS: reliable, keep-all (``/reference_path`` transient local),
so a completed run loses nothing. The log time of a message is its header stamp (the step time
t_k; ``/clock``: its clock value); ``/slip_ukf/covariance`` has no header and takes the stamp of
the ``/slip_ukf/odom`` message published with it (the i-th of one with the i-th of the other).

Each node publishes a final status with its published counts and waits; once the bag holds all
of them (its final status and, per topic, as many messages as it says it published) the recorder
names it in a ``/slip_ukf/run_control`` status ``recorded`` (value ``nodes``, repeated every 0.25 s) and the
node leaves. (A DDS reader drops the messages it has not taken yet when their writer leaves, and
the recorder, which yields the CPU to the control loop, can be thousands of messages behind.)
The recording ends once the plant's final status is in the bag, every publisher has left and the
queues are drained (a publisher that stays is given :data:`LINGER_TIMEOUT`); with no plant of
ours (recording someone else's system) once every publisher has been gone for
:data:`FOREIGN_DRAIN`. It then publishes its own final status, records it, closes the bag and
exits 0. ``out`` names the bag directory (it must not exist; default ``rosbag2_<date>-<time>``
in the working directory).

SIGINT/SIGTERM: the recorder goes on recording (and confirming the final statuses of the nodes,
which stop on the same signal) until every publisher has left and the queues are drained, for at
most :data:`INTERRUPT_DRAIN`, then publishes its final status and closes the bag; a second signal
closes it at once. A write that fails (disk full) stops the recording with an ERROR status and
exit 1; the bag is closed with what was written.
"""

from __future__ import annotations

import collections
import json
import sys
import time
from pathlib import Path
from typing import Any

from slip_ukf_ros.bag import viewer
from slip_ukf_ros.bag.track import TrackBuilder
from slip_ukf_ros.bag.writer import BagWriter, qos
from slip_ukf_ros.base.param_file import ConfigError
from slip_ukf_ros.nodes.common import DRAIN_TIME, READY_PERIOD, RECORDED_MESSAGE, RUN_CONTROL, RUN_NODES, SlipNode
from slip_ukf_ros.nodes.messaging import cdr_stamp_ns
from slip_ukf_ros.nodes.runner import run
from slip_ukf_ros.wire import cdr_end, msgs, robot_msgs

NO_HEADER = {"/slip_ukf/covariance": "/slip_ukf/odom"}  # header-less topic → its stamped partner
#: the base's sensor topics recorded when published (the suite's names; a TIAGo's IMU and AMCL pose)
RECORDED_SENSOR_TOPICS: tuple[str, ...] = (
    *robot_msgs.SENSOR_TOPICS["suite"].values(),
    robot_msgs.SENSOR_TOPICS["tiago"]["imu"],
    robot_msgs.SENSOR_TOPICS["tiago"]["loc_pose"],
)
FINAL_TIMEOUT = 3.0  # s (wall) to see the own final status recorded
LINGER_TIMEOUT = 10.0  # s (wall) after the plant's final status for the other publishers to leave
FOREIGN_DRAIN = 2.0  # s (wall) with no publisher left before a recording without our plant ends
RECORDED_PERIOD = 0.25  # s (wall) between repeated 'recorded' statuses
#: log line once per simulated second: ``recorder: t = 12.0 s`` (slip-ukf-launch reads it)
PROGRESS_PREFIX = "recorder: t = "
INTERRUPT_DRAIN = 8.0  # s (wall) of recording after SIGINT/SIGTERM while publishers remain


def write(writer: BagWriter, topic: str, typename: str, t_ns: int, raw: bytes) -> None:
    """``raw`` into the bag as ``writer.write`` puts it: cut at the message's end when more than 3
    bytes follow it (rclpy's padding), else as it is; the end is found by walking the lengths
    (:func:`wire.cdr_end`, ~5 µs) instead of decoding the message (25–300 µs), and where it is
    not (another type, big endian, bytes too short) the writer decodes and checks as before."""
    end = cdr_end(raw, typename)
    if end is None:
        writer.write(topic, t_ns, raw)
    else:
        writer.write(topic, t_ns, raw if end >= len(raw) - 3 else memoryview(raw)[:end], trusted=True)


class RecorderNode(SlipNode):
    NAME = "recorder"
    GUARD_INPUTS = False  # records until the bag is closed
    CONFIRMED = False  # it confirms the others

    def __init__(self) -> None:
        super().__init__()
        out = self.section["out"] or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self.out = Path(out).absolute()
        try:
            self.writer = BagWriter(self.out)
            self.writer.open()
        except FileExistsError:
            raise ConfigError(f"recorder.out: {self.out} exists already (bags are never overwritten)") from None
        except OSError as exc:
            raise ConfigError(f"recorder.out: cannot write {self.out} ({exc.strerror or exc})") from None
        for topic in msgs.TOPICS:
            self.writer.add_topic(
                topic,
                qos_profiles=[
                    qos(depth=1 if topic == "/reference_path" else 1000, transient_local=topic == "/reference_path")
                ],
            )
        self.counts = dict.fromkeys(msgs.TOPICS, 0)
        viewer.add_topics(self.writer)  # /tf & co., derived from what is recorded (write_viewer)
        self.track = TrackBuilder()
        self.partner_stamps: dict[str, collections.deque] = {p: collections.deque() for p in NO_HEADER.values()}
        self.pending: dict[str, collections.deque] = {t: collections.deque() for t in NO_HEADER}
        for topic in msgs.TOPICS:
            wanted = 1 + len(RUN_NODES) if topic in ("/diagnostics", RUN_CONTROL) else 1
            self.subscribe(topic, self._callback(topic), publishers=wanted, decode=False)
        for topic in (*RECORDED_SENSOR_TOPICS, robot_msgs.LOAD_TOPIC):  # base sensors, load estimate: if published
            self.subscribe(topic, self._sensor_callback(topic), publishers=0, decode=False)
        self.last_clock_ns = 0
        self.next_status_ns = 0
        self.status_every_ns = 1_000_000_000
        self.state = "recording"  # → 'final sent' → 'closed'
        self.plant_final_at: float | None = None  # wall time the plant's final status was recorded
        self.last_msg_at = 0.0  # wall time of the last message taken (a backlog keeps it fresh)
        self.finals: dict[str, dict[str, str]] = {}  # node → values of its final status
        self.recorded_nodes: set[str] = set()  # nodes whose every message is in the bag
        self._recorded_sent = -1e9
        self.final_sent_at = 0.0
        self.interrupted_at: float | None = None
        self.write_error: str | None = None
        self.closed = False
        self.log.info(f"recording to {self.out}")

    def sim_time(self) -> float:
        return self.last_clock_ns * 1e-9

    def _callback(self, topic: str):
        writer, counts = self.writer, self.counts
        if topic in NO_HEADER:
            partner = NO_HEADER[topic]
            stamps, pending = self.partner_stamps[partner], self.pending[topic]

            def on_headerless(raw: bytes) -> None:
                if self.write_error:
                    return
                self.last_msg_at = time.monotonic()
                if stamps:
                    try:
                        write(writer, topic, msgs.TOPICS[topic], stamps.popleft(), raw)
                    except OSError as exc:
                        self.on_write_error(exc)
                        return
                    counts[topic] += 1
                else:
                    pending.append(raw)

            return on_headerless
        paired = [(t, self.pending[t]) for t, p in NO_HEADER.items() if p == topic]
        partner_stamps = self.partner_stamps.get(topic)
        track = self.track.add if topic in TrackBuilder.SOURCES else None
        typename = msgs.TOPICS[topic]

        def on_message(raw: bytes) -> None:
            if self.write_error:
                return
            self.last_msg_at = time.monotonic()
            t_ns = cdr_stamp_ns(raw)
            try:
                write(writer, topic, typename, t_ns, raw)
                counts[topic] += 1
                if track is not None:
                    track(topic, raw)
                if partner_stamps is not None:
                    for other, pend in paired:
                        if pend:
                            writer.write(other, t_ns, pend.popleft())
                            counts[other] += 1
                        else:
                            partner_stamps.append(t_ns)
            except OSError as exc:
                self.on_write_error(exc)
                return
            if topic == "/clock":
                self.on_clock(t_ns)
            elif topic == RUN_CONTROL and b"final" in raw:  # cheap filter before decoding
                self.running = True
                finals = [s for s in self._deser(raw, msgs.TOPICS[topic]).status if s.message == "final"]
                for s in finals:
                    self.finals[s.name] = {kv.key: kv.value for kv in s.values}
                names = {s.name for s in finals}
                if "plant" in names and self.plant_final_at is None:
                    self.plant_final_at = time.monotonic()
                if self.NAME in names and self.state == "final sent":
                    self.close_bag()

        return on_message

    def _sensor_callback(self, topic: str):
        """A sensor topic (robot_msgs.SENSOR_TOPICS): added to the bag with its first message, so a
        run without that sensor makes the bag it made before the sensors existed."""
        typename = robot_msgs.topic_type(topic)

        def on_sensor(raw: bytes) -> None:
            if self.write_error:
                return
            self.last_msg_at = time.monotonic()
            try:
                if topic not in self.counts:
                    self.writer.add_topic(topic, typename, qos_profiles=[qos(depth=1000)])
                    self.counts[topic] = 0
                write(self.writer, topic, typename, cdr_stamp_ns(raw), raw)
            except OSError as exc:
                self.on_write_error(exc)
                return
            self.counts[topic] += 1

        return on_sensor

    def on_clock(self, t_ns: int) -> None:
        self.running = True
        self.last_clock_ns = t_ns
        if t_ns >= self.next_status_ns:
            self.next_status_ns = t_ns + self.status_every_ns
            if t_ns:
                print(f"{PROGRESS_PREFIX}{t_ns * 1e-9:.1f} s", flush=True)  # slip-ukf-launch's progress bar

    def write_viewer(self) -> None:
        """The viewer topics derived from what was recorded (bag/viewer.py), before the final
        status, which counts them as published by the recorder."""
        if self.write_error:
            return
        try:
            written = viewer.write_viewer(self.writer, self.track.track(), self.shared.get("urdf") or "")
        except OSError as exc:
            self.on_write_error(exc)
            return
        for topic, n in written.items():
            self.published[topic] = self.published.get(topic, 0) + n
            self.counts[topic] = self.counts.get(topic, 0) + n

    def on_write_error(self, exc: OSError) -> None:
        """The bag cannot be written (disk full, ...): ERROR status, close what there is, exit 1."""
        self.write_error = f"cannot write {self.out}: {exc.strerror or exc}"
        self.log.error(f"{self.write_error}; recording stopped")
        self.exit_code = 1
        try:
            self.diagnose(self.sim_time(), 2, self.write_error, {"bag": str(self.out)})
        except Exception:  # noqa: BLE001 - the error is logged; the status is a courtesy
            pass
        try:
            self.close_bag()
        except OSError as err:
            self.log.error(f"closing {self.out} failed too: {err.strerror or err}")
            self.closed, self.done = True, True

    def interrupt(self, reason: str) -> None:
        """Keep recording until the publishers (stopping on the same signal) have left."""
        if self.interrupted_at is None:
            self.interrupted_at = time.monotonic()
            self.stop_reason = reason
            self.running = True

    def on_poll(self, now: float) -> None:
        if not self.running and self.endpoints_matched():
            if not self.ready:
                self.ready = True
                self.settle()
            if now - self._ready_sent >= READY_PERIOD:
                self._ready_sent = now
                self.control("ready", {"node": self.NAME, "bag": str(self.out)})
        if self.state == "recording":
            self.confirm_recorded(now)
        if self.state == "recording" and self.running:
            remote = sum(sub.get_publisher_count() for sub in self._subs.values()) - 2  # own two status topics
            reason = None
            if remote > 0:
                self._finish_at = None
                if self.plant_final_at is not None and now - self.plant_final_at > LINGER_TIMEOUT:
                    reason = f"plant finished {LINGER_TIMEOUT:g} s ago; {remote} publisher(s) still there"
            elif self._finish_at is None:
                ours = self.plant_final_at is not None or self.interrupted_at is not None
                self._finish_at = now + (DRAIN_TIME if ours else FOREIGN_DRAIN)
            elif now >= self._finish_at and now - self.last_msg_at >= DRAIN_TIME:  # queues drained
                reason = "plant finished, every publisher left" if self.plant_final_at else "every publisher left"
                if self.interrupted_at is not None:
                    reason = f"{self.stop_reason}; every publisher left"
            if self.interrupted_at is not None and reason is None and now - self.interrupted_at > INTERRUPT_DRAIN:
                reason = f"{self.stop_reason}; {remote} publisher(s) still there after {INTERRUPT_DRAIN:g} s"
            if reason is not None:
                self.write_viewer()
                self.publish_final(reason)
                self.state = "final sent"
                self.final_sent_at = time.monotonic()
        elif self.state == "final sent" and now - max(self.final_sent_at, self.last_msg_at) > FINAL_TIMEOUT:
            self.log.warning(f"own final status not seen on {RUN_CONTROL}; closing anyway")
            self.close_bag()

    def confirm_recorded(self, now: float) -> None:
        """Name the nodes whose final status and every counted message are in the bag."""
        changed = False
        for name, values in self.finals.items():
            if name == self.NAME or name in self.recorded_nodes:
                continue
            expected = {k.split(":", 1)[1]: int(v) for k, v in values.items() if k.startswith("published:")}
            if all(self.counts.get(t, 0) >= n for t, n in expected.items() if t != RUN_CONTROL):
                self.recorded_nodes.add(name)  # (its run control: the final status is the last)
                changed = True
        if self.recorded_nodes and (changed or now - self._recorded_sent >= RECORDED_PERIOD):
            self._recorded_sent = now
            self.control(RECORDED_MESSAGE, {"nodes": ",".join(sorted(self.recorded_nodes))})

    def summary(self) -> tuple[int, str, dict[str, Any]]:
        if self.write_error:
            return 2, self.write_error, {"bag": str(self.out)}
        return 0, "recording", {"messages": sum(self.counts.values()), "bag": str(self.out)}

    def final_values(self) -> dict[str, Any]:
        return {f"recorded:{k}": v for k, v in self.counts.items()}

    def close_bag(self) -> None:
        if self.closed:
            return
        self.closed = True
        for topic, pend in self.pending.items():  # partner never came (run interrupted)
            while pend and self.write_error is None:
                self.writer.write(topic, self.last_clock_ns, pend.popleft())
                self.counts[topic] += 1
        self.writer.close()
        self.state = "closed"
        self.done = True
        print(f"recorder: closed {self.out}: {json.dumps(self.counts)}", flush=True)

    def close(self) -> None:
        self.close_bag()


def main(args: list[str] | None = None) -> int:
    return run(RecorderNode, args)


if __name__ == "__main__":
    sys.exit(main())
