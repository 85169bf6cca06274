"""``slip-ukf-replay``: publish a recorded run again, with its timing and a ``/clock``.

    slip-ukf-replay BAG [--rate X | --rate max] [--topics T ...] [--loop]

The recorded CDR bytes are published unchanged (``Publisher.publish(bytes)``), in log-time order
(stable, so messages of one instant keep their recorded order). Before the messages of each
recorded instant t a ``rosgraph_msgs/Clock`` with value t is published on ``/clock`` (the bag's own
``/clock`` is not replayed twice), so nodes with ``use_sim_time`` follow the replay; ``--no-clock``
leaves ``/clock`` out. ``--topics`` selects a subset (``/clock`` alone replays just the clock).

Timing: instant t goes out at wall time ``start + (t − t0) / rate`` (sleep, then a short busy wait
for sub-millisecond accuracy; ``--realtime`` asks for SCHED_FIFO, which keeps it there on a loaded
machine). ``--rate max`` (or 0) publishes as fast as DDS takes the messages: keep-all reliable
publishers, so a reliable keep-all subscriber (every node of the suite) gets every message however
slowly it processes them; ``--ack-every K`` also waits for every subscriber's acknowledgement every
K instants (bounded lag). With Fast DDS the replay's writers send heartbeats every 10 ms (readers
acknowledge on heartbeats; the default period is 3 s), see :func:`fast_heartbeat_profile`.

Start and end: the publishers are created, then the replay waits until every replayed topic has
``--wait-subscribers N`` subscribers (default 1 for ``--rate max``, else 0: just ``--delay``
seconds for discovery), for at most ``--wait-timeout`` s. At the end it waits until reliable
subscribers acknowledged everything, then leaves (a node waiting for ``/clock`` to go away sees
the end). ``--loop`` starts again with the same stamps (as ``ros2 bag play --loop``).

Only the main thread publishes; no executor is spun (DESIGN.md: MultiThreadedExecutor is broken in
this rclpy and nothing here needs callbacks).
"""

from __future__ import annotations

import argparse
import signal
import struct
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from slip_ukf_ros.base.cli import UserError, run_cli
from slip_ukf_ros.wire import msgs

PROG = "slip-ukf-replay"
BUSY_WAIT_S = 0.002  # the last part of every wait is a busy wait on perf_counter
LATCHED = ("/reference_path", *msgs.VIEWER_LATCHED)


@dataclass
class Schedule:
    """What to publish: ``instants`` [(t_ns, clock bytes or None, [(topic, bytes), ...])]."""

    types: dict[str, str]
    instants: list[tuple[int, bytes | None, list[tuple[str, bytes]]]]

    @property
    def messages(self) -> int:
        return sum(len(m) + (c is not None) for _, c, m in self.instants)

    @property
    def topics(self) -> list[str]:
        seen = {t for _, _, m in self.instants for t, _ in m}
        if any(c is not None for _, c, _ in self.instants):
            seen.add("/clock")
        return sorted(seen)


def load_schedule(path: str | Path, topics: list[str] | None = None, clock: bool = True) -> Schedule:
    """Read the bag's selected topics; group them by log time; add the generated clocks."""
    from slip_ukf_ros.analysis.series import locate
    from slip_ukf_ros.bag.mcap_scan import BagError, raw_messages

    bag = locate(path).bag
    types, raw = raw_messages(bag, topics)
    if topics is None:  # /tf & co. (bag/viewer.py): a recorder derives them again from the replayed run;
        # the run protocol of the recorded run (ready / final / recorded) would end live nodes' runs
        skip = {*msgs.VIEWER_TOPICS, msgs.RUN_CONTROL}
        raw = [r for r in raw if r[0] not in skip]
        types = {t: v for t, v in types.items() if t not in skip}
    else:
        missing = [t for t in topics if t not in types]
        if missing:
            raise BagError(f"{bag}: no such topics in the bag: {', '.join(missing)}")
    raw.sort(key=lambda r: r[1])  # stable: one instant keeps the recorded order
    store = msgs.rosbags_resolver().typestore
    clock_type = msgs.TOPICS["/clock"]
    instants: list[tuple[int, bytes | None, list[tuple[str, bytes]]]] = []
    for topic, t_ns, data in raw:
        if not instants or instants[-1][0] != t_ns:
            c = (
                bytes(store.serialize_cdr(msgs.clock(msgs.rosbags_resolver(), t_ns * 1e-9), clock_type))
                if clock
                else None
            )
            instants.append((t_ns, c, []))
        if topic != "/clock" or not clock:  # the generated clock replaces the recorded one
            instants[-1][2].append((topic, data))
    if clock:
        types["/clock"] = clock_type
    return Schedule(types, instants)


def qos_for(topic: str, as_fast_as_possible: bool) -> Any:
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    if topic in LATCHED:
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=1,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.TRANSIENT_LOCAL,
        )
    if as_fast_as_possible:
        return QoSProfile(
            history=HistoryPolicy.KEEP_ALL,
            depth=1000,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.VOLATILE,
    )


class Replayer:
    """One rclpy node with a raw publisher per replayed topic."""

    def __init__(self, schedule: Schedule, rate: float, node_name: str = "replay"):
        import rclpy

        self.rclpy = rclpy
        self.schedule = schedule
        self.rate = rate
        self.node = rclpy.create_node(node_name)
        resolve = msgs.rclpy_resolver()
        self.pubs: dict[str, Any] = {}
        for topic in schedule.topics:
            try:
                cls = resolve(schedule.types[topic])
            except (ImportError, AttributeError) as exc:
                raise UserError(f"{topic}: message type {schedule.types[topic]} not available ({exc})") from None
            self.pubs[topic] = self.node.create_publisher(cls, topic, qos_for(topic, rate <= 0))
        self.published = 0
        self.executor: Any = None
        self.sync_timeout = 5.0
        self.synced_ns = -1  # newest stamp seen on the sync topic
        self.sync_timeouts = 0
        self.blocked = 0  # publishes refused because a keep-all writer's history was full

    def sync_on(self, topic: str, typename: str) -> None:
        """Lock-step with a downstream node: after instant t, wait for a message stamped ≥ t on
        ``topic`` (e.g. the estimator's ``/slip_ukf/slip``)."""
        from rclpy.experimental import EventsExecutor
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy

        def seen(raw: bytes) -> None:
            sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
            self.synced_ns = max(self.synced_ns, sec * 1_000_000_000 + nsec)

        qos = QoSProfile(history=HistoryPolicy.KEEP_ALL, depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.node.create_subscription(msgs.rclpy_resolver()(typename), topic, seen, qos, raw=True)
        self.sync_topic = topic
        self.executor = EventsExecutor()
        self.executor.add_node(self.node)

    def wait_synced(self, t_ns: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while self.synced_ns < t_ns:
            if time.monotonic() > deadline:
                self.sync_timeouts += 1
                return False
            self.executor.spin_once(timeout_sec=0.05)
        return True

    def wait_subscribers(self, n: int, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if all(p.get_subscription_count() >= n for p in self.pubs.values()):
                return True
            time.sleep(0.01)
        return False

    def wait_acked(self, timeout: float = 5.0) -> bool:
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout
        ok = True
        for p in self.pubs.values():
            left = max(0.0, deadline - time.monotonic())
            ok &= bool(p.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))))
        return ok

    def play_once(self, stop: list[int], ack_every: int = 0) -> None:
        pubs = self.pubs
        clock_pub = pubs.get("/clock")
        instants = self.schedule.instants
        if not instants:
            return
        t0 = instants[0][0]
        start = time.perf_counter()
        fast = self.rate <= 0
        for k, (t_ns, clock, batch) in enumerate(instants):
            if stop:
                return
            if not fast:
                target = start + (t_ns - t0) * 1e-9 / self.rate
                left = target - time.perf_counter()
                if left > BUSY_WAIT_S:
                    time.sleep(left - BUSY_WAIT_S)
                while time.perf_counter() < target:
                    pass
            if clock is not None and clock_pub is not None:
                self._publish(clock_pub, clock)
            for topic, data in batch:
                self._publish(pubs[topic], data)
            if fast and ack_every > 0 and (k + 1) % ack_every == 0:
                self.wait_acked(timeout=30.0)
            if self.executor is not None and not self.wait_synced(t_ns, self.sync_timeout):
                if self.sync_timeouts == 1:
                    print(
                        f"{PROG}: warning: nothing stamped {t_ns * 1e-9:.3f} s on {self.sync_topic} within "
                        f"{self.sync_timeout:g} s; going on (every miss counted)",
                        file=sys.stderr,
                    )

    def _publish(self, pub: Any, data: bytes) -> None:
        """Publish; a keep-all writer whose history is full (a subscriber far behind) refuses after
        its blocking time: wait for acknowledgements and try again."""
        deadline = None
        while True:
            try:
                pub.publish(data)
                break
            except Exception:  # rclpy's RCLError (no stable public name across versions)
                now = time.monotonic()
                deadline = deadline or now + 30.0
                if now > deadline:
                    raise
                self.blocked += 1
                time.sleep(0.001)
        self.published += 1

    def close(self) -> None:
        self.node.destroy_node()


def fast_heartbeat_profile(period_s: float = 0.01) -> Path | None:
    """Fast DDS only: make this process's writers send a heartbeat every ``period_s`` (default of
    Fast DDS: 3 s). Reliable readers acknowledge on heartbeats, so this is what bounds how long
    ``wait_for_all_acked`` takes at the end of a replay (3 s per topic otherwise). Nothing is done
    when the user has a profile file of their own or another RMW is selected."""
    import os
    import tempfile

    from slip_ukf_ros.app import processes

    if processes.has_user_profile(os.environ):
        return None
    if "fastrtps" not in os.environ.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp"):
        return None
    fd, name = tempfile.mkstemp(prefix="slip_ukf_replay_", suffix=".xml")
    os.close(fd)
    processes.install_heartbeat_profile(os.environ, Path(name), period_s, "slip_ukf_replay_writer")
    import atexit

    atexit.register(lambda: Path(name).unlink(missing_ok=True))
    return Path(name)


def realtime_priority(priority: int = 10) -> str:
    """Raise this process's scheduling priority before rclpy starts (its DDS threads inherit it):
    SCHED_FIFO if permitted, else nice −10, else nothing (one warning). Returns what was done."""
    import os

    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        return "SCHED_FIFO"
    except (AttributeError, OSError, PermissionError):
        pass
    try:
        os.nice(-10)
        return "nice -10"
    except (AttributeError, OSError, PermissionError):
        print(f"{PROG}: warning: --realtime: not permitted to raise the priority", file=sys.stderr)
        return "none"


def parse_rate(text: str) -> float:
    if text.strip().lower() in ("max", "inf", "fast"):
        return 0.0
    try:
        rate = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'--rate: expected a positive number or "max", got {text!r}') from None
    if not rate >= 0 or rate == float("inf"):
        raise argparse.ArgumentTypeError(f'--rate: expected a positive number or "max", got {text!r}')
    return rate


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description=__doc__.splitlines()[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="\n".join(__doc__.splitlines()[2:]),
    )
    parser.add_argument("bag", help="rosbag2 directory, bare .mcap, or run directory (run.mcap or bag/)")
    parser.add_argument(
        "--rate",
        type=parse_rate,
        default=1.0,
        metavar="X",
        help='time scale (1 = recorded timing); "max" or 0 = as fast as subscribers keep up',
    )
    parser.add_argument("--topics", nargs="+", metavar="T", help="replay only these topics")
    parser.add_argument("--loop", action="store_true", help="start again at the end (until interrupted)")
    parser.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    parser.add_argument(
        "--wait-subscribers",
        type=int,
        default=None,
        metavar="N",
        help="wait until every replayed topic has N subscribers (default: 1 with --rate max, else 0)",
    )
    parser.add_argument("--wait-timeout", type=float, default=10.0, metavar="S", help="at most this long (s)")
    parser.add_argument(
        "--delay",
        type=float,
        default=0.5,
        metavar="S",
        help="seconds for discovery before the first message when not waiting for subscribers",
    )
    parser.add_argument(
        "--ack-every",
        type=int,
        default=0,
        metavar="K",
        help="with --rate max: also wait for acknowledgements every K instants (0: only at the end)",
    )
    parser.add_argument(
        "--sync-topic",
        metavar="T",
        help="lock-step: after each instant t wait for a message stamped t on T (e.g. /slip_ukf/slip)",
    )
    parser.add_argument("--sync-timeout", type=float, default=5.0, metavar="S", help="wait at most S s per instant")
    parser.add_argument(
        "--linger",
        type=float,
        default=0.0,
        metavar="S",
        help="keep the publishers S s after the end (slow subscribers finish processing)",
    )
    parser.add_argument(
        "--realtime",
        action="store_true",
        help="run with SCHED_FIFO priority (or a lower nice value) for tighter timing, if allowed",
    )
    parser.add_argument("--node-name", default="replay", help="name of the replay node")
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    return parser


def main(argv: list[str] | None = None) -> int:
    return run_cli(build_parser(), _main, argv)


def _main(args: argparse.Namespace) -> int:
    from slip_ukf_ros.bag.mcap_scan import BagError

    try:
        schedule = load_schedule(args.bag, args.topics, clock=not args.no_clock)
    except BagError as exc:
        raise UserError(str(exc)) from None
    if not schedule.instants:
        raise UserError(f"{args.bag}: nothing to replay")
    if args.realtime:
        realtime_priority()
    fast_heartbeat_profile()
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(args=["--ros-args"], signal_handler_options=SignalHandlerOptions.NO)
    stop: list[int] = []
    previous = {s: signal.signal(s, lambda signum, _f: stop.append(signum)) for s in (signal.SIGINT, signal.SIGTERM)}
    player = None
    try:
        player = Replayer(schedule, args.rate, args.node_name)
        if args.sync_topic:
            typename = schedule.types.get(args.sync_topic) or msgs.TOPICS.get(args.sync_topic)
            if typename is None:
                raise UserError(f"--sync-topic {args.sync_topic}: unknown message type")
            player.sync_on(args.sync_topic, typename)
            player.sync_timeout = args.sync_timeout
        want = args.wait_subscribers if args.wait_subscribers is not None else (1 if args.rate <= 0 else 0)
        if want > 0:
            if not player.wait_subscribers(want, args.wait_timeout):
                counts = {t: p.get_subscription_count() for t, p in player.pubs.items()}
                print(
                    f"{PROG}: warning: not every topic has {want} subscriber(s) after {args.wait_timeout:g} s "
                    f"({counts}); replaying anyway",
                    file=sys.stderr,
                )
        else:
            time.sleep(max(0.0, args.delay))
        tic = time.perf_counter()
        rounds = 0
        while not stop:
            player.play_once(stop, args.ack_every)
            rounds += 1
            if not args.loop:
                break
        acked = player.wait_acked()
        wall = time.perf_counter() - tic
        if args.linger > 0 and not stop:
            time.sleep(args.linger)
        if not acked:
            print(f"{PROG}: warning: not every subscriber acknowledged every message", file=sys.stderr)
        rate = "max" if args.rate <= 0 else f"{args.rate:g}"
        sync = f", {player.sync_timeouts} sync timeouts" if args.sync_topic else ""
        sync += f", {player.blocked} publishes retried (subscriber behind)" if player.blocked else ""
        print(
            f"{PROG}: {player.published} messages ({len(schedule.topics)} topics, {rounds} round(s)) "
            f"in {wall:.2f} s wall at rate {rate}{sync}" + (" (interrupted)" if stop else ""),
            flush=True,
        )
        return 0
    finally:
        rclpy.try_shutdown()  # first (DESIGN.md: EventsExecutor)
        if player is not None:
            player.close()
        for s, h in previous.items():
            signal.signal(s, h)


if __name__ == "__main__":
    sys.exit(main())
