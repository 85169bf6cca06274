"""Fast numpy reading of a recorded run: :func:`read_run`, the column decoder of our CDR messages.

The same :class:`slip_ukf_ros.bag.reader.BagSeries` as :func:`~slip_ukf_ros.bag.reader.read_series`
(same keys and values per topic, plus ``log_ns``: the exact integer log time), about 10x faster:
the raw CDR bytes come from :func:`~slip_ukf_ros.bag.reader.iter_raw` (linear MCAP scan; a
truncated file is read up to its last complete record with one warning) and the numbers are
taken out of all messages of one topic at once. Messages of a topic with the same byte length
are stacked into one ``uint8`` matrix; the first one is walked by a small CDR cursor that notes
where each float field sits and which bytes are structure (string lengths and characters,
sequence counts). Every row whose structure bytes equal the first one's has the same layout, so
its fields are sliced out of the matrix with one numpy view; rows that differ form the next
group. Alignment padding is never compared (Fast CDR leaves it uninitialised). Big-endian data,
``/diagnostics`` and ``/reference_path`` are decoded message by message.
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros.bag import reader
from slip_ukf_ros.bag.mcap_scan import (
    BagError,
    Scan,
    TruncatedBagWarning,
    index_scan,
    is_complete,
    mcap_file,
    scan_records,
)
from slip_ukf_ros.bag.reader import BagSeries
from slip_ukf_ros.core import angles
from slip_ukf_ros.wire import msgs

_U32 = struct.Struct("<I")
_I32U32 = struct.Struct("<iI")


# --------------------------------------------------------------------------- CDR layout cursor


class _Cursor:
    """Walks one little-endian CDR message: offsets of float64 fields, structure byte ranges."""

    __slots__ = ("b", "p", "structure")

    def __init__(self, b: memoryview | bytes) -> None:
        self.b = b
        self.p = 4  # after the encapsulation header; alignment is relative to it
        self.structure: list[tuple[int, int]] = []

    def align(self, n: int) -> None:
        self.p = 4 + ((self.p - 4 + n - 1) & -n)

    def u32(self) -> int:
        self.align(4)
        (v,) = _U32.unpack_from(self.b, self.p)
        self.structure.append((self.p, self.p + 4))
        self.p += 4
        return v

    def string(self) -> str:
        n = self.u32()
        s = self.p
        if n == 0 or s + n > len(self.b):
            raise BagError("bad CDR string")
        self.structure.append((s, s + n))
        self.p += n
        return bytes(self.b[s : s + n - 1]).decode()

    def header(self) -> None:
        self.align(4)
        self.p += 8  # stamp: numeric, not structure
        self.string()

    def f64(self, n: int) -> int:
        """Offset of ``n`` consecutive float64 (aligned only when ``n`` > 0, as rosbags does)."""
        if n:
            self.align(8)
        off = self.p
        self.p += 8 * n
        return off

    def f64_seq(self) -> tuple[int, int]:
        n = self.u32()
        return self.f64(n), n


def _odometry_layout(c: _Cursor) -> dict[str, Any]:
    c.header()
    c.string()  # child_frame_id
    return {"f": c.f64(85)}  # pose 7, pose cov 36, twist 6, twist cov 36


def _joint_state_layout(c: _Cursor) -> dict[str, Any]:
    c.header()
    names = [c.string() for _ in range(c.u32())]
    out: dict[str, Any] = {"names": names}
    for fld in ("position", "velocity", "effort"):
        out[fld] = c.f64_seq()
    return out


def _wrench_layout(c: _Cursor) -> dict[str, Any]:
    c.header()
    return {"f": c.f64(6)}


def _multiarray_layout(c: _Cursor) -> dict[str, Any]:
    dims = []
    for _ in range(c.u32()):
        c.string()
        dims.append((c.u32(), c.u32()))
    off = c.u32()
    return {"dims": dims, "data_offset": off, "data": c.f64_seq()}


def _clock_layout(c: _Cursor) -> dict[str, Any]:
    c.p += 8
    return {}


_LAYOUTS = {
    "nav_msgs/msg/Odometry": _odometry_layout,
    "sensor_msgs/msg/JointState": _joint_state_layout,
    "geometry_msgs/msg/WrenchStamped": _wrench_layout,
    "std_msgs/msg/Float64MultiArray": _multiarray_layout,
    "rosgraph_msgs/msg/Clock": _clock_layout,
}


def _f64_cols(A: np.ndarray, off: int, n: int) -> np.ndarray:
    """(rows, n) float64 starting at byte ``off`` of every row of the uint8 matrix ``A``."""
    return np.ascontiguousarray(A[:, off : off + 8 * n]).view("<f8").reshape(len(A), n)


def _stamps(A: np.ndarray) -> np.ndarray:
    """(rows, 2) int64 (sec, nanosec) at bytes 4..12 (header stamp or Clock value)."""
    raw = np.ascontiguousarray(A[:, 4:12])
    sec = raw[:, 0:4].copy().view("<i4").reshape(-1).astype(np.int64)
    nsec = raw[:, 4:8].copy().view("<u4").reshape(-1).astype(np.int64)
    return np.stack([sec, nsec], axis=1)


# --------------------------------------------------------------------------- per-topic decoders


def _joint_cols(A: np.ndarray, lay: dict[str, Any], fld: str, names: Iterable[str]) -> np.ndarray:
    """(rows, len(names)) of JointState field ``fld`` per wanted joint; NaN if absent or empty."""
    off, n = lay[fld]
    have = lay["names"]
    names = list(names)
    out = np.full((len(A), len(names)), np.nan)
    if n != len(have) or n == 0:
        return out
    vals = _f64_cols(A, off, n)
    for j, name in enumerate(names):
        if name in have:
            out[:, j] = vals[:, have.index(name)]
    return out


def _decode_odometry(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
    F = _f64_cols(A, lay["f"], 85)
    yaw = angles.quaternion_yaws(F[:, 3:7])
    i, j = msgs.POSE_COV_INDEX, msgs.TWIST_COV_INDEX
    pc = F[:, 7:43].reshape(-1, 6, 6)
    tc = F[:, 49:85].reshape(-1, 6, 6)
    return {
        "orientation": F[:, 3:7].copy(),
        "pose": np.column_stack([F[:, 0], F[:, 1], yaw]),
        "twist": np.column_stack([F[:, 43], F[:, 48]]),
        "pose_cov": pc[:, i][:, :, i],
        "twist_cov": tc[:, j][:, :, j],
    }


def _decode_wrench(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
    return {"tau": _f64_cols(A, lay["f"], 6)[:, 4].copy()}


def _decode_covariance(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
    dims = lay["dims"]
    if len(dims) != 2:
        raise BagError(f"/slip_ukf/covariance: expected a 2-D layout, got {len(dims)} dims")
    n, m = dims[0][0], dims[1][0]
    off, count = lay["data"]
    d0 = lay["data_offset"]
    if d0 + n * m > count:
        raise BagError("/slip_ukf/covariance: data shorter than its layout")
    return {"P": _f64_cols(A, off + 8 * d0, n * m).reshape(-1, n, m)}


def _joints(spec: dict[str, tuple[str, tuple[str, ...]]]):
    def decode(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
        out = {}
        for key, (fld, names) in spec.items():
            cols = _joint_cols(A, lay, fld, names)
            out[key] = cols[:, 0] if len(names) == 1 and key == "torso" else cols
        return out

    return decode


_W = msgs.WHEEL_JOINTS
_DECODERS: dict[str, Any] = {
    "/clock": lambda A, lay: {},
    "/odom": _decode_odometry,
    "/reference": _decode_odometry,
    "/slip_ukf/odom": _decode_odometry,
    "/ground_truth/odom": _decode_odometry,
    "/joint_states": _joints({"omega": ("velocity", _W), "torso": ("position", (msgs.TORSO_JOINT,))}),
    "/wheel_left/torque": _decode_wrench,
    "/wheel_right/torque": _decode_wrench,
    "/slip_ukf/slip": _joints({"i": ("position", _W), "var": ("velocity", _W)}),
    "/slip_ukf/joint_states": _joints({"omega": ("velocity", _W)}),
    "/slip_ukf/covariance": _decode_covariance,
    "/ground_truth/slip": _joints({"i": ("position", _W)}),
    "/slip_ukf/applied_torque": _joints({"tau": ("effort", _W)}),  # the plant's (robot_msgs.applied_torque)
    "/ground_truth/joint_states": _joints({"omega": ("velocity", _W), "slip_velocity": ("effort", _W)}),
}
_STAMPED = {t for t in _DECODERS if t != "/slip_ukf/covariance"}


class _Rows:
    """The CDR messages of one topic: a list of buffers, or (start, length) into one big buffer."""

    def __init__(
        self,
        datas: list[memoryview] | None = None,
        big: np.ndarray | None = None,
        starts: np.ndarray | None = None,
        lengths: np.ndarray | None = None,
    ) -> None:
        self.datas, self.big, self.starts = datas, big, starts
        if datas is not None:
            lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=len(datas))
        self.lengths = np.asarray(lengths, dtype=np.int64)

    def __len__(self) -> int:
        return len(self.lengths)

    def item(self, k: int) -> memoryview:
        if self.datas is not None:
            return self.datas[k]
        a = int(self.starts[k])
        return memoryview(self.big[a : a + int(self.lengths[k])])

    def matrix(self, rows: np.ndarray, L: int) -> np.ndarray:
        """(len(rows), L) uint8 of the given rows, all of length L."""
        if self.datas is not None:
            return np.frombuffer(b"".join(self.datas[k] for k in rows), dtype=np.uint8).reshape(len(rows), L)
        return np.lib.stride_tricks.sliding_window_view(self.big, L)[self.starts[rows]]  # copies n x L bytes


def _groups(datas: _Rows, typename: str) -> list[tuple[np.ndarray, np.ndarray, dict[str, Any]]]:
    """Split the messages of one topic into (row indices, uint8 matrix, layout) of equal layout.

    Rows that cannot be decoded this way (big-endian, malformed) are returned with layout None.
    """
    layout_of = _LAYOUTS[typename]
    lengths = datas.lengths
    out: list[tuple[np.ndarray, np.ndarray, dict[str, Any]]] = []
    for L in np.unique(lengths):
        rows = np.flatnonzero(lengths == L)
        A = datas.matrix(rows, int(L))
        while len(rows):
            first = A[0].tobytes()
            if len(first) < 12 or first[:2] != b"\x00\x01":
                out.append((rows[:1], A[:1], None))
                rows, A = rows[1:], A[1:]
                continue
            c = _Cursor(first)
            try:
                lay = layout_of(c)
                if c.p > len(first):
                    raise BagError("short message")
            except (BagError, struct.error, UnicodeDecodeError):
                out.append((rows[:1], A[:1], None))
                rows, A = rows[1:], A[1:]
                continue
            idx = np.concatenate([np.arange(a, b) for a, b in c.structure] + [np.arange(0, 2)])
            same = np.all(A[:, idx] == A[0, idx], axis=1)
            out.append((rows[same], A[same], lay))
            rows, A = rows[~same], A[~same]
    return out


def _decode_topic(topic: str, typename: str, datas: _Rows, store: Any) -> dict[str, Any]:
    """Arrays of one topic (keys as in reader.read_series), vectorised where the layout allows."""
    n = len(datas)
    decode = _DECODERS[topic]
    parts: list[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]] = []
    slow: list[int] = []
    for rows, A, lay in _groups(datas, typename):
        if lay is None:
            slow.extend(rows.tolist())
            continue
        parts.append((rows, _stamps(A), decode(A, lay)))
    if slow:  # message by message through rosbags and the reader's collectors
        col = reader.collector(topic)
        for k in slow:
            col.add(reader.deserialize_cdr(store, datas.item(k), typename))
        arr = col.arrays()
        st = np.zeros((len(slow), 2), dtype=np.int64)
        if "stamp_ns" in arr:
            st[:, 0], st[:, 1] = np.divmod(arr["stamp_ns"], 1_000_000_000)
        parts.append((np.array(slow), st, {k: v for k, v in arr.items() if k not in ("t", "stamp_ns")}))
    keys = parts[0][2].keys() if parts else _empty(topic).keys()
    out: dict[str, Any] = {}
    order = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    inv = np.empty(n, dtype=np.int64)
    inv[order] = np.arange(n)
    for key in keys:
        out[key] = np.concatenate([p[2][key] for p in parts])[inv] if parts else _empty(topic)[key]
    st = np.concatenate([p[1] for p in parts])[inv] if parts else np.zeros((0, 2), dtype=np.int64)
    if topic in _STAMPED:
        out["t"] = st[:, 0] + st[:, 1] * 1e-9
        out["stamp_ns"] = st[:, 0] * 1_000_000_000 + st[:, 1]
    return out


def _diagnostic_statuses(b: memoryview) -> tuple[int, int, dict[str, dict[str, Any]]]:
    """(sec, nanosec, statuses as msgs.diagnostics_to_dict) of a little-endian DiagnosticArray."""
    c = _Cursor(b)
    sec, nsec = _I32U32.unpack_from(b, 4)
    c.header()
    out: dict[str, dict[str, Any]] = {}
    for _ in range(c.u32()):
        level = b[c.p]
        c.p += 1
        name, message, hardware_id = c.string(), c.string(), c.string()
        values = {}
        for _ in range(c.u32()):
            key = c.string()
            values[key] = c.string()
        out[name] = {"level": int(level), "message": message, "hardware_id": hardware_id, "values": values}
    return sec, nsec, out


def _decode_diagnostics(datas: _Rows, store: Any) -> dict[str, Any]:
    stamps, status = [], []
    for k in range(len(datas)):
        d = datas.item(k)
        try:
            if d[1] != 1:
                raise BagError("big-endian")
            sec, nsec, st = _diagnostic_statuses(d)
        except (BagError, struct.error, UnicodeDecodeError, IndexError):
            msg = reader.deserialize_cdr(store, d, msgs.TOPICS["/diagnostics"])
            sec, nsec, st = msg.header.stamp.sec, msg.header.stamp.nanosec, msgs.diagnostics_to_dict(msg)
        stamps.append((sec, nsec))
        status.append(st)
    st = np.array(stamps, dtype=np.int64).reshape(-1, 2)
    level = [max((s["level"] for s in d.values()), default=0) for d in status]
    return {
        "t": st[:, 0] + st[:, 1] * 1e-9,
        "stamp_ns": st[:, 0] * 1_000_000_000 + st[:, 1],
        "level": np.array(level, dtype=np.int64),
        "status": status,
    }


def _empty(topic: str) -> dict[str, np.ndarray]:
    col = reader.collector(topic)
    return {k: v for k, v in col.arrays().items() if k not in ("t", "stamp_ns")}


def _linear_scan(path: Path, wanted: set[str] | None) -> tuple[Scan, dict[str, tuple[_Rows, np.ndarray]], bool]:
    """{topic: (rows, log ns)} by the record-by-record scan (truncated files too)."""
    datas: dict[str, list[memoryview]] = {}
    logs: dict[str, list[int]] = {}
    scan = Scan(mcap_file(path))
    truncated = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", TruncatedBagWarning)
        chan: dict[int, tuple[list, list] | None] = {}
        for cid, t_ns, data in scan_records(path, scan):
            slot = chan.get(cid, ())
            if slot == ():
                topic = scan.channels[cid][0]
                slot = chan[cid] = (
                    (datas.setdefault(topic, []), logs.setdefault(topic, []))
                    if wanted is None or topic in wanted
                    else None
                )
            if slot is not None:
                slot[0].append(data)
                slot[1].append(t_ns)
    for w in caught:
        if issubclass(w.category, TruncatedBagWarning):
            truncated = True
            warnings.warn(str(w.message), TruncatedBagWarning, stacklevel=3)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    out = {t: (_Rows(datas=d), np.array(logs[t], dtype=np.int64)) for t, d in datas.items()}
    return scan, out, truncated


class _LazyStore:
    """The typestore of the bag's embedded definitions, built on first use (parsing them costs
    ~40 ms, and the vectorised decoders never need it)."""

    def __init__(self, scan: Scan) -> None:
        self.scan, self.store = scan, None

    def __getattr__(self, name: str) -> Any:
        if self.store is None:
            self.store = reader.typestore_from_schemas(self.scan.schemas.values())
        return getattr(self.store, name)


def read_run(
    path: str | Path, topics: Iterable[str] | None = None, topic_map: dict[str, str] | None = None
) -> BagSeries:
    """Numpy series of a bag, as :func:`slip_ukf_ros.bag.reader.read_series` gives them, fast.

    ``topics`` restricts what is decoded (None: all; names after ``topic_map``). ``topic_map``
    {name in the bag: our name} reads a bag whose topics are named otherwise (a bag topic that is
    the target of a mapping and not mapped itself is ignored). Topics of :data:`msgs.TOPICS` absent from the
    file are present with zero-length arrays and count 0. A truncated file gives one
    :class:`~slip_ukf_ros.bag.reader.TruncatedBagWarning` and ``truncated=True``. Every topic also
    has ``log_ns`` (int64 log time).

    A complete chunked file is read through its message index records (per chunk and channel one
    numpy view: ~2M msg/s here); otherwise (truncated, unindexed) record by record.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    remap = dict(topic_map or {})
    keep = lambda t: t in remap or t not in remap.values()  # noqa: E731
    source = None if wanted is None else {t for t in set(remap) | wanted if remap.get(t, t) in wanted and keep(t)}
    found = index_scan(path, source) if is_complete(path) else None
    if found is not None:
        scan, indexed = found
        rows = {t: (_Rows(big=x.big, starts=x.starts, lengths=x.lengths), x.log_ns) for t, x in indexed.items()}
        truncated = False
    else:
        scan, rows, truncated = _linear_scan(path, source)
    rows = {remap.get(t, t): r for t, r in rows.items() if keep(t)}
    types = {remap.get(topic, topic): scan.typename(cid) for cid, (topic, _sid) in scan.channels.items() if keep(topic)}
    store = _LazyStore(scan)
    names = set(msgs.TOPICS) | set(rows)
    if wanted is not None:
        names &= wanted
    series: dict[str, dict[str, Any]] = {}
    counts: dict[str, int] = {}
    for topic in sorted(names):
        ds, log_ns = rows.get(topic, (_Rows(datas=[]), np.zeros(0, dtype=np.int64)))
        typename = types.get(topic, msgs.TOPICS.get(topic, ""))
        if len(ds) and topic in _DECODERS and typename == msgs.TOPICS[topic]:
            arr = _decode_topic(topic, typename, ds, store)
        elif len(ds) and topic in msgs.STATUS_TOPICS and typename == msgs.TOPICS[topic]:
            arr = _decode_diagnostics(ds, store)
        else:  # as reader.read_series does it (also for topics without messages)
            col = reader.collector(topic)
            for k in range(len(ds)):
                col.add(reader.deserialize_cdr(store, ds.item(k), typename))
            arr = col.arrays()
        t_log = log_ns * 1e-9
        out = {"t_log": t_log, "log_ns": log_ns, **arr}
        out.setdefault("t", t_log)
        series[topic] = out
        counts[topic] = len(log_ns)
    return BagSeries(path, series, counts, truncated)
