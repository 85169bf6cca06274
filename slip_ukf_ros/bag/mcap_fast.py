"""A chunked, indexed MCAP file written from the mcap library's public records, at the speed of the bytes.

:class:`McapStreamWriter` writes the file ``mcap.writer.Writer`` writes with its defaults
(chunked, every index, schemas and channels repeated in the summary, statistics, summary
offsets, CRCs of the chunks and the summary): the same records in the same order, so the same
bytes (test/test_speed_bag.py compares the files byte for byte). The records are the library's
documented ``mcap.records`` classes serialised into ``mcap.data_stream.RecordBuilder``; only the
Message records and their chunk's message index are written here without a record object:
:meth:`McapStreamWriter.add_message` with one ``struct.pack`` per message (~3x less time than
``Writer.add_message``), :meth:`McapStreamWriter.add_many` for many at once with numpy (chunk
boundaries, time ranges, message indices, statistics) and one joined write per chunk. Nothing
of the library's private state is used, so no mcap release can break it silently.
"""

from __future__ import annotations

import io
import struct
import zlib
from collections import defaultdict
from collections.abc import Sequence
from typing import Any, BinaryIO

import numpy as np
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    MessageIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

#: the 8 magic bytes that open and close an MCAP file (spec: "\x89MCAP0\r\n")
MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEADER = struct.Struct("<BQHIQQ")  # Message record: opcode, length, channel, sequence, log, publish
_MESSAGE = int(Opcode.MESSAGE)
_FOOTER_HEAD = struct.Struct("<BQQQ")  # Footer record up to its CRC: opcode, length, two offsets
COMPRESSIONS = ("zstd", "lz4", "")


class FastMessageIndex(MessageIndex):
    """``mcap.records.MessageIndex`` whose ``write`` serialises its (log time, offset) pairs with
    one ``tobytes``: the bytes of the library's two ``write8`` per record."""

    def write(self, stream: RecordBuilder) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(np.array(self.records, dtype="<u8").reshape(-1, 2).tobytes())
        stream.finish_record()


def _compressor(compression: str) -> Any:
    """``bytes -> bytes`` of a chunk compression ('zstd', 'lz4' or '' for none), as the library's
    writer compresses (zstandard's and lz4.frame's defaults)."""
    if compression == "zstd":
        import zstandard

        return zstandard.compress
    if compression == "lz4":
        import lz4.frame

        return lz4.frame.compress
    if compression == "":
        return bytes
    raise ValueError(f"compression must be one of 'zstd', 'lz4', '', not {compression!r}")


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


class McapStreamWriter:
    """Writes one chunked MCAP file into ``stream`` (a binary file opened for writing; its
    position is the file's offset): ``start``, ``register_schema``, ``register_channel``,
    ``add_message`` / ``add_many``, ``finish``, with ``mcap.writer.Writer``'s arguments.

    ``chunk_size`` (bytes): a chunk is closed once its uncompressed records exceed it;
    ``compression``: 'zstd', 'lz4' or ''.
    """

    def __init__(self, stream: BinaryIO, chunk_size: int = 1024 * 1024, compression: str = "zstd"):
        self.stream = stream
        self.chunk_size = int(chunk_size)
        self.compression = compression
        self._compress = _compressor(compression)
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.stats = Statistics(
            attachment_count=0,
            channel_count=0,
            channel_message_counts=defaultdict(int),
            chunk_count=0,
            message_count=0,
            metadata_count=0,
            message_start_time=0,
            message_end_time=0,
            schema_count=0,
        )
        self._counts = self.stats.channel_message_counts  # messages per channel id
        self.chunk_indexes: list[ChunkIndex] = []
        self._chunk = io.BytesIO()  # the open chunk's uncompressed records
        self._indices: dict[int, FastMessageIndex] = {}  # the open chunk's message index per channel
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0  # the open chunk's log time range (ns)

    # ---- records around the messages
    def start(self, profile: str = "", library: str = "") -> None:
        self.stream.write(MAGIC + _record_bytes(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A new schema's id (1, 2, ...), its record into the open chunk."""
        schema = self.schemas[len(self.schemas) + 1] = Schema(
            id=len(self.schemas) + 1, name=name, encoding=encoding, data=data
        )
        self.stats.schema_count += 1
        self._chunk_record(schema)
        return schema.id

    def register_channel(
        self, topic: str, message_encoding: str, schema_id: int, metadata: dict[str, str] | None = None
    ) -> int:
        """A new channel's id (1, 2, ...), its record into the open chunk."""
        channel = self.channels[len(self.channels) + 1] = Channel(
            id=len(self.channels) + 1,
            topic=topic,
            message_encoding=message_encoding,
            schema_id=schema_id,
            metadata=dict(metadata or {}),
        )
        self.stats.channel_count += 1
        self._chunk_record(channel)
        return channel.id

    def _chunk_record(self, record: McapRecord) -> None:
        self._chunk.write(_record_bytes(record))
        if self._chunk.tell() > self.chunk_size:
            self._finish_chunk()

    # ---- messages
    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        """One Message record into the open chunk (times in ns), as ``Writer.add_message``."""
        stats, buf = self.stats, self._chunk
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        self._counts[channel_id] += 1
        stats.message_count += 1
        if self._chunk_messages == 0 or log_time < self._chunk_start:
            self._chunk_start = log_time
        if log_time > self._chunk_end:
            self._chunk_end = log_time
        index = self._indices.get(channel_id)
        if index is None:
            index = self._indices[channel_id] = FastMessageIndex(channel_id=channel_id, records=[])
        index.records.append((log_time, buf.tell()))
        self._chunk_messages += 1
        buf.write(_MESSAGE_HEADER.pack(_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time))
        buf.write(data)
        if buf.tell() > self.chunk_size:
            self._finish_chunk()

    def add_many(self, cids: Any, times: Any, datas: Sequence[bytes], seqs: Any) -> None:
        """Many messages, the same bytes as :meth:`add_message` called for each in turn (tested):
        channel ids ``(n,)``, log times ``(n,)`` ns (publish time = log time), ``n`` CDR payloads,
        sequence numbers ``(n,)``. The Python work per message is one ``struct.pack``."""
        cids, times = np.asarray(cids, dtype=np.int64), np.asarray(times, dtype=np.int64)
        n = len(cids)
        if n == 0:
            return
        lengths = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        ends = np.cumsum(lengths + 31)  # record end offsets, all records laid end to end
        headers = list(
            map(
                _MESSAGE_HEADER.pack,
                [_MESSAGE] * n,
                (lengths + 22).tolist(),
                cids.tolist(),
                np.asarray(seqs).tolist(),
                times.tolist(),
                times.tolist(),
            )
        )
        start = 0
        while start < n:
            before = int(ends[start - 1]) if start else 0
            base = self._chunk.tell() - before  # chunk offset of record 0
            # through the record that overflows the chunk
            stop = int(np.searchsorted(ends, self.chunk_size - base, side="right")) + 1
            stop = min(max(stop, start + 1), n)
            offsets = base + np.concatenate([[before], ends[start : stop - 1]])
            self._add_chunk_part(cids[start:stop], times[start:stop], offsets, headers[start:stop], datas[start:stop])
            if self._chunk.tell() > self.chunk_size:
                self._finish_chunk()
            start = stop

    def _add_chunk_part(
        self, cids: Any, times: Any, offsets: Any, headers: list[bytes], datas: Sequence[bytes]
    ) -> None:
        """Messages into the open chunk: statistics, time range, message index, the records."""
        stats = self.stats
        t_min, t_max = int(times.min()), int(times.max())
        stats.message_start_time = t_min if stats.message_count == 0 else min(stats.message_start_time, t_min)
        stats.message_end_time = max(stats.message_end_time, t_max)
        stats.message_count += len(cids)
        self._chunk_start = t_min if self._chunk_messages == 0 else min(self._chunk_start, t_min)
        self._chunk_end = max(self._chunk_end, t_max)
        self._chunk_messages += len(cids)
        _, first = np.unique(cids, return_index=True)
        for cid in cids[np.sort(first)].tolist():  # channels in the order of their first message
            mine = cids == cid
            self._counts[cid] += int(mine.sum())
            index = self._indices.get(cid)
            if index is None:
                index = self._indices[cid] = FastMessageIndex(channel_id=cid, records=[])
            index.records.extend(zip(times[mine].tolist(), offsets[mine].tolist(), strict=True))
        joined = [b""] * (2 * len(headers))
        joined[::2], joined[1::2] = headers, datas
        self._chunk.write(b"".join(joined))

    # ---- chunks and the summary
    def _finish_chunk(self) -> None:
        """The open chunk (if it has a message), its message indexes and its chunk index."""
        if self._chunk_messages == 0:
            return
        self.stats.chunk_count += 1
        data = self._chunk.getvalue()
        packed = self._compress(data)
        chunk = Chunk(
            compression=self.compression,
            data=packed,
            message_start_time=self._chunk_start,
            message_end_time=self._chunk_end,
            uncompressed_crc=zlib.crc32(data),
            uncompressed_size=len(data),
        )
        chunk_start = self.stream.tell()
        chunk_bytes = _record_bytes(chunk)
        self.stream.write(chunk_bytes)
        index = ChunkIndex(
            message_start_time=self._chunk_start,
            message_end_time=self._chunk_end,
            chunk_start_offset=chunk_start,
            chunk_length=len(chunk_bytes),
            message_index_offsets={},
            message_index_length=0,
            compression=self.compression,
            compressed_size=len(packed),
            uncompressed_size=len(data),
        )
        indexes = RecordBuilder()
        for cid, message_index in self._indices.items():
            index.message_index_offsets[cid] = chunk_start + len(chunk_bytes) + indexes.count
            message_index.write(indexes)
        index.message_index_length = indexes.count
        self.stream.write(indexes.end())
        self.chunk_indexes.append(index)
        self._chunk = io.BytesIO()
        self._indices = {}
        self._chunk_messages = 0
        self._chunk_start = self._chunk_end = 0

    def finish(self) -> None:
        """The last chunk, DataEnd, the summary (schemas, channels, statistics, chunk indexes, the
        empty attachment and metadata index groups, their summary offsets), the footer and the
        closing magic. The stream stays open."""
        self._finish_chunk()
        self.stream.write(_record_bytes(DataEnd(data_section_crc=0)))
        summary_start = self.stream.tell()
        summary = RecordBuilder()
        offsets = []
        groups = (
            (Opcode.SCHEMA, self.schemas.values()),
            (Opcode.CHANNEL, self.channels.values()),
            (Opcode.STATISTICS, [self.stats]),
            (Opcode.CHUNK_INDEX, self.chunk_indexes),
            (Opcode.ATTACHMENT_INDEX, []),
            (Opcode.METADATA_INDEX, []),
        )
        for opcode, records in groups:
            group_start = summary.count
            for record in records:
                record.write(summary)
            offsets.append(
                SummaryOffset(
                    group_opcode=opcode,
                    group_start=summary_start + group_start,
                    group_length=summary.count - group_start,
                )
            )
        offset_start = summary_start + summary.count
        for offset in offsets:
            offset.write(summary)
        data = summary.end()
        crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offset_start), zlib.crc32(data))
        self.stream.write(data)
        self.stream.write(
            _record_bytes(Footer(summary_start=summary_start, summary_offset_start=offset_start, summary_crc=crc))
            + MAGIC
        )
