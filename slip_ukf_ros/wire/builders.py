"""Message builders: a resolver first, then the numbers in SI units; the same code makes rosbags
typestore dataclasses and rclpy messages (conventions: :mod:`slip_ukf_ros.wire.topics`).

Every builder takes a *resolver* ``resolve`` first (a callable ``'nav_msgs/msg/Odometry' -> class``)
and constructs messages with keyword arguments for all fields: :func:`rosbags_resolver` (the
in-process simulator and offline tools) or :func:`rclpy_resolver` (the nodes). Header stamps are
the step time t_k (sim time): seconds as a float, or integer :class:`Nanoseconds`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from slip_ukf_ros.core.angles import yaw_to_quaternion
from slip_ukf_ros.wire.topics import (
    BASE_FRAME,
    HARDWARE_ID,
    ODOM_FRAME,
    POSE_COV_INDEX,
    TORSO_JOINT,
    TWIST_COV_INDEX,
    UNOBSERVED_VARIANCE,
    WHEEL_FRAMES,
    WHEEL_JOINTS,
)

Resolver = Callable[[str], Any]

# --------------------------------------------------------------------------- resolvers


class _Resolver:
    """Callable type name -> message class, cached; ``kind`` is 'rosbags' or 'rclpy'."""

    def __init__(self, kind: str, lookup: Callable[[str], Any], typestore: Any = None):
        self.kind = kind
        self.typestore = typestore
        self._lookup = functools.lru_cache(maxsize=None)(lookup)

    def __call__(self, typename: str) -> Any:
        return self._lookup(typename)

    def __repr__(self) -> str:
        return f"<{self.kind} message resolver>"


@functools.lru_cache(maxsize=1)
def rosbags_resolver() -> _Resolver:
    """Resolver backed by ``rosbags.typesys.get_typestore(Stores.ROS2_JAZZY)``.

    The returned object also carries the typestore as ``.typestore`` (for serialisation).
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    return _Resolver("rosbags", lambda name: store.types[name], store)


@functools.lru_cache(maxsize=1)
def rclpy_resolver() -> _Resolver:
    """Resolver backed by the rclpy message packages (``importlib('nav_msgs.msg').Odometry``)."""
    import importlib

    def lookup(name: str) -> Any:
        pkg, kind, cls = name.split("/")
        return getattr(importlib.import_module(f"{pkg}.{kind}"), cls)

    return _Resolver("rclpy", lookup)


# --------------------------------------------------------------------------- time


class Nanoseconds(int):
    """A time given as integer nanoseconds, for the builders' ``t`` (seconds otherwise): exact at
    any epoch, where a float of seconds near a wall-clock time (1.8e9 s) keeps only ~0.2 µs, so an
    estimate echoes its measurement's stamp to the nanosecond."""


def to_ns(t: float) -> int:
    """Seconds (float) -> integer nanoseconds, rounded to nearest (a :class:`Nanoseconds` as it is)."""
    if isinstance(t, Nanoseconds):
        return int(t)
    return int(round(float(t) * 1e9))


def stamp_parts(t: float) -> tuple[int, int]:
    """(sec, nanosec) of builtin_interfaces/Time for ``t`` (seconds, or :class:`Nanoseconds`):
    integer ns rounding, nanosec in [0, 1e9)."""
    return divmod(to_ns(t), 1_000_000_000)


def stamp(resolve: Resolver, t: float) -> Any:
    """builtin_interfaces/Time for ``t`` seconds (:func:`stamp_parts`)."""
    sec, nanosec = stamp_parts(t)
    return resolve("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def header(resolve: Resolver, t: float, frame_id: str = "") -> Any:
    return resolve("std_msgs/msg/Header")(stamp=stamp(resolve, t), frame_id=frame_id)


def clock(resolve: Resolver, t: float) -> Any:
    return resolve("rosgraph_msgs/msg/Clock")(clock=stamp(resolve, t))


# --------------------------------------------------------------------------- geometry helpers


def f64(values: Any, n: int | None = None) -> np.ndarray:
    """``values`` as a flat contiguous float64 array; ValueError unless it has ``n`` values (if given)."""
    a = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if n is not None and a.size != n:
        raise ValueError(f"expected {n} values, got {a.size}")
    return a


def vector3(resolve: Resolver, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    """geometry_msgs/Vector3 (x, y, z)."""
    return resolve("geometry_msgs/msg/Vector3")(x=float(x), y=float(y), z=float(z))


def planar_pose(resolve: Resolver, pose3: Any) -> Any:
    """geometry_msgs/Pose of a planar pose (x, y, θ) in m, rad: z = 0, the quaternion of the yaw θ."""
    x, y, yaw = (float(v) for v in f64(pose3, 3))
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return resolve("geometry_msgs/msg/Pose")(
        position=resolve("geometry_msgs/msg/Point")(x=x, y=y, z=0.0),
        orientation=resolve("geometry_msgs/msg/Quaternion")(x=qx, y=qy, z=qz, w=qw),
    )


def cov6(block: Any, index: Sequence[int]) -> list[float]:
    """6x6 row-major covariance (36 values) with the square ``block`` at rows and columns ``index``
    and :data:`UNOBSERVED_VARIANCE` on the other diagonal entries; ``None`` -> all 0."""
    cov = [0.0] * 36
    if block is None:
        return cov
    rows = np.asarray(block, dtype=np.float64).reshape(len(index), len(index)).tolist()
    for k in range(6):
        if k not in index:
            cov[7 * k] = UNOBSERVED_VARIANCE
    for i, a in enumerate(index):
        for j, b in enumerate(index):
            cov[6 * a + b] = rows[i][j]
    return cov


# --------------------------------------------------------------------------- builders


def odometry(
    resolve: Resolver,
    t: float,
    pose3: Any,
    twist2: Any = (0.0, 0.0),
    pose_cov3x3: Any = None,
    twist_cov2x2: Any = None,
    frame: str = ODOM_FRAME,
    child: str = BASE_FRAME,
) -> Any:
    """nav_msgs/Odometry: pose (x, y, θ), twist (v, ω) = (linear.x, angular.z).

    A covariance block given is mapped to (x, y, yaw) = (0, 1, 5) / (vx, wz) = (0, 5) and the
    other diagonal entries of that 6x6 matrix are :data:`UNOBSERVED_VARIANCE`; ``None`` -> all 0.
    """
    v, w = (float(u) for u in f64(twist2, 2))
    return resolve("nav_msgs/msg/Odometry")(
        header=header(resolve, t, frame),
        child_frame_id=child,
        pose=resolve("geometry_msgs/msg/PoseWithCovariance")(
            pose=planar_pose(resolve, pose3), covariance=np.array(cov6(pose_cov3x3, POSE_COV_INDEX))
        ),
        twist=resolve("geometry_msgs/msg/TwistWithCovariance")(
            twist=resolve("geometry_msgs/msg/Twist")(linear=vector3(resolve, x=v), angular=vector3(resolve, z=w)),
            covariance=np.array(cov6(twist_cov2x2, TWIST_COV_INDEX)),
        ),
    )


def joint_state(
    resolve: Resolver,
    t: float,
    names: Sequence[str],
    position: Any = (),
    velocity: Any = (),
    effort: Any = (),
) -> Any:
    """sensor_msgs/JointState; each of position/velocity/effort is empty or one value per name."""
    names = [str(n) for n in names]
    arrays = {}
    for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        a = f64(values)
        if a.size not in (0, len(names)):
            raise ValueError(f"JointState.{field}: {a.size} values for {len(names)} names")
        arrays[field] = a
    return resolve("sensor_msgs/msg/JointState")(header=header(resolve, t, ""), name=names, **arrays)


def wrench(resolve: Resolver, t: float, frame: str, axle_torque: float) -> Any:
    """geometry_msgs/WrenchStamped with torque.y = axle torque (N·m), all else 0."""
    return resolve("geometry_msgs/msg/WrenchStamped")(
        header=header(resolve, t, frame),
        wrench=resolve("geometry_msgs/msg/Wrench")(
            force=vector3(resolve), torque=vector3(resolve, y=float(axle_torque))
        ),
    )


def wheel_torques(resolve: Resolver, t: float, tau2: Any) -> tuple[Any, Any]:
    """(left, right) WrenchStamped for ``tau2 = (τ_L, τ_R)``, for :data:`TORQUE_TOPICS`."""
    tl, tr = f64(tau2, 2)
    return wrench(resolve, t, WHEEL_FRAMES[0], tl), wrench(resolve, t, WHEEL_FRAMES[1], tr)


def covariance_array(resolve: Resolver, P: Any) -> Any:
    """std_msgs/Float64MultiArray: square P row-major, layout dims 'row' and 'col'."""
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ValueError(f"covariance must be square, got shape {P.shape}")
    n = P.shape[0]
    Dim = resolve("std_msgs/msg/MultiArrayDimension")
    layout = resolve("std_msgs/msg/MultiArrayLayout")(
        dim=[Dim(label="row", size=n, stride=n * n), Dim(label="col", size=n, stride=n)],
        data_offset=0,
    )
    return resolve("std_msgs/msg/Float64MultiArray")(layout=layout, data=f64(P))


def path(resolve: Resolver, t: float, poses: Any, frame: str = ODOM_FRAME) -> Any:
    """nav_msgs/Path of an (N, 3) array of (x, y, θ), every pose stamped ``t``."""
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    PoseStamped = resolve("geometry_msgs/msg/PoseStamped")
    return resolve("nav_msgs/msg/Path")(
        header=header(resolve, t, frame),
        poses=[PoseStamped(header=header(resolve, t, frame), pose=planar_pose(resolve, p)) for p in P],
    )


def value_str(v: Any) -> str:
    """A diagnostics KeyValue value: a string as it is, bools 'true'/'false', ints in decimal, other
    numbers as ``repr(float(v))`` (round-trips)."""
    if isinstance(v, str):
        return v
    if isinstance(v, (bool, np.bool_)):
        return str(bool(v)).lower()
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    return repr(float(v))


def diagnostics(
    resolve: Resolver,
    t: float,
    name: str,
    level: int,
    message: str,
    values: Mapping[str, float | int | str] | None = None,
) -> Any:
    """diagnostic_msgs/DiagnosticArray with one status (hardware_id 'slip_ukf_ros').

    ``level`` is 0 OK, 1 WARN, 2 ERROR, 3 STALE (rclpy wants ``bytes`` for ``byte``, rosbags an
    ``int``: the class constant ``OK`` tells which).
    """
    Status = resolve("diagnostic_msgs/msg/DiagnosticStatus")
    KeyValue = resolve("diagnostic_msgs/msg/KeyValue")
    lvl = bytes([int(level)]) if isinstance(Status.OK, bytes) else int(level)
    status = Status(
        level=lvl,
        name=name,
        message=message,
        hardware_id=HARDWARE_ID,
        values=[KeyValue(key=str(k), value=value_str(v)) for k, v in (values or {}).items()],
    )
    return resolve("diagnostic_msgs/msg/DiagnosticArray")(header=header(resolve, t, ""), status=[status])


def nis(T: Resolver, t: float, value: float, rows: int, gated: bool) -> Any:
    """/slip_ukf/nis: geometry_msgs/Vector3Stamped (x NIS, y measured rows, z 1 if gated)."""
    return T("geometry_msgs/msg/Vector3Stamped")(
        header=header(T, t, ""), vector=vector3(T, value, float(rows), 1.0 if gated else 0.0)
    )


def measured_joint_states(
    resolve: Resolver, t: float, omega2: Any, torso: float | None = None, joints: Sequence[str] = WHEEL_JOINTS
) -> Any:
    """/joint_states: wheel speeds in velocity; with a torso joint, position = [nan, nan, z] and
    velocity = [ω_L, ω_R, nan] (JointState wants one entry per name or none; NaN = not measured).
    ``joints``: the (left, right) wheel joint names."""
    w = f64(omega2, 2)
    if torso is None:
        return joint_state(resolve, t, tuple(joints), velocity=w)
    nan = float("nan")
    return joint_state(resolve, t, (*joints, TORSO_JOINT), position=(nan, nan, float(torso)), velocity=(*w, nan))


def slip_estimate(resolve: Resolver, t: float, i2: Any, var2: Any, joints: Sequence[str] = WHEEL_JOINTS) -> Any:
    """/slip_ukf/slip: position = [i_L, i_R], velocity = [σ²_L, σ²_R]."""
    return joint_state(resolve, t, tuple(joints), position=f64(i2, 2), velocity=f64(var2, 2))


def true_slip(
    resolve: Resolver, t: float, i2: Any, valid2: Any = (True, True), joints: Sequence[str] = WHEEL_JOINTS
) -> Any:
    """/ground_truth/slip: only the wheels with ``valid2`` True are listed (the mask)."""
    i2 = f64(i2, 2)
    keep = [k for k in range(2) if bool(np.asarray(valid2).reshape(-1)[k])]
    return joint_state(resolve, t, [joints[k] for k in keep], position=i2[keep])
