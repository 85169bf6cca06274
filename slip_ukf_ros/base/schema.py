"""The parameter schema: every parameter of every node, its kind, default, range and meaning.

The one place a parameter and its default are written. :mod:`slip_ukf_ros.base.config` checks
values against it, :mod:`slip_ukf_ros.base.settings` builds the typed records from it, the nodes
declare their ROS parameters from it, and the README's parameter tables document it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from slip_ukf_ros.base.config_fusion import fusion_schema
from slip_ukf_ros.base.config_health import health_schema
from slip_ukf_ros.base.config_load import load_schema

INF = float("inf")


@dataclass(frozen=True)
class Spec:
    """One parameter: kind is 'float', 'int', 'bool', 'str', 'floats' (list of float), 'ints'."""

    kind: str
    default: Any
    doc: str
    lo: float = -INF
    hi: float = INF
    choices: tuple[str, ...] = ()
    length: int | None = None  # exact list length for list kinds
    open_lo: bool = False  # lo excluded
    open_hi: bool = False  # hi excluded


def _f(default: float, doc: str, lo: float = -INF, hi: float = INF, **kw: Any) -> Spec:
    return Spec("float", default, doc, lo, hi, **kw)


def _pos(default: float, doc: str, hi: float = INF) -> Spec:
    return Spec("float", default, doc, 0.0, hi, open_lo=True)


MAX_STEPS = 10_000_000  # duration / dt: 27.8 h at 100 Hz, a 15 GB bag; beyond it a run is a mistake

# The schema tables are kept as tables (one parameter a line, read like the README's): not formatted.
# fmt: off
SHARED_SCHEMA: dict[str, Spec] = {
    "dt": _pos(0.01, "control and estimation period, s", hi=1.0),
    "duration": _pos(100.0, "run length, s"),
    "seed": Spec("int", 1, "random seed (plant noise and filter initialisation)", 0, 2**31 - 1),
    "wheel_radius": _pos(0.0985, "wheel radius r, m"),
    "wheel_separation": _pos(0.2022, "wheel separation b (full track), m"),
    "mass": _pos(62.758, "total mass m, kg (default: urdf/tiago_like.urdf by Pinocchio)"),
    "yaw_inertia": _pos(1.6434, "yaw inertia I about the base centre, kg m^2 (default: the URDF, arm forward)"),
    "urdf": Spec("str", "", "URDF to take mass and yaw inertia from (empty: use mass/yaw_inertia)"),
    "use_sim_time": Spec("bool", False, "ROS: follow /clock (slip-ukf-launch sets it true for its nodes)"),
    "odom_frame_id": Spec("str", "odom", "frame of the odometry poses (header.frame_id of odom, slip_ukf/odom)"),
    "base_frame_id": Spec("str", "base_link", "frame of the robot base (child_frame_id; TIAGo: base_footprint)"),
    "left_wheel_joint": Spec("str", "wheel_left_joint", "name of the left wheel joint in joint_states"),
    "right_wheel_joint": Spec("str", "wheel_right_joint", "name of the right wheel joint in joint_states"),
}
# fmt: on

#: the base's sensors beside the measured pose (plants/sensors.py, docs/sensors.md): plant.* parameters;
#: a rate of 0 turns a sensor off. IMU defaults: Bosch BMI088 (datasheet BST-BMI088-DS001 rev 1.9)
# fmt: off
SENSOR_SCHEMA: dict[str, Spec] = {
    "encoder_odom_rate": _f(0.0, "encoder odometry (diff_drive_controller) publish rate, Hz; 0: off", 0.0, 1e4),
    "encoder_odom_rolling_window": Spec(
        "int", 10, "encoder odometry: velocity_rolling_window_size (steps averaged in its twist)", 1, 10000),
    "encoder_odom_pose_covariance_diagonal": Spec(
        "floats", [0.001, 0.001, 0.001, 0.001, 0.001, 0.01],
        "encoder odometry: static pose covariance diagonal (x, y, z, roll, pitch, yaw), m², rad²", 0.0, length=6),
    "encoder_odom_twist_covariance_diagonal": Spec(
        "floats", [0.001, 0.001, 0.001, 0.001, 0.001, 0.01],
        "encoder odometry: static twist covariance diagonal (vx, vy, vz, wx, wy, wz)", 0.0, length=6),
    "imu_rate": _f(0.0, "IMU output data rate, Hz; 0: off", 0.0, 1e4),
    "imu_gyro_noise_density": _f(0.014, "IMU gyro white noise density, deg/s/sqrt(Hz) (BMI088: 0.014)", 0.0),
    "imu_accel_noise_density": Spec(
        "floats", [160.0, 160.0, 190.0], "IMU accelerometer noise density (x, y, z), ug/sqrt(Hz) (BMI088, +-3 g)",
        0.0, length=3),
    "imu_gyro_bias_instability": _f(2.0, "IMU gyro bias instability (bias process sigma), deg/h", 0.0),
    "imu_accel_bias_instability": _f(40.0, "IMU accelerometer bias instability (bias process sigma), ug", 0.0),
    "imu_bias_correlation_time": _pos(100.0, "IMU bias processes' correlation time (Gauss-Markov), s"),
    "imu_gyro_turn_on_bias_std": _f(
        0.0, "IMU gyro turn-on offset sigma, deg/s (BMI088 zero-rate offset +-1 typ. before calibration)", 0.0),
    "imu_accel_turn_on_bias_std": _f(
        0.0, "IMU accelerometer turn-on offset sigma, mg (BMI088 zero-g offset +-20 typ.)", 0.0),
    "localization_rate": _f(0.0, "localization pose (AMCL-like, in map) rate, Hz; 0: off", 0.0, 1e4),
    "localization_delay": _f(0.15, "localization pose: arrival after its stamp, s", 0.0, 60.0),
    "localization_noise_std": Spec(
        "floats", [0.05, 0.05, 0.02], "localization pose noise std (x, y, yaw), m, m, rad", 0.0, length=3),
    "map_to_odom": Spec(
        "floats", [1.5, -0.8, 0.35], "pose of odom in map (x, y, yaw), m, m, rad: the localization's frame offset",
        length=3),
    "localization_dropout": _f(0.0, "localization pose: fraction of readings dropped", 0.0, 1.0, open_hi=True),
    "localization_jump": Spec(
        "floats", [], "localization pose jump: [] or t_start (s), duration (s, <= 0: to the end), dx, dy (m), "
        "dyaw (rad) added in map"),
}
# fmt: on

TORQUE_SOURCES = ("auto", "applied", "wrench", "joint_states")  # estimator.torque_source
#: input checks of the estimator and the controller (nodes/validation.py, docs/faults.md)
# fmt: off
INPUT_CHECKS: dict[str, Spec] = {
    "time_jump_threshold": _pos(
        0.5, "ROS: a stamp more than this many s ahead of the stream's time (/clock, else the newest stamp plus "
        "the wall time since) or behind its newest stamp (and history_length) is a time jump: rejected", hi=3600.0),
    "time_jump_confirm": _f(
        0.1, "ROS: s of their own time that stamps of a jumped clock must span, agreeing among themselves and "
        "with none on the old time between, before the node re-anchors on them (a single outlier never does)",
        0.0, 60.0),
    "quaternion_tolerance": _f(
        0.01, "ROS: orientations whose norm is not 1 within this are rejected; within it they are normalised",
        0.0, 1.0, open_lo=True, open_hi=True),
}
# fmt: on
# fmt: off
NODE_SCHEMA: dict[str, dict[str, Spec]] = {
    "plant": {
        "backend": Spec("str", "ode", "plant backend", choices=("ode", "pybullet", "mujoco")),
        "initial_pose": Spec("floats", [1.0, 1.0, math.pi / 4], "true initial pose (x, y, θ), m, rad", length=3),
        "slip_left.times": Spec("floats", [0.0], "prescribed left slip: breakpoint times, s (ode)", 0.0),
        "slip_left.values": Spec(
            "floats", [0.0], "prescribed left slip i: values in [−1, 1), negative = braking (ode)", -1.0, 1.0,
            open_hi=True),
        "slip_right.times": Spec("floats", [0.0], "prescribed right slip: breakpoint times, s (ode)", 0.0),
        "slip_right.values": Spec(
            "floats", [0.0], "prescribed right slip i: values in [−1, 1), negative = braking (ode)", -1.0, 1.0,
            open_hi=True),
        "measurement_noise_std": Spec(
            "floats", [math.sqrt(1e-5)] * 5, "std of (x, y, θ, ω_L, ω_R) noise (m, m, rad, rad/s, rad/s)", 0.0, length=5
        ),
        "contact_model": Spec(
            "str", "creep", "wheel-ground traction (pybullet): creep = force-dependent slip (Gazebo WheelSlip's "
            "meaning, slip = compliance·F/N capped at μN), coulomb = Bullet's rigid friction",
            choices=("creep", "coulomb")),
        "slip_compliance_longitudinal": _pos(
            0.1, "creep: longitudinal slip ratio per unit F/N (Gazebo slip_compliance_longitudinal; 1/C)"),
        "slip_compliance_lateral": _f(
            0.0, "lateral slip ratio per unit F/N (0: Bullet's rigid sideways grip)", 0.0),
        "ground_incline": _f(0.0, "ground tilt about world y, rad, +x uphill (pybullet)", -1.5, 1.5),
        "friction_patches": Spec(
            "floats", [], "friction patches, 6 numbers a patch: x_min, y_min, x_max, y_max (m), mu, "
            "slip_compliance_longitudinal (pybullet)"),
        "tow_force": _f(0.0, "towed cart: force opposite to the base's ground velocity, N (pybullet)", 0.0),
        "payload_mass": _f(0.0, "payload on the torso, kg, unknown to the model (pybullet)", 0.0),
        "lateral_friction": _f(1.0, "wheel-ground lateral (longitudinal) friction, pybullet", 0.0),
        "spinning_friction": _f(
            0.0, "torsional friction at each wheel's contact patch, m (torque = coefficient × N), pybullet", 0.0),
        "rolling_friction": _f(0.0, "wheel-ground rolling friction, m (torque = coefficient × N), pybullet", 0.0),
        "anisotropic_friction": Spec("floats", [1.0, 1.0, 1.0], "pybullet anisotropic friction scales", 0.0, length=3),
        "mu": _f(-1.0, "Gazebo μ: if ≥ 0 overrides lateral_friction", -1.0),
        "mu2": _f(-1.0, "Gazebo μ2: if ≥ 0 the sideways (axle-direction) friction μ2 (anisotropic μ2/μ)", -1.0),
        "physics_rate": _f(
            0.0, "physics sub-step rate, Hz (pybullet); a multiple of 1/dt; 0: 500 (creep) or 1000 (coulomb)", 0.0),
        "effort_limit": _pos(6.0, "wheel axle torque limit applied by the plant, N m"),
        "torso_height.times": Spec("floats", [0.0], "torso lift profile: times, s (pybullet)", 0.0),
        "torso_height.values": Spec("floats", [0.0], "torso lift profile: heights, m (pybullet)", 0.0, 0.35),
        "arm_swing.times": Spec("floats", [0.0], "arm swing (yaw) profile: times, s (pybullet)", 0.0),
        "arm_swing.values": Spec("floats", [0.0], "arm swing (yaw) profile: angles, rad (pybullet)", -2.75, 2.75),
        "gui": Spec("bool", False, "open the PyBullet GUI"),
        # MuJoCo's own contact (plants/mujoco_friction.py: the mapping, docs/mujoco_plant.md)
        "mujoco_solref": Spec("floats", [0.02, 1.0], "mujoco: wheel contact solref (time constant s, damping ratio)",
                              0.0, length=2),
        "mujoco_solimp": Spec("floats", [0.9, 0.95, 0.001, 0.5, 2.0],
                              "mujoco: wheel contact solimp (d_min, d_max, width m, mid, power)", 0.0, length=5),
        "mujoco_solref_friction": Spec(
            "floats", [0.0, 0.0], "mujoco: the friction rows' solref (0, 0: mujoco_solref); softer = more creep slip",
            0.0, length=2),
        "mujoco_cone": Spec("str", "elliptic", "mujoco: friction cone", choices=("elliptic", "pyramidal")),
        "interface": Spec(
            "str", "suite", "ROS: suite (lock-step topics of the node suite) or tiago (a TIAGo's asynchronous, "
            "wall-clock topics: mobile_base_controller/odom 50 Hz, joint_states 100 Hz with efforts, free-run)",
            choices=("suite", "tiago")),
        "clock_mode": Spec("str", "lockstep", "ROS: lockstep or freerun", choices=("lockstep", "freerun")),
        "real_time_factor": _pos(1.0, "ROS free-run: simulated seconds per wall second"),
        "step_timeout": _pos(2.0, "ROS lock-step: wall seconds to wait for torques before counting a miss"),
        # fault injection (plant node only; docs/faults.md): off by default, own random stream
        "fault_drop_fraction": _f(
            0.0, "fault injection: fraction of measurements (/odom + /joint_states) not published", 0.0, 1.0),
        "fault_delay_fraction": _f(
            0.0, "fault injection: fraction of measurements sent fault_delay_steps late (own stamp)", 0.0, 1.0),
        "fault_delay_steps": Spec(
            "int", 5, "fault injection: how many steps late a delayed measurement goes out", 1, 10000),
        "fault_outlier_fraction": _f(
            0.0, "fault injection: fraction of measurements with a Gaussian outlier error added", 0.0, 1.0),
        "fault_outlier_std": _pos(
            1.0, "fault injection: std of the outlier error on each of (x, y, θ, ω_L, ω_R), m, rad, rad/s"),
        "fault_nonfinite_fraction": _f(
            0.0, "fault injection: fraction of measurements with one value set to NaN or ±inf", 0.0, 1.0),
        **SENSOR_SCHEMA,
    },
    "estimator": {
        "method": Spec(
            "str", "ukf", "slip filter: the UKF of SPEC §4 or an EKF of the same model", choices=("ukf", "ekf")),
        "alpha": _f(0.001, "UKF sigma-point spread α", 0.0, 1.0, open_lo=True),
        "beta": _f(2.0, "UKF prior-knowledge parameter β", 0.0),
        "kappa": _f(0.0, "UKF secondary scaling κ (the report's γ)", -6.0),
        "q_diag": Spec("floats", [1e-5] * 7, "process noise Q diagonal (7 states)", 0.0, length=7),
        "r_diag": Spec("floats", [1e-5] * 5, "measurement noise R diagonal (5 outputs)", 0.0, length=5, open_lo=True),
        "p0_diag": Spec("floats", [1.0] * 7, "initial covariance P0 diagonal", 0.0, length=7, open_lo=True),
        "x0": Spec("floats", [1.0, 1.0, math.pi / 4, 0.0, 0.0, 0.0, 0.0], "initial state mean", length=7),
        "x0_noise_std": Spec("floats", [0.01] * 7, "std of the random offset added to x0", 0.0, length=7),
        "slip_bounds": Spec("floats", [0.0, 0.95], "slip estimates kept inside [lo, hi]", -1.0, 0.999, length=2),
        "nis_gate": _f(
            0.0, "outlier gate: no update when NIS exceeds the χ²(5) quantile of this probability (0: off)",
            0.0, 1.0, open_hi=True),
        "nis_gate_max_rejects": Spec(
            "int", 10, "outlier gate: after this many consecutive rejections the gate is suspended until a "
            "measurement is within it again (a plant change, not an outlier; 0: never)", 0, 1_000_000),
        "history_length": _f(
            0.0, "s of steps kept so that a measurement or torque stamped before the filter's time is used by "
            "rewinding and replaying (0: such input is rejected and counted)", 0.0, 60.0),
        "torque_source": Spec("str", "auto", "axle torques (N m): applied = the plant's slip_ukf/applied_torque (what "
                              "it integrated), wrench = the commands, joint_states = the wheels' effort; auto = "
                              "applied where a plant publishes it, else wrench", choices=TORQUE_SOURCES),
        "sensor_timeout": _f(
            0.0, "ROS: wall s without any measurement after which the estimator publishes predictions (one per "
            "dt, said in diagnostics) until measurements return (0: off)", 0.0, 60.0),
        **fusion_schema(Spec, _f, _pos),
        **health_schema(Spec, _f, _pos),
        **load_schema(Spec),
        "measurement_timeout": _f(
            0.01, "ROS: wall s after /clock reached t_k with no usable measurement before the estimate of t_k "
            "is published as a prediction (0: wait for the next measurement)", 0.0, 10.0),
        **INPUT_CHECKS,
    },
    "controller": {
        "k1": _pos(1.0, "kinematic gain on e1"),
        "k2": _pos(15.0, "kinematic gain on e2 (report law)"),
        "k3": _pos(1.0, "kinematic gain on e3"),
        "k4": _pos(10.0, "wheel-speed gain, left"),
        "k5": _pos(10.0, "wheel-speed gain, right"),
        "law": Spec("str", "report", "kinematic law", choices=("report", "linearized", "nonlinear")),
        "zeta": _f(0.7, "damping ζ of the linearized/nonlinear laws", 0.0, 1.0, open_lo=True, open_hi=True),
        "a": _pos(1.0, "natural frequency a of the linearized/nonlinear laws, rad/s"),
        "slip_compensation": Spec(
            "str", "estimate", "slip used by the controller", choices=("estimate", "none", "truth")),
        "feedback": Spec("str", "estimate", "state the controller acts on", choices=("estimate", "measurement")),
        "slip_clamp": _f(0.9, "slip estimates clamped to at most this before 1/(1−i)", 0.0, 0.99),
        "slip_floor": _f(
            0.0, "slip estimates clamped to at least this (< 0: braking slip compensated too)", -0.99, 0.0),
        "compensation_knee": _f(
            1.0, "compensated slip = estimate up to this |i|, falling to 0 at twice it (core/compensation.py: "
            "cannot run away past the traction peak; ≥ 1: off)", 0.0, 1.0, open_lo=True),
        "load_compensation": Spec("bool", False, "feed the estimated load (estimator.model: load) forward as torque"),
        "load_filter_tau": _f(0.1, "time constant of the low-pass of the load estimate fed forward, s (0: none)", 0.0),
        "oracle_filter_tau": _f(0.0, "time constant of the low-pass of the true slip fed to the oracle, s", 0.0),
        "torque_limit": _f(
            0.0, "controller saturation of the axle torque, N m; 0: the plant's effort_limit in a run of the "
            "suite (sim, launch), else the URDF's wheel joint effort limit", 0.0),
        "reference_jump_speed": _f(
            1.0, "ROS: m/s the tracked reference may move beyond the received reference's own motion (v_r, ω_r): "
            "a reference that jumps is approached at this speed (0: followed at once)", 0.0),
        "reference_jump_yaw_rate": _f(
            2.0, "ROS: rad/s the tracked reference heading may turn beyond ω_r (0: followed at once)", 0.0),
        "xi_d_filter_tau": _f(0.05, "time constant of the filtered derivative of ξ_d, s (0: backward difference)", 0.0),
        "estimate_timeout": _pos(0.5, "ROS: seconds without an estimate before zero torque"),
        **INPUT_CHECKS,
        "output": Spec(
            "str", "wrench", "ROS: what the controller commands: axle torques as wheel_left/torque and "
            "wheel_right/torque (WrenchStamped), effort_controller/commands (Float64MultiArray [left, right], "
            "N m) or cmd_vel (TwistStamped: the body twist whose wheel speeds are the slip-compensated ones)",
            choices=("wrench", "effort", "cmd_vel")),
    },
    "trajectory": {
        "shape": Spec("str", "circle", "reference shape", choices=("line", "circle", "figure8", "waypoints")),
        "v": _f(0.3, "cruise forward speed v_r, m/s", -5.0, 5.0),
        "omega": _f(0.1, "cruise yaw rate ω_r, rad/s", -5.0, 5.0),
        "ramp": Spec("str", "bezier2", "start-up ramp", choices=("none", "bezier2", "bezier3")),
        "ramp_time": _pos(5.0, "start-up ramp duration, s"),
        "period": _pos(60.0, "figure8: period of one figure, s"),
        "waypoints": Spec("floats", [0.0, 0.0, 2.0, 0.0, 2.0, 2.0], "waypoints as x0, y0, x1, y1, ... (m)"),
        "initial_pose": Spec("floats", [1.0, 1.0, math.pi / 4], "reference start pose (x, y, θ)", length=3),
    },
    "recorder": {
        "out": Spec("str", "", "rosbag2 directory to write (must not exist)"),
        "topics": Spec("floats", [], "unused placeholder; the recorder records every topic"),
    },
}
# fmt: on


def schema_for(node: str) -> dict[str, Spec]:
    """All parameters a node accepts: the shared ones and its own."""
    return {**SHARED_SCHEMA, **NODE_SCHEMA.get(node, {})}


def range_text(spec: Spec) -> str:
    """What ``spec`` allows, as errors and node parameter descriptors say it ("a number in [0, 1]")."""
    if spec.choices:
        return "one of " + ", ".join(spec.choices)
    lo = "(" if spec.open_lo else "["
    hi = ")" if spec.open_hi else "]"
    what = {
        "float": "a number",
        "int": "an integer",
        "floats": "numbers",
        "ints": "integers",
        "bools": "true/false values",
    }.get(spec.kind, spec.kind)
    if spec.lo == -INF and spec.hi == INF:
        return what
    return f"{what} in {lo}{spec.lo:g}, {spec.hi:g}{hi}"
