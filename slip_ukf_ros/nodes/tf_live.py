"""Live ``/tf``, ``/tf_static`` and ``/robot_description`` where ``tf2_msgs`` imports (a ROS 2 install).

The ``ros-jazzy-*`` wheels have no ``tf2_msgs``: there the nodes publish no ``/tf`` and the
recorder derives it from what it received (:func:`slip_ukf_ros.bag.viewer.write_viewer`). With
``tf2_msgs``:

- the estimator calls :func:`attach` once and :meth:`LiveTf.send` after each step: ``/tf`` with
  ``odom`` → ``base_link`` (the estimated pose, as on ``/slip_ukf/odom``) and the wheel links
  turned by φ = ∫ω̂ dt; ``/tf_static`` (the URDF's other joints) and ``/robot_description``
  (the URDF, std_msgs/String) once, transient local, as robot_state_publisher offers them.
  Published counts go into the node's final status like its other topics.
- the recorder calls :func:`record` to record those three topics too; the derived ``/tf`` then
  carries only ``odom`` → ``base_link_true`` (no node publishes the truth as a frame).

Frames and units as in :mod:`slip_ukf_ros.bag.viewer`.
"""

from __future__ import annotations

import importlib.util
import struct
from collections.abc import Callable
from typing import Any

import numpy as np
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from slip_ukf_ros import msgs
from slip_ukf_ros.bag import viewer

TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                    durability=DurabilityPolicy.VOLATILE)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
LIVE_TOPICS = ('/tf', '/tf_static', '/robot_description')


def available() -> bool:
    """True where the tf2_msgs Python package imports (a ROS 2 install)."""
    return importlib.util.find_spec('tf2_msgs') is not None


def _qos(topic: str) -> QoSProfile:
    return LATCHED_QOS if topic in viewer.LATCHED else TF_QOS


class LiveTf:
    """The estimator's live frames (see the module docstring); ``node`` is a SlipNode."""

    def __init__(self, node: Any, urdf: str = '') -> None:
        self.node = node
        self.T = msgs.rclpy_resolver()
        urdf_text = viewer.urdf_text(urdf)
        self.wheels = viewer.wheel_joints(viewer.urdf_joints(urdf_text))
        self.pubs = {t: node.create_publisher(self.T(viewer.VIEWER_TOPICS[t]), t, _qos(t)) for t in LIVE_TOPICS}
        self.angle = np.zeros(2)  # wheel angles φ_L, φ_R, rad
        self.t_last: float | None = None
        stamp = msgs.stamp(self.T, 0.0)
        self._publish('/robot_description', self.T('std_msgs/msg/String')(data=urdf_text))
        self._publish('/tf_static', viewer.static_transforms(
            self.T, stamp, viewer.urdf_joints(urdf_text), msgs.WHEEL_JOINTS))

    def _publish(self, topic: str, msg: Any) -> None:
        self.pubs[topic].publish(msg)
        self.node.published[topic] = self.node.published.get(topic, 0) + 1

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
        self._publish('/tf', self.T(viewer.TF_TYPE)(transforms=transforms))


def attach(node: Any) -> LiveTf | None:
    """The estimator's :class:`LiveTf`, or None where tf2_msgs does not import."""
    return LiveTf(node, node.shared.get('urdf') or '') if available() else None


def tf_stamp_ns(raw: bytes, default: int) -> int:
    """Stamp of a CDR TFMessage's first transform (``default`` for an empty one or a String)."""
    if len(raw) >= 16 and struct.unpack_from('<I' if raw[1] == 1 else '>I', raw, 4)[0] > 0:
        sec, nsec = struct.unpack_from('<iI' if raw[1] == 1 else '>iI', raw, 8)
        return sec * 1_000_000_000 + nsec
    return default


def record(node: Any, write: Callable[[str, bytes], None]) -> bool:
    """Subscribe ``node`` (the recorder) to the live topics, raw; ``write(topic, raw)`` each message.
    False (nothing subscribed) where tf2_msgs does not import."""
    if not available():
        return False
    T = msgs.rclpy_resolver()
    for topic in LIVE_TOPICS:
        node.create_subscription(T(viewer.VIEWER_TOPICS[topic]), topic,
                                 lambda raw, topic=topic: write(topic, raw), _qos(topic), raw=True)
    return True
