"""The message conventions in one namespace: the topic table, the builders and the readers.

``from slip_ukf_ros.wire import msgs`` then ``msgs.TOPICS``, ``msgs.odometry(resolve, t, ...)``,
``msgs.odometry_to_arrays(msg)``. The names live in :mod:`slip_ukf_ros.wire.topics` (topics,
frames, covariance layout, with the conventions of every topic), :mod:`slip_ukf_ros.wire.builders`
(resolvers, stamps, message builders) and :mod:`slip_ukf_ros.wire.readers` (messages back to
numbers); :mod:`slip_ukf_ros.wire` exports the same names with the byte codecs.
"""

from __future__ import annotations

from slip_ukf_ros.core.angles import yaw_of, yaw_to_quaternion
from slip_ukf_ros.wire.builders import (
    Nanoseconds,
    Resolver,
    clock,
    cov6,
    covariance_array,
    diagnostics,
    f64,
    header,
    joint_state,
    measured_joint_states,
    nis,
    odometry,
    path,
    planar_pose,
    rclpy_resolver,
    rosbags_resolver,
    slip_estimate,
    stamp,
    stamp_parts,
    to_ns,
    true_slip,
    value_str,
    vector3,
    wheel_torques,
    wrench,
)
from slip_ukf_ros.wire.readers import (
    covariance_from_array,
    diagnostics_to_dict,
    joint_state_to_dict,
    odometry_to_arrays,
    path_to_array,
    quaternion_to_yaw,
    stamp_to_ns,
    stamp_to_sec,
    wheel_arrays,
    wrench_axle_torque,
)
from slip_ukf_ros.wire.topics import (
    BASE_FRAME,
    HARDWARE_ID,
    ODOM_FRAME,
    POSE_COV_INDEX,
    RUN_CONTROL,
    STATE_NAMES,
    STATUS_TOPICS,
    TOPICS,
    TORQUE_TOPICS,
    TORSO_JOINT,
    TWIST_COV_INDEX,
    UNOBSERVED_VARIANCE,
    VIEWER_LATCHED,
    VIEWER_TOPICS,
    WHEEL_FRAMES,
    WHEEL_JOINTS,
    relative,
)

__all__ = [
    'BASE_FRAME', 'HARDWARE_ID', 'ODOM_FRAME', 'POSE_COV_INDEX', 'RUN_CONTROL', 'STATE_NAMES', 'STATUS_TOPICS',
    'TOPICS', 'TORQUE_TOPICS', 'TORSO_JOINT', 'TWIST_COV_INDEX', 'UNOBSERVED_VARIANCE', 'VIEWER_LATCHED',
    'VIEWER_TOPICS', 'WHEEL_FRAMES', 'WHEEL_JOINTS', 'Nanoseconds', 'Resolver', 'clock', 'cov6',
    'covariance_array', 'covariance_from_array', 'diagnostics', 'diagnostics_to_dict', 'f64', 'header',
    'joint_state', 'joint_state_to_dict', 'measured_joint_states', 'nis', 'odometry', 'odometry_to_arrays',
    'path', 'path_to_array', 'planar_pose', 'quaternion_to_yaw', 'rclpy_resolver', 'relative',
    'rosbags_resolver', 'slip_estimate', 'stamp', 'stamp_parts', 'stamp_to_ns', 'stamp_to_sec', 'to_ns',
    'true_slip', 'value_str', 'vector3', 'wheel_arrays', 'wheel_torques', 'wrench', 'wrench_axle_torque',
    'yaw_of', 'yaw_to_quaternion',
]
