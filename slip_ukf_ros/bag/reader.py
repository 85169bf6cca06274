"""Read a recorded run (rosbag2 directory or bare ``.mcap``) into messages or numpy series.

- :func:`open_messages` yields ``(topic, t_ns, msg)`` with messages deserialised by the rosbags
  typestore (attribute access as on rclpy messages, so :mod:`slip_ukf_ros.msgs` readers apply).
  A complete file is read with rosbags' ``AnyReader`` (it opens a rosbag2 directory and a bare
  ``.mcap`` alike, checks the embedded type hashes and merges by log time).
- :func:`iter_raw` yields ``(topic, t_ns, cdr_bytes)`` without deserialising, by a linear scan of
  the MCAP records (faster than either library: see ``benchmarks/bench_bag.py``).
- A truncated file (writer killed: no footer, no metadata.yaml) is read by the same linear scan up
  to its last complete record/chunk, with one warning.
- :func:`read_series` turns a run into :class:`RunSeries`: per topic, numpy arrays of header
  stamps (s) and values; :func:`require_topics` raises :class:`BagError` naming missing topics.

Measured on this machine (2 cores, 100 s x 100 Hz, 130k messages, see the benchmark): linear
scan raw ~0.9-1.2M msg/s; AnyReader raw ~185k msg/s; mcap ``make_reader`` raw ~60k msg/s;
rosbags ``deserialize_cdr`` ~40k msg/s; ``mcap_ros2`` DecoderFactory ~15k msg/s. So
deserialisation uses rosbags, raw reading the scan.
"""

from __future__ import annotations

import logging
import struct
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import msgs as M

log = logging.getLogger(__name__)

MAGIC = b'\x89MCAP0\r\n'
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_FOOTER, _OP_DATA_END = 3, 4, 5, 6, 2, 0x0F
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_REC = struct.Struct('<BQ')  # opcode, length
_MSG = struct.Struct('<HIQQ')  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct('<QQQI')  # start, end, uncompressed size, crc


class BagError(ValueError):
    """A recording that cannot serve: missing, unreadable or lacking required topics."""


class TruncatedBagWarning(UserWarning):
    """The recording ended early (writer killed); what was complete has been read."""


# --------------------------------------------------------------------------- locating files


def mcap_file(path: str | Path) -> Path:
    """The ``.mcap`` file of a bare file or a rosbag2 directory (one storage file expected)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'{path}: no such file or directory')
    if path.is_file():
        return path
    files = sorted(path.glob('*.mcap'))
    if len(files) != 1:
        raise BagError(f'{path}: expected one .mcap file in the bag, found {len(files)}')
    return files[0]


def is_complete(path: str | Path) -> bool:
    """True when the MCAP file ends with a footer (and a directory has its metadata.yaml)."""
    path = Path(path)
    f = mcap_file(path)
    if path.is_dir() and not (path / 'metadata.yaml').exists():
        return False
    size = f.stat().st_size
    if size < 8 + 9 + 28 + 8:
        return False
    with f.open('rb') as fh:
        head = fh.read(8)
        fh.seek(size - 37)
        tail = fh.read(37)
    return head == MAGIC and tail[-8:] == MAGIC and tail[0] == _OP_FOOTER


# --------------------------------------------------------------------------- linear MCAP scan


@dataclass
class _Scan:
    """State of one linear scan: schemas {id: (name, encoding, text)}, channels {id: (topic,
    schema id)}, how far it got and whether it saw the end of the data section."""

    path: Path
    schemas: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    channels: dict[int, tuple[str, int]] = field(default_factory=dict)
    complete: bool = False
    good_bytes: int = 0
    size: int = 0

    def typename(self, cid: int) -> str:
        return self.schemas[self.channels[cid][1]][0]


def _string(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    return bytes(buf[off + 4 : off + 4 + n]).decode(), off + 4 + n


def _decompress(data: memoryview, compression: str, size: int) -> bytes | memoryview:
    if not compression:
        return data
    if compression == 'zstd':
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == 'lz4':
        import lz4.frame

        return lz4.frame.decompress(data)
    raise BagError(f'unsupported MCAP chunk compression {compression!r}')


def _records(scan: _Scan, buf: memoryview, top: bool) -> Iterator[tuple[int, int, memoryview]]:
    """(channel id, log time, data) of the message records in ``buf``; schemas and channels are
    registered on the way. At top level, stops at DataEnd/Footer or at the first incomplete
    record (``scan.complete`` tells which)."""
    off, end = (8, len(buf)) if top else (0, len(buf))
    while off < end:
        if off + 9 > end:
            break
        op, length = _REC.unpack_from(buf, off)
        body = off + 9
        nxt = body + length
        if nxt > end:
            break
        if op == _OP_MESSAGE:
            cid, _seq, t_log, _t_pub = _MSG.unpack_from(buf, body)
            yield cid, t_log, buf[body + 22 : nxt]
        elif op == _OP_CHUNK:
            _s, _e, usize, _crc = _CHUNK.unpack_from(buf, body)
            comp, p = _string(buf, body + 28)
            (clen,) = _U64.unpack_from(buf, p)
            inner = memoryview(_decompress(buf[p + 8 : p + 8 + clen], comp, usize))
            yield from _records(scan, inner, False)
        elif op == _OP_SCHEMA:
            (sid,) = _U16.unpack_from(buf, body)
            name, p = _string(buf, body + 2)
            enc, p = _string(buf, p)
            text, _ = _string(buf, p)
            scan.schemas[sid] = (name, enc, text)
        elif op == _OP_CHANNEL:
            cid, sid = struct.unpack_from('<HH', buf, body)
            topic, _ = _string(buf, body + 4)
            scan.channels[cid] = (topic, sid)
        elif top and op in (_OP_DATA_END, _OP_FOOTER):
            scan.complete = True
            scan.good_bytes = nxt
            return
        off = nxt
        if top:
            scan.good_bytes = off


def _scan(path: str | Path, scan: _Scan | None = None) -> Iterator[tuple[int, int, memoryview]]:
    f = mcap_file(path)
    data = f.read_bytes()
    scan = scan if scan is not None else _Scan(f)
    scan.size = len(data)
    if data[:8] != MAGIC:
        raise BagError(f'{f}: not an MCAP file')
    yield from _records(scan, memoryview(data), True)
    if not scan.complete:
        warnings.warn(
            f'{f}: truncated recording (writer killed?): read up to byte {scan.good_bytes} of '
            f'{scan.size}, the last complete record',
            TruncatedBagWarning,
            stacklevel=3,
        )


def iter_raw(path: str | Path) -> Iterator[tuple[str, int, memoryview]]:
    """(topic, log time ns, CDR data) in file order, not deserialised.

    The data is a ``memoryview`` into the file's buffer: ``bytes(data)`` to keep it. Works on
    complete and truncated files (one warning for the latter).
    """
    scan = _Scan(Path(path))
    channels = scan.channels
    for cid, t_ns, data in _scan(path, scan):
        yield channels[cid][0], t_ns, data


# --------------------------------------------------------------------------- deserialising


def _typestore_from_schemas(schemas: Iterable[tuple[str, str, str]]) -> Any:
    """A typestore with the embedded definitions (the Jazzy store when none are embedded)."""
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    typs: dict[str, Any] = {}
    for name, enc, text in schemas:
        if enc == 'ros2msg':
            typs.update(get_types_from_msg(text, name))
        elif enc == 'ros2idl':
            typs.update(get_types_from_idl(text))
    if not typs:
        return M.rosbags_resolver().typestore
    store = get_typestore(Stores.EMPTY)
    store.register(typs)
    return store


def open_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> Iterator[tuple[str, int, Any]]:
    """(topic, log time ns, deserialised message) of a rosbag2 directory or bare ``.mcap``.

    ``topics`` restricts the topics (None: all). A complete file goes through rosbags'
    ``AnyReader`` (log-time order); a truncated one through the linear scan (file order, which
    is log-time order for our writers) after one warning.
    """
    path = Path(path)
    wanted = None if topics is None else set(topics)
    if is_complete(path):
        from rosbags.highlevel import AnyReader, AnyReaderError

        reader = AnyReader([path])
        try:
            reader.open()
        except AnyReaderError as err:  # an unreadable index: fall back on the scan below
            log.warning('%s: rosbags could not open it (%s); scanning the records', path, err)
        else:
            try:
                conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
                deser = reader.typestore.deserialize_cdr
                for conn, t_ns, raw in reader.messages(connections=conns) if conns else ():
                    yield conn.topic, t_ns, deser(raw, conn.msgtype)
            finally:
                reader.close()
            return
    scan = _Scan(path)
    store = None
    types: dict[int, tuple[str, str]] = {}
    for cid, t_ns, raw in _scan(path, scan):
        info = types.get(cid)
        if info is None:
            store = _typestore_from_schemas(scan.schemas.values())
            info = types[cid] = (scan.channels[cid][0], scan.typename(cid))
        if wanted is None or info[0] in wanted:
            yield info[0], t_ns, store.deserialize_cdr(raw, info[1])


# --------------------------------------------------------------------------- numpy series


@dataclass
class RunSeries:
    """Numpy time series of a run: ``series[topic]`` is a dict of arrays, ``'t'`` (header stamps,
    s) first; ``counts[topic]`` the messages read; ``path`` the source; ``truncated`` whether the
    file ended early.

    Per topic (N messages):

    - ``/odom``, ``/reference``, ``/slip_ukf/odom``, ``/ground_truth/odom``: ``pose`` (N, 3)
      (x, y, θ), ``twist`` (N, 2) (v, ω), ``pose_cov`` (N, 3, 3), ``twist_cov`` (N, 2, 2)
    - ``/joint_states``: ``omega`` (N, 2) measured wheel speeds, ``torso`` (N,) (NaN if absent)
    - ``/wheel_left/torque``, ``/wheel_right/torque``: ``tau`` (N,)
    - ``/slip_ukf/slip``: ``i`` (N, 2), ``var`` (N, 2)
    - ``/slip_ukf/joint_states``: ``omega`` (N, 2)
    - ``/slip_ukf/covariance``: ``P`` (N, 7, 7)
    - ``/ground_truth/slip``: ``i`` (N, 2), NaN where the wheel was not listed (masked)
    - ``/ground_truth/joint_states``: ``omega`` (N, 2), ``slip_velocity`` (N, 2)
    - ``/clock``: ``t`` only (the clock value)
    - ``/reference_path``: ``poses`` (M, 3) of the last path message
    - ``/diagnostics``: ``level`` (N,), and ``status``: list of dicts (see msgs.diagnostics_to_dict)
    - any other topic: ``t`` of the log time only
    """

    path: Path
    series: dict[str, dict[str, Any]]
    counts: dict[str, int]
    truncated: bool = False

    def __getitem__(self, topic: str) -> dict[str, Any]:
        return self.series[topic]

    def __contains__(self, topic: object) -> bool:
        return topic in self.series and self.counts.get(topic, 0) > 0

    @property
    def topics(self) -> list[str]:
        return [k for k, n in self.counts.items() if n]


def _odometry(msg: Any) -> tuple:
    t, pose, twist, pcov = M.odometry_to_arrays(msg)
    return t, pose, twist, pcov, M.odometry_twist_cov(msg)


def _joints(names: tuple[str, ...], fields: tuple[str, ...]):
    def extract(msg: Any) -> tuple:
        d = M.joint_state_to_dict(msg)
        nan3 = (np.nan, np.nan, np.nan)
        out = [M.stamp_to_sec(msg.header.stamp)]
        for f in fields:
            k = ('position', 'velocity', 'effort').index(f)
            out.append(np.array([d.get(n, nan3)[k] for n in names]))
        return tuple(out)

    return extract


def _stamped(fn):
    return lambda msg: (M.stamp_to_sec(msg.header.stamp), fn(msg))


_ODOM = (_odometry, ('pose', 'twist', 'pose_cov', 'twist_cov'))
_EXTRACT: dict[str, tuple[Any, tuple[str, ...]]] = {
    '/odom': _ODOM,
    '/reference': _ODOM,
    '/slip_ukf/odom': _ODOM,
    '/ground_truth/odom': _ODOM,
    '/joint_states': (_joints(M.WHEEL_JOINTS, ('velocity',)), ('omega',)),
    '/wheel_left/torque': (_stamped(M.wrench_axle_torque), ('tau',)),
    '/wheel_right/torque': (_stamped(M.wrench_axle_torque), ('tau',)),
    '/slip_ukf/slip': (_joints(M.WHEEL_JOINTS, ('position', 'velocity')), ('i', 'var')),
    '/slip_ukf/joint_states': (_joints(M.WHEEL_JOINTS, ('velocity',)), ('omega',)),
    '/slip_ukf/covariance': (lambda m: (np.nan, M.covariance_from_array(m)), ('P',)),
    '/ground_truth/slip': (_joints(M.WHEEL_JOINTS, ('position',)), ('i',)),
    '/ground_truth/joint_states': (
        _joints(M.WHEEL_JOINTS, ('velocity', 'effort')), ('omega', 'slip_velocity')),
    '/clock': (lambda m: (M.stamp_to_sec(m.clock),), ()),
}


def read_series(path: str | Path, topics: Iterable[str] | None = None) -> RunSeries:
    """Numpy time series of a run (see :class:`RunSeries` for the arrays per topic).

    ``/slip_ukf/covariance`` has no header: its ``t`` is the log time. Topics of
    :data:`msgs.TOPICS` absent from the file are present with zero-length arrays and count 0.
    """
    path = Path(path)
    rows: dict[str, list] = {}
    log_t: dict[str, list[float]] = {}
    extra: dict[str, Any] = {}
    torso: list[float] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter('always', TruncatedBagWarning)
        for topic, t_ns, msg in open_messages(path, topics):
            log_t.setdefault(topic, []).append(t_ns * 1e-9)
            spec = _EXTRACT.get(topic)
            if spec is not None:
                rows.setdefault(topic, []).append(spec[0](msg))
                if topic == '/joint_states':
                    torso.append(M.joint_state_to_dict(msg).get(M.TORSO_JOINT, (np.nan,))[0])
            elif topic == '/reference_path':
                extra['/reference_path'] = M.path_to_array(msg)
            elif topic == '/diagnostics':
                d = M.diagnostics_to_dict(msg)
                rows.setdefault(topic, []).append(
                    (M.stamp_to_sec(msg.header.stamp),
                     max((s['level'] for s in d.values()), default=0), d))
            else:
                rows.setdefault(topic, []).append((t_ns * 1e-9,))
    truncated = False
    for w in caught:  # re-issue the truncation warning once, from here
        if issubclass(w.category, TruncatedBagWarning):
            truncated = True
            warnings.warn(str(w.message), TruncatedBagWarning, stacklevel=2)
        else:
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)

    series: dict[str, dict[str, Any]] = {}
    counts: dict[str, int] = {}
    names = set(M.TOPICS) | set(log_t)
    if topics is not None:
        names &= set(topics)
    for topic in sorted(names):
        r = rows.get(topic, [])
        counts[topic] = len(log_t.get(topic, []))
        spec = _EXTRACT.get(topic)
        out: dict[str, Any] = {'t_log': np.asarray(log_t.get(topic, []), dtype=np.float64)}
        if topic == '/reference_path':
            out['t'] = out['t_log']
            out['poses'] = extra.get(topic, np.zeros((0, 3)))
        elif topic == '/diagnostics':
            out['t'] = np.array([x[0] for x in r], dtype=np.float64)
            out['level'] = np.array([x[1] for x in r], dtype=np.int64)
            out['status'] = [x[2] for x in r]
        elif spec is not None:
            cols = list(zip(*r)) if r else [[] for _ in range(1 + len(spec[1]))]
            out['t'] = np.asarray(cols[0], dtype=np.float64)
            for k, name in enumerate(spec[1]):
                out[name] = np.asarray(cols[k + 1], dtype=np.float64)
                if not r:  # keep the trailing shape of an empty series
                    out[name] = out[name].reshape(0, *_EMPTY_SHAPES.get(name, ()))
            if topic == '/joint_states':
                out['torso'] = np.asarray(torso, dtype=np.float64)
        else:
            out['t'] = out['t_log']
        if topic == '/slip_ukf/covariance':
            out['t'] = out['t_log']
        series[topic] = out
    return RunSeries(path, series, counts, truncated)


_EMPTY_SHAPES = {
    'pose': (3,), 'twist': (2,), 'pose_cov': (3, 3), 'twist_cov': (2, 2), 'omega': (2,),
    'i': (2,), 'var': (2,), 'P': (7, 7), 'slip_velocity': (2,),
}


def require_topics(series: RunSeries, topics: Iterable[str]) -> None:
    """Raise :class:`BagError` naming every topic of ``topics`` with no message in ``series``."""
    missing = [t for t in topics if series.counts.get(t, 0) == 0]
    if missing:
        raise BagError(f'{series.path}: missing required topics: {", ".join(missing)}')


def message_counts(path: str | Path) -> dict[str, int]:
    """{topic: messages} by a raw scan (complete or truncated files)."""
    counts: dict[str, int] = {}
    for topic, _t, _d in iter_raw(path):
        counts[topic] = counts.get(topic, 0) + 1
    return counts
