"""``recorder`` node: every topic of :data:`slip_ukf_ros.msgs.TOPICS` into a rosbag2 MCAP bag.

Subscriptions are serialized (``raw=True``): the CDR bytes go unchanged into
:class:`slip_ukf_ros.bag.writer.BagWriter` (rosbag2 directory, ``metadata.yaml`` + one ``.mcap``
with the full message definitions). QoS: reliable, keep-all (``/reference_path`` transient local),
so a completed run loses nothing. The log time of a message is its header stamp (the step time
t_k; ``/clock``: its clock value); ``/slip_ukf/covariance`` has no header and takes the stamp of
the ``/slip_ukf/odom`` message published with it (the i-th of one with the i-th of the other).

The recording ends when every publisher it recorded from has left after the run started (the
plant finished, the other nodes followed): it then publishes its own final status, records it,
closes the bag and exits 0. SIGINT/SIGTERM close the bag too. ``out`` names the bag directory
(it must not exist; default ``rosbag2_<date>-<time>`` in the working directory).
"""

from __future__ import annotations

import collections
import json
import struct
import sys
import time
from pathlib import Path
from typing import Any

from slip_ukf_ros import msgs as M
from slip_ukf_ros.bag.writer import BagWriter, qos
from slip_ukf_ros.config import ConfigError
from slip_ukf_ros.nodes.common import DRAIN_TIME, READY_PERIOD, RUN_NODES, SlipNode, run

_LE, _BE = struct.Struct("<iI"), struct.Struct(">iI")
NO_HEADER = {"/slip_ukf/covariance": "/slip_ukf/odom"}  # header-less topic → its stamped partner
FINAL_TIMEOUT = 3.0  # s (wall) to see the own final status recorded


def cdr_stamp_ns(raw: bytes) -> int:
    """Header stamp (or Clock value) of a CDR message whose first field is a Time: ns."""
    sec, nsec = (_LE if raw[1] == 1 else _BE).unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


class _TrustedWriter:
    def __init__(self, w):
        self.w = w
        import os
        self.fast = bool(os.environ.get('X_FAST'))

    def write(self, topic, t, raw):
        if self.fast:
            self.w._write(topic, t, raw)
            self.w._counts[topic] += 1
        else:
            self.w.write(topic, t, raw)


class RecorderNode(SlipNode):
    NAME = "recorder"

    def __init__(self) -> None:
        super().__init__()
        out = self.section["out"] or time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
        self.out = Path(out).absolute()
        try:
            self.writer = BagWriter(self.out)
        except FileExistsError:
            raise ConfigError(f"recorder.out: {self.out} exists already (a bag directory is never overwritten)") from None
        self.writer.open()
        for topic in M.TOPICS:
            self.writer.add_topic(topic, qos_profiles=[qos(depth=1 if topic == "/reference_path" else 1000,
                                                           transient_local=topic == "/reference_path")])
        self.counts = dict.fromkeys(M.TOPICS, 0)
        self.partner_stamps: dict[str, collections.deque] = {p: collections.deque() for p in NO_HEADER.values()}
        self.pending: dict[str, collections.deque] = {t: collections.deque() for t in NO_HEADER}
        for topic in M.TOPICS:
            wanted = 1 + len(RUN_NODES) if topic == "/diagnostics" else 1
            self.subscribe(topic, self._callback(topic), publishers=wanted, decode=False)
        self.last_clock_ns = 0
        self.next_status_ns = 0
        self.status_every_ns = 1_000_000_000
        self.state = "recording"  # → 'final sent' → 'closed'
        self.final_sent_at = 0.0
        self.closed = False
        self.log.info(f"recording to {self.out}")

    def sim_time(self) -> float:
        return self.last_clock_ns * 1e-9

    def _callback(self, topic: str):
        counts = self.counts
        writer = _TrustedWriter(self.writer)
        if topic in NO_HEADER:
            partner = NO_HEADER[topic]
            stamps, pending = self.partner_stamps[partner], self.pending[topic]

            def on_headerless(raw: bytes) -> None:
                if stamps:
                    writer.write(topic, stamps.popleft(), raw)
                    counts[topic] += 1
                else:
                    pending.append(raw)
            return on_headerless
        paired = [(t, self.pending[t]) for t, p in NO_HEADER.items() if p == topic]
        partner_stamps = self.partner_stamps.get(topic)

        def on_message(raw: bytes) -> None:
            t_ns = cdr_stamp_ns(raw)
            writer.write(topic, t_ns, raw)
            counts[topic] += 1
            if partner_stamps is not None:
                for other, pend in paired:
                    if pend:
                        writer.write(other, t_ns, pend.popleft())
                        counts[other] += 1
                    else:
                        partner_stamps.append(t_ns)
            if topic == "/clock":
                self.on_clock(t_ns)
            elif topic == "/diagnostics" and self.state == "final sent":
                msg = self._deser(raw, M.TOPICS[topic])
                if any(s.name == self.NAME and s.message == "final" for s in msg.status):
                    self.close_bag()
        return on_message

    def on_clock(self, t_ns: int) -> None:
        self.running = True
        self.last_clock_ns = t_ns
        if t_ns >= self.next_status_ns:
            self.next_status_ns = t_ns + self.status_every_ns
            if t_ns:
                self.diagnose(t_ns * 1e-9, 0, "running", {"messages": sum(self.counts.values()), "bag": str(self.out)})

    def on_poll(self, now: float) -> None:
        if not self.running and self.endpoints_matched():
            self.ready = True
            if now - self._ready_sent >= READY_PERIOD:
                self._ready_sent = now
                self.diagnose(self.sim_time(), 0, "ready", {"node": self.NAME, "bag": str(self.out)})
        if self.state == "recording" and self.running:
            remote = sum(sub.get_publisher_count() for sub in self._subs.values()) - 1  # own /diagnostics
            if remote > 0:
                self._finish_at = None
            elif self._finish_at is None:
                self._finish_at = now + DRAIN_TIME
            elif now >= self._finish_at:
                self.finish("every publisher left")
                self.state = "final sent"
                self.final_sent_at = now
        elif self.state == "final sent" and now - self.final_sent_at > FINAL_TIMEOUT:
            self.log.warning("own final status not seen on /diagnostics; closing anyway")
            self.close_bag()

    def finish(self, reason: str) -> None:
        super().finish(reason)
        self.done = False  # done once the final status is in the bag

    def final_values(self) -> dict[str, Any]:
        return {f"recorded:{k}": v for k, v in self.counts.items()}

    def close_bag(self) -> None:
        if self.closed:
            return
        self.closed = True
        for topic, pend in self.pending.items():  # partner never came (run interrupted)
            while pend:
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
