"""A robot's own topics, beside the suite's (:data:`slip_ukf_ros.wire.topics.TOPICS`, which the recorder
records): the commands of ``controller.output`` for a robot's controllers, the odometry topic
of a TIAGo (``plant.interface: tiago``), and the base's sensors (:data:`SENSOR_TOPICS`: encoder
odometry, IMU, localization pose; the recorder records those the plant publishes). Builders as in
:mod:`slip_ukf_ros.wire.builders` (resolver first), and the way back from a message to a sensor reading.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from slip_ukf_ros.core.readings import SensorReading
from slip_ukf_ros.wire.builders import Nanoseconds, Resolver, f64, header, joint_state, planar_pose, vector3
from slip_ukf_ros.wire.readers import quaternion_to_yaw, stamp_to_ns
from slip_ukf_ros.wire.topics import BASE_FRAME, ODOM_FRAME, TOPICS, WHEEL_JOINTS

COMMAND_TOPICS: dict[str, str] = {
    "/mobile_base_controller/odom": "nav_msgs/msg/Odometry",  # a TIAGo's odometry (plant.interface: tiago)
    "/effort_controller/commands": "std_msgs/msg/Float64MultiArray",  # ros2_control JointGroupEffortController
    "/cmd_vel": "geometry_msgs/msg/TwistStamped",  # diff_drive_controller (Jazzy: stamped)
}
EFFORT_TOPIC = "/effort_controller/commands"
CMD_VEL_TOPIC = "/cmd_vel"
TIAGO_ODOM = "/mobile_base_controller/odom"
#: the estimator's load estimate (``estimator.model: load`` only): F along the heading (force.x, N)
#: and M about z (torque.z, N·m) in the base frame, stamped with the step's stamp
LOAD_TOPIC = "/slip_ukf/load"
LOAD_TOPICS: dict[str, str] = {LOAD_TOPIC: "geometry_msgs/msg/WrenchStamped"}


def topic_type(topic: str) -> str:
    """The message type of a topic of :data:`~slip_ukf_ros.wire.topics.TOPICS`, :data:`COMMAND_TOPICS` or
    :data:`SENSOR_TOPIC_TYPES` (or :data:`LOAD_TOPIC`)."""
    return TOPICS.get(topic) or COMMAND_TOPICS.get(topic) or LOAD_TOPICS.get(topic) or SENSOR_TOPIC_TYPES[topic]


def load_wrench(T: Resolver, t: float, load: Any, frame: str = BASE_FRAME) -> Any:
    """geometry_msgs/WrenchStamped of a load estimate ``(F, M)``: force.x = F (N, along the
    heading), torque.z = M (N·m, about z), all else 0, in ``frame`` (the base frame)."""
    F, M = (float(v) for v in f64(load, 2))
    return T("geometry_msgs/msg/WrenchStamped")(
        header=header(T, t, frame),
        wrench=T("geometry_msgs/msg/Wrench")(force=vector3(T, x=F), torque=vector3(T, z=M)),
    )


def load_from_wrench(msg: Any) -> np.ndarray:
    """(F in N, M in N·m) of a :func:`load_wrench` message."""
    return np.array([msg.wrench.force.x, msg.wrench.torque.z], dtype=float)


def effort_commands(T: Resolver, tau2: Any) -> Any:
    """std_msgs/Float64MultiArray [left, right] axle torques (N·m), empty layout: the command of
    a ros2_control ``JointGroupEffortController`` whose joints are the (left, right) wheels."""
    layout = T("std_msgs/msg/MultiArrayLayout")(dim=[], data_offset=0)
    return T("std_msgs/msg/Float64MultiArray")(layout=layout, data=f64(tau2, 2))


def twist_stamped(T: Resolver, t: float, v: float, w: float, frame: str = BASE_FRAME) -> Any:
    """geometry_msgs/TwistStamped: linear.x = v (m/s), angular.z = ω (rad/s) in ``frame``."""
    return T("geometry_msgs/msg/TwistStamped")(
        header=header(T, t, frame),
        twist=T("geometry_msgs/msg/Twist")(linear=vector3(T, x=float(v)), angular=vector3(T, z=float(w))),
    )


#: the plant's axle torques actually integrated over [t_k, t_{k+1}], stamped t_k (:func:`applied_torque`)
APPLIED_TORQUE_TOPIC = "/slip_ukf/applied_torque"


def applied_torque(T: Resolver, t: float, tau2: Any, joints: tuple[str, str] = WHEEL_JOINTS) -> Any:
    """sensor_msgs/JointState of the two wheel ``joints``: effort = the axle torques (N·m) the plant
    held over [t, t + dt] (the commanded pair, or the held one on a late step; clamped to the
    plant's effort limit); position and velocity empty. Plotted as ``.effort[0]`` / ``.effort[1]``."""
    return joint_state(T, t, joints, effort=f64(tau2, 2))


# --------------------------------------------------------------------------- the base's sensors

#: each sensor reading kind's topic (plants/sensors.py; docs/sensors.md) per ``plant.interface``:
#: the suite's own names, or a TIAGo's (diff_drive_controller's odometry, the base IMU, AMCL's pose)
SENSOR_TOPICS: dict[str, dict[str, str]] = {
    "suite": {"encoder_odom": "/wheel_odom", "imu": "/imu", "loc_pose": "/localization_pose"},
    "tiago": {"encoder_odom": TIAGO_ODOM, "imu": "/base_imu", "loc_pose": "/amcl_pose"},
}
#: message type of each reading kind on the wire
SENSOR_TYPES: dict[str, str] = {
    "encoder_odom": "nav_msgs/msg/Odometry",
    "imu": "sensor_msgs/msg/Imu",
    "loc_pose": "geometry_msgs/msg/PoseWithCovarianceStamped",
}
#: the rate parameter (``plant.*``, Hz, 0: off) of each reading kind
SENSOR_RATES: dict[str, str] = {
    "encoder_odom": "encoder_odom_rate",
    "imu": "imu_rate",
    "loc_pose": "localization_rate",
}
#: {topic: message type} of every sensor topic
SENSOR_TOPIC_TYPES: dict[str, str] = {
    topic: SENSOR_TYPES[kind] for names in SENSOR_TOPICS.values() for kind, topic in names.items()
}
MAP_FRAME = "map"


def sensor_topics(plant: dict[str, Any]) -> dict[str, str]:
    """{reading kind: topic} of the sensors the ``plant`` section turns on, for its ``interface``."""
    names = SENSOR_TOPICS[plant.get("interface", "suite")]
    return {kind: names[kind] for kind, rate in SENSOR_RATES.items() if plant.get(rate, 0.0) > 0}


def _stamp_t(reading: Any, offset_ns: int) -> Nanoseconds:
    return Nanoseconds(int(reading.stamp_ns) + int(offset_ns))


def _mat(values: Any, n: int) -> np.ndarray:
    return np.ascontiguousarray(values, dtype=np.float64).reshape(n * n)


def encoder_odometry(
    T: Resolver, reading: Any, offset_ns: int = 0, frame: str = ODOM_FRAME, child: str = BASE_FRAME
) -> Any:
    """nav_msgs/Odometry of an ``encoder_odom`` reading as diff_drive_controller publishes it: pose
    (x, y, heading), twist (linear.x, angular.z), the static 6×6 covariances as given."""
    x, y, heading, v, w = (float(u) for u in reading.values)
    return T("nav_msgs/msg/Odometry")(
        header=header(T, _stamp_t(reading, offset_ns), frame),
        child_frame_id=child,
        pose=T("geometry_msgs/msg/PoseWithCovariance")(
            pose=planar_pose(T, (x, y, heading)), covariance=_mat(reading.covariance, 6)
        ),
        twist=T("geometry_msgs/msg/TwistWithCovariance")(
            twist=T("geometry_msgs/msg/Twist")(linear=vector3(T, x=v), angular=vector3(T, z=w)),
            covariance=_mat(reading.extra, 6),
        ),
    )


def imu(T: Resolver, reading: Any, offset_ns: int = 0, frame: str = BASE_FRAME) -> Any:
    """sensor_msgs/Imu of an ``imu`` reading: no orientation (``orientation_covariance[0] = −1``,
    REP-145), angular velocity (rad/s) and linear acceleration (specific force, m/s², gravity
    included) with their 3×3 covariances."""
    gx, gy, gz, ax, ay, az = (float(u) for u in reading.values)
    no_orientation = np.zeros(9)
    no_orientation[0] = -1.0
    return T("sensor_msgs/msg/Imu")(
        header=header(T, _stamp_t(reading, offset_ns), frame),
        orientation=T("geometry_msgs/msg/Quaternion")(x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=no_orientation,
        angular_velocity=vector3(T, gx, gy, gz),
        angular_velocity_covariance=_mat(reading.covariance, 3),
        linear_acceleration=vector3(T, ax, ay, az),
        linear_acceleration_covariance=_mat(reading.extra, 3),
    )


def pose_with_covariance(T: Resolver, reading: Any, offset_ns: int = 0, frame: str = MAP_FRAME) -> Any:
    """geometry_msgs/PoseWithCovarianceStamped of a ``loc_pose`` reading (AMCL's ``amcl_pose``)."""
    return T("geometry_msgs/msg/PoseWithCovarianceStamped")(
        header=header(T, _stamp_t(reading, offset_ns), frame),
        pose=T("geometry_msgs/msg/PoseWithCovariance")(
            pose=planar_pose(T, reading.values), covariance=_mat(reading.covariance, 6)
        ),
    )


def reading_message(T: Resolver, reading: Any, offset_ns: int = 0, frames: dict[str, str] | None = None) -> Any:
    """The message of a sensor reading (``encoder_odom``, ``imu``, ``loc_pose``), stamped
    ``reading.stamp_ns + offset_ns``; ``frames`` may rename ``frame_id`` / ``child_frame_id``
    (the nodes' ``odom_frame_id`` / ``base_frame_id``)."""
    f = frames or {}
    if reading.kind == "encoder_odom":
        return encoder_odometry(T, reading, offset_ns, f.get("frame", ODOM_FRAME), f.get("child", BASE_FRAME))
    if reading.kind == "imu":
        return imu(T, reading, offset_ns, f.get("child", BASE_FRAME))
    if reading.kind == "loc_pose":
        return pose_with_covariance(T, reading, offset_ns)
    raise ValueError(f"no message for sensor reading kind {reading.kind!r}")


def _cov(values: Any, n: int) -> np.ndarray:
    return np.asarray(values, dtype=np.float64).reshape(n, n).copy()


def reading_from_message(kind: str, msg: Any, arrival_ns: int | None = None) -> Any:
    """The :class:`~slip_ukf_ros.core.readings.SensorReading` a message of ``kind`` carries
    (the inverse of :func:`reading_message`; θ from the quaternion); ``arrival_ns``: when it was
    received (default: its stamp)."""
    stamp = stamp_to_ns(msg.header.stamp)
    arrival = stamp if arrival_ns is None else int(arrival_ns)
    if kind == "imu":
        w, a = msg.angular_velocity, msg.linear_acceleration
        values = np.array([w.x, w.y, w.z, a.x, a.y, a.z], dtype=float)
        return SensorReading(
            kind,
            stamp,
            arrival,
            msg.header.frame_id,
            values,
            _cov(msg.angular_velocity_covariance, 3),
            _cov(msg.linear_acceleration_covariance, 3),
        )
    pose = msg.pose.pose
    xyt = [float(pose.position.x), float(pose.position.y), quaternion_to_yaw(pose.orientation)]
    if kind == "loc_pose":
        return SensorReading(kind, stamp, arrival, msg.header.frame_id, np.array(xyt), _cov(msg.pose.covariance, 6))
    if kind == "encoder_odom":
        tw = msg.twist.twist
        values = np.array(xyt + [float(tw.linear.x), float(tw.angular.z)])
        return SensorReading(
            kind,
            stamp,
            arrival,
            msg.header.frame_id,
            values,
            _cov(msg.pose.covariance, 6),
            _cov(msg.twist.covariance, 6),
        )
    raise ValueError(f"no sensor reading kind {kind!r} (encoder_odom, imu, loc_pose)")
