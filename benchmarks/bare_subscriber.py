"""A bare rclpy node beside the chaos run's nodes (benchmarks/bench_soak.py ``--bare``): the same
traffic, none of our code, so that its RSS tells what rclpy and the DDS implementation grow by
themselves.

It subscribes (raw, the suite's reliable keep-all QoS, rclpy's EventsExecutor as the nodes spin)
to every topic the estimator and the controller read and publish in the chaos run, and echoes
each ``/odom`` and ``/joint_states`` on a topic of its own that it also reads, so it writes as
well as reads. Each callback only counts. Runs until SIGINT or SIGTERM.

    python benchmarks/bare_subscriber.py DOMAIN_ID
"""

from __future__ import annotations

import signal
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: what the estimator and the controller read and publish in the chaos run
TOPICS = (
    "/odom",
    "/joint_states",
    "/reference",
    "/slip_ukf/applied_torque",
    "/slip_ukf/odom",
    "/slip_ukf/joint_states",
    "/slip_ukf/slip",
    "/slip_ukf/covariance",
    "/slip_ukf/nis",
    "/slip_ukf/step_status",
    "/wheel_left/torque",
    "/wheel_right/torque",
    "/diagnostics",
)
ECHO = {"/odom": "/bare/odom", "/joint_states": "/bare/joint_states"}


def main(argv: list[str]) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor

    from slip_ukf_ros.nodes.messaging import STEP_QOS
    from slip_ukf_ros.wire import msgs, robot_msgs

    rclpy.init(domain_id=int(argv[0]))
    node = rclpy.create_node("bare_subscriber")
    types = msgs.rclpy_resolver()
    counts = dict.fromkeys((*TOPICS, *ECHO.values()), 0)
    pubs = {t: node.create_publisher(types(robot_msgs.topic_type(t)), e, STEP_QOS) for t, e in ECHO.items()}

    def counter(topic: str):
        pub = pubs.get(topic)

        def cb(raw: bytes) -> None:
            counts[topic] += 1
            if pub is not None:
                pub.publish(raw)

        return cb

    for topic in TOPICS:
        node.create_subscription(types(robot_msgs.topic_type(topic)), topic, counter(topic), STEP_QOS, raw=True)
    for topic, echo in ECHO.items():
        node.create_subscription(types(robot_msgs.topic_type(topic)), echo, counter(echo), STEP_QOS, raw=True)
    stop: list[int] = []
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda signum, _frame: stop.append(signum))
    executor = EventsExecutor()
    executor.add_node(node)
    print("bare_subscriber: up", flush=True)
    while not stop:
        executor.spin_once(timeout_sec=0.05)
    print(f"bare_subscriber: received {counts}", flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
