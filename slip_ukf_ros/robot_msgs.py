"""A robot's own topics, beside the suite's (:data:`slip_ukf_ros.msgs.TOPICS`, which the recorder
records): the commands of ``controller.output`` for a robot's controllers, and the odometry topic
of a TIAGo (``plant.interface: tiago``). Builders as in :mod:`slip_ukf_ros.msgs` (resolver first).
"""

from __future__ import annotations

from typing import Any

from slip_ukf_ros.msgs import BASE_FRAME, TOPICS, WHEEL_JOINTS, Resolver, _f64, _vector3, header, joint_state

COMMAND_TOPICS: dict[str, str] = {
    '/mobile_base_controller/odom': 'nav_msgs/msg/Odometry',  # a TIAGo's odometry (plant.interface: tiago)
    '/effort_controller/commands': 'std_msgs/msg/Float64MultiArray',  # ros2_control JointGroupEffortController
    '/cmd_vel': 'geometry_msgs/msg/TwistStamped',  # diff_drive_controller (Jazzy: stamped)
}
EFFORT_TOPIC = '/effort_controller/commands'
CMD_VEL_TOPIC = '/cmd_vel'
TIAGO_ODOM = '/mobile_base_controller/odom'


def topic_type(topic: str) -> str:
    """The message type of a topic of :data:`~slip_ukf_ros.msgs.TOPICS` or :data:`COMMAND_TOPICS`."""
    return TOPICS.get(topic) or COMMAND_TOPICS[topic]


def effort_commands(T: Resolver, tau2: Any) -> Any:
    """std_msgs/Float64MultiArray [left, right] axle torques (N·m), empty layout: the command of
    a ros2_control ``JointGroupEffortController`` whose joints are the (left, right) wheels."""
    layout = T('std_msgs/msg/MultiArrayLayout')(dim=[], data_offset=0)
    return T('std_msgs/msg/Float64MultiArray')(layout=layout, data=_f64(tau2, 2))


def twist_stamped(T: Resolver, t: float, v: float, w: float, frame: str = BASE_FRAME) -> Any:
    """geometry_msgs/TwistStamped: linear.x = v (m/s), angular.z = ω (rad/s) in ``frame``."""
    return T('geometry_msgs/msg/TwistStamped')(
        header=header(T, t, frame),
        twist=T('geometry_msgs/msg/Twist')(linear=_vector3(T, x=float(v)), angular=_vector3(T, z=float(w))),
    )


#: the plant's axle torques actually integrated over [t_k, t_{k+1}], stamped t_k (:func:`applied_torque`)
APPLIED_TORQUE_TOPIC = '/slip_ukf/applied_torque'


def applied_torque(T: Resolver, t: float, tau2: Any, joints: tuple[str, str] = WHEEL_JOINTS) -> Any:
    """sensor_msgs/JointState of the two wheel ``joints``: effort = the axle torques (N·m) the plant
    held over [t, t + dt] (the commanded pair, or the held one on a late step; clamped to the
    plant's effort limit); position and velocity empty. Plotted as ``.effort[0]`` / ``.effort[1]``."""
    return joint_state(T, t, joints, effort=_f64(tau2, 2))
