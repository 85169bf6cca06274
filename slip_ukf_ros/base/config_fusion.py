"""The ``estimator`` parameters of the fused inputs (core/fusion_inputs.py), declared as
robot_localization declares its inputs, and the check that the declared inputs see slip.

:func:`fusion_schema` gives the entries of :data:`slip_ukf_ros.base.config.NODE_SCHEMA` ``["estimator"]``
(it takes config's ``Spec`` builders, so that this module does not import config).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from slip_ukf_ros.base.param_file import ConfigError

_RL = "[x, y, z, roll, pitch, yaw, vx, vy, vz, vroll, vpitch, vyaw, ax, ay, az] (robot_localization's order)"


def _input_specs(Spec: Callable, _f: Callable, name: str, what: str, allowed: str) -> dict[str, Any]:
    """The robot_localization-style declaration of one fused input."""
    return {
        name: Spec("str", "", f"fused input: topic of {what} (empty: not used)"),
        f"{name}_config": Spec(
            "bools", [False] * 15, f"components {name} measures, 15 booleans {_RL}; allowed: {allowed}", length=15
        ),
        f"{name}_covariance": Spec(
            "floats",
            [],
            "variances of the measured components in config order, "
            "replacing the message's (empty: the message's; all-zero there: "
            "the documented floor)",
            0.0,
            open_lo=True,
        ),
        f"{name}_rejection_threshold": _f(
            0.0,
            f"Mahalanobis distance above which a {name} reading is "
            "rejected (NIS > threshold², counted as gated; 0: no gate)",
            0.0,
        ),
        f"{name}_differential": Spec("bool", False, f"{name}: integrate differences (not supported: false)"),
    }


def fusion_schema(Spec: Callable, _f: Callable, _pos: Callable) -> dict[str, Any]:
    """The fused inputs' entries of the ``estimator`` schema (README "On your robot")."""
    return {
        **_input_specs(
            Spec,
            _f,
            "odom0",
            "nav_msgs/Odometry from the wheel encoders (diff_drive_controller): "
            "used only as the wheel speeds its twist was computed from",
            "vx and vyaw together",
        ),
        **_input_specs(
            Spec,
            _f,
            "imu0",
            "sensor_msgs/Imu (TIAGo: base_imu)",
            "vyaw (the gyro's yaw rate), ay (the lateral accelerometer: v·θ̇ on level ground)",
        ),
        **_input_specs(
            Spec, _f, "pose0", "geometry_msgs/PoseWithCovarianceStamped (TIAGo: amcl_pose)", "any of x, y, yaw"
        ),
        "pose0_frame": Spec(
            "str",
            "map",
            "pose0's frame: map (through the estimated map → odom offset) or odom (a motion-capture-like pose)",
            choices=("map", "odom"),
        ),
        "allow_unobservable": Spec(
            "bool",
            False,
            "run although no declared input sees slip (wheel speeds and "
            "encoder odometry alone: slip stays at its prior)",
        ),
        "gyro_bias_std0": _pos(0.01, "fusion: prior std of the gyro's yaw-rate bias, rad/s"),
        "gyro_bias_random_walk": _f(1e-4, "fusion: gyro bias random walk, rad/s/√s", 0.0),
        "map_offset_std0": Spec(
            "floats",
            [1.0, 1.0, 0.5],
            "fusion: prior std of the map → odom offset (m, m, rad; its mean is set from the first map pose)",
            0.0,
            length=3,
            open_lo=True,
        ),
        "map_offset_random_walk": Spec(
            "floats", [1e-3, 1e-3, 1e-3], "fusion: map → odom offset random walk, m/√s, m/√s, rad/√s", 0.0, length=3
        ),
        "slip_in_dynamics": Spec(
            "bool",
            False,
            "fusion: slip also enters the wheels' torque-to-acceleration "
            "model (true: the 7-state filter's; false: slip seen by the kinematics only)",
        ),
        "stall_slip": _f(
            0.8, "a wheel is stalled while its estimated slip is at least this (turning)", 0.0, 1.0, open_lo=True
        ),
        "stall_window": _f(1.0, "s a stall (or an immobilized base) must last before it is flagged", 0.0),
    }


def check_estimator_inputs(config: Any) -> None:
    """The declared fused inputs are usable and one of them sees slip (or ``allow_unobservable``):
    else :class:`ConfigError` (one line, exit 2 in every command and node)."""
    from slip_ukf_ros.core.fusion_inputs import InputError, inputs_from_config, observability_problem

    est = config.node("estimator")
    try:
        inputs = inputs_from_config(est)
    except InputError as exc:
        raise ConfigError(f"{config.source}: {exc}") from None
    if inputs and not est["allow_unobservable"] and (why := observability_problem(inputs)):
        raise ConfigError(f"{config.source}: {why}")


#: the plant sensor a declared input needs (input → plant parameter whose rate switches it on)
NEEDS = {"imu0": "imu_rate", "odom0": "encoder_odom_rate"}


def check_simulated_sensors(config: Any) -> None:
    """In a run of the suite (``slip-ukf-sim``, ``-launch``, a campaign: a parameter file read by
    :func:`~slip_ukf_ros.base.config.load_config`) the simulated plant makes each declared input's
    readings: a declared input whose plant sensor is off (rate 0) is a :class:`ConfigError`. A node
    started on its own (its plant section the defaults) is not checked: its inputs are a robot's."""
    from slip_ukf_ros.core.fusion_inputs import InputError, inputs_from_config

    plant = config.node("plant")
    try:
        inputs = inputs_from_config(config.node("estimator"))
    except InputError as exc:
        raise ConfigError(f"{config.source}: {exc}") from None
    for spec in inputs:
        need = "localization_rate" if spec.name == "pose0" and spec.frame == "map" else NEEDS.get(spec.name)
        if need and not plant[need] > 0:
            raise ConfigError(
                f"{config.source}: estimator.{spec.name} is declared but plant.{need} is 0 "
                f"(the simulated plant makes no such reading)"
            )
