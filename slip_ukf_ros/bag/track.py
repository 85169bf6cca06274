"""The time series a viewer's messages are made of (:class:`Track`), from a run's log or from
the CDR bytes a recorder receives (:class:`TrackBuilder`, without deserialising them).

Units SI, angles in radians, poses in ``odom``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from slip_ukf_ros.wire import CdrReader


@dataclass
class Track:
    """What the viewer messages are made of, one row per step k (N rows).

    ``t_ns`` (N,) int stamps, ns (integer, so that a run's log and its recording give the same
    wheel angles); ``pose`` (N, 7) estimated position (x, y, z) and orientation quaternion
    (qx, qy, qz, qw) in ``odom``, as ``/slip_ukf/odom`` carries it; ``wheel_speed`` (N, 2)
    estimated ω̂_L, ω̂_R, rad/s; ``pose_true`` (N, 7) or None; ``slip`` / ``slip_var`` (N, 2)
    slip estimates and their variances, or None. NaN marks a value missing at a step.
    """

    t_ns: np.ndarray
    pose: np.ndarray
    wheel_speed: np.ndarray
    pose_true: np.ndarray | None = None
    slip: np.ndarray | None = None
    slip_var: np.ndarray | None = None


def planar_pose7(pose3: np.ndarray) -> np.ndarray:
    """(N, 7) position and quaternion of planar poses (x, y, θ), as :func:`msgs.odometry` puts them."""
    from slip_ukf_ros.core.angles import yaw_to_quaternion

    pose3 = np.asarray(pose3, dtype=np.float64).reshape(-1, 3)
    q = np.array([yaw_to_quaternion(float(th)) for th in pose3[:, 2]]).reshape(-1, 4)
    return np.concatenate([pose3[:, :2], np.zeros((len(pose3), 1)), q], axis=1)


# --------------------------------------------------------------------------- from recorded CDR


def odometry_pose(raw: bytes | memoryview) -> tuple[int, tuple[float, ...]]:
    """(stamp ns, (x, y, z, qx, qy, qz, qw)) of a little-endian CDR nav_msgs/Odometry's pose,
    without deserialising it."""
    c = CdrReader(raw)
    c.skip(2)  # header.frame_id, child_frame_id
    return c.stamp_ns(), c.f64s(7)


def joint_state_arrays(raw: bytes | memoryview) -> tuple[int, tuple[float, ...], tuple[float, ...]]:
    """(stamp ns, position, velocity) of a little-endian CDR sensor_msgs/JointState."""
    c = CdrReader(raw)
    c.skip(1)  # header.frame_id
    c.skip(c.u32())  # the names
    position = c.f64s(c.u32())
    velocity = c.f64s(c.u32())
    return c.stamp_ns(), position, velocity


class TrackBuilder:
    """Collects a :class:`Track` from the recorded CDR messages of a node-suite run.

    :meth:`add` takes the raw bytes of :data:`SOURCES` (others are ignored); rows are the stamps
    of ``/slip_ukf/odom``, the other topics matched by stamp (NaN where one is missing).
    Big-endian CDR (no ROS 2 middleware here sends it) is skipped.
    """

    SOURCES = ("/slip_ukf/odom", "/slip_ukf/joint_states", "/slip_ukf/slip", "/ground_truth/odom")

    def __init__(self) -> None:
        self.rows: dict[str, dict[int, tuple[float, ...]]] = {s: {} for s in self.SOURCES}

    def add(self, topic: str, raw: bytes | memoryview) -> None:
        rows = self.rows.get(topic)
        if rows is None or len(raw) < 12 or raw[1] != 1:
            return
        if topic.endswith("/odom"):
            t, pose = odometry_pose(raw)
            rows[t] = pose
        else:
            t, position, velocity = joint_state_arrays(raw)
            rows[t] = (*position[:2], *velocity[:2]) if topic == "/slip_ukf/slip" else velocity[:2]

    def track(self) -> Track | None:
        """The track so far (None before the first estimate)."""
        stamps = np.array(sorted(self.rows["/slip_ukf/odom"]), dtype=np.int64)
        if stamps.size == 0:
            return None

        def column(topic: str, width: int) -> np.ndarray:
            got = self.rows[topic]
            nan = (math.nan,) * width
            return np.array([got.get(int(s), nan) if len(got.get(int(s), nan)) == width else nan for s in stamps])

        truth = column("/ground_truth/odom", 7)
        slip = column("/slip_ukf/slip", 4)
        return Track(
            t_ns=stamps,
            pose=column("/slip_ukf/odom", 7),
            wheel_speed=column("/slip_ukf/joint_states", 2),
            pose_true=truth if np.isfinite(truth).any() else None,
            slip=slip[:, :2],
            slip_var=slip[:, 2:],
        )


def run_log_track(log: Any) -> Track:
    """The :class:`Track` of an in-process run (``core.loop.RunLog``)."""
    from slip_ukf_ros.wire import to_ns

    P = np.asarray(log.P)
    return Track(
        t_ns=np.array([to_ns(t) for t in log.t], dtype=np.int64),
        pose=planar_pose7(log.x_hat[:, :3]),
        wheel_speed=log.x_hat[:, 3:5],
        pose_true=planar_pose7(log.pose),
        slip=log.x_hat[:, 5:7],
        slip_var=np.stack([P[:, 5, 5], P[:, 6, 6]], axis=1),
    )
