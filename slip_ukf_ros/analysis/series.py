"""A recorded run as numpy arrays, aligned on the estimator's steps, and its figures of merit.

Reading (:func:`read_run`)
    The same :class:`slip_ukf_ros.bag.reader.RunSeries` as :func:`~slip_ukf_ros.bag.reader.read_series`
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

Aligning (:func:`scoring_series`)
    One row per step of ``/slip_ukf/slip`` (the estimate), matched on every other topic by the
    integer header stamp (``/slip_ukf/covariance`` has no header: its log time, which the recorder
    and the simulator set to the step time). A step missing on a topic the scoring needs is dropped
    and counted per topic (``AlignedRun.dropped``). The true slip is NaN where the plant masked it.

NIS
    NIS is not on a topic of its own. :func:`scoring_series` takes it from the ``/diagnostics``
    statuses that carry a ``nis`` value (the estimator node sends one per step; ``slip-ukf-sim``
    one per second), NaN at the other steps, and says so in ``AlignedRun.nis_source``. The NIS of
    every step is available by re-running the estimator on the bag
    (:func:`slip_ukf_ros.analysis.reestimate.reestimate_nis`, ``slip-ukf-analyze --reestimate-nis``).
"""

from __future__ import annotations

import json
import struct
import warnings
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from slip_ukf_ros import msgs
from slip_ukf_ros.bag import reader
from slip_ukf_ros.bag.reader import BagError, RunSeries, TruncatedBagWarning
from slip_ukf_ros.core import scoring

_U32 = struct.Struct('<I')
_I32U32 = struct.Struct('<iI')

#: topics the scoring needs (a step missing on one of them is dropped)
ESTIMATE_TOPICS = ('/slip_ukf/slip', '/slip_ukf/odom', '/slip_ukf/joint_states', '/slip_ukf/covariance')
TRUTH_TOPICS = ('/ground_truth/odom', '/ground_truth/joint_states', '/ground_truth/slip')
SCORING_TOPICS = (*ESTIMATE_TOPICS, *TRUTH_TOPICS, '/reference', *msgs.TORQUE_TOPICS)
#: the plant's measurements and the torques: what re-estimation needs
MEASUREMENT_TOPICS = ('/odom', '/joint_states', *msgs.TORQUE_TOPICS)


# --------------------------------------------------------------------------- CDR layout cursor


class _Cursor:
    """Walks one little-endian CDR message: offsets of float64 fields, structure byte ranges."""

    __slots__ = ('b', 'p', 'structure')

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
            raise BagError('bad CDR string')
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
    return {'f': c.f64(85)}  # pose 7, pose cov 36, twist 6, twist cov 36


def _joint_state_layout(c: _Cursor) -> dict[str, Any]:
    c.header()
    names = [c.string() for _ in range(c.u32())]
    out: dict[str, Any] = {'names': names}
    for fld in ('position', 'velocity', 'effort'):
        out[fld] = c.f64_seq()
    return out


def _wrench_layout(c: _Cursor) -> dict[str, Any]:
    c.header()
    return {'f': c.f64(6)}


def _multiarray_layout(c: _Cursor) -> dict[str, Any]:
    dims = []
    for _ in range(c.u32()):
        c.string()
        dims.append((c.u32(), c.u32()))
    off = c.u32()
    return {'dims': dims, 'data_offset': off, 'data': c.f64_seq()}


def _clock_layout(c: _Cursor) -> dict[str, Any]:
    c.p += 8
    return {}


_LAYOUTS = {
    'nav_msgs/msg/Odometry': _odometry_layout,
    'sensor_msgs/msg/JointState': _joint_state_layout,
    'geometry_msgs/msg/WrenchStamped': _wrench_layout,
    'std_msgs/msg/Float64MultiArray': _multiarray_layout,
    'rosgraph_msgs/msg/Clock': _clock_layout,
}


def _f64_cols(A: np.ndarray, off: int, n: int) -> np.ndarray:
    """(rows, n) float64 starting at byte ``off`` of every row of the uint8 matrix ``A``."""
    return np.ascontiguousarray(A[:, off : off + 8 * n]).view('<f8').reshape(len(A), n)


def _stamps(A: np.ndarray) -> np.ndarray:
    """(rows, 2) int64 (sec, nanosec) at bytes 4..12 (header stamp or Clock value)."""
    raw = np.ascontiguousarray(A[:, 4:12])
    sec = raw[:, 0:4].copy().view('<i4').reshape(-1).astype(np.int64)
    nsec = raw[:, 4:8].copy().view('<u4').reshape(-1).astype(np.int64)
    return np.stack([sec, nsec], axis=1)


# --------------------------------------------------------------------------- per-topic decoders


def _joint_cols(A: np.ndarray, lay: dict[str, Any], fld: str, names: Iterable[str]) -> np.ndarray:
    """(rows, len(names)) of JointState field ``fld`` per wanted joint; NaN if absent or empty."""
    off, n = lay[fld]
    have = lay['names']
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
    F = _f64_cols(A, lay['f'], 85)
    yaw = msgs.quaternion_yaws(F[:, 3:7])
    i, j = msgs.POSE_COV_INDEX, msgs.TWIST_COV_INDEX
    pc = F[:, 7:43].reshape(-1, 6, 6)
    tc = F[:, 49:85].reshape(-1, 6, 6)
    return {
        'orientation': F[:, 3:7].copy(),
        'pose': np.column_stack([F[:, 0], F[:, 1], yaw]),
        'twist': np.column_stack([F[:, 43], F[:, 48]]),
        'pose_cov': pc[:, i][:, :, i],
        'twist_cov': tc[:, j][:, :, j],
    }


def _decode_wrench(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
    return {'tau': _f64_cols(A, lay['f'], 6)[:, 4].copy()}


def _decode_covariance(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
    dims = lay['dims']
    if len(dims) != 2:
        raise BagError(f'/slip_ukf/covariance: expected a 2-D layout, got {len(dims)} dims')
    n, m = dims[0][0], dims[1][0]
    off, count = lay['data']
    d0 = lay['data_offset']
    if d0 + n * m > count:
        raise BagError('/slip_ukf/covariance: data shorter than its layout')
    return {'P': _f64_cols(A, off + 8 * d0, n * m).reshape(-1, n, m)}


def _joints(spec: dict[str, tuple[str, tuple[str, ...]]]):
    def decode(A: np.ndarray, lay: dict[str, Any]) -> dict[str, np.ndarray]:
        out = {}
        for key, (fld, names) in spec.items():
            cols = _joint_cols(A, lay, fld, names)
            out[key] = cols[:, 0] if len(names) == 1 and key == 'torso' else cols
        return out

    return decode


_W = msgs.WHEEL_JOINTS
_DECODERS: dict[str, Any] = {
    '/clock': lambda A, lay: {},
    '/odom': _decode_odometry,
    '/reference': _decode_odometry,
    '/slip_ukf/odom': _decode_odometry,
    '/ground_truth/odom': _decode_odometry,
    '/joint_states': _joints({'omega': ('velocity', _W), 'torso': ('position', (msgs.TORSO_JOINT,))}),
    '/wheel_left/torque': _decode_wrench,
    '/wheel_right/torque': _decode_wrench,
    '/slip_ukf/applied_torque': _joints({'tau': ('effort', _W)}),  # the plant's (robot_msgs.applied_torque)
    '/slip_ukf/slip': _joints({'i': ('position', _W), 'var': ('velocity', _W)}),
    '/slip_ukf/joint_states': _joints({'omega': ('velocity', _W)}),
    '/slip_ukf/covariance': _decode_covariance,
    '/ground_truth/slip': _joints({'i': ('position', _W)}),
    '/ground_truth/joint_states': _joints({'omega': ('velocity', _W), 'slip_velocity': ('effort', _W)}),
}
_STAMPED = {t for t in _DECODERS if t != '/slip_ukf/covariance'}


class _Rows:
    """The CDR messages of one topic: a list of buffers, or (start, length) into one big buffer."""

    def __init__(self, datas: list[memoryview] | None = None, big: np.ndarray | None = None,
                 starts: np.ndarray | None = None, lengths: np.ndarray | None = None) -> None:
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
            return np.frombuffer(b''.join(self.datas[k] for k in rows), dtype=np.uint8).reshape(len(rows), L)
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
            if len(first) < 12 or first[:2] != b'\x00\x01':
                out.append((rows[:1], A[:1], None))
                rows, A = rows[1:], A[1:]
                continue
            c = _Cursor(first)
            try:
                lay = layout_of(c)
                if c.p > len(first):
                    raise BagError('short message')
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
        col = reader._COLLECTORS[topic]()
        for k in slow:
            col.add(reader.deserialize_cdr(store, datas.item(k), typename))
        arr = col.arrays()
        st = np.zeros((len(slow), 2), dtype=np.int64)
        if 'stamp_ns' in arr:
            st[:, 0], st[:, 1] = np.divmod(arr['stamp_ns'], 1_000_000_000)
        parts.append((np.array(slow), st, {k: v for k, v in arr.items() if k not in ('t', 'stamp_ns')}))
    keys = parts[0][2].keys() if parts else _empty(topic).keys()
    out: dict[str, Any] = {}
    order = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, dtype=np.int64)
    inv = np.empty(n, dtype=np.int64)
    inv[order] = np.arange(n)
    for key in keys:
        out[key] = np.concatenate([p[2][key] for p in parts])[inv] if parts else _empty(topic)[key]
    st = np.concatenate([p[1] for p in parts])[inv] if parts else np.zeros((0, 2), dtype=np.int64)
    if topic in _STAMPED:
        out['t'] = st[:, 0] + st[:, 1] * 1e-9
        out['stamp_ns'] = st[:, 0] * 1_000_000_000 + st[:, 1]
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
        out[name] = {'level': int(level), 'message': message, 'hardware_id': hardware_id, 'values': values}
    return sec, nsec, out


def _decode_diagnostics(datas: _Rows, store: Any) -> dict[str, Any]:
    stamps, status = [], []
    for k in range(len(datas)):
        d = datas.item(k)
        try:
            if d[1] != 1:
                raise BagError('big-endian')
            sec, nsec, st = _diagnostic_statuses(d)
        except (BagError, struct.error, UnicodeDecodeError, IndexError):
            msg = reader.deserialize_cdr(store, d, msgs.TOPICS['/diagnostics'])
            sec, nsec, st = msg.header.stamp.sec, msg.header.stamp.nanosec, msgs.diagnostics_to_dict(msg)
        stamps.append((sec, nsec))
        status.append(st)
    st = np.array(stamps, dtype=np.int64).reshape(-1, 2)
    level = [max((s['level'] for s in d.values()), default=0) for d in status]
    return {'t': st[:, 0] + st[:, 1] * 1e-9, 'stamp_ns': st[:, 0] * 1_000_000_000 + st[:, 1],
            'level': np.array(level, dtype=np.int64), 'status': status}


def _empty(topic: str) -> dict[str, np.ndarray]:
    col = reader._COLLECTORS.get(topic, reader._LogOnly)()
    return {k: v for k, v in col.arrays().items() if k not in ('t', 'stamp_ns')}


_OP_MESSAGE_INDEX = 0x07


def _index_scan(path: Path, wanted: set[str] | None) -> tuple[reader._Scan, dict[str, tuple[_Rows, np.ndarray]]] | None:
    """Messages of the wanted topics of a chunked, indexed MCAP file, found through the message
    index records that follow every chunk (no per-message Python work): {topic: (rows, log ns)}.

    None when the file is not like that (truncated, unchunked, a chunk without index): the caller
    then scans record by record.
    """
    f = reader.mcap_file(path)
    data = f.read_bytes()
    if data[:8] != reader.MAGIC:
        raise BagError(f'{f}: not an MCAP file')
    mv = memoryview(data)
    scan = reader._Scan(f)
    scan.size = len(data)
    chunks: list[np.ndarray] = []
    base = 0
    parts: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # channel -> [(global starts of records, log)]
    cur: memoryview | None = None
    cur_scanned = False
    indexed = True
    off = 8
    rec, u16, u32, u64 = reader._REC, reader._U16, reader._U32, reader._U64
    while True:
        if off + 9 > len(data):
            return None  # no end record: truncated
        op, length = rec.unpack_from(data, off)
        body, nxt = off + 9, off + 9 + length
        if nxt > len(data):
            return None
        if op == reader._OP_CHUNK:
            if not indexed:
                return None  # the previous chunk had no message index
            _s, _e, usize, _crc = reader._CHUNK.unpack_from(data, body)
            comp, p = reader._string(mv, body + 28)
            (clen,) = u64.unpack_from(data, p)
            cur = memoryview(reader._decompress(mv[p + 8 : p + 8 + clen], comp, usize))
            if chunks:
                base += len(chunks[-1])
            chunks.append(np.frombuffer(cur, dtype=np.uint8))
            cur_scanned, indexed = False, False
        elif op == _OP_MESSAGE_INDEX:
            indexed = True
            (cid,) = u16.unpack_from(data, body)
            (nbytes,) = u32.unpack_from(data, body + 2)
            entries = np.frombuffer(data, dtype='<u8', count=nbytes // 8, offset=body + 6).reshape(-1, 2)
            if cid not in scan.channels and not cur_scanned and cur is not None:
                for _ in reader._records(scan, cur, False):  # registers the chunk's schemas/channels
                    pass
                cur_scanned = True
            if cid not in scan.channels:
                return None
            topic = scan.channels[cid][0]
            if wanted is None or topic in wanted:
                starts = entries[:, 1].astype(np.int64) + base
                parts.setdefault(cid, []).append((starts, entries[:, 0].astype(np.int64)))
        elif op == reader._OP_SCHEMA or op == reader._OP_CHANNEL:
            for _ in reader._records(scan, mv[off:nxt], False):
                pass
        elif op == reader._OP_MESSAGE:
            return None  # messages outside chunks
        elif op in (reader._OP_DATA_END, reader._OP_FOOTER):
            break
        off = nxt
    if not indexed:
        return None
    big = np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.uint8)
    out: dict[str, tuple[_Rows, np.ndarray]] = {}
    for cid, plist in parts.items():
        recs = np.concatenate([a for a, _ in plist])
        logs = np.concatenate([b for _, b in plist])
        order = np.argsort(recs, kind='stable')  # file order
        recs, logs = recs[order], logs[order]
        if len(recs) and (recs.max() + 31 > len(big) or np.any(big[recs] != reader._OP_MESSAGE)):
            return None
        head = np.lib.stride_tricks.sliding_window_view(big, 11)[recs]  # opcode, length, channel id
        reclen = head[:, 1:9].copy().view('<u8').reshape(-1).astype(np.int64)
        if np.any(head[:, 9:11].copy().view('<u2').reshape(-1) != cid):
            return None
        topic = scan.channels[cid][0]
        out[topic] = (_Rows(big=big, starts=recs + 9 + 22, lengths=reclen - 22), logs)
    scan.complete = True
    return scan, out


def _linear_scan(path: Path, wanted: set[str] | None) -> tuple[reader._Scan, dict[str, tuple[_Rows, np.ndarray]], bool]:
    """The same by :func:`bag.reader.iter_raw`'s record-by-record scan (truncated files too)."""
    datas: dict[str, list[memoryview]] = {}
    logs: dict[str, list[int]] = {}
    scan = reader._Scan(reader.mcap_file(path))
    truncated = False
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', TruncatedBagWarning)
        chan: dict[int, tuple[list, list] | None] = {}
        for cid, t_ns, data in reader._scan(path, scan):
            slot = chan.get(cid, ())
            if slot == ():
                topic = scan.channels[cid][0]
                slot = chan[cid] = (
                    (datas.setdefault(topic, []), logs.setdefault(topic, []))
                    if wanted is None or topic in wanted else None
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

    def __init__(self, scan: reader._Scan) -> None:
        self.scan, self.store = scan, None

    def __getattr__(self, name: str) -> Any:
        if self.store is None:
            self.store = reader._typestore_from_schemas(self.scan.schemas.values())
        return getattr(self.store, name)


def read_run(path: str | Path, topics: Iterable[str] | None = None,
             topic_map: dict[str, str] | None = None) -> RunSeries:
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
    found = _index_scan(path, source) if reader.is_complete(path) else None
    if found is not None:
        scan, rows = found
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
        typename = types.get(topic, msgs.TOPICS.get(topic, ''))
        if len(ds) and topic in _DECODERS and typename == msgs.TOPICS[topic]:
            arr = _decode_topic(topic, typename, ds, store)
        elif len(ds) and topic == '/diagnostics' and typename == msgs.TOPICS[topic]:
            arr = _decode_diagnostics(ds, store)
        else:  # as reader.read_series does it (also for topics without messages)
            col = reader._COLLECTORS.get(topic, reader._LogOnly)()
            for k in range(len(ds)):
                col.add(reader.deserialize_cdr(store, ds.item(k), typename))
            arr = col.arrays()
        t_log = log_ns * 1e-9
        out = {'t_log': t_log, 'log_ns': log_ns, **arr}
        out.setdefault('t', t_log)
        series[topic] = out
        counts[topic] = len(log_ns)
    return RunSeries(path, series, counts, truncated)


# --------------------------------------------------------------------------- aligning on the steps


@dataclass
class AlignedRun(scoring.RunSeries):
    """:class:`core.scoring.RunSeries` of a bag plus what the figures and reports need.

    ``stamp_ns`` the step stamps; ``measurement`` the measured y = (x, y, θ, ω_L, ω_R) at the
    steps (NaN where not recorded); ``dropped`` {topic: steps of the estimate missing on it};
    ``nis_source`` where ``nis`` came from; ``source`` the bag.
    """

    stamp_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    measurement: np.ndarray = field(default_factory=lambda: np.zeros((0, 5)))
    dropped: dict[str, int] = field(default_factory=dict)
    nis_source: str = ''
    source: str = ''
    truncated: bool = False

    @property
    def steps(self) -> int:
        return len(self.t)


def topic_ns(run: RunSeries, topic: str) -> np.ndarray:
    """Integer ns the steps of ``topic`` are matched on: header stamp, else the log time."""
    s = run.series[topic]
    if 'stamp_ns' in s and len(s['stamp_ns']) == run.counts.get(topic, 0):
        return np.asarray(s['stamp_ns'], dtype=np.int64)
    if 'log_ns' in s:
        return np.asarray(s['log_ns'], dtype=np.int64)
    return np.round(np.asarray(s['t_log'], dtype=np.float64) * 1e9).astype(np.int64)


def match(steps: np.ndarray, stamps: np.ndarray) -> np.ndarray:
    """Index into ``stamps`` of each of ``steps`` (the first message with that stamp), −1 if none."""
    if len(stamps) == 0:
        return np.full(len(steps), -1, dtype=np.int64)
    order = np.argsort(stamps, kind='stable')
    s = stamps[order]
    pos = np.searchsorted(s, steps, side='left')
    pos_c = np.minimum(pos, len(s) - 1)
    ok = (pos < len(s)) & (s[pos_c] == steps)
    return np.where(ok, order[pos_c], -1)


def recorded_nis(run: RunSeries, steps: np.ndarray) -> tuple[np.ndarray, str]:
    """NIS at ``steps`` from the /diagnostics statuses carrying a ``nis`` value; NaN elsewhere."""
    nis = np.full(len(steps), np.nan)
    diag = run.series.get('/diagnostics', {})
    stamps, values, names = [], [], set()
    for st_ns, statuses in zip(diag.get('stamp_ns', []), diag.get('status', []), strict=True):
        for name, s in statuses.items():
            v = s['values'].get('nis')
            if v is not None and s['message'] not in ('ready', 'final'):
                try:
                    values.append(float(v))
                except ValueError:
                    continue
                stamps.append(int(st_ns))
                names.add(name)
    if stamps:
        idx = match(steps, np.array(stamps, dtype=np.int64))
        ok = idx >= 0
        nis[ok] = np.asarray(values)[idx[ok]]
    got = int(np.isfinite(nis).sum())
    src = f'diagnostics ({", ".join(sorted(names))}): {got} of {len(steps)} steps' if got else 'none'
    return nis, src


def _unwrap(theta: np.ndarray) -> np.ndarray:
    return np.unwrap(theta) if len(theta) else theta


def scoring_series(run: RunSeries, required: Iterable[str] = SCORING_TOPICS) -> AlignedRun:
    """One row per estimator step (``/slip_ukf/slip`` stamps), every topic matched by stamp.

    Raises :class:`BagError` naming the topics of ``required`` without any message, or when no
    step is on all of them. θ columns are unwrapped (continuous) for plotting; the scoring wraps.
    """
    required = tuple(required)
    reader.require_topics(run, required)
    S = run.series
    steps = np.unique(topic_ns(run, '/slip_ukf/slip'))
    idx: dict[str, np.ndarray] = {}
    dropped: dict[str, int] = {}
    keep = np.ones(len(steps), dtype=bool)
    for topic in required:
        idx[topic] = match(steps, topic_ns(run, topic))
        miss = idx[topic] < 0
        if miss.any():
            dropped[topic] = int(miss.sum())
        keep &= ~miss
    if not keep.any():
        raise BagError(f'{run.path}: no estimator step is on every topic of {", ".join(required)}')
    steps = steps[keep]
    idx = {t: i[keep] for t, i in idx.items()}

    def col(topic: str, key: str) -> np.ndarray:
        return np.asarray(S[topic][key])[idx[topic]]

    x_hat = np.concatenate([col('/slip_ukf/odom', 'pose'), col('/slip_ukf/joint_states', 'omega'),
                            col('/slip_ukf/slip', 'i')], axis=1)
    pose = col('/ground_truth/odom', 'pose')
    x_true = np.concatenate([pose, col('/ground_truth/joint_states', 'omega'), col('/ground_truth/slip', 'i')], axis=1)
    axle = np.stack([col(msgs.TORQUE_TOPICS[0], 'tau'), col(msgs.TORQUE_TOPICS[1], 'tau')], axis=1)
    ref = col('/reference', 'pose')
    for a in (x_hat, pose, ref):
        a[:, 2] = _unwrap(a[:, 2])
    x_true[:, 2] = pose[:, 2]
    meas = np.full((len(steps), 5), np.nan)
    if run.counts.get('/odom', 0):
        i = match(steps, topic_ns(run, '/odom'))
        meas[i >= 0, :3] = np.asarray(S['/odom']['pose'])[i[i >= 0]]
        meas[:, 2] = _unwrap(meas[:, 2]) if np.isfinite(meas[:, 2]).all() else meas[:, 2]
    if run.counts.get('/joint_states', 0):
        i = match(steps, topic_ns(run, '/joint_states'))
        meas[i >= 0, 3:5] = np.asarray(S['/joint_states']['omega'])[i[i >= 0]]
    nis, nis_source = recorded_nis(run, steps)
    return AlignedRun(
        t=steps * 1e-9, reference_pose=ref, pose=pose, x_hat=x_hat, P=col('/slip_ukf/covariance', 'P'),
        x_true=x_true, nis=nis, axle=axle, stamp_ns=steps, measurement=meas, dropped=dropped,
        nis_source=nis_source, source=str(run.path), truncated=run.truncated,
    )


# --------------------------------------------------------------------------- locating runs, metrics


@dataclass
class RunLocation:
    """A bag found from a user's path: the bag itself and, if the run directory has one, its
    ``metrics.json`` (parameters of the run)."""

    bag: Path
    run_dir: Path | None
    metrics_file: Path | None

    @property
    def label(self) -> str:
        return (self.run_dir or self.bag).name if self.bag.name in ('run.mcap', 'bag') else self.bag.stem


def locate(path: str | Path) -> RunLocation:
    """Bag of a rosbag2 directory, a bare ``.mcap``, or a run directory holding ``run.mcap`` or ``bag/``."""
    p = Path(path)
    if not p.exists():
        raise BagError(f'{p}: no such file or directory')
    if p.is_file():
        run_dir = p.parent
    elif (p / 'run.mcap').is_file():
        run_dir, p = p, p / 'run.mcap'
    elif (p / 'bag').is_dir():
        run_dir, p = p, p / 'bag'
    elif (p / 'metadata.yaml').exists() or any(p.glob('*.mcap')):
        run_dir = p.parent
    else:
        raise BagError(f'{p}: not a bag (rosbag2 directory or .mcap) nor a run directory with run.mcap or bag/')
    m = run_dir / 'metrics.json'
    return RunLocation(p, run_dir, m if m.is_file() else None)


def run_params(loc: RunLocation) -> dict[str, Any] | None:
    """The ``params`` of the run's metrics.json (every parameter used), if there is one."""
    if loc.metrics_file is None:
        return None
    try:
        return json.loads(loc.metrics_file.read_text()).get('params')
    except (OSError, ValueError):
        return None


def config_from_params(params: dict[str, Any]):
    """:class:`slip_ukf_ros.config.Config` of a metrics.json ``params`` mapping (as written by
    ``Config.as_dict``), validated again through :func:`config.load_config`."""
    import tempfile

    import yaml

    from slip_ukf_ros.config import load_config

    doc = {sec: {'ros__parameters': vals} for sec, vals in params.items()}
    with tempfile.NamedTemporaryFile('w', suffix='.yaml', delete=False) as fh:
        yaml.safe_dump(doc, fh)
    try:
        return load_config(fh.name)
    finally:
        Path(fh.name).unlink()


def load_run(path: str | Path) -> tuple[AlignedRun, RunSeries]:
    """(aligned scoring series, raw numpy series) of a bag, a bare .mcap or a run directory."""
    loc = locate(path)
    run = read_run(loc.bag)
    return scoring_series(run), run


def run_metrics(
    path: str | Path | None = None,
    steady_from: float | None = None,
    config: Any = None,
    aligned: tuple[AlignedRun, RunSeries] | None = None,
) -> dict[str, Any]:
    """Figures of merit of a recorded run (``core.scoring.score``, as slip-ukf-sim's metrics.json)
    plus what the bag says about itself: steps, dropped steps per topic, message counts,
    truncation, where the NIS came from, the estimator's step time from its diagnostics.

    ``steady_from`` (s) as in ``score``; by default taken from ``config`` (or the run directory's
    metrics.json parameters) the way ``slip-ukf-sim`` takes it. ``aligned`` reuses a
    :func:`load_run` result.
    """
    if aligned is None:
        aligned = load_run(path)
    series, run = aligned
    if steady_from is None:
        if config is None and path is not None:
            params = run_params(locate(path))
            config = config_from_params(params) if params else None
        if config is not None:
            from slip_ukf_ros.sim import steady_start

            steady_from = steady_start(config)
    out = scoring.score(series, steady_from=steady_from)
    out['steps'] = series.steps
    out['dropped_steps'] = series.dropped
    out['nis_source'] = series.nis_source
    out['messages'] = {t: n for t, n in sorted(run.counts.items()) if n}
    out['truncated'] = run.truncated
    out['source'] = str(run.path)
    t = series.t
    out['duration_s'] = float(t[-1] - t[0]) if len(t) else 0.0
    step_us = _diag_values(run, 'ukf_step_us')
    if step_us.size:
        out['timing'] = {'ukf_step_us_median': float(np.median(step_us))}
    return out


def _diag_values(run: RunSeries, key: str) -> np.ndarray:
    vals = []
    for statuses in run.series.get('/diagnostics', {}).get('status', []):
        for s in statuses.values():
            v = s['values'].get(key)
            if v is not None and s['message'] not in ('ready', 'final'):
                try:
                    vals.append(float(v))
                except ValueError:
                    pass
    return np.asarray(vals, dtype=float)


def raw_messages(path: str | Path, topics: Iterable[str] | None = None
                 ) -> tuple[dict[str, str], list[tuple[str, int, bytes]]]:
    """({topic: message type} of every channel, [(topic, log ns, CDR bytes)] of ``topics`` in file
    order) of a bag, complete or truncated (one warning), by the linear scan."""
    wanted = None if topics is None else set(topics)
    scan = reader._Scan(reader.mcap_file(path))
    out: list[tuple[str, int, bytes]] = []
    keep: dict[int, str | None] = {}
    for cid, t_ns, data in reader._scan(path, scan):
        topic = keep.get(cid, '')
        if topic == '':
            name = scan.channels[cid][0]
            topic = keep[cid] = name if wanted is None or name in wanted else None
        if topic is not None:
            out.append((topic, t_ns, bytes(data)))
    return {topic: scan.typename(cid) for cid, (topic, _sid) in scan.channels.items()}, out
