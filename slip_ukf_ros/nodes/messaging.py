"""Raw (CDR) messaging of the nodes: the QoS of the suite's topics and the header stamp of a CDR
message read without decoding it (docs/nodes.md "Messages")."""

from __future__ import annotations

import struct

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from slip_ukf_ros.wire import RUN_CONTROL

#: every step topic: reliable, keep-all (nothing dropped, a slow reader slows the writer instead)
STEP_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
#: /reference_path: latched for late joiners
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LATCHED_TOPICS = ("/reference_path",)
#: the run protocol (ready / final / recorded): reliable, keep-all and transient local, so a reader
#: that matches late (the recorder, under load) still gets every status published before: a bag's
#: recorded count then equals the published one (seen: a 'ready' sent before the recorder matched)
CONTROL_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_ALL,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

_STAMP_LE, _STAMP_BE = struct.Struct("<iI"), struct.Struct(">iI")


def cdr_stamp_ns(raw: bytes) -> int:
    """Header stamp (or Clock value) of a CDR message whose first field is a Time: ns."""
    sec, nsec = (_STAMP_LE if raw[1] == 1 else _STAMP_BE).unpack_from(raw, 4)
    return sec * 1_000_000_000 + nsec


def qos_for(topic: str) -> QoSProfile:
    """The QoS of one of the suite's topics (absolute name)."""
    if topic == RUN_CONTROL:
        return CONTROL_QOS
    return LATCHED_QOS if topic in LATCHED_TOPICS else STEP_QOS
