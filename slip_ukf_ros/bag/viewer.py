"""Messages a viewer understands (Foxglove, RViz), derived from the time series of a run.

Pure functions: the time series in (:class:`Track`), pre-serialised CDR messages out
(:data:`ViewerMessage` = ``(topic, msgtype, log time ns, bytes)``) with their schemas
(:func:`schemas`) and offered QoS (:data:`LATCHED`), so any MCAP writer can take them. Topics
(:data:`VIEWER_TOPICS`; frames after REP-105, units SI, angles in radians):

``/tf`` (tf2_msgs/TFMessage), one message per step k stamped t_k:
    ``odom`` → ``base_link``: the estimated pose (x̂, ŷ, θ̂) (z = 0, the pose of ``/slip_ukf/odom``);
    ``odom`` → ``base_link_true``: the true pose (``/ground_truth/odom``), when known;
    ``base_link`` → ``wheel_left_link`` / ``wheel_right_link``: the URDF joint origin turned about
    the joint axis by the wheel angle φ = ∫ω̂ dt (estimated wheel speeds, rectangle rule from 0).
``/tf_static`` (TFMessage, transient local): the URDF's other joints at position 0, stamped t_0.
``/robot_description`` (std_msgs/String, transient local): the URDF text.
``/slip_ukf/path``, ``/ground_truth/path`` (nav_msgs/Path in ``odom``): the estimated and true
    path so far, one message every :data:`PATH_PERIOD` s with a pose every
    :data:`PATH_POSE_PERIOD` s (and the current one).
``/slip_ukf/slip_bounds`` (sensor_msgs/JointState): the ±2σ band of the slip estimate, one per
    step: names ``wheel_left_joint_lower``, ``..._upper``, ``wheel_right_joint_lower``, ``..._upper``,
    position = î ∓ 2σ (a plot cannot add two fields of ``/slip_ukf/slip``).

Steps whose estimate is not finite get no ``/tf`` and no path pose (a viewer rejects NaN).
Serialisation goes through byte templates (:class:`_Template`): one message of each layout is
serialised by rosbags' typestore with sentinel values, the offsets of its float64 fields and
stamps are found, and every step's bytes are that template with its numbers written in (~100x
faster than ``serialize_cdr`` per message; the layout is checked against rosbags on creation).
"""

from __future__ import annotations

import math
import struct
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from slip_ukf_ros.bag.track import Track
from slip_ukf_ros.wire import msgs

ViewerMessage = tuple[str, str, int, bytes]  # topic, msgtype, log time (ns), CDR bytes

TF_TYPE = "tf2_msgs/msg/TFMessage"
VIEWER_TOPICS = msgs.VIEWER_TOPICS
LATCHED = msgs.VIEWER_LATCHED
TRUE_BASE_FRAME = "base_link_true"
PATH_PERIOD = 0.5  # s between path messages (2 Hz)
PATH_POSE_PERIOD = 0.2  # s between the poses of a path
BOUND_SIGMAS = 2.0  # half-width of /slip_ukf/slip_bounds in standard deviations
BOUND_NAMES: tuple[str, ...] = tuple(f"{j}_{side}" for j in msgs.WHEEL_JOINTS for side in ("lower", "upper"))


@dataclass(frozen=True)
class Joint:
    """One URDF joint: origin translation (m) and rotation (quaternion x, y, z, w), axis."""

    name: str
    kind: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    quat: tuple[float, float, float, float]
    axis: tuple[float, float, float]


# --------------------------------------------------------------------------- URDF


def rpy_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the URDF rotation R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
        cr * cp * cy + sr * sp * sy,
    )


def urdf_joints(urdf_text: str) -> list[Joint]:
    """The joints of a URDF, in file order (origin and axis defaults as the URDF spec says)."""

    def floats(elem: Any, attr: str, default: str) -> tuple[float, ...]:
        return tuple(float(v) for v in (elem.get(attr, default) if elem is not None else default).split())

    out = []
    for j in ET.fromstring(urdf_text).iter("joint"):
        origin = j.find("origin")
        xyz = floats(origin, "xyz", "0 0 0")
        out.append(
            Joint(
                name=j.get("name", ""),
                kind=j.get("type", ""),
                parent=j.find("parent").get("link"),
                child=j.find("child").get("link"),
                xyz=(xyz[0], xyz[1], xyz[2]),
                quat=rpy_to_quaternion(*floats(origin, "rpy", "0 0 0")),
                axis=floats(j.find("axis"), "xyz", "1 0 0"),
            )
        )
    return out


def _quat_mul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product of (..., 4) quaternions (x, y, z, w)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def joint_rotation(joint: Joint, angle: np.ndarray) -> np.ndarray:
    """(N, 4) rotations of a revolute/continuous joint at ``angle`` (N,) rad: origin ⊗ axis-angle."""
    axis = np.asarray(joint.axis, dtype=np.float64)
    axis = axis / np.linalg.norm(axis)
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    turn = np.concatenate([np.sin(half)[:, None] * axis, np.cos(half)[:, None]], axis=1)
    return _quat_mul(np.broadcast_to(np.asarray(joint.quat), turn.shape), turn)


def wheel_angles(t_ns: np.ndarray, wheel_speed: np.ndarray) -> np.ndarray:
    """(N, 2) wheel angles φ_k = Σ_{j<k} ω_j (t_{j+1} − t_j), rad (φ_0 = 0; NaN speeds count 0)."""
    w = np.nan_to_num(np.asarray(wheel_speed, dtype=np.float64).reshape(-1, 2))
    dt = np.diff(np.asarray(t_ns, dtype=np.int64)) * 1e-9
    return np.concatenate([np.zeros((1, 2)), np.cumsum(w[:-1] * dt[:, None], axis=0)])


# --------------------------------------------------------------------------- builders (any resolver)


def transform_stamped(
    resolve: msgs.Resolver, stamp: Any, parent: str, child: str, xyz: Sequence[float], quat: Sequence[float]
) -> Any:
    """geometry_msgs/TransformStamped ``parent`` → ``child`` (translation m, quaternion x, y, z, w)."""
    V, Q = resolve("geometry_msgs/msg/Vector3"), resolve("geometry_msgs/msg/Quaternion")
    return resolve("geometry_msgs/msg/TransformStamped")(
        header=resolve("std_msgs/msg/Header")(stamp=stamp, frame_id=parent),
        child_frame_id=child,
        transform=resolve("geometry_msgs/msg/Transform")(
            translation=V(x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2])),
            rotation=Q(x=float(quat[0]), y=float(quat[1]), z=float(quat[2]), w=float(quat[3])),
        ),
    )


def base_transform(
    resolve: msgs.Resolver,
    stamp: Any,
    pose3: Sequence[float],
    child: str = msgs.BASE_FRAME,
    parent: str = msgs.ODOM_FRAME,
) -> Any:
    """``odom`` → ``child`` for a planar pose (x, y, θ): the pose of an Odometry, z = 0."""
    return transform_stamped(resolve, stamp, parent, child, (pose3[0], pose3[1], 0.0), msgs.yaw_to_quaternion(pose3[2]))


def static_transforms(resolve: msgs.Resolver, stamp: Any, joints: Sequence[Joint], moving: Sequence[str]) -> Any:
    """TFMessage of every joint not in ``moving``, at its origin (joint position 0)."""
    return resolve(TF_TYPE)(
        transforms=[
            transform_stamped(resolve, stamp, j.parent, j.child, j.xyz, j.quat) for j in joints if j.name not in moving
        ]
    )


def wheel_joints(joints: Sequence[Joint]) -> list[Joint]:
    """The two wheel joints (:data:`msgs.WHEEL_JOINTS`) of a URDF, left first."""
    by_name = {j.name: j for j in joints}
    missing = [n for n in msgs.WHEEL_JOINTS if n not in by_name]
    if missing:
        raise ValueError(f"URDF has no joint {missing[0]}")
    return [by_name[n] for n in msgs.WHEEL_JOINTS]


# --------------------------------------------------------------------------- byte templates

_STAMP_SENTINEL = (0x5A5A5A5A, 0x3A5A5A5A)  # (sec, nanosec): valid values, a pattern nothing else has


def _sentinel(k: int) -> float:
    """A float64 that cannot come from the message's other bytes (tiny, distinct, negative)."""
    return -(k + 1) * 2.0**-1000


def _ns_to_stamp_bytes(t_ns: np.ndarray) -> np.ndarray:
    """(N, 8) little-endian (int32 sec, uint32 nanosec) of integer nanoseconds."""
    sec, nsec = np.divmod(np.asarray(t_ns, dtype=np.int64), 1_000_000_000)
    out = np.empty((len(sec), 2), dtype="<u4")
    out[:, 0] = sec.astype("<i4").view("<u4")
    out[:, 1] = nsec
    return out.view(np.uint8).reshape(-1, 8)


class _Template:
    """CDR bytes of a fixed-layout message with ``n`` float64 fields and its stamps at known offsets.

    ``build(values, stamp)`` makes the rosbags message from ``n`` floats and a Time; it is called
    once with sentinels to find where each float and every stamp lands in the bytes.
    """

    def __init__(self, msgtype: str, n: int, build: Callable[[Sequence[float], Any], Any]):
        resolve = msgs.rosbags_resolver()
        self.msgtype, self.n, self._build = msgtype, n, build
        stamp = resolve("builtin_interfaces/msg/Time")(sec=_STAMP_SENTINEL[0], nanosec=_STAMP_SENTINEL[1])
        data = bytes(resolve.typestore.serialize_cdr(build([_sentinel(k) for k in range(n)], stamp), msgtype))
        self.base = np.frombuffer(data, dtype=np.uint8)
        self.float_at = []
        for k in range(n):
            pattern = struct.pack("<d", _sentinel(k))
            at = data.find(pattern)
            if at < 0 or data.find(pattern, at + 1) >= 0:
                raise RuntimeError(f"{msgtype} template: float {k} not found exactly once")
            self.float_at.append(at)
        pattern, self.stamp_at = struct.pack("<II", *_STAMP_SENTINEL), []
        at = data.find(pattern)
        while at >= 0:
            self.stamp_at.append(at)
            at = data.find(pattern, at + 1)

    def rows(self, values: np.ndarray, t_ns: np.ndarray) -> np.ndarray:
        """(N, size) uint8: row i is the message of ``values[i]`` (n floats) stamped ``t_ns[i]``."""
        values = np.ascontiguousarray(values, dtype="<f8").reshape(len(t_ns), self.n)
        out = np.tile(self.base, (len(t_ns), 1))
        vb = values.view(np.uint8).reshape(len(t_ns), self.n, 8)
        for k, at in enumerate(self.float_at):
            out[:, at : at + 8] = vb[:, k]
        sb = _ns_to_stamp_bytes(t_ns)
        for at in self.stamp_at:
            out[:, at : at + 8] = sb
        return out

    def check(self, values: Sequence[float], t_ns: int) -> None:
        """Raise unless the template gives rosbags' bytes for one message (layout assumption)."""
        resolve = msgs.rosbags_resolver()
        sec, nsec = divmod(int(t_ns), 1_000_000_000)
        ref = bytes(
            resolve.typestore.serialize_cdr(
                self._build(list(values), resolve("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)), self.msgtype
            )
        )
        if self.rows(np.asarray([values]), np.asarray([t_ns])).tobytes() != ref:
            raise RuntimeError(f"{self.msgtype} template differs from rosbags serialisation")


def _split(rows: np.ndarray) -> list[bytes]:
    blob = rows.tobytes()
    size = rows.shape[1]
    return [blob[i * size : (i + 1) * size] for i in range(rows.shape[0])]


def _tf_template(frames: Sequence[tuple[str, str]]) -> _Template:
    """TFMessage of ``frames`` (parent, child) pairs; 7 floats each (x, y, z, qx, qy, qz, qw)."""
    resolve = msgs.rosbags_resolver()

    def build(v: Sequence[float], stamp: Any) -> Any:
        return resolve(TF_TYPE)(
            transforms=[
                transform_stamped(resolve, stamp, p, c, v[7 * i : 7 * i + 3], v[7 * i + 3 : 7 * i + 7])
                for i, (p, c) in enumerate(frames)
            ]
        )

    return _Template(TF_TYPE, 7 * len(frames), build)


def _path_templates() -> tuple[_Template, _Template]:
    """(the empty Path in ``odom``; one of its PoseStamped elements in ``odom``, 7 floats each).

    A Path of n poses is the empty one with n in its last 4 bytes (the sequence length) followed
    by n elements: checked here against rosbags for 1 and 3 poses (the padding repeats).
    """
    resolve = msgs.rosbags_resolver()
    P, Pose = resolve("geometry_msgs/msg/Point"), resolve("geometry_msgs/msg/Pose")
    Q, PS = resolve("geometry_msgs/msg/Quaternion"), resolve("geometry_msgs/msg/PoseStamped")

    def element(v: Sequence[float], stamp: Any) -> Any:
        return PS(
            header=resolve("std_msgs/msg/Header")(stamp=stamp, frame_id=msgs.ODOM_FRAME),
            pose=Pose(position=P(x=v[0], y=v[1], z=v[2]), orientation=Q(x=v[3], y=v[4], z=v[5], w=v[6])),
        )

    def path(v: Sequence[float], stamp: Any) -> Any:
        poses = [element(v[7 * i : 7 * i + 7], stamp) for i in range(len(v) // 7)]
        header = resolve("std_msgs/msg/Header")(stamp=stamp, frame_id=msgs.ODOM_FRAME)
        return resolve("nav_msgs/msg/Path")(header=header, poses=poses)

    empty, one = _Template("nav_msgs/msg/Path", 0, path), _Template("nav_msgs/msg/Path", 7, path)
    cut = len(empty.base)
    elem = _Template.__new__(_Template)  # the bytes of `one` after the empty path's
    elem.msgtype, elem.n, elem._build = "geometry_msgs/msg/PoseStamped", 7, element
    elem.base = one.base[cut:]
    elem.float_at = [at - cut for at in one.float_at]
    elem.stamp_at = [at - cut for at in one.stamp_at if at >= cut]
    v3 = np.arange(21, dtype=np.float64)
    t35 = resolve("builtin_interfaces/msg/Time")(sec=3, nanosec=5)
    ref = bytes(resolve.typestore.serialize_cdr(path(list(v3), t35), "nav_msgs/msg/Path"))
    mine = _path_bytes(empty, elem.rows(v3.reshape(3, 7), np.full(3, 3_000_000_005)).tobytes(), 3, 3_000_000_005)
    if mine != ref:
        raise RuntimeError("nav_msgs/Path template differs from rosbags serialisation")
    return empty, elem


def _path_bytes(empty: _Template, elements: bytes, n: int, t_ns: int) -> bytes:
    """A Path stamped ``t_ns`` with ``n`` pre-serialised ``elements``."""
    head = empty.rows(np.zeros((1, 0)), np.asarray([t_ns]))[0]
    head[-4:] = np.frombuffer(struct.pack("<I", n), dtype=np.uint8)
    return head.tobytes() + elements


def _first_per_period(t: np.ndarray, ok: np.ndarray, period: float) -> np.ndarray:
    """Mask of the first ``ok`` step of each ``period``-long bin of ``t`` (from the first ok step)."""
    mask = np.zeros(len(t), dtype=bool)
    okk = np.flatnonzero(ok)
    if okk.size:
        bins = np.floor((t[okk] - t[okk[0]]) / period + 1e-9)
        mask[okk[np.r_[True, bins[1:] != bins[:-1]]]] = True
    return mask


# --------------------------------------------------------------------------- the messages of a run


def tf_messages(track: Track, joints: Sequence[Joint], ok: np.ndarray, t_ns: np.ndarray) -> list[ViewerMessage]:
    """/tf at every step with a finite estimate: base, true base (if known), both wheels."""
    left, right = wheel_joints(joints)
    frames = [(msgs.ODOM_FRAME, msgs.BASE_FRAME)]
    blocks = [track.pose[ok]]
    if track.pose_true is not None:
        frames.append((msgs.ODOM_FRAME, TRUE_BASE_FRAME))
        blocks.append(np.nan_to_num(track.pose_true[ok]))
    phi = wheel_angles(track.t_ns, track.wheel_speed)[ok]
    for k, j in enumerate((left, right)):
        frames.append((j.parent, j.child))
        blocks.append(np.concatenate([np.tile(j.xyz, (len(phi), 1)), joint_rotation(j, phi[:, k])], axis=1))
    template = _tf_template(frames)
    values = np.concatenate(blocks, axis=1)
    if len(values):
        template.check(values[0], int(t_ns[ok][0]))
    rows = template.rows(values, t_ns[ok])
    return [("/tf", TF_TYPE, int(t), b) for t, b in zip(t_ns[ok], _split(rows), strict=True)]


def path_messages(topic: str, t: np.ndarray, pose7: np.ndarray, t_ns: np.ndarray) -> list[ViewerMessage]:
    """``topic`` every :data:`PATH_PERIOD` and at the last step: the path so far, a pose every
    :data:`PATH_POSE_PERIOD` and the current one (steps with a non-finite pose are left out)."""
    ok = np.all(np.isfinite(pose7), axis=1)
    if not ok.any():
        return []
    empty, elem = _path_templates()
    kept = np.flatnonzero(_first_per_period(t, ok, PATH_POSE_PERIOD))
    poses = elem.rows(pose7[kept], t_ns[kept])
    size = poses.shape[1]
    blob = poses.tobytes()
    when = _first_per_period(t, ok, PATH_PERIOD)
    when[np.flatnonzero(ok)[-1]] = True
    out = []
    for k in np.flatnonzero(when):
        n = int(np.searchsorted(kept, k, side="right"))  # kept poses up to step k
        body = blob[: n * size]
        if kept[n - 1] != k:
            body += elem.rows(pose7[[k]], t_ns[[k]]).tobytes()
            n += 1
        out.append((topic, VIEWER_TOPICS[topic], int(t_ns[k]), _path_bytes(empty, body, n, int(t_ns[k]))))
    return out


def bounds_messages(track: Track, t_ns: np.ndarray) -> list[ViewerMessage]:
    """/slip_ukf/slip_bounds at every step with a finite slip estimate: î ∓ 2σ per wheel."""
    if track.slip is None or track.slip_var is None:
        return []
    i, sd = np.asarray(track.slip, dtype=np.float64), np.sqrt(np.maximum(track.slip_var, 0.0))
    values = np.stack(
        [
            i[:, 0] - BOUND_SIGMAS * sd[:, 0],
            i[:, 0] + BOUND_SIGMAS * sd[:, 0],
            i[:, 1] - BOUND_SIGMAS * sd[:, 1],
            i[:, 1] + BOUND_SIGMAS * sd[:, 1],
        ],
        axis=1,
    )
    ok = np.all(np.isfinite(values), axis=1)
    resolve = msgs.rosbags_resolver()
    template = _Template(
        "sensor_msgs/msg/JointState",
        4,
        lambda v, stamp: resolve("sensor_msgs/msg/JointState")(
            header=resolve("std_msgs/msg/Header")(stamp=stamp, frame_id=""),
            name=list(BOUND_NAMES),
            position=np.asarray(v, dtype=np.float64),
            velocity=np.zeros(0),
            effort=np.zeros(0),
        ),
    )
    rows = template.rows(values[ok], t_ns[ok])
    return [
        ("/slip_ukf/slip_bounds", VIEWER_TOPICS["/slip_ukf/slip_bounds"], int(t), b)
        for t, b in zip(t_ns[ok], _split(rows), strict=True)
    ]


def latched_messages(urdf_text: str, t0_ns: int) -> list[ViewerMessage]:
    """/robot_description (the URDF) and /tf_static (its joints but the wheels), stamped t_0."""
    resolve = msgs.rosbags_resolver()
    ser = resolve.typestore.serialize_cdr
    sec, nsec = divmod(int(t0_ns), 1_000_000_000)
    stamp = resolve("builtin_interfaces/msg/Time")(sec=sec, nanosec=nsec)
    static = static_transforms(resolve, stamp, urdf_joints(urdf_text), msgs.WHEEL_JOINTS)
    return [
        (
            "/robot_description",
            VIEWER_TOPICS["/robot_description"],
            int(t0_ns),
            bytes(ser(resolve("std_msgs/msg/String")(data=urdf_text), VIEWER_TOPICS["/robot_description"])),
        ),
        ("/tf_static", TF_TYPE, int(t0_ns), bytes(ser(static, TF_TYPE))),
    ]


def viewer_messages(track: Track, urdf_text: str) -> list[ViewerMessage]:
    """Every viewer message of a run (see the module docstring), sorted by log time."""
    t_ns = np.asarray(track.t_ns, dtype=np.int64)
    if t_ns.size == 0:
        return []
    t = t_ns * 1e-9
    ok = np.all(np.isfinite(track.pose), axis=1)
    out = latched_messages(urdf_text, int(t_ns[0])) + tf_messages(track, urdf_joints(urdf_text), ok, t_ns)
    out += path_messages("/slip_ukf/path", t, track.pose, t_ns)
    if track.pose_true is not None:
        out += path_messages("/ground_truth/path", t, track.pose_true, t_ns)
    out += bounds_messages(track, t_ns)
    out.sort(key=lambda m: m[2])  # stable: the latched ones first at t_0
    return out


def schemas() -> dict[str, str]:
    """{msgtype: ros2msg schema text} of every viewer topic (as ``ros2 bag record`` writes it)."""
    store = msgs.rosbags_resolver().typestore
    return {typ: store.generate_msgdef(typ, ros_version=2)[0] for typ in sorted(set(VIEWER_TOPICS.values()))}


# --------------------------------------------------------------------------- into a bag


def urdf_text(urdf: str = "") -> str:
    """The URDF to publish: the file ``urdf`` (the shared ``urdf`` parameter) or the packaged one."""
    from slip_ukf_ros.base.resources import default_urdf_path

    return open(urdf or default_urdf_path(), encoding="utf8").read()


def add_topics(bag: Any) -> None:
    """Add the viewer topics (:data:`VIEWER_TOPICS`, :data:`LATCHED` transient local) to an open
    writer of :mod:`.writer`."""
    from slip_ukf_ros.bag.writer import qos

    for topic, typename in VIEWER_TOPICS.items():
        latched = topic in LATCHED
        bag.add_topic(topic, typename, qos_profiles=[qos(depth=1 if latched else 100, transient_local=latched)])


def write_viewer(bag: Any, track: Track | None, urdf: str = "") -> dict[str, int]:
    """Add the viewer topics to an open writer of :mod:`.writer` and write the messages of
    ``track`` (see :func:`viewer_messages`); returns {topic: messages written}."""
    add_topics(bag)
    counts = dict.fromkeys(VIEWER_TOPICS, 0)
    if track is None:
        return counts
    for topic, _typename, t_ns, data in viewer_messages(track, urdf_text(urdf)):
        bag.write(topic, t_ns, data, trusted=True)
        counts[topic] += 1
    return counts
