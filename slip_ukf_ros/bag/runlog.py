"""Write an in-process run (``core.loop.RunLog``) as ``run.mcap`` with the node suite's topics.

Every step k produces the messages the nodes would publish for t_k (msgs.TOPICS), serialised
with rosbags' typestore: no running ROS graph is needed, and ``slip-ukf-analyze`` reads the file
exactly like a bag recorded from the nodes.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from slip_ukf_ros import msgs
from slip_ukf_ros.bag import viewer
from slip_ukf_ros.bag.writer import McapFileWriter
from slip_ukf_ros.config import Config
from slip_ukf_ros.core.loop import RunLog
from slip_ukf_ros.core.model import RobotParams, body_velocity

DIAGNOSTICS_PERIOD = 1.0  # s between /diagnostics messages of the in-process run


def step_messages(
    T: msgs.Resolver, log: RunLog, k: int, noise_var: np.ndarray, twist_hat: np.ndarray
) -> list[tuple[str, object]]:
    """(topic, message) pairs of step k, in the order the nodes publish them.

    ``twist_hat`` is the estimated body twist (v̂, ω̂) of step k, from the slip kinematics.
    """
    t = float(log.t[k])
    x, P = log.x_hat[k], log.P[k]
    out: list[tuple[str, object]] = [
        ("/clock", msgs.clock(T, t)),
        ("/odom", msgs.odometry(T, t, log.measurement[k, :3], pose_cov3x3=np.diag(noise_var[:3]))),
        ("/joint_states", msgs.measured_joint_states(T, t, log.measurement[k, 3:5])),
        ("/ground_truth/odom", msgs.odometry(T, t, log.pose[k], log.twist[k])),
        ("/ground_truth/slip", msgs.true_slip(T, t, log.slip[k], log.slip_valid[k])),
        (
            "/ground_truth/joint_states",
            msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=log.wheel_speed[k], effort=log.slip_velocity[k]),
        ),
        ("/reference", msgs.odometry(T, t, log.reference[k, :3], log.reference[k, 3:5])),
        ("/slip_ukf/odom", msgs.odometry(T, t, x[:3], twist_hat, pose_cov3x3=P[:3, :3])),
        ("/slip_ukf/slip", msgs.slip_estimate(T, t, x[5:7], np.diag(P)[5:7])),
        ("/slip_ukf/joint_states", msgs.joint_state(T, t, msgs.WHEEL_JOINTS, velocity=x[3:5])),
        ("/slip_ukf/covariance", msgs.covariance_array(T, P)),
    ]
    left, right = msgs.wheel_torques(T, t, log.axle[k])
    out += [("/wheel_left/torque", left), ("/wheel_right/torque", right)]
    return out


def write_run_mcap(log: RunLog, path: str | Path, config: Config, params: RobotParams) -> dict[str, int]:
    """Write the whole run to one bare MCAP file; return the message count per topic."""
    T = msgs.rosbags_resolver()
    noise_var = np.asarray(config.node("plant")["measurement_noise_std"]) ** 2
    v, w = body_velocity(params, log.x_hat[:, 3:5], log.x_hat[:, 5:7])
    twist_hat = np.stack([v, w], axis=1)
    with McapFileWriter(path) as bag:
        for topic, typename in msgs.TOPICS.items():
            bag.add_topic(topic, typename)
        bag.write("/reference_path", msgs.to_ns(log.t[0]), msgs.path(T, log.t[0], log.reference[::100, :3]))
        next_diag = 0.0
        for k in range(len(log.t)):
            t_ns = msgs.to_ns(log.t[k])
            for topic, msg in step_messages(T, log, k, noise_var, twist_hat[k]):
                bag.write(topic, t_ns, msg)
            if log.t[k] >= next_diag:
                next_diag += DIAGNOSTICS_PERIOD
                values = {"nis": float(log.nis[k]), "repairs": log.repairs, "step": k}
                bag.write("/diagnostics", t_ns, msgs.diagnostics(T, log.t[k], "slip_ukf_sim", 0, "ok", values))
        viewer.write_viewer(bag, viewer.run_log_track(log), config.shared.get("urdf") or "")  # /tf, paths, URDF
        return bag.message_counts()
