"""The topic table and the wire conventions: the one source of truth for what goes on the wire.

Builders (:mod:`slip_ukf_ros.wire.builders`) make these messages from numbers, readers
(:mod:`slip_ukf_ros.wire.readers`) turn them back into numbers; both follow the table below.

Conventions (units SI, angles in radians, frames after REP-103/REP-105):

``/odom`` (nav_msgs/Odometry, plant, measured)
    pose = noisy measured (x, y, θ); twist = 0 (not measured, covariance 0: ignore it);
    pose covariance = measurement noise variances of x, y, yaw at 6x6 indices (0,0), (1,1), (5,5).
``/joint_states`` (sensor_msgs/JointState, plant, measured)
    name = ``['wheel_left_joint', 'wheel_right_joint']`` (+ ``'torso_lift_joint'`` when present);
    velocity = measured wheel speeds ω_L, ω_R in rad/s; position = ``[]`` (or, only when the torso
    joint is present, position = ``[nan, nan, z_torso]``: JointState needs one position per name,
    and the wheel entries are not measured); effort = ``[]``.
``/wheel_left/torque``, ``/wheel_right/torque`` (geometry_msgs/WrenchStamped, controller)
    frame_id ``wheel_left_link`` / ``wheel_right_link``; torque.y = axle torque in N·m; every
    other field 0.
``/reference`` (nav_msgs/Odometry, trajectory)
    pose = reference pose q_r; twist.linear.x = v_r; twist.angular.z = ω_r; covariances 0.
``/reference_path`` (nav_msgs/Path, trajectory, transient local): the whole reference path.
``/slip_ukf/odom`` (nav_msgs/Odometry, estimator)
    pose = estimated (x, y, θ); pose covariance = the (x, y, θ) block of P at indices x=0, y=1,
    yaw=5, the unobserved z/roll/pitch variances = :data:`UNOBSERVED_VARIANCE`; twist.linear.x =
    v̂, twist.angular.z = ω̂ (computed by the caller), twist covariance from the caller (same
    mapping, vx=0, wz=5, other diagonal entries :data:`UNOBSERVED_VARIANCE`).
``/slip_ukf/slip`` (sensor_msgs/JointState, estimator)
    name = the two wheel joints; **position = slip ratio estimates [i_L, i_R]**; **velocity =
    their variances [σ²_L, σ²_R]** (diagonal of P); effort = ``[]``.
``/slip_ukf/joint_states`` (sensor_msgs/JointState, estimator)
    name = the two wheel joints; velocity = estimated wheel speeds [ω̂_L, ω̂_R]; position and
    effort ``[]``. With ``/slip_ukf/odom`` and ``/slip_ukf/slip`` the whole 7-state estimate
    (x, y, θ, ω_L, ω_R, i_L, i_R) is on the wire.
``/slip_ukf/covariance`` (std_msgs/Float64MultiArray, estimator)
    the full 7x7 P row-major; layout dims ``row`` (size 7, stride 49) and ``col`` (7, 7).
``/ground_truth/odom`` (nav_msgs/Odometry, plant): true pose, true body twist v, ω; cov 0.
``/ground_truth/slip`` (sensor_msgs/JointState, plant)
    name lists ONLY the wheels whose true slip ratio is defined (the mask is carried by the
    name list, never by NaN); position = their true slip ratios; velocity = effort = ``[]``.
``/ground_truth/joint_states`` (sensor_msgs/JointState, plant)
    name = the two wheel joints; velocity = true wheel speeds rad/s; **effort = slip velocity of
    each wheel in m/s** (r·ω − v_wheel, not a torque); position = ``[]``.
``/diagnostics`` (diagnostic_msgs/DiagnosticArray, every node): one DiagnosticStatus per
    message, hardware_id ``slip_ukf_ros``, values as KeyValue strings (floats with ``repr``).
``/slip_ukf/run_control`` (diagnostic_msgs/DiagnosticArray, every node): the run protocol
    (``ready``, ``final`` with the published counts, the recorder's ``recorded``), encoded as on
    ``/diagnostics``; bags made before it have these statuses on ``/diagnostics``.
``/slip_ukf/nis`` (geometry_msgs/Vector3Stamped, estimator): one per step, stamped t_k;
    vector.x = the NIS of the update (NaN on a prediction only), vector.y = the measured rows m
    (its χ²(m) degrees of freedom; 0 = prediction only), vector.z = 1 when the NIS gate rejected
    the update (its NIS is then in ``/slip_ukf/step_status``). Bags made before it carry the NIS in the
    estimator's per-step ``/diagnostics`` statuses.
``/slip_ukf/step_status`` (diagnostic_msgs/DiagnosticArray, estimator): one status per step
    (name ``estimator``, message ``step``, stamped t_k: ``step``, ``nis``, ``updated``, the fault
    counters, ``ukf_step_us``; level WARN on a step with a fault), what older bags carried on
    ``/diagnostics`` at the step rate.
``/clock`` (rosgraph_msgs/Clock, plant).

Header stamps are the step time t_k (sim time); the bag's log time is the same instant.
"""

from __future__ import annotations

TOPICS: dict[str, str] = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/odom": "nav_msgs/msg/Odometry",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/wheel_left/torque": "geometry_msgs/msg/WrenchStamped",
    "/wheel_right/torque": "geometry_msgs/msg/WrenchStamped",
    "/slip_ukf/applied_torque": "sensor_msgs/msg/JointState",  # the plant's: robot_msgs.applied_torque
    "/reference": "nav_msgs/msg/Odometry",
    "/reference_path": "nav_msgs/msg/Path",
    "/slip_ukf/odom": "nav_msgs/msg/Odometry",
    "/slip_ukf/slip": "sensor_msgs/msg/JointState",
    "/slip_ukf/joint_states": "sensor_msgs/msg/JointState",
    "/slip_ukf/covariance": "std_msgs/msg/Float64MultiArray",
    "/ground_truth/odom": "nav_msgs/msg/Odometry",
    "/ground_truth/slip": "sensor_msgs/msg/JointState",
    "/ground_truth/joint_states": "sensor_msgs/msg/JointState",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
    "/slip_ukf/run_control": "diagnostic_msgs/msg/DiagnosticArray",
    "/slip_ukf/nis": "geometry_msgs/msg/Vector3Stamped",
    "/slip_ukf/step_status": "diagnostic_msgs/msg/DiagnosticArray",
}
#: the run protocol's topic (ready / final / recorded statuses; on /diagnostics in older bags)
RUN_CONTROL = "/slip_ukf/run_control"
#: topics holding DiagnosticArrays
STATUS_TOPICS = ("/diagnostics", RUN_CONTROL, "/slip_ukf/step_status")
#: topics for viewers (Foxglove, RViz) derived from a run by :mod:`slip_ukf_ros.bag.viewer` (the
#: recorder and ``slip-ukf-sim`` write them; live ``/tf`` only where tf2_msgs imports): not
#: subscribed by the nodes, so not in :data:`TOPICS`
VIEWER_TOPICS: dict[str, str] = {
    "/tf": "tf2_msgs/msg/TFMessage",
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/robot_description": "std_msgs/msg/String",
    "/slip_ukf/path": "nav_msgs/msg/Path",
    "/ground_truth/path": "nav_msgs/msg/Path",
    "/slip_ukf/slip_bounds": "sensor_msgs/msg/JointState",
}
#: viewer topics offered transient local (depth 1): a late viewer still gets them
VIEWER_LATCHED: tuple[str, ...] = ("/tf_static", "/robot_description")


def relative(topic: str) -> str:
    """The name a node creates for a topic: relative (``odom``,
    ``slip_ukf/slip``, ``wheel_left/torque``), so ``__ns`` and remaps move it; in the root namespace
    it resolves to the key itself (``/odom``), the name recorded in bags."""
    return topic.lstrip("/")


ODOM_FRAME = "odom"
BASE_FRAME = "base_link"
WHEEL_JOINTS: tuple[str, str] = ("wheel_left_joint", "wheel_right_joint")
WHEEL_FRAMES: tuple[str, str] = ("wheel_left_link", "wheel_right_link")
TORQUE_TOPICS: tuple[str, str] = ("/wheel_left/torque", "/wheel_right/torque")
TORSO_JOINT = "torso_lift_joint"
HARDWARE_ID = "slip_ukf_ros"
#: variance put on the pose/twist axes a planar estimate does not observe (REP-105 habit)
UNOBSERVED_VARIANCE = 1e6
#: indices of x, y, yaw in the 6x6 pose covariance (x, y, z, roll, pitch, yaw)
POSE_COV_INDEX: tuple[int, int, int] = (0, 1, 5)
#: indices of v_x, ω_z in the 6x6 twist covariance
TWIST_COV_INDEX: tuple[int, int] = (0, 5)
#: state order of the 7x7 covariance on /slip_ukf/covariance
STATE_NAMES: tuple[str, ...] = ("x", "y", "theta", "omega_l", "omega_r", "i_l", "i_r")
