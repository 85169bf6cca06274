"""Input checks shared by the estimator and the controller: what a robot that runs for days meets.

Each rejected message is counted under its cause (:data:`CAUSES`), never taken in:

- ``rejected_quaternion``: an orientation whose norm is not 1 within ``quaternion_tolerance``
  (|‖q‖ − 1| above it, e.g. (0, 0, 0, 0) or a quaternion scaled ×10). Within the tolerance the
  quaternion is normalised before its yaw is read (left as it is when ‖q‖² is 1 within 1e-9, so a
  unit quaternion's yaw is bit for bit that of :func:`~slip_ukf_ros.core.angles.yaw_of`);
- ``rejected_duplicate_joint``: a JointState naming a joint twice (which value is meant?);
- ``rejected_length``: a JointState whose non-empty ``position``, ``velocity`` or ``effort``
  array is not as long as ``name`` (an empty array is allowed: the field is not given);
- ``rejected_conflicting_publisher``: a message of a topic that has a second writer (two drivers
  on ``/odom``, each with its own stamps): the two streams cannot be told apart, so none is
  fused until one of them leaves the graph; the writers are named in the WARN status, said as
  soon as the second one is seen;
- ``rejected_future_stamp``, ``rejected_past_stamp``, ``rejected_zero_stamp``: stamps off the
  stream's time by more than ``time_jump_threshold`` (:class:`TimeGuard`); ``time_jumps``
  counts the jumps followed (the filter or controller re-anchored on the new time).

A cause is *sustained* once it rejected :data:`SUSTAINED_COUNT` messages among the last
:data:`SUSTAINED_WINDOW` input messages: the node then says so in a WARN status (message
``rejecting input: <cause> on <topic>``) and a log line at once, again at most once a wall second
while it lasts, and its 1 Hz summary is WARN for that second. A single bad message is counted
only. Time jumps are ERROR statuses (message ``time jump: ...``) from the first message.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from slip_ukf_ros.core.angles import yaw_of

CAUSES = (
    "rejected_quaternion",
    "rejected_duplicate_joint",
    "rejected_length",
    "rejected_conflicting_publisher",
    "rejected_future_stamp",
    "rejected_past_stamp",
    "rejected_zero_stamp",
)
SUSTAINED_COUNT = 5  # rejections of one cause ...
SUSTAINED_WINDOW = 100  # ... among this many input messages: sustained (WARN)
REPEAT_S = 1.0  # wall s between two WARN statuses of a cause that goes on
GRAPH_PERIOD_S = 0.05  # wall s between two looks at a topic's publishers
NAMES_WAIT = 20  # conflicting messages the WARN may wait for the graph to name a new writer


def yaw_checked(q: Any, tolerance: float) -> float | None:
    """Yaw (rad, in (−π, π]) of the geometry_msgs/Quaternion ``q`` normalised, or None when its
    norm is not 1 within ``tolerance`` (or not finite)."""
    x, y, z, w = float(q.x), float(q.y), float(q.z), float(q.w)
    n2 = x * x + y * y + z * z + w * w
    if not math.isfinite(n2):
        return None
    if abs(n2 - 1.0) <= 1e-9:
        return yaw_of(x, y, z, w)
    n = math.sqrt(n2)
    if abs(n - 1.0) > tolerance:
        return None
    return yaw_of(x / n, y / n, z / n, w / n)


def joint_state_problem(msg: Any) -> str | None:
    """The cause a sensor_msgs/JointState is rejected for (:data:`CAUSES`), None if it is sound."""
    names = list(msg.name)
    if len(set(names)) != len(names):
        return "rejected_duplicate_joint"
    if any(len(a) not in (0, len(names)) for a in (msg.position, msg.velocity, msg.effort)):
        return "rejected_length"
    return None


@dataclass
class _Candidate:
    """Stamps (ns) off the stream's time that agree among themselves: maybe a new time base."""

    first: int
    newest: int


class TimeGuard:
    """Where a message stamp stands against the stream's time (all ns).

    The stream's time is the newest accepted stamp; "now" is ``/clock`` where the node has one,
    else that stamp plus the wall time since it came. A stamp more than ``threshold`` ahead of now
    (and of the newest stamp) is *future*, one more than ``max(threshold, history)`` behind the
    newest stamp is *past*, a zero stamp once the stream is past 0 is *zero*: all are rejected.
    Without /clock, ``floor`` (the other inputs' now, :class:`TimeGuards`) is a time too: a stamp
    ahead of this stream but not of it, or behind this stream but not behind it, is on the
    node's time and taken.
    Such stamps that agree among themselves (each within ``threshold`` of the newest of them) and
    span ``confirm`` of their own time, with no stamp on the old time accepted in between, are the
    clock that jumped: the guard re-anchors on it (:meth:`check` returns ``"jump"``) and the node
    starts again from there. A single outlier never spans anything; zero stamps never advance:
    neither is ever followed.
    """

    def __init__(self, threshold_ns: int, confirm_ns: int, history_ns: int = 0) -> None:
        self.threshold = int(threshold_ns)
        self.back = max(int(threshold_ns), int(history_ns))
        self.confirm = int(confirm_ns)
        self.reset()

    def reset(self) -> None:
        self.newest: int | None = None
        self.wall = 0.0
        self.candidate: _Candidate | None = None
        self.jump_ns = 0  # the last jump followed: its first stamp minus the newest on the old time
        self.fresh = False  # the last stamp checked started a new candidate
        self.pre: int | None = None  # the newest stamp before another topic's jump moved this one

    def now(self) -> int | None:
        """The stream's time without /clock: the newest stamp plus the wall time since (ns)."""
        return None if self.newest is None else self.newest + int((time.monotonic() - self.wall) * 1e9)

    def offset(self, stamp: int, clock_ns: int | None, floor: int | None = None) -> int:
        """ns ``stamp`` is ahead of the stream's now (> 0) or behind its newest stamp (< 0); 0 inside.
        ``floor``: the time of the node's other inputs (a stamp is ahead of none of them)."""
        if self.newest is None:
            return 0
        now = clock_ns if clock_ns is not None else self.now()
        ahead = stamp - max(now, self.newest, self.newest if floor is None else floor)
        if ahead > self.threshold:
            return ahead
        behind = stamp - self.newest
        return behind if behind < -self.back and (floor is None or stamp < floor - self.back) else 0

    def check(self, stamp: int, clock_ns: int | None = None, floor: int | None = None) -> str:
        """``"ok"`` (accepted), ``"future"``, ``"past"``, ``"zero"`` (rejected), ``"jump"``
        (accepted: the first stamp of the new time, ``jump_ns`` from the old) or ``"rejoin"``
        (accepted: this stream was moved by another topic's jump, but its stamps go on from where
        they were: its clock did not jump, it lagged; it takes its own time back, no jump)."""
        if stamp == 0 and self.newest:  # a driver that does not stamp: never a time
            self.fresh = False
            return "zero"
        off = self.offset(stamp, clock_ns, floor)
        if off == 0:
            if self.newest is not None and stamp < self.newest - self.back:
                self.newest = None  # behind this stream's newest, on the other inputs' time: taken as it is
            self.accept(stamp)
            self.pre = None
            return "ok"
        c = self.candidate
        self.fresh = c is None or not c.newest - self.threshold <= stamp <= c.newest + self.threshold
        if self.fresh:
            c = self.candidate = _Candidate(stamp, stamp)
        else:
            c.newest = max(c.newest, stamp)
        if c.newest - c.first >= self.confirm:
            assert self.newest is not None
            rejoin = self.pre is not None and abs(c.first - self.pre) <= self.back
            self.jump_ns = c.first - self.newest
            self.newest, self.pre = None, None
            self.accept(stamp)
            return "rejoin" if rejoin else "jump"
        return "future" if off > 0 else "past"

    def follow(self, old_ns: int, jump_ns: int) -> None:
        """Another topic followed a jump of ``jump_ns`` from its newest stamp ``old_ns``: move this
        stream's time by as much if it was on the old time (nearer ``old_ns`` than the new one),
        remembering where it was (:meth:`check`'s ``"rejoin"``); leave it if it is on the new time."""
        if self.newest is None or abs(self.newest - old_ns) >= abs(self.newest - (old_ns + jump_ns)):
            return
        self.pre = self.newest
        self.newest = max(0, self.newest + jump_ns)
        self.candidate = None

    def accept(self, stamp: int) -> None:
        self.newest = stamp if self.newest is None else max(self.newest, stamp)
        self.wall = time.monotonic()
        self.candidate = None


class TimeGuards:
    """One :class:`TimeGuard` per input topic: a topic that lags behind another (a stalled
    estimator's backlog, a sensor at a lower rate) is no time jump. A jump followed on one topic
    moves the others' time by as much, so that the other drivers' stamps on the new clock are
    taken at once (an NTP step is one jump, not one per topic). Only streams still on the old time
    are moved; one moved whose own stamps then go on from where they were (it lagged: a backlog on
    the old clock) takes its own time back without a jump, so two streams a jump apart never
    throw each other back and forth."""

    def __init__(
        self, threshold_ns: int, confirm_ns: int, history_ns: int = 0, wall: Callable[[], float] = time.monotonic
    ) -> None:
        self.threshold, self.confirm, self.history = int(threshold_ns), int(confirm_ns), int(history_ns)
        self.guards: dict[str, TimeGuard] = {}
        self.jump_ns = 0
        self.fresh = False
        self.wall = wall  # s, monotonic
        self._clock: tuple[int, float] | None = None  # the last /clock value passed in, and the wall time it came

    def clock_now(self, clock_ns: int | None) -> int | None:
        """/clock's time (ns) now: ``clock_ns`` plus the wall time since that value first came. The
        executor does not order callbacks across topics: after a stall, a backlog of other inputs
        may be taken before the newest /clock is, and their stamps are then ahead of the /clock
        known, by at most the wall time of the stall. Without /clock: None."""
        if clock_ns is None:
            return None
        now = self.wall()
        if self._clock is None or self._clock[0] != clock_ns:
            self._clock = (clock_ns, now)
            return clock_ns
        return clock_ns + int((now - self._clock[1]) * 1e9)

    def guard(self, topic: str) -> TimeGuard:
        g = self.guards.get(topic)
        if g is None:
            g = self.guards[topic] = TimeGuard(self.threshold, self.confirm, self.history)
        return g

    def check(self, topic: str, stamp: int, clock_ns: int | None = None) -> str:
        """:meth:`TimeGuard.check` on ``topic``'s guard; without /clock a stamp is ahead only of
        the newest time of every input (a stream that paused, say while a second writer was
        rejected, comes back on the others' time: no jump)."""
        g = self.guard(topic)
        old = g.newest
        clock_ns = self.clock_now(clock_ns)
        floor = (
            None
            if clock_ns is not None
            else max((t for t in (o.now() for o in self.guards.values() if o is not g) if t is not None), default=None)
        )
        kind = g.check(stamp, clock_ns, floor)
        self.fresh = g.fresh
        if kind == "jump":
            self.jump_ns = g.jump_ns
            assert old is not None
            for other in self.guards.values():
                if other is not g:
                    other.follow(old, g.jump_ns)
        return kind

    def newest(self, topic: str) -> int | None:
        return self.guard(topic).newest

    def future_offset(self, stamp: int, clock_ns: int | None) -> int:
        """ns ``stamp`` is ahead of every input's time (> 0 only beyond the threshold)."""
        clock_ns = self.clock_now(clock_ns)
        offsets = [g.offset(stamp, clock_ns) for g in self.guards.values() if g.newest is not None]
        return min(offsets) if offsets and min(offsets) > 0 else 0

    def future(self, topic: str, stamp: int, clock_ns: int | None) -> int:
        """:meth:`future_offset` of a stamp of ``topic`` (a torque: only a stamp far ahead is
        refused), ``topic``'s own newest stamp one of the times; on time (0) the stamp is that
        topic's newest. The executor takes a backlog a topic at a time: after a stall, the whole
        backlog of one topic (one event of hundreds of messages) may be taken while /clock's own
        backlog, one stale value after the other, still waits, and the other inputs' times are
        then seconds behind; the topic's own stamps, a step apart, are its time."""
        ahead = self.future_offset(stamp, clock_ns)
        if ahead == 0:
            self.guard(topic).accept(stamp)
        return ahead

    def reset(self) -> None:
        self.guards.clear()
        self._clock = None


class PublisherWatch:
    """Whether a topic has more than one writer: its messages cannot be told apart (rclpy's
    EventsExecutor gives no message info, so no writer id or sequence number), so while a second
    writer is matched every message of the topic is rejected rather than two streams fused. The
    graph is asked at most every :data:`GRAPH_PERIOD_S` wall seconds per topic."""

    def __init__(self, count: Callable[[str], int]) -> None:
        self.count = count  # topic → matched publishers
        self._asked: dict[str, tuple[float, int]] = {}  # topic → (wall time, publishers then)

    def writers(self, topic: str) -> int:
        now = time.monotonic()
        asked = self._asked.get(topic)
        if asked is None or now - asked[0] >= GRAPH_PERIOD_S:
            asked = self._asked[topic] = (now, self.count(topic))
        return asked[1]

    def accept(self, topic: str) -> bool:
        return self.writers(topic) <= 1

    def reset(self) -> None:
        self._asked.clear()


class Rejections:
    """Counters per cause, and the WARN status of a cause that is sustained.

    ``report(level, message, values)`` publishes a status (the node's ``diagnose`` with its
    time); ``log(text)`` and ``error(text)`` write the WARN and ERROR log lines;
    ``publishers(topic)`` names a topic's writers."""

    def __init__(
        self,
        report: Callable[[int, str, dict[str, Any]], None],
        log: Callable[[str], None],
        publishers: Callable[[str], str],
        error: Callable[[str], None] | None = None,
    ) -> None:
        self.count = dict.fromkeys((*CAUSES, "time_jumps"), 0)
        self.report, self.log, self.publishers = report, log, publishers
        self.error = error or log
        self.seen = 0  # input messages seen
        self._recent: dict[str, deque[int]] = {}
        self._said: dict[str, float] = {}  # cause → wall time of its last WARN
        self._period: set[str] = set()  # causes sustained since the last summary

    def message(self) -> None:
        """One input message came (counted before it is checked)."""
        self.seen += 1

    def reject(self, cause: str, topic: str, at_once: bool = False) -> None:
        """One message of ``topic`` rejected for ``cause``: counted; WARN if sustained (or ``at_once``)."""
        self.count[cause] += 1
        recent = self._recent.setdefault(cause, deque(maxlen=SUSTAINED_COUNT))
        recent.append(self.seen)
        if not at_once and (len(recent) < SUSTAINED_COUNT or self.seen - recent[0] >= SUSTAINED_WINDOW):
            return
        self._period.add(cause)
        now = time.monotonic()
        if now - self._said.get(cause, -math.inf) < REPEAT_S:
            return
        who = f" ({self.publishers(topic)})" if cause == "rejected_conflicting_publisher" else ""
        if "_UNKNOWN_" in who and self.count[cause] < NAMES_WAIT:
            return  # the writer's endpoint is known before its node's name: said once it is named
        self._said[cause] = now
        text = f"rejecting input: {cause} on {topic}{who}"
        self.log(f"{text}: {self.count[cause]} so far")
        self.report(1, text, {"cause": cause, "topic": topic, cause: self.count[cause]})

    def jump(self, kind: str, offset_ns: int, topic: str, followed: bool) -> None:
        """A time jump: the first stamp off the stream (``followed`` False, rejected) or the jump
        followed; ERROR status and log line either way, once per candidate or jump."""
        sign = "ahead of" if offset_ns > 0 else "behind"
        if followed:
            self.count["time_jumps"] += 1
            text = (
                f"time jump: clock jumped {'forward' if offset_ns > 0 else 'back'} by "
                f"{abs(offset_ns) * 1e-9:.3f} s on {topic}: re-anchored"
            )
        else:
            text = f"time jump: {kind} stamp {abs(offset_ns) * 1e-9:.3f} s {sign} the stream on {topic}: rejected"
        self.error(text)
        self.report(2, text, {"offset_s": offset_ns * 1e-9, "topic": topic, "time_jumps": self.count["time_jumps"]})

    def period(self) -> list[str]:
        """Causes sustained since the last call (for the 1 Hz summary)."""
        out, self._period = sorted(self._period), set()
        return out

    @property
    def rejected(self) -> int:
        return sum(self.count[c] for c in CAUSES)


def publisher_names(node: Any, topic: str) -> str:
    """``N publishers: /ns/node, ...`` of ``topic`` (resolved in the node's namespace)."""
    try:
        infos = node.get_publishers_info_by_topic(node.resolve_topic_name(topic.lstrip("/")))
    except Exception:  # noqa: BLE001 - the graph is not available (shutting down)
        return "publishers unknown"
    names = sorted({f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos})
    return f"{len(infos)} publishers: {', '.join(names)}"


class InputChecks:
    """The checks of one node's inputs, counted and reported (see the module docstring).

    ``node`` is a :class:`~slip_ukf_ros.nodes.common.SlipNode` (its ``diagnose``, ``log`` and
    ``sim_time``); ``section`` its parameters (``time_jump_threshold``, ``time_jump_confirm``,
    ``quaternion_tolerance``); ``history_ns`` how far back late input is still used."""

    def __init__(self, node: Any, section: dict[str, Any], history_ns: int = 0) -> None:
        self.tolerance = float(section["quaternion_tolerance"])
        self.time = TimeGuards(
            int(round(section["time_jump_threshold"] * 1e9)), int(round(section["time_jump_confirm"] * 1e9)), history_ns
        )
        self.writers = PublisherWatch(lambda topic: node._subs[topic].get_publisher_count())
        self.rejections = Rejections(
            lambda level, text, values: node.diagnose(node.sim_time(), level, text, values),
            node.log.warning,
            lambda topic: publisher_names(node, topic),
            node.log.error,
        )
        self.count = self.rejections.count
        self.admitted = True  # the last stamp checked was on the stream's time (or started a new one)

    def writer(self, topic: str) -> bool:
        """Whether a message of ``topic`` may be taken: the topic has one writer."""
        self.rejections.message()
        if self.writers.accept(topic):
            return True
        self.rejections.reject("rejected_conflicting_publisher", topic, at_once=True)
        return False

    def stamp(self, topic: str, stamp: int, clock_ns: int | None = None) -> str:
        """``"ok"``, ``"jump"`` (the first stamp of a new time: the caller starts again) or
        ``"rejected"`` (counted; a time jump's first stamp is an ERROR status)."""
        kind = self.time.check(topic, stamp, clock_ns)
        self.admitted = kind in ("ok", "jump", "rejoin")
        if kind == "rejoin":
            self.rejections.log(
                f"{topic}: its stamps go on from before the other inputs' time jump: it lagged, its own time taken back"
            )
            return "ok"
        if kind == "ok":
            return kind
        if kind == "jump":
            self.rejections.jump(kind, self.time.jump_ns, topic, followed=True)
            return kind
        if self.time.fresh:
            newest = self.time.newest(topic)
            newest = stamp if newest is None else newest
            self.rejections.jump(kind, stamp - newest, topic, followed=False)
        self.rejections.reject(f"rejected_{kind}_stamp", topic)
        return "rejected"

    def future(self, topic: str, stamp: int, clock_ns: int | None = None) -> bool:
        """A stamp far ahead of the stream (a torque echoing an outlier): True, counted, not kept."""
        if self.time.future(topic, stamp, clock_ns) > 0:
            self.rejections.reject("rejected_future_stamp", topic)
            return True
        return False

    def orientation(self, topic: str, q: Any) -> float | None:
        """The yaw of ``q`` normalised; None (counted) when its norm is not about 1; NaN for a
        non-finite quaternion (left to the caller's non-finite check, not counted here)."""
        if not all(math.isfinite(float(v)) for v in (q.x, q.y, q.z, q.w)):
            return math.nan
        yaw = yaw_checked(q, self.tolerance)
        if yaw is None:
            self.rejections.reject("rejected_quaternion", topic)
        return yaw

    def yaw(self, topic: str, q: Any) -> float:
        """:meth:`orientation` with NaN for a rejected quaternion too."""
        yaw = self.orientation(topic, q)
        return math.nan if yaw is None else yaw

    def joint_state(self, topic: str, msg: Any) -> bool:
        """Whether a JointState is sound (a duplicate name or an array of the wrong length is counted)."""
        cause = joint_state_problem(msg)
        if cause is not None:
            self.rejections.reject(cause, topic)
        return cause is None

    def reset(self) -> None:
        """Forget the stream's time and writers (``~/reset``, a /clock that went back)."""
        self.time.reset()
        self.writers.reset()

    def figures(self) -> dict[str, int]:
        return dict(self.count)

    def summary(self) -> tuple[int, str] | None:
        """WARN naming the causes sustained since the last summary, None if there were none."""
        causes = self.rejections.period()
        return (1, f"rejecting input: {', '.join(causes)}") if causes else None
