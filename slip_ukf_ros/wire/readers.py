"""Readers: from a message (rosbags, rclpy, or decoded from a bag) back to numbers, by attribute
access only (conventions: :mod:`slip_ukf_ros.wire.topics`)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from slip_ukf_ros.core.angles import yaw_of
from slip_ukf_ros.wire.topics import POSE_COV_INDEX, WHEEL_JOINTS


def quaternion_to_yaw(q: Any) -> float:
    """Yaw (rad, in (-π, π]) of a geometry_msgs/Quaternion (:func:`yaw_of`)."""
    return yaw_of(float(q.x), float(q.y), float(q.z), float(q.w))


def stamp_to_ns(st: Any) -> int:
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def stamp_to_sec(st: Any) -> float:
    return int(st.sec) + int(st.nanosec) * 1e-9


def odometry_to_arrays(msg: Any) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(t, pose3 (x, y, θ), twist2 (v, ω), pose_cov3x3) of a nav_msgs/Odometry."""
    p = msg.pose.pose
    pose3 = np.array([p.position.x, p.position.y, quaternion_to_yaw(p.orientation)])
    tw = msg.twist.twist
    twist2 = np.array([tw.linear.x, tw.angular.z], dtype=np.float64)
    cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
    return stamp_to_sec(msg.header.stamp), pose3, twist2, cov[np.ix_(POSE_COV_INDEX, POSE_COV_INDEX)]


def joint_state_to_dict(msg: Any) -> dict[str, tuple[float, float, float]]:
    """{name: (position, velocity, effort)}; a field left empty reads as NaN."""
    names = list(msg.name)
    out = {}
    cols = []
    for field in (msg.position, msg.velocity, msg.effort):
        a = np.asarray(field, dtype=np.float64)
        cols.append(a if a.size == len(names) else np.full(len(names), np.nan))
    for k, n in enumerate(names):
        out[n] = (float(cols[0][k]), float(cols[1][k]), float(cols[2][k]))
    return out


def wheel_arrays(msg: Any, field: str, joints: Sequence[str] = WHEEL_JOINTS) -> np.ndarray:
    """(2,) values of ``field`` ('position'|'velocity'|'effort') for the two wheel joints
    (``joints``: left, right names), NaN where a wheel is not listed or the field is empty."""
    d = joint_state_to_dict(msg)
    k = ("position", "velocity", "effort").index(field)
    return np.array([d[n][k] if n in d else np.nan for n in joints])


def wrench_axle_torque(msg: Any) -> float:
    return float(msg.wrench.torque.y)


def covariance_from_array(msg: Any) -> np.ndarray:
    """(n, m) matrix of a Float64MultiArray written by :func:`covariance_array`."""
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    if len(dims) != 2:
        raise ValueError(f"expected a 2-D layout, got {len(dims)} dims")
    n, m = int(dims[0].size), int(dims[1].size)
    off = int(msg.layout.data_offset)
    return data[off : off + n * m].reshape(n, m).copy()


def path_to_array(msg: Any) -> np.ndarray:
    """(N, 3) array of (x, y, θ) of a nav_msgs/Path."""
    return np.array(
        [[p.pose.position.x, p.pose.position.y, quaternion_to_yaw(p.pose.orientation)] for p in msg.poses],
        dtype=np.float64,
    ).reshape(-1, 3)


def diagnostics_to_dict(msg: Any) -> dict[str, dict[str, Any]]:
    """{status name: {'level': int, 'message': str, 'hardware_id': str, 'values': {k: str}}}."""
    out = {}
    for s in msg.status:
        lvl = s.level
        lvl = lvl[0] if isinstance(lvl, (bytes, bytearray)) else int(lvl)
        out[s.name] = {
            "level": lvl,
            "message": s.message,
            "hardware_id": s.hardware_id,
            "values": {kv.key: kv.value for kv in s.values},
        }
    return out
