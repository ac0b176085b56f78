"""A chunked MCAP file writer on the ``mcap`` package's public records: fast per message.

:class:`ChunkedMcapWriter` writes what :class:`mcap.writer.Writer` writes with its defaults
(chunks with CRCs, message and chunk indexes, repeated schemas and channels, statistics,
summary offsets, a summary CRC; no data section CRC), byte for byte
(``test/test_bag_chunks.py`` compares the two on any sequence of calls), through the same
public interface (``start``, ``register_schema``, ``register_channel``, ``add_metadata``,
``add_attachment``, ``flush``, ``finish``) plus :meth:`ChunkedMcapWriter.add`, which takes a
message as plain values.

Why not the Writer itself: its ``add_message`` builds a ``Message`` dataclass and a dozen
``struct.pack`` / ``BytesIO`` calls per message, and keeps each chunk's message index as a
list of tuples and every chunk index as an object until ``finish()``: the recorder's
largest cost per message at 1 kHz, on the plant's step thread where a composed recorder
drains, and memory growing with the recording (about 3 KB per chunk). Here a message record
is one ``struct.pack`` into a ``bytearray``, a channel's message index an ``array('Q')``
written as one block, and a chunk index is serialized when its chunk closes. Every other
record is the library's own (:mod:`mcap.records`, written with
:class:`mcap.data_stream.RecordBuilder`); compression is the library's choice
(``zstandard.compress``, ``lz4.frame.compress``).
"""

from __future__ import annotations

from array import array
from collections.abc import Mapping
import struct
import sys
from typing import Any, BinaryIO
import zlib

import lz4.frame
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
import zstandard

__all__ = ['COMPRESSIONS', 'MCAP_MAGIC', 'ChunkedMcapWriter']

MCAP_MAGIC = b'\x89MCAP0\r\n'
#: chunk compression names (as in the file) by the writer's option
COMPRESSIONS = {'none': '', 'lz4': 'lz4', 'zstd': 'zstd'}

#: opcode, record length, channel id, sequence, log time, publish time (then the data)
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIXED = 22          # bytes of a message record's body before its data
#: opcode, record length, channel id, length of the (log time, offset) pairs
_INDEX = struct.Struct('<BQHI')
_FOOTER_HEAD = struct.Struct('<BQQQ')


def _record(rec: Any) -> bytes:
    """One record, serialized by the library."""
    builder = RecordBuilder()
    rec.write(builder)
    out: bytes = builder.end()
    return out


def _compress(kind: str, data: bytes) -> bytes:
    if kind == 'zstd':
        out: bytes = zstandard.compress(data)
        return out
    if kind == 'lz4':
        return bytes(lz4.frame.compress(data))
    return data


class ChunkedMcapWriter:
    """Write one chunked MCAP file to ``stream`` (the ``mcap`` Writer's defaults).

    Parameters
    ----------
    stream
        A binary file opened for writing (not closed here).
    chunk_size
        A chunk is closed when its records exceed this many bytes after a record was added.
    compression
        ``'none'``, ``'lz4'`` or ``'zstd'``.
    """

    __slots__ = ('_attachment_indexes', '_buf', '_channels', '_chunk_indexes', '_chunk_size',
                 '_compression', '_end', '_indexes', '_metadata_indexes', '_n', '_pos',
                 '_schemas', '_start', '_stats', '_stream')

    def __init__(self, stream: BinaryIO, *, chunk_size: int = 1024 * 1024,
                 compression: str = 'zstd') -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                             f'got {compression!r}')
        self._stream = stream
        self._pos = 0
        self._chunk_size = chunk_size
        self._compression = COMPRESSIONS[compression]
        # the open chunk: its records, message indexes, time range and message count
        self._buf = bytearray()
        self._indexes: dict[int, array[int]] = {}
        self._start = self._end = self._n = 0
        self._schemas: list[Schema] = []
        self._channels: list[Channel] = []
        self._chunk_indexes = bytearray()
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._stats = Statistics(message_count=0, schema_count=0, channel_count=0,
                                 attachment_count=0, metadata_count=0, chunk_count=0,
                                 message_start_time=0, message_end_time=0,
                                 channel_message_counts={})

    def _write(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._pos += len(data)

    @property
    def chunk_bytes(self) -> int:
        """Bytes of records in the open chunk."""
        return len(self._buf)

    # -- the Writer's interface ----------------------------------------------------------------
    def start(self, profile: str = '', library: str = '') -> None:
        """Magic and header record."""
        self._write(MCAP_MAGIC)
        self._write(_record(Header(profile=profile, library=library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        """A schema into the open chunk (and the summary); returns its id."""
        schema = Schema(id=len(self._schemas) + 1, name=name, encoding=encoding, data=data)
        self._schemas.append(schema)
        self._stats.schema_count += 1
        self._buf += _record(schema)
        self._maybe_close_chunk()
        return schema.id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        """A channel into the open chunk (and the summary); returns its id."""
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=message_encoding, schema_id=schema_id,
                          metadata=dict(metadata or {}))
        self._channels.append(channel)
        self._stats.channel_count += 1
        self._buf += _record(channel)
        self._maybe_close_chunk()
        return channel.id

    def add(self, channel_id: int, sequence: int, log_time: int, publish_time: int,
            data: bytes) -> None:
        """Append one message record and its index entry (the Writer's ``add_message``)."""
        if self._n:
            if log_time < self._start:
                self._start = log_time
            elif log_time > self._end:
                self._end = log_time
        else:
            self._start = self._end = log_time
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = array('Q')
        buf = self._buf
        index.append(log_time)
        index.append(len(buf))
        buf += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                             sequence, log_time, publish_time)
        buf += data
        self._n += 1
        if len(buf) > self._chunk_size:
            self._close_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A metadata record (outside chunks) and its index."""
        record = _record(Metadata(name=name, metadata=dict(data)))
        self._metadata_indexes.append(MetadataIndex(offset=self._pos, length=len(record),
                                                    name=name))
        self._stats.metadata_count += 1
        self._write(record)

    def add_attachment(self, create_time: int, log_time: int, name: str, media_type: str,
                       data: bytes) -> None:
        """An attachment record (outside chunks) and its index."""
        record = _record(Attachment(create_time=create_time, log_time=log_time, name=name,
                                    media_type=media_type, data=data))
        self._attachment_indexes.append(AttachmentIndex(
            offset=self._pos, length=len(record), create_time=create_time,
            log_time=log_time, data_size=len(data), name=name, media_type=media_type))
        self._stats.attachment_count += 1
        self._write(record)

    def flush(self) -> None:
        """Close the open chunk (if it holds a message) and flush the stream."""
        self._close_chunk()
        self._stream.flush()

    def finish(self) -> None:
        """Close the chunk; data end, summary, footer and magic (the stream stays open)."""
        self._close_chunk()
        self._write(_record(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        summary = bytearray()
        offsets = []
        groups: list[tuple[int, list[bytes] | bytes]] = [
            (Opcode.SCHEMA, [_record(s) for s in self._schemas]),
            (Opcode.CHANNEL, [_record(c) for c in self._channels]),
            (Opcode.STATISTICS, [_record(self._stats)]),
            (Opcode.CHUNK_INDEX, bytes(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, [_record(i) for i in self._attachment_indexes]),
            (Opcode.METADATA_INDEX, [_record(i) for i in self._metadata_indexes]),
        ]
        for opcode, records in groups:
            start = len(summary)
            summary += records if isinstance(records, bytes) else b''.join(records)
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=summary_start + start,
                                         group_length=len(summary) - start))
        offset_start = summary_start + len(summary)
        for o in offsets:
            summary += _record(o)
        crc = zlib.crc32(_FOOTER_HEAD.pack(Opcode.FOOTER, 20, summary_start, offset_start),
                         zlib.crc32(summary))
        self._write(summary)
        self._write(_record(Footer(summary_start=summary_start,
                                   summary_offset_start=offset_start, summary_crc=crc)))
        self._write(MCAP_MAGIC)

    # -- chunks --------------------------------------------------------------------------------
    def _maybe_close_chunk(self) -> None:
        if len(self._buf) > self._chunk_size:
            self._close_chunk()

    def _close_chunk(self) -> None:
        """Write the open chunk, its message indexes; count it into the statistics."""
        if self._n == 0:
            return
        raw = bytes(self._buf)
        packed = _compress(self._compression, raw)
        chunk_start = self._pos
        record = _record(Chunk(message_start_time=self._start, message_end_time=self._end,
                               uncompressed_size=len(raw), uncompressed_crc=zlib.crc32(raw),
                               compression=self._compression, data=packed))
        self._write(record)
        index_start = at = self._pos
        index_offsets: dict[int, int] = {}
        blocks = []
        for channel_id, entries in self._indexes.items():
            if sys.byteorder == 'big':   # MCAP is little-endian
                entries = array('Q', entries)
                entries.byteswap()
            body = entries.tobytes()
            block = _INDEX.pack(Opcode.MESSAGE_INDEX, 6 + len(body), channel_id,
                                len(body)) + body
            index_offsets[channel_id] = at
            at += len(block)
            blocks.append(block)
        self._write(b''.join(blocks))
        self._chunk_indexes += _record(ChunkIndex(
            message_start_time=self._start, message_end_time=self._end,
            chunk_start_offset=chunk_start, chunk_length=len(record),
            message_index_offsets=index_offsets, message_index_length=at - index_start,
            compression=self._compression, compressed_size=len(packed),
            uncompressed_size=len(raw)))
        self._count_chunk()
        self._buf = bytearray()
        self._indexes = {}
        self._start = self._end = self._n = 0

    def _count_chunk(self) -> None:
        """Add the open chunk's messages to the statistics."""
        stats = self._stats
        if stats.message_count == 0:
            stats.message_start_time = self._start
        else:
            stats.message_start_time = min(stats.message_start_time, self._start)
        stats.message_end_time = max(stats.message_end_time, self._end)
        counts = stats.channel_message_counts
        for channel_id, entries in self._indexes.items():
            counts[channel_id] = counts.get(channel_id, 0) + len(entries) // 2
        stats.message_count += self._n
        stats.chunk_count += 1
