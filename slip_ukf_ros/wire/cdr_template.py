"""Fixed-layout CDR byte templates: serialise many messages of one shape with numpy fills.

A run's messages of one topic have the same shape at every step (same strings, same array
lengths): only numbers change. :func:`cdr_layout` walks one message with the typestore's field
definitions and returns where each number sits in its little-endian CDR bytes (offsets count
the 4-byte encapsulation header; alignment is relative to the body, as rosbags and rclpy
serialise). :class:`Template` copies the serialised example into an ``(N, size)`` byte array
and writes one field for all N rows at once; row k's bytes are then what
``typestore.serialize_cdr`` gives for the message of row k (:meth:`Template.check` verifies
this for one row against rosbags every time a template is made, and the tests for whole files).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

#: CDR primitive -> little-endian numpy dtype
PRIMITIVES: dict[str, str] = {
    "bool": "u1",
    "byte": "u1",
    "char": "u1",
    "int8": "i1",
    "uint8": "u1",
    "int16": "<i2",
    "uint16": "<u2",
    "int32": "<i4",
    "uint32": "<u4",
    "float32": "<f4",
    "int64": "<i8",
    "uint64": "<u8",
    "float64": "<f8",
}
ENCAPSULATION_BYTES = 4  # CDR encapsulation header bytes before the body


@dataclass(frozen=True)
class Slot:
    """Where a number (or a fixed run of ``count`` numbers) sits: byte ``offset``, ``dtype``."""

    offset: int
    dtype: str
    count: int = 1


def _align(pos: int, size: int) -> int:
    return pos + (-pos) % size


class _Walker:
    """Computes slot offsets of one concrete message (a rosbags dataclass)."""

    def __init__(self, typestore: Any):
        self.fielddefs = typestore.fielddefs
        self.slots: dict[str, Slot] = {}
        self.pos = 0  # body offset

    def message(self, typename: str, msg: Any, prefix: str) -> None:
        for name, desc in self.fielddefs[typename][1]:
            self.field(desc, getattr(msg, name), f"{prefix}{name}")

    def field(self, desc: tuple, value: Any, path: str) -> None:
        from rosbags.interfaces import Nodetype

        kind, rest = desc
        if kind == Nodetype.NAME:
            self.message(rest, value, f"{path}.")
        elif kind == Nodetype.BASE:
            self.base(rest[0], value, path)
        elif kind in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            if kind == Nodetype.SEQUENCE:
                self.pos = _align(self.pos, 4) + 4
            (ekind, erest), _ = rest
            if ekind == Nodetype.BASE and erest[0] in PRIMITIVES:
                count = len(value)
                if count:
                    dtype = PRIMITIVES[erest[0]]
                    size = np.dtype(dtype).itemsize
                    self.pos = _align(self.pos, size)
                    self.slots[path] = Slot(ENCAPSULATION_BYTES + self.pos, dtype, count)
                    self.pos += size * count
            else:
                for k, item in enumerate(value):
                    self.field((ekind, erest), item, f"{path}[{k}]")
        else:
            raise TypeError(f"{path}: field kind {kind} has no fixed layout")

    def base(self, prim: str, value: Any, path: str) -> None:
        if prim == "string":
            self.pos = _align(self.pos, 4) + 4 + len(value.encode()) + 1
            return
        dtype = PRIMITIVES[prim]
        size = np.dtype(dtype).itemsize
        self.pos = _align(self.pos, size)
        self.slots[path] = Slot(ENCAPSULATION_BYTES + self.pos, dtype)
        self.pos += size


def cdr_layout(typestore: Any, typename: str, msg: Any) -> dict[str, Slot]:
    """{'header.stamp.sec': Slot, 'pose.covariance': Slot(count=36), …} of ``msg``'s CDR bytes."""
    walker = _Walker(typestore)
    walker.message(typename, msg, "")
    return walker.slots


class Template:
    """N messages shaped like ``example``; fill numeric fields per column, then take the bytes."""

    def __init__(self, typestore: Any, typename: str, example: Any, rows: int):
        self.typename = typename
        self.example = bytes(typestore.serialize_cdr(example, typename))
        self.slots = cdr_layout(typestore, typename, example)
        self.buf = np.tile(np.frombuffer(self.example, dtype=np.uint8), (rows, 1))

    @property
    def rows(self) -> int:
        return len(self.buf)

    def fill(self, path: str, values: Any) -> None:
        """Set field ``path`` of every row: ``values`` ``(N,)`` or ``(N, count)``."""
        slot = self.slots[path]
        size = np.dtype(slot.dtype).itemsize * slot.count
        col = np.ascontiguousarray(values, dtype=slot.dtype).reshape(self.rows, slot.count)
        self.buf[:, slot.offset : slot.offset + size] = col.view(np.uint8).reshape(self.rows, size)

    def fill_stamp(self, path: str, t_ns: np.ndarray) -> None:
        """builtin_interfaces/Time field ``path`` from integer nanoseconds (msgs.stamp's split)."""
        sec, nanosec = np.divmod(np.asarray(t_ns, dtype=np.int64), 1_000_000_000)
        self.fill(f"{path}.sec", sec)
        self.fill(f"{path}.nanosec", nanosec)

    def row(self, k: int) -> bytes:
        return self.buf[k].tobytes()

    def rows_bytes(self) -> list[bytes]:
        """Every row's bytes, in row order."""
        return [r.tobytes() for r in self.buf]

    def check(self, typestore: Any, k: int, msg: Any) -> None:
        """Raise if row ``k`` differs from rosbags' serialisation of ``msg`` (a layout bug)."""
        expected = bytes(typestore.serialize_cdr(msg, self.typename))
        if self.row(k) != expected:
            raise AssertionError(f"{self.typename}: template row {k} differs from serialize_cdr")


#: builtin_interfaces/Time in CDR: int32 sec, uint32 nanosec
STAMP = struct.Struct("<iI")
_PAD = (b"", b"\0", b"\0\0", b"\0\0\0")


def put_u32(out: bytearray, value: int) -> None:
    """Append a CDR uint32 to ``out`` (encapsulation header included: the body starts at 4)."""
    out += _PAD[-len(out) % 4]
    out += value.to_bytes(4, "little")


def put_string(out: bytearray, text: str) -> int:
    """Append a CDR string (uint32 length with the terminating NUL, the UTF-8 bytes, NUL);
    returns the offset of its first byte of text in ``out``."""
    data = text.encode()
    out += _PAD[-len(out) % 4]
    out += (len(data) + 1).to_bytes(4, "little")
    start = len(out)
    out += data
    out += b"\0"
    return start


#: one DiagnosticStatus: (level, name, message, hardware_id, [(key, value), …])
StatusRow = tuple[int, str, str, str, list[tuple[str, str]]]


def diagnostic_array_cdr(
    stamp_ns: int, frame_id: str, statuses: list[StatusRow], value_offsets: list[int] | None = None
) -> bytes:
    """CDR of a diagnostic_msgs/DiagnosticArray: header (``stamp_ns``, ``frame_id``) and statuses
    ``(level, name, message, hardware_id, [(key, value), …])``; equal to rosbags' serialize_cdr
    of the same message (tested, and checked once per run by the writers). Alignment is relative
    to the body, which starts after the 4-byte encapsulation header: a multiple of 4 either way.
    ``value_offsets``, if given, gets the byte offset of every value string's text, in order (a
    template's fields: :func:`slip_ukf_ros.wire.status_rows.status_rows`)."""
    out = bytearray(b"\x00\x01\x00\x00")
    out += STAMP.pack(*divmod(int(stamp_ns), 1_000_000_000))
    put_string(out, frame_id)
    put_u32(out, len(statuses))
    for level, name, message, hardware_id, values in statuses:
        out.append(level)
        put_string(out, name)
        put_string(out, message)
        put_string(out, hardware_id)
        put_u32(out, len(values))
        for key, value in values:
            put_string(out, key)
            start = put_string(out, value)
            if value_offsets is not None:
                value_offsets.append(start)
    return bytes(out)
