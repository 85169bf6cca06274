"""The base's sensors on the TIAGo-shaped plant (``plant.interface: tiago``, wall clock, real
processes over DDS, a test peer listening): encoder odometry on ``mobile_base_controller/odom``
instead of the mocap-like pose, the IMU on ``base_imu``, AMCL's pose on ``amcl_pose`` in ``map``;
the estimator, controller and trajectory run on them as the README's robot recipe starts them."""

from __future__ import annotations

import numpy as np
import pytest
import ros_helpers as rh
from test_robot_tiago import LISTEN
from test_sensors import wheel_integral

from slip_ukf_ros.compose.factory import robot_params
from slip_ukf_ros.wire import msgs

SETS = (
    "duration=3.0",
    "plant.encoder_odom_rate=50",
    "plant.imu_rate=200",
    "plant.localization_rate=5",
    "plant.slip_right.times=[0, 1]",
    "plant.slip_right.values=[0, 0.2]",
)
TOPICS = ("/mobile_base_controller/odom", "/base_imu", "/amcl_pose", "/joint_states")


def _stamp(m) -> int:
    return msgs.stamp_to_ns(m.header.stamp)


@pytest.mark.slow  # ~80 s of process start-up under load; the lock-step suite check is in test_sensors_bag.py
def test_tiago_shaped_plant_publishes_the_bases_sensors(tmp_path) -> None:
    params, config = rh.tiago_param_file(tmp_path / "tiago.yaml", SETS)
    peer, final = rh.run_tiago_rig(tmp_path, params, tuple(dict.fromkeys((*LISTEN, *TOPICS))))
    published = {t: int(final["plant"][f"published:{t}"]) for t in TOPICS[:3]}
    assert published == {"/mobile_base_controller/odom": 151, "/base_imu": 601, "/amcl_pose": 15}, published
    odom, imu, loc, joints = (peer.got[t] for t in TOPICS)
    # the peer takes what arrived before the plant left (a DDS reader drops the samples it has not
    # taken when their writer leaves, and a TIAGo's drivers do not wait for a recorder): a prefix
    assert len(imu) >= 300 and len(odom) >= 75 and len(loc) >= 7, (len(imu), len(odom), len(loc))
    t0 = _stamp(imu[0])
    assert t0 > 1.5e18 and all(m.header.frame_id == "map" for m in loc)
    assert [round((_stamp(m) - t0) / 5e6) for m in imu] == list(range(len(imu)))  # 200 Hz, wall-clock epoch
    assert abs(imu[0].linear_acceleration.z - 9.81) < 0.05 and imu[0].orientation_covariance[0] == -1.0
    # the odometry is diff_drive_controller's: the joint_states wheel speeds integrated (nominal r, b)
    params = robot_params(config.shared)
    speeds = np.array([msgs.wheel_arrays(m, "velocity") for m in sorted(joints, key=_stamp)])
    steps = np.arange(len(speeds)) * 0.01
    integral = wheel_integral(speeds, steps, params.r, params.b, np.asarray(config.node("plant")["initial_pose"]))
    rows = [round((_stamp(m) - t0) / 1e7) for m in odom]
    assert rows == list(range(0, 2 * len(odom), 2))
    xy = np.array([[m.pose.pose.position.x, m.pose.pose.position.y] for m in odom])
    np.testing.assert_allclose(xy, integral[rows, :2], atol=1e-9)
