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

from dataclasses import dataclass
from typing import Any

import numpy as np

#: CDR primitive -> little-endian numpy dtype
PRIMITIVES: dict[str, str] = {
    'bool': 'u1', 'byte': 'u1', 'char': 'u1', 'int8': 'i1', 'uint8': 'u1',
    'int16': '<i2', 'uint16': '<u2', 'int32': '<i4', 'uint32': '<u4', 'float32': '<f4',
    'int64': '<i8', 'uint64': '<u8', 'float64': '<f8',
}
HEADER = 4  # CDR encapsulation header bytes before the body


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
            self.field(desc, getattr(msg, name), f'{prefix}{name}')

    def field(self, desc: tuple, value: Any, path: str) -> None:
        from rosbags.interfaces import Nodetype

        kind, rest = desc
        if kind == Nodetype.NAME:
            self.message(rest, value, f'{path}.')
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
                    self.slots[path] = Slot(HEADER + self.pos, dtype, count)
                    self.pos += size * count
            else:
                for k, item in enumerate(value):
                    self.field((ekind, erest), item, f'{path}[{k}]')
        else:
            raise TypeError(f'{path}: field kind {kind} has no fixed layout')

    def base(self, prim: str, value: Any, path: str) -> None:
        if prim == 'string':
            self.pos = _align(self.pos, 4) + 4 + len(value.encode()) + 1
            return
        dtype = PRIMITIVES[prim]
        size = np.dtype(dtype).itemsize
        self.pos = _align(self.pos, size)
        self.slots[path] = Slot(HEADER + self.pos, dtype)
        self.pos += size


def cdr_layout(typestore: Any, typename: str, msg: Any) -> dict[str, Slot]:
    """{'header.stamp.sec': Slot, 'pose.covariance': Slot(count=36), …} of ``msg``'s CDR bytes."""
    walker = _Walker(typestore)
    walker.message(typename, msg, '')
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
        self.buf[:, slot.offset:slot.offset + size] = col.view(np.uint8).reshape(self.rows, size)

    def fill_stamp(self, path: str, t_ns: np.ndarray) -> None:
        """builtin_interfaces/Time field ``path`` from integer nanoseconds (msgs.stamp's split)."""
        sec, nanosec = np.divmod(np.asarray(t_ns, dtype=np.int64), 1_000_000_000)
        self.fill(f'{path}.sec', sec)
        self.fill(f'{path}.nanosec', nanosec)

    def row(self, k: int) -> bytes:
        return self.buf[k].tobytes()

    def rows_bytes(self) -> list[bytes]:
        """Every row's bytes, in row order."""
        return [r.tobytes() for r in self.buf]

    def check(self, typestore: Any, k: int, msg: Any) -> None:
        """Raise if row ``k`` differs from rosbags' serialisation of ``msg`` (a layout bug)."""
        expected = bytes(typestore.serialize_cdr(msg, self.typename))
        if self.row(k) != expected:
            raise AssertionError(f'{self.typename}: template row {k} differs from serialize_cdr')


class _Cdr:
    """Little-endian CDR body writer for the few variable-length messages serialised by hand."""

    def __init__(self) -> None:
        self.parts: list[bytes] = []
        self.pos = 0

    def _put(self, data: bytes) -> None:
        self.parts.append(data)
        self.pos += len(data)

    def align(self, size: int) -> None:
        pad = (-self.pos) % size
        if pad:
            self._put(b'\0' * pad)

    def u32(self, value: int) -> None:
        self.align(4)
        self._put(int(value).to_bytes(4, 'little'))

    def i32(self, value: int) -> None:
        self.align(4)
        self._put(int(value).to_bytes(4, 'little', signed=True))

    def u8(self, value: int) -> None:
        self._put(bytes([value]))

    def string(self, text: str) -> None:
        data = text.encode()
        self.u32(len(data) + 1)
        self._put(data + b'\0')

    def bytes(self) -> bytes:
        return b'\x00\x01\x00\x00' + b''.join(self.parts)


Status = tuple[int, str, str, str, list[tuple[str, str]]]


def diagnostic_array_cdr(stamp_ns: int, frame_id: str, statuses: list[Status]) -> bytes:
    """CDR of a diagnostic_msgs/DiagnosticArray: header (``stamp_ns``, ``frame_id``) and statuses
    ``(level, name, message, hardware_id, [(key, value), …])``; equal to rosbags' serialize_cdr
    of the same message (tested, and checked once per run by the writers)."""
    w = _Cdr()
    sec, nanosec = divmod(int(stamp_ns), 1_000_000_000)
    w.i32(sec)
    w.u32(nanosec)
    w.string(frame_id)
    w.u32(len(statuses))
    for level, name, message, hardware_id, values in statuses:
        w.u8(level)
        w.string(name)
        w.string(message)
        w.string(hardware_id)
        w.u32(len(values))
        for key, value in values:
            w.string(key)
            w.string(value)
    return w.bytes()
