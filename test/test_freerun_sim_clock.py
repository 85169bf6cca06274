"""Free-run and lock-step speed: a node's sim time comes from its own ``/clock``
subscription, not from a second one of rclpy's TimeSource (docs/performance.md §6).

Real ``trajectory`` processes over real DDS, fed ``/clock`` by a test peer:
- in the root namespace the node reads ``/clock`` once (its reliable subscription; the
  TimeSource's best-effort one is gone) and its 1 Hz ``/diagnostics`` summaries are still stamped
  in sim time, i.e. the clock the peer published;
- in a namespace (``/r1``: its ``/clock`` is ``/r1/clock``, not the TimeSource's topic) the
  TimeSource's ``/clock`` subscription stays as rclpy makes it.
No wall-clock bound: every wait is a hang guard.
"""

from __future__ import annotations

import faults_peer as fp
from faults_peer import Peer, start_node, stop_node
from rclpy.qos import ReliabilityPolicy

from slip_ukf_ros.nodes.messaging import qos_for
from slip_ukf_ros.wire import msgs

SIM_TIME = ("-p", "use_sim_time:=true")
STEPS = 40  # /clock values 0.1, 0.2, ... 4.0 s


def _clock_subscriptions(peer: Peer, topic: str, node: str, namespace: str) -> list[ReliabilityPolicy]:
    """The reliability of every ``topic`` subscription of ``namespace/node`` the peer sees."""
    return [
        info.qos_profile.reliability
        for info in peer.node.get_subscriptions_info_by_topic(topic)
        if info.node_name == node and info.node_namespace == namespace
    ]


def test_sim_time_follows_the_nodes_own_clock_subscription(tmp_path) -> None:
    domain = fp.domain()
    peer = Peer(domain, "clock_peer")
    root_log, ns_log = tmp_path / "root.log", tmp_path / "ns.log"
    root = start_node("trajectory", domain, root_log, *SIM_TIME)
    ns = start_node("trajectory", domain, ns_log, *SIM_TIME, "-r", "__ns:=/r1")
    try:
        peer.publisher("/clock")
        peer.subscriber("/reference")
        peer.subscriber("/diagnostics")
        ns_clock = peer.node.create_publisher(peer._types(msgs.TOPICS["/clock"]), "/r1/clock", qos_for("/clock"))
        reliable, best_effort = ReliabilityPolicy.RELIABLE, ReliabilityPolicy.BEST_EFFORT
        peer.wait(
            lambda: (
                reliable in _clock_subscriptions(peer, "/clock", "trajectory", "/")
                and reliable in _clock_subscriptions(peer, "/r1/clock", "trajectory", "/r1")
                and best_effort in _clock_subscriptions(peer, "/clock", "trajectory", "/r1")
            ),
            what="both nodes' /clock subscriptions discovered",
        )
        peer.wait(lambda: peer.matched(["/clock"], ["/reference"]), what="peer matched")
        for k in range(1, STEPS + 1):
            stamp = msgs.to_ns(k * 0.1)
            data = bytes(peer.T.typestore.serialize_cdr(msgs.clock(peer.T, k * 0.1), msgs.TOPICS["/clock"]))
            peer.pubs["/clock"][0].publish(data)
            ns_clock.publish(data)
            peer.wait(lambda stamp=stamp: stamp in peer.stamps("/reference"), what=f"/reference at {k * 0.1:.1f} s")
            peer.spin(0.05)  # room for the node's 20 ms poll (its summaries); not a bound

        def summaries() -> list[int]:
            out = []
            for m in peer.got["/diagnostics"]:
                if msgs.diagnostics_to_dict(m).get("slip_ukf/trajectory", {}).get("values", {}).get("period_s"):
                    out.append(msgs.stamp_to_ns(m.header.stamp))
            return out

        peer.wait(lambda: bool(summaries()), what="a 1 Hz summary of the root node")
        # stamped on the peer's clock: one of the values published, past the first whole second
        # (on the wall clock they would be ~1.8e9 s)
        published = {msgs.to_ns(k * 0.1) for k in range(10, STEPS + 1)}
        assert summaries() and set(summaries()) <= published, summaries()
        # the root node reads /clock once: the TimeSource's best-effort subscription is gone
        assert _clock_subscriptions(peer, "/clock", "trajectory", "/") == [reliable]
        # in a namespace the TimeSource keeps its own /clock subscription (and the node its /r1/clock)
        assert _clock_subscriptions(peer, "/clock", "trajectory", "/r1") == [best_effort]
        assert _clock_subscriptions(peer, "/r1/clock", "trajectory", "/r1") == [reliable]
    finally:
        for proc, log in ((root, root_log), (ns, ns_log)):
            stop_node(proc, log)
        peer.close()
