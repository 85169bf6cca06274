"""What goes on the wire, and its bytes: the one place the package gets messages and CDR from.

- the topic table and conventions (:mod:`.topics`): ``TOPICS``, frames, covariance layout;
- builders (:mod:`.builders`): a resolver first (rosbags or rclpy classes), then numbers in SI
  units: ``odometry(resolve, t, pose3, ...)``, ``joint_state``, ``diagnostics`` ...;
- readers (:mod:`.readers`): messages back to numbers (``odometry_to_arrays``, ``wheel_arrays`` ...);
- a robot's own topics and the base's sensors (:mod:`.robot_msgs`);
- CDR bytes: fixed-layout templates filled with numpy (:class:`Template`, :func:`cdr_layout`), the
  hand writer of DiagnosticArrays (:func:`diagnostic_array_cdr`) and the per-step statuses of a
  whole run (:func:`status_rows`), the nodes' step messages (:class:`Encoder`, :func:`decoder`,
  :func:`cdr_end`, :class:`CdrReader`). Every fast path is checked against rosbags' ``serialize_cdr``.

Import the names from here (``from slip_ukf_ros.wire import TOPICS, Encoder``) or use the two
namespaces ``msgs`` (topics, builders, readers: ``msgs.odometry``) and ``robot_msgs``; the
modules behind them are this package's own (test/test_wire_api.py).
"""

from __future__ import annotations

from slip_ukf_ros.wire import msgs, robot_msgs
from slip_ukf_ros.wire.cdr_template import (
    ENCAPSULATION_BYTES,
    PRIMITIVES,
    STAMP,
    Slot,
    StatusRow,
    Template,
    cdr_layout,
    diagnostic_array_cdr,
    put_string,
    put_u32,
)
from slip_ukf_ros.wire.msgs import *  # noqa: F403 (the names of msgs.__all__, listed below)
from slip_ukf_ros.wire.robot_msgs import (
    APPLIED_TORQUE_TOPIC,
    CMD_VEL_TOPIC,
    COMMAND_TOPICS,
    EFFORT_TOPIC,
    LOAD_TOPIC,
    LOAD_TOPICS,
    MAP_FRAME,
    SENSOR_RATES,
    SENSOR_TOPIC_TYPES,
    SENSOR_TOPICS,
    SENSOR_TYPES,
    TIAGO_ODOM,
    applied_torque,
    effort_commands,
    encoder_odometry,
    imu,
    load_from_wrench,
    load_wrench,
    pose_with_covariance,
    reading_from_message,
    reading_message,
    sensor_topics,
    topic_type,
    twist_stamped,
)
from slip_ukf_ros.wire.status_rows import status_rows
from slip_ukf_ros.wire.step_cdr import CdrReader, Encoder, Shape, cdr_end, decoder

__all__ = [
    "msgs",
    "robot_msgs",
    *msgs.__all__,
    "APPLIED_TORQUE_TOPIC",
    "CMD_VEL_TOPIC",
    "COMMAND_TOPICS",
    "EFFORT_TOPIC",
    "LOAD_TOPIC",
    "LOAD_TOPICS",
    "MAP_FRAME",
    "SENSOR_RATES",
    "SENSOR_TOPIC_TYPES",
    "SENSOR_TOPICS",
    "SENSOR_TYPES",
    "TIAGO_ODOM",
    "applied_torque",
    "effort_commands",
    "encoder_odometry",
    "imu",
    "load_from_wrench",
    "load_wrench",
    "pose_with_covariance",
    "reading_from_message",
    "reading_message",
    "sensor_topics",
    "topic_type",
    "twist_stamped",
    "ENCAPSULATION_BYTES",
    "PRIMITIVES",
    "STAMP",
    "Slot",
    "StatusRow",
    "Template",
    "cdr_layout",
    "diagnostic_array_cdr",
    "put_string",
    "put_u32",
    "status_rows",
    "CdrReader",
    "Encoder",
    "Shape",
    "cdr_end",
    "decoder",
]
