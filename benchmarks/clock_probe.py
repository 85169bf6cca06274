"""A /clock subscriber that records (wall arrival ns, stamp ns) of the first N messages as JSON.

    python benchmarks/clock_probe.py N OUT.json

Used by ``bench_replay.py`` (the inter-arrival figures of ``slip-ukf-replay --realtime``) and by
``test/test_analysis.py`` (which asserts only that every stamp arrived, in order). It asks for
SCHED_FIFO where permitted so that its own wake-ups do not dominate the figures, and prints
``probe up`` once subscribed; it gives up 300 s after that if fewer than N messages came.
"""

from __future__ import annotations

import json
import os
import struct
import sys
import time


def main() -> None:
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
    except (AttributeError, OSError):
        pass
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    n, out = int(sys.argv[1]), sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("clock_probe")
    got: list[tuple[int, bytes]] = []
    qos = QoSProfile(depth=max(1000, n), history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Clock, "/clock", lambda raw: got.append((time.perf_counter_ns(), raw)), qos, raw=True)
    ex = EventsExecutor()
    ex.add_node(node)
    print("probe up", flush=True)
    deadline = time.monotonic() + 300  # a hang guard only
    while len(got) < n and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.1)
    rows = []
    for wall, raw in got:
        sec, nsec = struct.unpack_from("<iI", raw, 4)
        rows.append((wall, sec * 10**9 + nsec))
    with open(out, "w") as fh:
        json.dump(rows, fh)
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
