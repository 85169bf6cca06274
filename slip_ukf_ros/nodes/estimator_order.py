"""Stamp-ordered processing of the fused estimator node's queue (nodes/estimator_inputs.py).

Each message of a declared input (and each ``joint_states``) is queued in the step engine when it
arrives; :class:`StampOrder` decides when the engine runs:

- when the executor has nothing more to hand over (the ``spin_once`` after the last message found
  none): everything queued, in stamp order. A plant step's burst (two IMU samples and the held
  ``joint_states``) is then one sorted batch instead of messages that overtake each other;
- while messages keep coming (a backlog after a stall), only up to the *frontier*, the oldest of
  the fast streams' newest stamps (``joint_states``, ``imu0``, ``odom0``), so that the executor's
  rounds (one message per ready topic each) do not let one stream run ahead of the other: every
  message of the slower stream would rewind the filter, and under load that skew grew past the
  history, whose messages were rejected. Past :data:`DRAIN_LIMIT` queued measurements the batch
  runs whole.

``sensor_timeout``'s predictions wait until :meth:`StampOrder.silent`. A step newer than the last
published one is published; a message stamped before it is in the
estimate by rewinding and counted in ``merged_late``, and its update's NIS goes out on
``/slip_ukf/nis`` (with its own, older stamp): every update's NIS is on that topic once (a replayed
step's is not sent again); nothing else is left out.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from typing import Any

from slip_ukf_ros.core.engine import ALL_ROWS
from slip_ukf_ros.core.fusion_loop import UpdateLedger
from slip_ukf_ros.wire import msgs

#: while a backlog drains, at most this many queued measurements wait for the slowest fast stream
DRAIN_LIMIT = 500
#: the streams whose newest stamps bound a draining batch (a pose input is late by design: it rewinds)
FAST_STREAMS = ("joint_states", "imu0", "odom0")
#: polls in a row without a message before ``sensor_timeout`` may call the inputs quiet
IDLE_POLLS = 3


class StampOrder:
    """When the estimator node's engine runs (see the module docstring)."""

    def __init__(self, node: Any) -> None:
        self.node = node
        self.waiting = False  # measurements queued and not yet stepped
        self.arrived = 0  # messages handed over since the last poll
        self.idle_polls = 0  # polls in a row that followed no message
        self.newest: dict[str, int] = {}  # fast stream → newest stamp queued, ns
        self.received: Counter[str] = Counter()  # stream → messages queued
        self.ledger = UpdateLedger(keep_ns=2 * node.engine.history_ns)  # the updates whose NIS went out

    def queued(self, stream: str, stamp_ns: int) -> None:
        """One message of ``stream`` (``joint_states`` or an input's name) is in the engine's queue."""
        self.waiting = True
        self.arrived += 1
        self.received[stream] += 1
        if stream in FAST_STREAMS:
            self.newest[stream] = max(stamp_ns, self.newest.get(stream, stamp_ns))

    def silent(self) -> bool:
        """Whether the inputs may have gone quiet (``sensor_timeout``'s predictions): nothing queued
        and :data:`IDLE_POLLS` polls in a row with no message. A process the machine did not run
        for a while wakes up to other callbacks (its 1 Hz timer) before the messages that wait:
        predicting then would step the filter past them, and each would rewind it."""
        return not self.waiting and self.idle_polls >= IDLE_POLLS

    def spin_timeout(self, default: float) -> float:
        """0 while measurements wait (the next ``spin_once`` only asks whether more are ready)."""
        return 0.0 if self.waiting else default

    def poll(self) -> None:
        """After each ``spin_once``: run the engine as the module docstring says."""
        busy, self.arrived = self.arrived > 0, 0
        self.idle_polls = 0 if busy else self.idle_polls + 1
        if not self.waiting or self.node.finishing:
            return
        pending = sum(len(group) for group in self.node.engine.pending.values())
        if busy and pending < DRAIN_LIMIT:
            if self.newest:  # (strictly before: another stream's message may share that stamp)
                self.run(min(self.newest.values()) - 1)
            return
        self.run(None)

    def run(self, until_ns: int | None) -> None:
        """Step the engine through its queue (up to ``until_ns``; None: all) and publish."""
        node = self.node
        for result in node.engine.process(until_ns=until_ns):
            if node.last_ns is None or result.stamp_ns > node.last_ns:
                node.count["partial_updates"] += 0 < len(result.rows) < len(ALL_ROWS)
                node.publish_step(result, time.perf_counter(), node.repairs)
                self.ledger.new(result)
                continue
            new = self.ledger.new(result)  # a late reading's update (older than the newest step)
            node.count["merged_late"] += len(new)  # in the estimate by rewinding
            counted = [(n, m) for n, m in new if math.isfinite(n)]
            if counted:  # its NIS too, out of stamp order
                node.send(
                    "/slip_ukf/nis",
                    node.wire.nis(
                        msgs.Nanoseconds(result.stamp_ns), sum(n for n, _ in counted), sum(m for _, m in counted), False
                    ),
                )
        self.waiting = bool(node.engine.pending)

    def figures(self) -> dict[str, int]:
        """Messages queued per stream (``joint_states_received``, ``imu0_received``, ...) and those
        still waiting to be stepped (``queued``)."""
        out = {f"{k}_received": v for k, v in sorted(self.received.items())}
        out["queued"] = sum(len(group) for group in self.node.engine.pending.values())
        return out
