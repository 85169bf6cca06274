"""The MCAP container, record by record: locating the file, the linear scan (complete and
truncated files), the message-index fast path, raw CDR messages.

Nothing here deserialises a message: the records' bytes go to :mod:`slip_ukf_ros.bag.reader`
(rosbags' deserialisers) or to :mod:`slip_ukf_ros.bag.columns` (numpy column decoding). A file
whose writer was killed (no footer) is read up to its last complete record with one
:class:`TruncatedBagWarning`. Layout of the records: https://mcap.dev/spec (opcodes below).
"""

from __future__ import annotations

import struct
import warnings
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import numpy as np

from slip_ukf_ros.wire import msgs

MAGIC = b"\x89MCAP0\r\n"
_OP_MESSAGE_INDEX = 0x07
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK, _OP_FOOTER, _OP_DATA_END = 3, 4, 5, 6, 2, 0x0F
_U16, _U32, _U64 = struct.Struct("<H"), struct.Struct("<I"), struct.Struct("<Q")
_REC = struct.Struct("<BQ")  # opcode, length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, crc


class BagError(ValueError):
    """A recording that cannot serve: missing, unreadable or lacking required topics."""


class TruncatedBagWarning(UserWarning):
    """The recording ended early (writer killed); what was complete has been read."""


class IndexedRows(NamedTuple):
    """The messages of one topic found through the message index: record data ``big[starts[k] :
    starts[k] + lengths[k]]`` (``big`` the decompressed chunks, concatenated), log times (ns)."""

    big: np.ndarray
    starts: np.ndarray
    lengths: np.ndarray
    log_ns: np.ndarray


def mcap_file(path: str | Path) -> Path:
    """The ``.mcap`` file of a bare file or a rosbag2 directory (one storage file expected)."""
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such file or directory")
    if path.is_file():
        return path
    files = sorted(path.glob("*.mcap"))
    if len(files) != 1:
        raise BagError(f"{path}: expected one .mcap file in the bag, found {len(files)}")
    return files[0]


def is_complete(path: str | Path) -> bool:
    """True when the MCAP file ends with a footer (and a directory has its metadata.yaml)."""
    path = Path(path)
    f = mcap_file(path)
    if path.is_dir() and not (path / "metadata.yaml").exists():
        return False
    size = f.stat().st_size
    if size < 8 + 9 + 28 + 8:
        return False
    with f.open("rb") as fh:
        head = fh.read(8)
        fh.seek(size - 37)
        tail = fh.read(37)
    return head == MAGIC and tail[-8:] == MAGIC and tail[0] == _OP_FOOTER


# --------------------------------------------------------------------------- linear MCAP scan


@dataclass
class Scan:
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


def check_type(path: str | Path, topic: str, typename: str) -> None:
    """BagError unless a topic of :data:`slip_ukf_ros.wire.msgs.TOPICS` has its own message type (a
    bag whose ``/odom`` is ``std_msgs/msg/String`` is not a run of ours); other topics pass."""
    expected = msgs.TOPICS.get(topic)
    if expected is not None and typename != expected:
        raise BagError(f"{path}: topic {topic} has message type {typename}, expected {expected}")


def read_string(buf: memoryview, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    return bytes(buf[off + 4 : off + 4 + n]).decode(), off + 4 + n


def decompress(data: memoryview, compression: str, size: int) -> bytes | memoryview:
    if not compression:
        return data
    if compression == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(data, max_output_size=size)
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(data)
    raise BagError(f"unsupported MCAP chunk compression {compression!r}")


def records(scan: Scan, buf: memoryview, top: bool) -> Iterator[tuple[int, int, memoryview]]:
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
            comp, p = read_string(buf, body + 28)
            (clen,) = _U64.unpack_from(buf, p)
            inner = memoryview(decompress(buf[p + 8 : p + 8 + clen], comp, usize))
            yield from records(scan, inner, False)
        elif op == _OP_SCHEMA:
            (sid,) = _U16.unpack_from(buf, body)
            name, p = read_string(buf, body + 2)
            enc, p = read_string(buf, p)
            text, _ = read_string(buf, p)
            scan.schemas[sid] = (name, enc, text)
        elif op == _OP_CHANNEL:
            cid, sid = struct.unpack_from("<HH", buf, body)
            topic, _ = read_string(buf, body + 4)
            check_type(scan.path, topic, scan.schemas[sid][0] if sid in scan.schemas else "")
            scan.channels[cid] = (topic, sid)
        elif top and op in (_OP_DATA_END, _OP_FOOTER):
            scan.complete = True
            scan.good_bytes = nxt
            return
        off = nxt
        if top:
            scan.good_bytes = off


def scan_records(path: str | Path, scan: Scan | None = None) -> Iterator[tuple[int, int, memoryview]]:
    f = mcap_file(path)
    data = f.read_bytes()
    scan = scan if scan is not None else Scan(f)
    scan.size = len(data)
    if data[:8] != MAGIC:
        raise BagError(f"{f}: not an MCAP file")
    yield from records(scan, memoryview(data), True)
    if not scan.complete and scan.good_bytes <= len(MAGIC):
        raise BagError(f"{f}: MCAP magic, then no valid MCAP record (the file is {scan.size} bytes of something else)")
    if not scan.complete:
        warnings.warn(
            f"{f}: truncated recording (writer killed?): read up to byte {scan.good_bytes} of "
            f"{scan.size}, the last complete record",
            TruncatedBagWarning,
            stacklevel=3,
        )


def iter_raw(path: str | Path) -> Iterator[tuple[str, int, memoryview]]:
    """(topic, log time ns, CDR data) in file order, not deserialised.

    The data is a ``memoryview`` into the file's buffer: ``bytes(data)`` to keep it. Works on
    complete and truncated files (one warning for the latter).
    """
    scan = Scan(Path(path))
    channels = scan.channels
    for cid, t_ns, data in scan_records(path, scan):
        yield channels[cid][0], t_ns, data


def index_scan(path: Path, wanted: set[str] | None) -> tuple[Scan, dict[str, IndexedRows]] | None:
    """Messages of the wanted topics of a chunked, indexed MCAP file, found through the message
    index records that follow every chunk (no per-message Python work): {topic: IndexedRows}.

    None when the file is not like that (truncated, unchunked, a chunk without index): the caller
    then scans record by record.
    """
    f = mcap_file(path)
    data = f.read_bytes()
    if data[:8] != MAGIC:
        raise BagError(f"{f}: not an MCAP file")
    mv = memoryview(data)
    scan = Scan(f)
    scan.size = len(data)
    chunks: list[np.ndarray] = []
    base = 0
    parts: dict[int, list[tuple[np.ndarray, np.ndarray]]] = {}  # channel -> [(global starts of records, log)]
    cur: memoryview | None = None
    cur_scanned = False
    indexed = True
    off = 8
    rec, u16, u32, u64 = _REC, _U16, _U32, _U64
    while True:
        if off + 9 > len(data):
            return None  # no end record: truncated
        op, length = rec.unpack_from(data, off)
        body, nxt = off + 9, off + 9 + length
        if nxt > len(data):
            return None
        if op == _OP_CHUNK:
            if not indexed:
                return None  # the previous chunk had no message index
            _s, _e, usize, _crc = _CHUNK.unpack_from(data, body)
            comp, p = read_string(mv, body + 28)
            (clen,) = u64.unpack_from(data, p)
            cur = memoryview(decompress(mv[p + 8 : p + 8 + clen], comp, usize))
            if chunks:
                base += len(chunks[-1])
            chunks.append(np.frombuffer(cur, dtype=np.uint8))
            cur_scanned, indexed = False, False
        elif op == _OP_MESSAGE_INDEX:
            indexed = True
            (cid,) = u16.unpack_from(data, body)
            (nbytes,) = u32.unpack_from(data, body + 2)
            entries = np.frombuffer(data, dtype="<u8", count=nbytes // 8, offset=body + 6).reshape(-1, 2)
            if cid not in scan.channels and not cur_scanned and cur is not None:
                for _ in records(scan, cur, False):  # registers the chunk's schemas/channels
                    pass
                cur_scanned = True
            if cid not in scan.channels:
                return None
            topic = scan.channels[cid][0]
            if wanted is None or topic in wanted:
                starts = entries[:, 1].astype(np.int64) + base
                parts.setdefault(cid, []).append((starts, entries[:, 0].astype(np.int64)))
        elif op == _OP_SCHEMA or op == _OP_CHANNEL:
            for _ in records(scan, mv[off:nxt], False):
                pass
        elif op == _OP_MESSAGE:
            return None  # messages outside chunks
        elif op in (_OP_DATA_END, _OP_FOOTER):
            break
        off = nxt
    if not indexed:
        return None
    big = np.concatenate(chunks) if chunks else np.zeros(0, dtype=np.uint8)
    out: dict[str, IndexedRows] = {}
    for cid, plist in parts.items():
        rows = _indexed_rows(big, cid, plist)
        if rows is None:
            return None
        out[scan.channels[cid][0]] = rows
    scan.complete = True
    return scan, out


def _indexed_rows(big: np.ndarray, cid: int, plist: list[tuple[np.ndarray, np.ndarray]]) -> IndexedRows | None:
    """The message records of channel ``cid`` at the indexed offsets into ``big``, in file order;
    None unless every offset holds a message record of that channel."""
    recs = np.concatenate([a for a, _ in plist])
    logs = np.concatenate([b for _, b in plist])
    order = np.argsort(recs, kind="stable")  # file order
    recs, logs = recs[order], logs[order]
    if len(recs) and (recs.max() + 31 > len(big) or np.any(big[recs] != _OP_MESSAGE)):
        return None
    head = np.lib.stride_tricks.sliding_window_view(big, 11)[recs]  # opcode, length, channel id
    reclen = head[:, 1:9].copy().view("<u8").reshape(-1).astype(np.int64)
    if np.any(head[:, 9:11].copy().view("<u2").reshape(-1) != cid):
        return None
    return IndexedRows(big, recs + 9 + 22, reclen - 22, logs)


def raw_messages(
    path: str | Path, topics: Iterable[str] | None = None
) -> tuple[dict[str, str], list[tuple[str, int, bytes]]]:
    """({topic: message type} of every channel, [(topic, log ns, CDR bytes)] of ``topics`` in file
    order) of a bag, complete or truncated (one warning), by the linear scan."""
    wanted = None if topics is None else set(topics)
    scan = Scan(mcap_file(path))
    out: list[tuple[str, int, bytes]] = []
    keep: dict[int, str | None] = {}
    for cid, t_ns, data in scan_records(path, scan):
        topic = keep.get(cid, "")
        if topic == "":
            name = scan.channels[cid][0]
            topic = keep[cid] = name if wanted is None or name in wanted else None
        if topic is not None:
            out.append((topic, t_ns, bytes(data)))
    return {topic: scan.typename(cid) for cid, (topic, _sid) in scan.channels.items()}, out


def raw_in_file_order(path: str | Path, keep: Callable[[str], bool]) -> tuple[list[str], np.ndarray, np.ndarray, list]:
    """``(topics, which, log ns, data)`` of the messages of the topics ``keep`` accepts, in file
    order: message j is of ``topics[which[j]]``, its CDR ``data[j]`` a memoryview into the
    decompressed chunks. Through the message index (:func:`index_scan`) where the file has one,
    else by the linear scan (:func:`iter_raw`); the same messages either way."""
    found = index_scan(mcap_file(path), None)
    if found is None:
        rows = [m for m in iter_raw(path) if keep(m[0])]
        topics = list(dict.fromkeys(m[0] for m in rows))
        slot = {t: i for i, t in enumerate(topics)}
        return (
            topics,
            np.array([slot[m[0]] for m in rows], dtype=np.int64),
            np.array([m[1] for m in rows], dtype=np.int64),
            [m[2] for m in rows],
        )
    _, by_topic = found
    topics = [t for t in by_topic if keep(t)]
    if not topics:
        return [], np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), []
    parts = [by_topic[t] for t in topics]
    starts = np.concatenate([r.starts for r in parts])
    order = np.argsort(starts, kind="stable")  # file order: offsets into the chunks laid end to end
    which = np.concatenate([np.full(len(r.starts), i, dtype=np.int64) for i, r in enumerate(parts)])[order]
    lengths = np.concatenate([r.lengths for r in parts])[order]
    log_ns = np.concatenate([r.log_ns for r in parts])[order]
    big = memoryview(parts[0].big)
    return (
        topics,
        which,
        log_ns,
        [big[a:b] for a, b in zip(starts[order].tolist(), (starts[order] + lengths).tolist(), strict=True)],
    )


def message_counts(path: str | Path) -> dict[str, int]:
    """{topic: messages} by a raw scan (complete or truncated files)."""
    counts: dict[str, int] = {}
    for topic, _t, _d in iter_raw(path):
        counts[topic] = counts.get(topic, 0) + 1
    return counts
