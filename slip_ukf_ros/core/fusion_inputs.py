"""Declared estimator inputs (robot_localization's way) and their readings as filter measurements.

An input is declared as robot_localization declares one (``params/ukf.yaml``): a topic
(``odom0``, ``imu0``, ``pose0``), a ``*_config`` of 15 booleans
``[x, y, z, roll, pitch, yaw, vx, vy, vz, vroll, vpitch, vyaw, ax, ay, az]`` naming the components
it measures, ``*_differential`` and ``*_rejection_threshold`` (a Mahalanobis distance; 0: no
gate). What each input may measure here (anything else is refused by :func:`inputs_from_config`):

- ``odom0`` (``nav_msgs/Odometry`` of ``diff_drive_controller``, encoder odometry): ``vx`` and
  ``vyaw`` together, used *only* as the two wheel speeds they were computed from (nominal r, b);
  never its pose, which rolls with the wheels and is blind to slip;
- ``imu0`` (``sensor_msgs/Imu``): ``vyaw``, the gyro's yaw rate (with the bias state), and ``ay``,
  the accelerometer's lateral axis (centripetal ``v θ̇`` on level ground: fusion_model row 9);
- ``pose0`` (``PoseWithCovarianceStamped``): any of ``x``, ``y``, ``yaw``; in ``map`` (through the
  map → odom offset state) or in ``odom`` (a motion-capture-like pose, today's pose rows).

Covariances come from the message unless an override is set. A component whose covariance is
all zero (the ROS convention for "unknown") is given the documented floor :data:`COVARIANCE_FLOOR`
(variance per row) and counted; one with a non-finite entry, or an IMU block whose first entry is −1 ("not
produced"), drops the reading (counted). It is never used as infinitely precise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from slip_ukf_ros.core.engine import Measurement
from slip_ukf_ros.core.fusion_model import ACCEL_ROWS, GYRO_ROWS, MAP_ROWS, MOCAP_ROWS, WHEEL_ROWS, FusionLayout
from slip_ukf_ros.core.model import RobotParams
from slip_ukf_ros.core.readings import SensorReading

COMPONENTS: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "roll",
    "pitch",
    "yaw",
    "vx",
    "vy",
    "vz",
    "vroll",
    "vpitch",
    "vyaw",
    "ax",
    "ay",
    "az",
)
ALLOWED: dict[str, tuple[str, ...]] = {"odom0": ("vx", "vyaw"), "imu0": ("vyaw", "ay"), "pose0": ("x", "y", "yaw")}
#: variance given to a row whose message covariance is all zero: (0.05 m)², (0.05 rad)²,
#: (0.05 rad/s)² per wheel, (0.02 rad/s)² for the gyro and (0.05 m/s²)² for the accelerometer (a
#: MEMS IMU's noise is ~2–10× smaller: the floor is deliberately pessimistic, an override gives the
#: sensor's own figure)
COVARIANCE_FLOOR: dict[int, float] = {
    0: 2.5e-3,
    1: 2.5e-3,
    2: 2.5e-3,
    3: 2.5e-3,
    4: 2.5e-3,
    5: 4e-4,
    6: 2.5e-3,
    7: 2.5e-3,
    8: 2.5e-3,
    9: 2.5e-3,
}
_POSE_INDEX = {"x": 0, "y": 1, "yaw": 5}  # in the 6×6 pose covariance of the message


class InputError(ValueError):
    """A declared input that cannot be used (the message names the parameter and what is allowed)."""


@dataclass(frozen=True)
class InputSpec:
    """One declared input: ``name`` (``odom0``, ``imu0``, ``pose0``), topic, measured components,
    ``frame`` (pose0: ``map`` or ``odom``), covariance override (variances per used component,
    empty: the message's) and NIS gate (a Mahalanobis distance; inf: none)."""

    name: str
    topic: str
    components: tuple[str, ...]
    frame: str = "map"
    override: tuple[float, ...] = ()
    rejection_threshold: float = np.inf
    counts: dict[str, int] = field(default_factory=lambda: {"floored": 0, "dropped": 0, "used": 0}, compare=False)

    @property
    def rows(self) -> tuple[int, ...]:
        """The filter rows this input measures."""
        if self.name == "odom0":
            return WHEEL_ROWS
        if self.name == "imu0":
            return tuple((GYRO_ROWS if c == "vyaw" else ACCEL_ROWS)[0] for c in self.components)
        base = MAP_ROWS if self.frame == "map" else MOCAP_ROWS
        return tuple(base[("x", "y", "yaw").index(c)] for c in self.components)


def inputs_from_config(est: dict[str, Any]) -> list[InputSpec]:
    """The declared inputs of an ``estimator`` section (empty: none, today's 7-state filter)."""
    out = []
    for name in ("odom0", "imu0", "pose0"):
        topic = est.get(name, "")
        if not topic:
            continue
        flags = list(est.get(f"{name}_config", [False] * 15))
        used = tuple(c for c, on in zip(COMPONENTS, flags, strict=True) if on)
        bad = [c for c in used if c not in ALLOWED[name]]
        if bad or not used:
            why = (
                " (encoder odometry rolls with the wheels: its pose is blind to slip)"
                if name == "odom0" and set(bad) & {"x", "y", "yaw"}
                else ""
            )
            raise InputError(
                f"estimator.{name}_config: {', '.join(bad) or 'nothing'} measured; "
                f"{name} may measure {', '.join(ALLOWED[name])}{why}"
            )
        if name == "odom0" and set(used) != {"vx", "vyaw"}:
            raise InputError("estimator.odom0_config: vx and vyaw together (they are the two wheel speeds)")
        if est.get(f"{name}_differential", False):
            raise InputError(
                f"estimator.{name}_differential: true is not supported (the map → odom offset "
                "state absorbs a pose's slow drift); set false"
            )
        override = tuple(est.get(f"{name}_covariance", []))
        if override and len(override) != len(used):
            raise InputError(
                f"estimator.{name}_covariance: {len(override)} variances for {len(used)} "
                f"components ({', '.join(used)}); give one per component or none"
            )
        threshold = float(est.get(f"{name}_rejection_threshold", 0.0))
        out.append(
            InputSpec(
                name,
                topic,
                used,
                est.get("pose0_frame", "map") if name == "pose0" else "",
                override,
                threshold if threshold > 0 else np.inf,
            )
        )
    return out


def observability_problem(inputs: list[InputSpec]) -> str | None:
    """Why no declared input sees slip (None: one does). Wheel speeds and encoder odometry roll with
    the wheels; slip shows only in a gyro or a pose that does not."""
    if any(s.name in ("imu0", "pose0") for s in inputs):
        return None
    have = ", ".join(s.name for s in inputs) or "none besides joint_states"
    return (
        f"no input sees slip (declared: {have}): wheel speeds and encoder odometry turn with the wheels; "
        "declare estimator.imu0 (gyro vyaw) or estimator.pose0 (localization), "
        "or set estimator.allow_unobservable: true"
    )


def layout_for(inputs: list[InputSpec]) -> FusionLayout:
    """The state the inputs need: a gyro bias with ``imu0``, the map offset with a ``map`` pose."""
    return FusionLayout(
        gyro_bias=any(s.name == "imu0" for s in inputs),
        map_offset=any(s.name == "pose0" and s.frame == "map" for s in inputs),
    )


def _block(spec: InputSpec, reading: SensorReading, params: RobotParams) -> tuple[np.ndarray, np.ndarray] | None:
    """Values and message covariance of the components ``spec`` uses (None: not produced)."""
    if spec.name == "imu0":  # vyaw: angular_velocity.z; ay: linear_acceleration.y
        blocks = {"vyaw": (reading.covariance, 2), "ay": (reading.extra, 1)}
        values, variances = [], []
        for c in spec.components:
            cov, i = blocks[c]
            cov = np.asarray(cov if cov is not None else np.zeros(9), dtype=float).reshape(3, 3)
            if cov[0, 0] == -1.0:
                return None
            values.append(reading.values[i if c == "vyaw" else 3 + i])
            variances.append(cov[i, i])
        return np.array(values), np.diag(variances)
    if spec.name == "odom0":
        v, w = reading.values[3], reading.values[4]
        J = np.array([[1.0, -0.5 * params.b], [1.0, 0.5 * params.b]]) / params.r
        twist = np.asarray(reading.extra if reading.extra is not None else np.zeros((6, 6)), dtype=float)
        cov_vw = twist.reshape(6, 6)[np.ix_([0, 5], [0, 5])]
        return J @ np.array([v, w]), J @ cov_vw @ J.T
    cov = np.asarray(reading.covariance, dtype=float)
    wide = cov.size == 36  # PoseWithCovariance's 6×6; a mocap_pose reading carries (x, y, θ)'s 3×3
    idx = [_POSE_INDEX[c] if wide else ("x", "y", "yaw").index(c) for c in spec.components]
    cov = cov.reshape((6, 6) if wide else (3, 3))[np.ix_(idx, idx)]
    return np.asarray(reading.values, dtype=float)[[("x", "y", "yaw").index(c) for c in spec.components]], cov


def to_measurement(spec: InputSpec, reading: SensorReading, params: RobotParams) -> Measurement | None:
    """The filter measurement of one reading of input ``spec`` (None: dropped, counted)."""
    got = _block(spec, reading, params)
    if got is None or not (np.all(np.isfinite(got[0])) and np.all(np.isfinite(got[1]))):
        spec.counts["dropped"] += 1
        return None
    values, cov = got
    rows = spec.rows
    if spec.override:
        cov = np.diag(np.asarray(spec.override, dtype=float)) if spec.name != "odom0" else _odom_override(spec, params)
    elif not np.all(np.any(cov, axis=1)):  # a component whose covariance is all zero: the floor
        unknown = ~np.any(cov, axis=1)
        cov = np.where(np.outer(unknown, unknown), np.diag([COVARIANCE_FLOOR[r] for r in rows]), cov)
        spec.counts["floored"] += 1
    spec.counts["used"] += 1
    return Measurement(reading.stamp_ns, rows, values, cov=cov)


def _odom_override(spec: InputSpec, params: RobotParams) -> np.ndarray:
    """The wheel-speed covariance of an ``odom0`` twist override (vx in m²/s², vyaw in rad²/s²)."""
    J = np.array([[1.0, -0.5 * params.b], [1.0, 0.5 * params.b]]) / params.r
    return J @ np.diag(spec.override) @ J.T
