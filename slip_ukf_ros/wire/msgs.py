"""Topic table and message conventions: the one source of truth for what goes on the wire.

Every builder takes a *resolver* ``resolve`` first (a callable ``'nav_msgs/msg/Odometry' -> class``) and
constructs messages with keyword arguments for all fields, so the same code makes rosbags
typestore dataclasses (:func:`rosbags_resolver`, used by the in-process simulator and offline
tools) and rclpy message objects (:func:`rclpy_resolver`, used by the nodes). Readers use
attribute access only and work on both kinds, and on messages deserialised from a bag.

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

import functools
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from slip_ukf_ros.core.angles import yaw_of, yaw_to_quaternion

Resolver = Callable[[str], Any]

TOPICS: dict[str, str] = {
    '/clock': 'rosgraph_msgs/msg/Clock',
    '/odom': 'nav_msgs/msg/Odometry',
    '/joint_states': 'sensor_msgs/msg/JointState',
    '/wheel_left/torque': 'geometry_msgs/msg/WrenchStamped',
    '/wheel_right/torque': 'geometry_msgs/msg/WrenchStamped',
    '/slip_ukf/applied_torque': 'sensor_msgs/msg/JointState',  # the plant's: robot_msgs.applied_torque
    '/reference': 'nav_msgs/msg/Odometry',
    '/reference_path': 'nav_msgs/msg/Path',
    '/slip_ukf/odom': 'nav_msgs/msg/Odometry',
    '/slip_ukf/slip': 'sensor_msgs/msg/JointState',
    '/slip_ukf/joint_states': 'sensor_msgs/msg/JointState',
    '/slip_ukf/covariance': 'std_msgs/msg/Float64MultiArray',
    '/ground_truth/odom': 'nav_msgs/msg/Odometry',
    '/ground_truth/slip': 'sensor_msgs/msg/JointState',
    '/ground_truth/joint_states': 'sensor_msgs/msg/JointState',
    '/diagnostics': 'diagnostic_msgs/msg/DiagnosticArray',
    '/slip_ukf/run_control': 'diagnostic_msgs/msg/DiagnosticArray',
    '/slip_ukf/nis': 'geometry_msgs/msg/Vector3Stamped',
    '/slip_ukf/step_status': 'diagnostic_msgs/msg/DiagnosticArray',
}
#: the run protocol's topic (ready / final / recorded statuses; on /diagnostics in older bags)
RUN_CONTROL = '/slip_ukf/run_control'
#: topics holding DiagnosticArrays
STATUS_TOPICS = ('/diagnostics', RUN_CONTROL, '/slip_ukf/step_status')
#: topics for viewers (Foxglove, RViz) derived from a run by :mod:`slip_ukf_ros.bag.viewer` (the
#: recorder and ``slip-ukf-sim`` write them; live ``/tf`` only where tf2_msgs imports): not
#: subscribed by the nodes, so not in :data:`TOPICS`
VIEWER_TOPICS: dict[str, str] = {
    '/tf': 'tf2_msgs/msg/TFMessage',
    '/tf_static': 'tf2_msgs/msg/TFMessage',
    '/robot_description': 'std_msgs/msg/String',
    '/slip_ukf/path': 'nav_msgs/msg/Path',
    '/ground_truth/path': 'nav_msgs/msg/Path',
    '/slip_ukf/slip_bounds': 'sensor_msgs/msg/JointState',
}
#: viewer topics offered transient local (depth 1): a late viewer still gets them
VIEWER_LATCHED: tuple[str, ...] = ('/tf_static', '/robot_description')


def relative(topic: str) -> str:
    """The name a node creates for a topic: relative (``odom``,
    ``slip_ukf/slip``, ``wheel_left/torque``), so ``__ns`` and remaps move it; in the root namespace
    it resolves to the key itself (``/odom``), the name recorded in bags."""
    return topic.lstrip('/')


ODOM_FRAME = 'odom'
BASE_FRAME = 'base_link'
WHEEL_JOINTS: tuple[str, str] = ('wheel_left_joint', 'wheel_right_joint')
WHEEL_FRAMES: tuple[str, str] = ('wheel_left_link', 'wheel_right_link')
TORQUE_TOPICS: tuple[str, str] = ('/wheel_left/torque', '/wheel_right/torque')
TORSO_JOINT = 'torso_lift_joint'
HARDWARE_ID = 'slip_ukf_ros'
#: variance put on the pose/twist axes a planar estimate does not observe (REP-105 habit)
UNOBSERVED_VARIANCE = 1e6
#: indices of x, y, yaw in the 6x6 pose covariance (x, y, z, roll, pitch, yaw)
POSE_COV_INDEX: tuple[int, int, int] = (0, 1, 5)
#: indices of v_x, ω_z in the 6x6 twist covariance
TWIST_COV_INDEX: tuple[int, int] = (0, 5)
#: state order of the 7x7 covariance on /slip_ukf/covariance
STATE_NAMES: tuple[str, ...] = ('x', 'y', 'theta', 'omega_l', 'omega_r', 'i_l', 'i_r')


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
        return f'<{self.kind} message resolver>'


@functools.lru_cache(maxsize=1)
def rosbags_resolver() -> _Resolver:
    """Resolver backed by ``rosbags.typesys.get_typestore(Stores.ROS2_JAZZY)``.

    The returned object also carries the typestore as ``.typestore`` (for serialisation).
    """
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    return _Resolver('rosbags', lambda name: store.types[name], store)


@functools.lru_cache(maxsize=1)
def rclpy_resolver() -> _Resolver:
    """Resolver backed by the rclpy message packages (``importlib('nav_msgs.msg').Odometry``)."""
    import importlib

    def lookup(name: str) -> Any:
        pkg, kind, cls = name.split('/')
        return getattr(importlib.import_module(f'{pkg}.{kind}'), cls)

    return _Resolver('rclpy', lookup)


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


def stamp(resolve: Resolver, t: float) -> Any:
    """builtin_interfaces/Time for ``t`` seconds (integer ns rounding; nanosec in [0, 1e9))."""
    sec, nanosec = divmod(to_ns(t), 1_000_000_000)
    return resolve('builtin_interfaces/msg/Time')(sec=sec, nanosec=nanosec)


def stamp_to_ns(st: Any) -> int:
    return int(st.sec) * 1_000_000_000 + int(st.nanosec)


def stamp_to_sec(st: Any) -> float:
    return int(st.sec) + int(st.nanosec) * 1e-9


def header(resolve: Resolver, t: float, frame_id: str = '') -> Any:
    return resolve('std_msgs/msg/Header')(stamp=stamp(resolve, t), frame_id=frame_id)


def clock(resolve: Resolver, t: float) -> Any:
    return resolve('rosgraph_msgs/msg/Clock')(clock=stamp(resolve, t))


# --------------------------------------------------------------------------- geometry helpers


def _f64(values: Any, n: int | None = None) -> np.ndarray:
    a = np.ascontiguousarray(values, dtype=np.float64).reshape(-1)
    if n is not None and a.size != n:
        raise ValueError(f'expected {n} values, got {a.size}')
    return a


def quaternion_to_yaw(q: Any) -> float:
    """Yaw (rad, in (-π, π]) of a geometry_msgs/Quaternion (:func:`yaw_of`)."""
    return yaw_of(float(q.x), float(q.y), float(q.z), float(q.w))


def _vector3(resolve: Resolver, x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return resolve('geometry_msgs/msg/Vector3')(x=float(x), y=float(y), z=float(z))


def _pose(resolve: Resolver, pose3: Any) -> Any:
    x, y, yaw = (float(v) for v in _f64(pose3, 3))
    qx, qy, qz, qw = yaw_to_quaternion(yaw)
    return resolve('geometry_msgs/msg/Pose')(
        position=resolve('geometry_msgs/msg/Point')(x=x, y=y, z=0.0),
        orientation=resolve('geometry_msgs/msg/Quaternion')(x=qx, y=qy, z=qz, w=qw),
    )


def _cov6(block: Any, index: Sequence[int]) -> np.ndarray:
    """6x6 row-major covariance (36,) with ``block`` at ``index``; other diagonals unobserved."""
    cov = np.zeros((6, 6))
    if block is None:
        return cov.reshape(36)
    n = len(index)
    b = np.asarray(block, dtype=np.float64).reshape(n, n)
    for k in set(range(6)) - set(index):
        cov[k, k] = UNOBSERVED_VARIANCE
    cov[np.ix_(index, index)] = b
    return cov.reshape(36)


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
    v, w = (float(u) for u in _f64(twist2, 2))
    return resolve('nav_msgs/msg/Odometry')(
        header=header(resolve, t, frame),
        child_frame_id=child,
        pose=resolve('geometry_msgs/msg/PoseWithCovariance')(
            pose=_pose(resolve, pose3), covariance=_cov6(pose_cov3x3, POSE_COV_INDEX)
        ),
        twist=resolve('geometry_msgs/msg/TwistWithCovariance')(
            twist=resolve('geometry_msgs/msg/Twist')(linear=_vector3(resolve, x=v), angular=_vector3(resolve, z=w)),
            covariance=_cov6(twist_cov2x2, TWIST_COV_INDEX),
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
    for field, values in (('position', position), ('velocity', velocity), ('effort', effort)):
        a = _f64(values)
        if a.size not in (0, len(names)):
            raise ValueError(f'JointState.{field}: {a.size} values for {len(names)} names')
        arrays[field] = a
    return resolve('sensor_msgs/msg/JointState')(header=header(resolve, t, ''), name=names, **arrays)


def wrench(resolve: Resolver, t: float, frame: str, axle_torque: float) -> Any:
    """geometry_msgs/WrenchStamped with torque.y = axle torque (N·m), all else 0."""
    return resolve('geometry_msgs/msg/WrenchStamped')(
        header=header(resolve, t, frame),
        wrench=resolve('geometry_msgs/msg/Wrench')(
            force=_vector3(resolve), torque=_vector3(resolve, y=float(axle_torque))
        ),
    )


def wheel_torques(resolve: Resolver, t: float, tau2: Any) -> tuple[Any, Any]:
    """(left, right) WrenchStamped for ``tau2 = (τ_L, τ_R)``, for :data:`TORQUE_TOPICS`."""
    tl, tr = _f64(tau2, 2)
    return wrench(resolve, t, WHEEL_FRAMES[0], tl), wrench(resolve, t, WHEEL_FRAMES[1], tr)


def covariance_array(resolve: Resolver, P: Any) -> Any:
    """std_msgs/Float64MultiArray: square P row-major, layout dims 'row' and 'col'."""
    P = np.asarray(P, dtype=np.float64)
    if P.ndim != 2 or P.shape[0] != P.shape[1]:
        raise ValueError(f'covariance must be square, got shape {P.shape}')
    n = P.shape[0]
    Dim = resolve('std_msgs/msg/MultiArrayDimension')
    layout = resolve('std_msgs/msg/MultiArrayLayout')(
        dim=[Dim(label='row', size=n, stride=n * n), Dim(label='col', size=n, stride=n)],
        data_offset=0,
    )
    return resolve('std_msgs/msg/Float64MultiArray')(layout=layout, data=_f64(P))


def path(resolve: Resolver, t: float, poses: Any, frame: str = ODOM_FRAME) -> Any:
    """nav_msgs/Path of an (N, 3) array of (x, y, θ), every pose stamped ``t``."""
    P = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
    PoseStamped = resolve('geometry_msgs/msg/PoseStamped')
    return resolve('nav_msgs/msg/Path')(
        header=header(resolve, t, frame),
        poses=[PoseStamped(header=header(resolve, t, frame), pose=_pose(resolve, p)) for p in P],
    )


def _value_str(v: Any) -> str:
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
    Status = resolve('diagnostic_msgs/msg/DiagnosticStatus')
    KeyValue = resolve('diagnostic_msgs/msg/KeyValue')
    lvl = bytes([int(level)]) if isinstance(Status.OK, bytes) else int(level)
    status = Status(
        level=lvl,
        name=name,
        message=message,
        hardware_id=HARDWARE_ID,
        values=[KeyValue(key=str(k), value=_value_str(v)) for k, v in (values or {}).items()],
    )
    return resolve('diagnostic_msgs/msg/DiagnosticArray')(header=header(resolve, t, ''), status=[status])


def nis(T: Resolver, t: float, value: float, rows: int, gated: bool) -> Any:
    """/slip_ukf/nis: geometry_msgs/Vector3Stamped (x NIS, y measured rows, z 1 if gated)."""
    return T('geometry_msgs/msg/Vector3Stamped')(
        header=header(T, t, ''), vector=_vector3(T, value, float(rows), 1.0 if gated else 0.0))


def measured_joint_states(
    resolve: Resolver, t: float, omega2: Any, torso: float | None = None, joints: Sequence[str] = WHEEL_JOINTS
) -> Any:
    """/joint_states: wheel speeds in velocity; with a torso joint, position = [nan, nan, z] and
    velocity = [ω_L, ω_R, nan] (JointState wants one entry per name or none; NaN = not measured).
    ``joints``: the (left, right) wheel joint names."""
    w = _f64(omega2, 2)
    if torso is None:
        return joint_state(resolve, t, tuple(joints), velocity=w)
    nan = float('nan')
    return joint_state(
        resolve, t, (*joints, TORSO_JOINT), position=(nan, nan, float(torso)), velocity=(*w, nan)
    )


def slip_estimate(resolve: Resolver, t: float, i2: Any, var2: Any, joints: Sequence[str] = WHEEL_JOINTS) -> Any:
    """/slip_ukf/slip: position = [i_L, i_R], velocity = [σ²_L, σ²_R]."""
    return joint_state(resolve, t, tuple(joints), position=_f64(i2, 2), velocity=_f64(var2, 2))


def true_slip(
    resolve: Resolver, t: float, i2: Any, valid2: Any = (True, True), joints: Sequence[str] = WHEEL_JOINTS
) -> Any:
    """/ground_truth/slip: only the wheels with ``valid2`` True are listed (the mask)."""
    i2 = _f64(i2, 2)
    keep = [k for k in range(2) if bool(np.asarray(valid2).reshape(-1)[k])]
    return joint_state(resolve, t, [joints[k] for k in keep], position=i2[keep])


# --------------------------------------------------------------------------- readers


def odometry_to_arrays(msg: Any) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """(t, pose3 (x, y, θ), twist2 (v, ω), pose_cov3x3) of a nav_msgs/Odometry."""
    p = msg.pose.pose
    pose3 = np.array([p.position.x, p.position.y, quaternion_to_yaw(p.orientation)])
    tw = msg.twist.twist
    twist2 = np.array([tw.linear.x, tw.angular.z], dtype=np.float64)
    cov = np.asarray(msg.pose.covariance, dtype=np.float64).reshape(6, 6)
    return stamp_to_sec(msg.header.stamp), pose3, twist2, cov[np.ix_(POSE_COV_INDEX, POSE_COV_INDEX)]


def joint_state_to_dict(msg: Any) -> dict[str, tuple[float, float, float]]:
    """{name: (position, velocity, effort)}; a field left empty reads as NaN."""
    names = list(msg.name)
    out = {}
    cols = []
    for field in (msg.position, msg.velocity, msg.effort):
        a = np.asarray(field, dtype=np.float64)
        cols.append(a if a.size == len(names) else np.full(len(names), np.nan))
    for k, n in enumerate(names):
        out[n] = (float(cols[0][k]), float(cols[1][k]), float(cols[2][k]))
    return out


def wheel_arrays(msg: Any, field: str, joints: Sequence[str] = WHEEL_JOINTS) -> np.ndarray:
    """(2,) values of ``field`` ('position'|'velocity'|'effort') for the two wheel joints
    (``joints``: left, right names), NaN where a wheel is not listed or the field is empty."""
    d = joint_state_to_dict(msg)
    k = ('position', 'velocity', 'effort').index(field)
    return np.array([d[n][k] if n in d else np.nan for n in joints])


def wrench_axle_torque(msg: Any) -> float:
    return float(msg.wrench.torque.y)


def covariance_from_array(msg: Any) -> np.ndarray:
    """(n, m) matrix of a Float64MultiArray written by :func:`covariance_array`."""
    dims = list(msg.layout.dim)
    data = np.asarray(msg.data, dtype=np.float64)
    if len(dims) != 2:
        raise ValueError(f'expected a 2-D layout, got {len(dims)} dims')
    n, m = int(dims[0].size), int(dims[1].size)
    off = int(msg.layout.data_offset)
    return data[off : off + n * m].reshape(n, m).copy()


def path_to_array(msg: Any) -> np.ndarray:
    """(N, 3) array of (x, y, θ) of a nav_msgs/Path."""
    return np.array(
        [[p.pose.position.x, p.pose.position.y, quaternion_to_yaw(p.pose.orientation)]
         for p in msg.poses],
        dtype=np.float64,
    ).reshape(-1, 3)


def diagnostics_to_dict(msg: Any) -> dict[str, dict[str, Any]]:
    """{status name: {'level': int, 'message': str, 'hardware_id': str, 'values': {k: str}}}."""
    out = {}
    for s in msg.status:
        lvl = s.level
        lvl = lvl[0] if isinstance(lvl, (bytes, bytearray)) else int(lvl)
        out[s.name] = {
            'level': lvl,
            'message': s.message,
            'hardware_id': s.hardware_id,
            'values': {kv.key: kv.value for kv in s.values},
        }
    return out
