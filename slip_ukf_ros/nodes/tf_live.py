"""Live ``/tf``, ``/tf_static`` and ``/robot_description`` where ``tf2_msgs`` imports (a ROS 2 install).

For viewers watching a run live (RViz, Foxglove on a bridge). The estimator calls :func:`attach`
once and :meth:`LiveTf.send` after each step: ``/tf`` with ``odom`` → ``base_link`` (the estimated
pose, as on ``/slip_ukf/odom``) and the wheel links turned by φ = ∫ω̂ dt; ``/tf_static`` (the
URDF's other joints) and ``/robot_description`` (the URDF, std_msgs/String) once, transient local,
as robot_state_publisher offers them. The ``ros-jazzy-*`` wheels have no ``tf2_msgs``: there
:func:`attach` returns None and nothing is published.

These messages are not part of the run's bookkeeping (not in the node's published counts, which
readiness and the recorder's confirmations rely on): the bag's ``/tf`` & co. are always the ones
the recorder derives from what it recorded (:func:`slip_ukf_ros.bag.viewer.write_viewer`), with or
without ROS 2, so a bag does not depend on where it was made and holds each frame once (also the
truth's ``base_link_true``, which no node publishes live). Frames and units as in
:mod:`slip_ukf_ros.bag.viewer`.
"""

from __future__ import annotations

import importlib.util
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from slip_ukf_ros.bag import viewer
from slip_ukf_ros.wire import msgs

TF_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
LIVE_TOPICS = ("/tf", "/tf_static", "/robot_description")


def available() -> bool:
    """True where the tf2_msgs Python package imports (a ROS 2 install)."""
    return importlib.util.find_spec("tf2_msgs") is not None


def _qos(topic: str) -> QoSProfile:
    return LATCHED_QOS if topic in viewer.LATCHED else TF_QOS


class LiveTf:
    """The estimator's live frames (see the module docstring); ``node`` is a SlipNode."""

    def __init__(self, node: Any, urdf: str = "") -> None:
        self.node = node
        self.T = msgs.rclpy_resolver()
        urdf_text = viewer.urdf_text(urdf)
        self.wheels = viewer.wheel_joints(viewer.urdf_joints(urdf_text))
        self.pubs = {t: node.create_publisher(self.T(viewer.VIEWER_TOPICS[t]), t, _qos(t)) for t in LIVE_TOPICS}
        self.sent = dict.fromkeys(LIVE_TOPICS, 0)  # messages published per topic
        self.angle = np.zeros(2)  # wheel angles φ_L, φ_R, rad
        self.t_last: float | None = None
        stamp = msgs.stamp(self.T, 0.0)
        self._publish("/robot_description", self.T("std_msgs/msg/String")(data=urdf_text))
        self._publish(
            "/tf_static", viewer.static_transforms(self.T, stamp, viewer.urdf_joints(urdf_text), msgs.WHEEL_JOINTS)
        )

    def _publish(self, topic: str, msg: Any) -> None:
        self.pubs[topic].publish(msg)
        self.sent[topic] += 1

    def send(self, t: float, x: np.ndarray) -> None:
        """``/tf`` of the estimate ``x`` = (x, y, θ, ω_L, ω_R, ...) at ``t`` s (skipped if not finite)."""
        if self.t_last is not None:
            self.angle += np.nan_to_num(np.asarray(x[3:5], dtype=np.float64)) * (t - self.t_last)
        self.t_last = t
        if not np.all(np.isfinite(x[:3])):
            return
        stamp = msgs.stamp(self.T, t)
        transforms = [viewer.base_transform(self.T, stamp, x[:3])]
        for k, j in enumerate(self.wheels):
            q = viewer.joint_rotation(j, np.array([self.angle[k]]))[0]
            transforms.append(viewer.transform_stamped(self.T, stamp, j.parent, j.child, j.xyz, q))
        self._publish("/tf", self.T(viewer.TF_TYPE)(transforms=transforms))


def attach(node: Any) -> LiveTf | None:
    """The estimator's :class:`LiveTf`, or None where tf2_msgs does not import."""
    return LiveTf(node, node.shared.get("urdf") or "") if available() else None
