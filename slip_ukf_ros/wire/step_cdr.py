"""The nodes' step messages as CDR bytes without rosbags dataclasses (the lock-step speed).

Building a message with the :mod:`slip_ukf_ros.wire.builders` and ``serialize_cdr`` costs
50–400 µs in Python (an Odometry ~250 µs), deserialising one 25–50 µs: at 16 messages a step
that would be most of the nodes' own time per step. Here:

- :class:`Encoder`: a message *shape* (type, strings, array lengths) is serialised once by the
  builder and rosbags; its bytes are then the template of every later message of that shape,
  whose numbers are written in place (:func:`slip_ukf_ros.wire.cdr_template.cdr_layout` says
  where, one ``struct`` per run of numbers). The first message of every shape is made both
  ways and compared byte for byte (a mismatch raises): what goes on the wire is what
  ``serialize_cdr`` of the builder's message gives, only sooner.
- :func:`decode`: Odometry, JointState and WrenchStamped read straight from little-endian CDR
  into light objects with the same attribute paths as the messages (``msg.header.stamp.sec``,
  ``msg.pose.pose.position.x``, ``msg.name``, ``msg.velocity``, ...), so the readers of
  :mod:`slip_ukf_ros.wire.readers` work on them unchanged; other types, and big-endian bytes, go
  through rosbags.

Stamps are integer nanoseconds or seconds (float) as for the builders
(:func:`~slip_ukf_ros.wire.builders.stamp_parts`); units and frames are those of the builders.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any

import numpy as np

from slip_ukf_ros.core.angles import yaw_to_quaternion
from slip_ukf_ros.wire import builders, topics
from slip_ukf_ros.wire.builders import cov6, stamp_parts, to_ns, value_str
from slip_ukf_ros.wire.cdr_template import STAMP, cdr_layout, diagnostic_array_cdr

#: numpy dtype of a CDR number -> struct code
_CODES = {
    "u1": "B",
    "i1": "b",
    "<i2": "h",
    "<u2": "H",
    "<i4": "i",
    "<u4": "I",
    "<f4": "f",
    "<i8": "q",
    "<u8": "Q",
    "<f8": "d",
}
_SIZES = {"B": 1, "b": 1, "h": 2, "H": 2, "i": 4, "I": 4, "f": 4, "q": 8, "Q": 8, "d": 8}


class Shape:
    """The bytes of one message shape with ``values`` (every number not under a ``fixed`` path
    prefix, in byte order) written in place: one ``struct.pack_into`` per run of numbers."""

    def __init__(self, reference: bytes, typestore: Any, typename: str, example: Any, fixed: tuple[str, ...] = ()):
        self.base = bytes(reference)
        slots = sorted(
            (s.offset, s) for path, s in cdr_layout(typestore, typename, example).items() if not path.startswith(fixed)
        )
        runs: list[list[Any]] = []  # [offset, format, end, n values]
        for offset, slot in slots:
            code = _CODES[slot.dtype]
            gap = offset - runs[-1][2] if runs else -1
            if runs and gap >= 0 and not any(self.base[runs[-1][2] : offset]):  # only alignment zeros between
                runs[-1][1] += "x" * gap + f"{slot.count}{code}"
            else:
                runs.append([offset, f"{slot.count}{code}", offset, 0])
            runs[-1][2] = offset + _SIZES[code] * slot.count
            runs[-1][3] += slot.count
        self.runs = [(off, struct.Struct("<" + fmt), n) for off, fmt, _, n in runs]

    def pack(self, values: Sequence[Any]) -> bytes:
        buf = bytearray(self.base)
        i = 0
        for offset, st, n in self.runs:
            st.pack_into(buf, offset, *values[i : i + n])
            i += n
        return bytes(buf)


class Encoder:
    """CDR bytes of the builders' messages; one :class:`Shape` per (type, strings, lengths) key."""

    def __init__(self, resolve: Any):
        self.T = resolve
        self.store = resolve.typestore
        self.shapes: dict[tuple, Shape] = {}
        self.diagnostics_checked = False

    def encode(
        self, typename: str, key: tuple, values: Sequence[Any], build: Callable[[], Any], fixed: tuple[str, ...] = ()
    ) -> bytes:
        """The bytes of the message ``build()`` makes, from ``values`` once ``key``'s shape is known.

        The first message of a key is serialised by rosbags; its template filled with ``values``
        must give the same bytes (else AssertionError: the values do not match the builder)."""
        shape = self.shapes.get(key)
        if shape is not None:
            return shape.pack(values)
        msg = build()
        reference = bytes(self.store.serialize_cdr(msg, typename))
        shape = Shape(reference, self.store, typename, msg, fixed)
        if shape.pack(values) != reference:
            raise AssertionError(f"{typename} {key}: the fast encoding differs from serialize_cdr")
        self.shapes[key] = shape
        return reference

    # ---- the builders of msgs, same arguments
    def odometry(
        self,
        t: float,
        pose3: Any,
        twist2: Any = (0.0, 0.0),
        pose_cov3x3: Any = None,
        twist_cov2x2: Any = None,
        frame: str = topics.ODOM_FRAME,
        child: str = topics.BASE_FRAME,
    ) -> bytes:
        """:func:`builders.odometry` (pose (x, y, θ) in m, rad; twist (v, ω) in m/s, rad/s)."""
        x, y, yaw = np.ascontiguousarray(pose3, dtype=np.float64).reshape(3).tolist()
        v, w = np.ascontiguousarray(twist2, dtype=np.float64).reshape(2).tolist()
        pc = cov6(pose_cov3x3, topics.POSE_COV_INDEX)
        tc = cov6(twist_cov2x2, topics.TWIST_COV_INDEX)
        values = (*stamp_parts(t), x, y, 0.0, *yaw_to_quaternion(yaw), *pc, v, 0.0, 0.0, 0.0, 0.0, w, *tc)
        return self.encode(
            "nav_msgs/msg/Odometry",
            ("odom", frame, child),
            values,
            lambda: builders.odometry(self.T, t, pose3, twist2, pose_cov3x3, twist_cov2x2, frame, child),
        )

    def joint_state(
        self, t: float, names: Sequence[str], position: Any = (), velocity: Any = (), effort: Any = ()
    ) -> bytes:
        """:func:`builders.joint_state` (one value per name or none in each field)."""
        names = tuple(str(n) for n in names)
        cols = [np.ascontiguousarray(a, dtype=np.float64).reshape(-1).tolist() for a in (position, velocity, effort)]
        key = ("js", names, *(len(c) for c in cols))
        return self.encode(
            "sensor_msgs/msg/JointState",
            key,
            (*stamp_parts(t), *cols[0], *cols[1], *cols[2]),
            lambda: builders.joint_state(self.T, t, names, position, velocity, effort),
        )

    def measured_joint_states(self, t: float, omega2: Any, torso: float | None, joints: Sequence[str]) -> bytes:
        """:func:`builders.measured_joint_states` (wheel speeds rad/s; the torso height m, if any)."""
        if torso is None:
            return self.joint_state(t, joints, velocity=omega2)
        w = np.ascontiguousarray(omega2, dtype=np.float64).reshape(2)
        nan = float("nan")
        return self.joint_state(t, (*joints, topics.TORSO_JOINT), position=(nan, nan, float(torso)), velocity=(*w, nan))

    def true_slip(self, t: float, i2: Any, valid2: Any, joints: Sequence[str]) -> bytes:
        """:func:`builders.true_slip`: only the wheels with a defined slip ratio are listed."""
        i2 = np.ascontiguousarray(i2, dtype=np.float64).reshape(2)
        keep = [k for k in range(2) if bool(np.asarray(valid2).reshape(-1)[k])]
        return self.joint_state(t, [joints[k] for k in keep], position=i2[keep])

    def clock(self, t: float) -> bytes:
        return self.encode("rosgraph_msgs/msg/Clock", ("clock",), stamp_parts(t), lambda: builders.clock(self.T, t))

    def wrench(self, t: float, frame: str, axle_torque: float) -> bytes:
        """:func:`builders.wrench`: torque.y = the axle torque (N·m)."""
        values = (*stamp_parts(t), 0.0, 0.0, 0.0, 0.0, float(axle_torque), 0.0)
        return self.encode(
            "geometry_msgs/msg/WrenchStamped",
            ("wrench", frame),
            values,
            lambda: builders.wrench(self.T, t, frame, axle_torque),
        )

    def wheel_torques(self, t: float, tau2: Any) -> tuple[bytes, bytes]:
        tl, tr = np.ascontiguousarray(tau2, dtype=np.float64).reshape(2).tolist()
        return self.wrench(t, topics.WHEEL_FRAMES[0], tl), self.wrench(t, topics.WHEEL_FRAMES[1], tr)

    def covariance_array(self, P: Any) -> bytes:
        """:func:`builders.covariance_array` of a square ``P``."""
        P = np.asarray(P, dtype=np.float64)
        return self.encode(
            "std_msgs/msg/Float64MultiArray",
            ("cov", P.shape),
            P.reshape(-1).tolist(),
            lambda: builders.covariance_array(self.T, P),
            fixed=("layout",),
        )

    def nis(self, t: float, value: float, rows: int, gated: bool) -> bytes:
        values = (*stamp_parts(t), float(value), float(rows), 1.0 if gated else 0.0)
        return self.encode(
            "geometry_msgs/msg/Vector3Stamped", ("nis",), values, lambda: builders.nis(self.T, t, value, rows, gated)
        )

    def diagnostics(self, t: float, name: str, level: int, message: str, values: dict[str, Any] | None = None) -> bytes:
        """:func:`builders.diagnostics` (one status) by :func:`~slip_ukf_ros.wire.cdr_template.diagnostic_array_cdr`;
        its first message is compared with rosbags' bytes (as the bag writers do once per run)."""
        pairs = [(str(k), value_str(v)) for k, v in (values or {}).items()]
        data = diagnostic_array_cdr(to_ns(t), "", [(int(level), name, message, topics.HARDWARE_ID, pairs)])
        if not self.diagnostics_checked:
            reference = self.store.serialize_cdr(
                builders.diagnostics(self.T, t, name, level, message, values), "diagnostic_msgs/msg/DiagnosticArray"
            )
            if bytes(reference) != data:
                raise AssertionError(f"diagnostics {name} {message}: the fast encoding differs from serialize_cdr")
            self.diagnostics_checked = True
        return data


# --------------------------------------------------------------------------- decoding


class CdrReader:
    """Cursor over the little-endian CDR bytes of a stamped message (alignment relative to the body
    after the 4-byte encapsulation header), starting after the header's stamp."""

    def __init__(self, raw: bytes | memoryview):
        self.raw, self.off = raw, 12  # after the encapsulation header and the header's stamp

    def stamp_ns(self) -> int:
        """The header's stamp in integer nanoseconds."""
        sec, nanosec = STAMP.unpack_from(self.raw, 4)
        return sec * 1_000_000_000 + nanosec

    def u32(self) -> int:
        self.off += -(self.off - 4) % 4
        (n,) = struct.unpack_from("<I", self.raw, self.off)
        self.off += 4
        return n

    def string(self) -> str:
        n = self.u32()
        s = self.raw[self.off : self.off + n - 1].decode()
        self.off += n
        return s

    def skip(self, n: int) -> None:
        """Skip ``n`` strings."""
        for _ in range(n):
            self.off += -(self.off - 4) % 4
            (size,) = struct.unpack_from("<I", self.raw, self.off)
            self.off += 4 + size

    def f64s(self, n: int) -> tuple[float, ...]:
        if n:  # an empty sequence has no alignment of its elements
            self.off += -(self.off - 4) % 8
        v = struct.unpack_from(f"<{n}d", self.raw, self.off)
        self.off += 8 * n
        return v

    def header(self) -> SimpleNamespace:
        sec, nanosec = STAMP.unpack_from(self.raw, 4)
        return SimpleNamespace(stamp=SimpleNamespace(sec=sec, nanosec=nanosec), frame_id=self.string())


def _xyz(v: Sequence[float]) -> SimpleNamespace:
    return SimpleNamespace(x=v[0], y=v[1], z=v[2])


def _odometry(r: CdrReader) -> SimpleNamespace:
    header, child = r.header(), r.string()
    v = r.f64s(85)  # position 3, orientation 4, covariance 36, linear 3, angular 3, covariance 36
    pose = SimpleNamespace(position=_xyz(v[0:3]), orientation=SimpleNamespace(x=v[3], y=v[4], z=v[5], w=v[6]))
    twist = SimpleNamespace(linear=_xyz(v[43:46]), angular=_xyz(v[46:49]))
    return SimpleNamespace(
        header=header,
        child_frame_id=child,
        pose=SimpleNamespace(pose=pose, covariance=np.array(v[7:43])),
        twist=SimpleNamespace(twist=twist, covariance=np.array(v[49:85])),
    )


def _joint_state(r: CdrReader) -> SimpleNamespace:
    header = r.header()
    names = [r.string() for _ in range(r.u32())]
    cols = [np.array(r.f64s(r.u32())) for _ in range(3)]
    return SimpleNamespace(header=header, name=names, position=cols[0], velocity=cols[1], effort=cols[2])


def _wrench(r: CdrReader) -> SimpleNamespace:
    header = r.header()
    v = r.f64s(6)
    return SimpleNamespace(header=header, wrench=SimpleNamespace(force=_xyz(v[0:3]), torque=_xyz(v[3:6])))


_DECODERS = {
    "nav_msgs/msg/Odometry": _odometry,
    "sensor_msgs/msg/JointState": _joint_state,
    "geometry_msgs/msg/WrenchStamped": _wrench,
}


def decoder(typestore: Any, typename: str) -> Callable[[bytes], Any]:
    """``raw -> message`` for ``typename``: the light reader above where there is one (little
    endian; big-endian bytes through rosbags), else rosbags' ``deserialize_cdr``."""
    deser = typestore.deserialize_cdr
    fast = _DECODERS.get(typename)
    if fast is None:
        return lambda raw: deser(raw, typename)

    def decode(raw: bytes) -> Any:
        return fast(CdrReader(raw)) if raw[1] == 1 else deser(raw, typename)

    return decode


# --------------------------------------------------------------------------- message ends (recorder)


def _end_header(r: CdrReader, f64s: int = 0) -> int:
    r.skip(1)
    r.f64s(f64s)
    return r.off


def _end_odometry(r: CdrReader) -> int:
    r.skip(2)
    r.f64s(85)
    return r.off


def _end_joint_state(r: CdrReader) -> int:
    r.skip(1)
    r.skip(r.u32())
    for _ in range(3):
        r.f64s(r.u32())
    return r.off


def _end_float64_multi_array(r: CdrReader) -> int:
    r.off = 4
    for _ in range(r.u32()):
        r.skip(1)
        r.u32(), r.u32()
    r.u32()
    r.f64s(r.u32())
    return r.off


def _end_diagnostic_array(r: CdrReader) -> int:
    r.skip(1)
    for _ in range(r.u32()):
        r.off += 1  # level (byte)
        r.skip(3)  # name, message, hardware_id
        r.skip(2 * r.u32())  # the key/value pairs
    return r.off


_ENDS: dict[str, Callable[[CdrReader], int]] = {
    "nav_msgs/msg/Odometry": _end_odometry,
    "sensor_msgs/msg/JointState": _end_joint_state,
    "geometry_msgs/msg/WrenchStamped": lambda r: _end_header(r, 6),
    "geometry_msgs/msg/Vector3Stamped": lambda r: _end_header(r, 3),
    "rosgraph_msgs/msg/Clock": lambda r: 12,
    "std_msgs/msg/Float64MultiArray": _end_float64_multi_array,
    "diagnostic_msgs/msg/DiagnosticArray": _end_diagnostic_array,
}


def cdr_end(raw: bytes, typename: str) -> int | None:
    """The byte length the little-endian CDR message ``raw`` really uses (the ``end`` of
    :func:`slip_ukf_ros.bag.reader.decode_cdr`, header included) by walking its lengths only;
    None for another type, big-endian or bytes too short (rosbags then decodes them)."""
    walk = _ENDS.get(typename)
    if walk is None or len(raw) < 12 or raw[1] != 1:
        return None
    try:
        end = walk(CdrReader(raw))
    except struct.error:
        return None
    return end if end <= len(raw) else None
