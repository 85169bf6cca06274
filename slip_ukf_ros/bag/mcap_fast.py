"""The mcap library's ``Writer.add_message`` at the speed of the bytes, the same file (tested).

:func:`fast_add` adds one message as ``Writer.add_message`` + ``ChunkBuilder.add_message`` do,
without a ``Message`` object; :func:`fast_add_many` adds many with numpy (chunk boundaries, time
ranges, message indices, statistics) and one joined write per chunk; the chunks' message index
records are serialised with one ``tobytes`` (:func:`message_index_type`) instead of two
``struct.pack`` per message. Both reach into the library's private state and return None where
this mcap version's internals differ from what they were written for (the caller then uses the
library's own ``add_message``); test/test_speed_bag.py compares the files byte for byte.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from functools import lru_cache
from typing import Any

import numpy as np

_MESSAGE_HEADER = struct.Struct('<BQHIQQ')  # MCAP Message record: opcode, length, then its fields


def _internals(writer: Any) -> tuple | None:
    """``(statistics, chunk builder, its record buffer, chunk size, finalize, the MessageIndex
    type to use)`` of a chunked mcap ``Writer``, or None where this mcap version's internals differ
    from what they were written for."""
    stats = getattr(writer, '_Writer__statistics', None)
    cb = getattr(writer, '_Writer__chunk_builder', None)
    chunk_size = getattr(writer, '_Writer__chunk_size', None)
    finalize = getattr(writer, '_Writer__finalize_chunk', None)
    rw = getattr(cb, 'record_writer', None)
    if None in (stats, chunk_size, finalize, rw) or not hasattr(rw, '_buffer') or not hasattr(cb, 'message_indices'):
        return None
    return stats, cb, rw, chunk_size, finalize, message_index_type()


def fast_add(writer: Any) -> Any:
    """A faster ``writer.add_message`` for a chunked mcap ``Writer``, or None (see :func:`_internals`).

    It does what ``Writer.add_message`` + ``ChunkBuilder.add_message`` do (statistics, the chunk's
    time range and message index, the Message record, the chunk-size check) without building a
    ``Message`` object and with one ``struct.pack`` per record: ~3× less time per message. The
    file is byte-identical to the library's own path (test/test_speed_bag.py).
    """
    parts = _internals(writer)
    if parts is None:
        return None
    stats, cb, rw, chunk_size, finalize, index_type = parts
    pack = _MESSAGE_HEADER.pack
    counts = stats.channel_message_counts

    def add(channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int) -> None:
        if stats.message_count == 0:
            stats.message_start_time = log_time
        elif log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        counts[channel_id] += 1
        stats.message_count += 1
        if cb.num_messages == 0:
            cb.message_start_time = log_time
        elif log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        buf = rw._buffer
        index = cb.message_indices.get(channel_id)
        if not index:
            index = cb.message_indices[channel_id] = index_type(channel_id=channel_id, records=[])
        index.records.append((log_time, buf.tell()))
        cb.num_messages += 1
        buf.write(pack(5, 22 + len(data), channel_id, sequence, log_time, publish_time))
        buf.write(data)
        if buf.tell() > chunk_size:
            finalize()

    return add


def fast_add_many(writer: Any) -> Any:
    """Many messages at once, the same bytes as :func:`fast_add` called for each in turn (tested):
    ``add_many(channel_ids (n,), log_times (n,) ns, data [n bytes], sequences (n,))``, publish
    time = log time. The chunk boundaries, the chunks' time ranges and message indices and the
    statistics are computed with numpy, one chunk's records joined into one write: the Python
    work per message is one ``struct.pack``. None where :func:`_internals` is."""
    parts = _internals(writer)
    if parts is None:
        return None
    stats, cb, rw, chunk_size, finalize, index_type = parts
    pack = _MESSAGE_HEADER.pack

    def add_many(cids: Any, times: Any, datas: Sequence[bytes], seqs: Any) -> None:
        cids, times = np.asarray(cids, dtype=np.int64), np.asarray(times, dtype=np.int64)
        n = len(cids)
        if n == 0:
            return
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        ends = np.cumsum(lengths + 31)  # record end offsets, all records laid end to end
        headers = list(map(pack, [5] * n, (lengths + 22).tolist(), cids.tolist(), np.asarray(seqs).tolist(),
                           times.tolist(), times.tolist()))
        start = 0
        while start < n:
            base = rw._buffer.tell() - (int(ends[start - 1]) if start else 0)  # chunk offset of record 0
            stop = int(np.searchsorted(ends, chunk_size - base, side='right')) + 1  # through the one that overflows
            stop = min(max(stop, start + 1), n)
            _add_chunk_part(stats, cb, rw, index_type, cids[start:stop], times[start:stop],
                            base + np.concatenate([[ends[start - 1] if start else 0], ends[start:stop - 1]]),
                            headers[start:stop], datas[start:stop])
            if rw._buffer.tell() > chunk_size:
                finalize()
            start = stop

    return add_many


def _add_chunk_part(stats: Any, cb: Any, rw: Any, index_type: type, cids: Any, times: Any, offsets: Any,
                    headers: list[bytes], datas: Sequence[bytes]) -> None:
    """Messages into the open chunk: statistics, time range, message index, the records."""
    t_min, t_max = int(times.min()), int(times.max())
    stats.message_start_time = t_min if stats.message_count == 0 else min(stats.message_start_time, t_min)
    stats.message_end_time = max(stats.message_end_time, t_max)
    stats.message_count += len(cids)
    cb.message_start_time = t_min if cb.num_messages == 0 else min(cb.message_start_time, t_min)
    cb.message_end_time = max(cb.message_end_time, t_max)
    cb.num_messages += len(cids)
    _, first = np.unique(cids, return_index=True)
    for cid in cids[np.sort(first)].tolist():  # channels in the order of their first message
        mine = cids == cid
        stats.channel_message_counts[cid] += int(mine.sum())
        index = cb.message_indices.get(cid)
        if not index:
            index = cb.message_indices[cid] = index_type(channel_id=cid, records=[])
        index.records.extend(zip(times[mine].tolist(), offsets[mine].tolist(), strict=True))
    joined = [b''] * (2 * len(headers))
    joined[::2], joined[1::2] = headers, datas
    rw._buffer.write(b''.join(joined))




@lru_cache(maxsize=1)
def message_index_type() -> type:
    """``mcap.records.MessageIndex`` whose ``write`` serialises its (log time, offset) pairs with
    one ``tobytes``: the bytes of the library's two ``write8`` per record."""
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex

    class FastMessageIndex(MessageIndex):
        def write(self, stream: Any) -> None:
            stream.start_record(Opcode.MESSAGE_INDEX)
            stream.write2(self.channel_id)
            stream.write4(len(self.records) * 16)
            stream.write(np.array(self.records, dtype='<u8').reshape(-1, 2).tobytes())
            stream.finish_record()

    return FastMessageIndex
