"""Fast chunk building for the ``mcap`` Writer: messages packed in one call, indexes as arrays.

The ``mcap`` package's Writer builds each message record from a ``Message`` dataclass with
about a dozen ``struct.pack`` / ``BytesIO`` calls and keeps each chunk's message index as a
list of tuples, written back two ``struct.pack`` calls per message when the chunk closes.
In a recording graph that is the recorder's largest cost per message (about 4-6 us on the
plant's step thread, where a composed recorder drains) and, at a chunk's close (3-4 ms, of
which zstd's 1.3 ms release it), Python on the executor thread holding the interpreter lock
against the step thread (docs/performance.md, 2026-12-20, third session).
:class:`PackedChunkBuilder` stands in for the Writer's chunk builder:
:meth:`PackedChunkBuilder.add` appends a message record with one ``struct.pack``, the
message index of each channel is an ``array('Q')`` written as one block, and the file's
statistics are updated once per chunk. The file is byte for byte what the Writer writes
itself (test/test_bag_chunks.py); :func:`install` keeps the Writer's own builder for an
``mcap`` version it was not read against.

:class:`PackedChunkIndexes` does the same for the chunk indexes the Writer keeps until
``finish()`` (memory, not time: one ``bytearray`` instead of an object per chunk).
"""

from __future__ import annotations

from array import array
from collections.abc import Iterator
import logging
import struct
import sys
from typing import Any

import mcap
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.writer import Writer

__all__ = ['PackedChunkBuilder', 'PackedChunkIndexes', 'install', 'pack_chunk_indexes']

_LOG = logging.getLogger(__name__)

#: opcode, record length, channel id, sequence, log time, publish time (then the data)
_MESSAGE = struct.Struct('<BQHIQQ')
_MESSAGE_FIXED = 22          # bytes of a message record's body before its data
#: opcode, record length, channel id, length of the (log time, offset) pairs
_INDEX = struct.Struct('<BQHI')

_BUILDER_ATTR = '_Writer__chunk_builder'         # private to mcap.writer.Writer
_STATISTICS_ATTR = '_Writer__statistics'
_CHUNK_INDEXES_ATTR = '_Writer__chunk_indices'
#: ``mcap`` versions whose Writer internals this module was read against (1.5.0 and 1.6.0 have
#: the same chunk builder, add_message and chunk close; the byte-for-byte tests run against
#: the installed one); others keep the Writer's own builder
TESTED_MCAP = ((1, 5), (1, 6))


def _version(text: str) -> tuple[int, int]:
    try:
        major, minor = text.split('.')[:2]
        return int(major), int(minor)
    except ValueError:
        return (0, 0)


class _ChannelIndex:
    """One channel's message index of the open chunk: (log time, offset) pairs, flat."""

    __slots__ = ('channel_id', 'entries')

    def __init__(self, channel_id: int):
        self.channel_id = channel_id
        self.entries = array('Q')

    def write(self, stream: RecordBuilder) -> None:
        """Write the ``MessageIndex`` record (what ``mcap.records.MessageIndex`` writes)."""
        entries = self.entries
        if sys.byteorder == 'big':   # MCAP is little-endian
            entries = array('Q', entries)
            entries.byteswap()
        body = entries.tobytes()
        stream.write(_INDEX.pack(Opcode.MESSAGE_INDEX, 6 + len(body), self.channel_id,
                                 len(body)) + body)


class PackedChunkBuilder:
    """The open chunk of an ``mcap`` Writer, built with one ``struct.pack`` per message.

    The interface the Writer uses of its own ``ChunkBuilder`` (``add_channel``,
    ``add_schema``, ``add_message``, ``count``, ``end``, ``reset``, ``num_messages``,
    ``message_start_time``, ``message_end_time``, ``message_indices``), plus :meth:`add`,
    which takes a message without a ``Message`` object and without the Writer's
    ``add_message``: the Writer's statistics (message count, time range, counts per
    channel) are brought up to date when the chunk closes (:meth:`reset`), which the Writer
    does before ``finish()`` writes them.

    Parameters
    ----------
    statistics
        The Writer's ``Statistics`` record.
    """

    def __init__(self, statistics: Any):
        self._statistics = statistics
        self._buf = bytearray()
        self.message_indices: dict[int, _ChannelIndex] = {}
        self.message_start_time = 0
        self.message_end_time = 0
        self.num_messages = 0

    def __bool__(self) -> bool:   # the Writer tests ``if self.__chunk_builder``
        return True

    @property
    def count(self) -> int:
        """Bytes in the open chunk."""
        return len(self._buf)

    def end(self) -> bytes:
        """The chunk's records; the buffer starts empty again."""
        out = bytes(self._buf)
        self._buf = bytearray()
        return out

    def _add_record(self, record: Any) -> None:
        builder = RecordBuilder()
        record.write(builder)
        self._buf += builder.end()

    def add_channel(self, channel: Any) -> None:
        """A ``Channel`` record into the chunk (the Writer's ``register_channel``)."""
        self._add_record(channel)

    def add_schema(self, schema: Any) -> None:
        """A ``Schema`` record into the chunk (the Writer's ``register_schema``)."""
        self._add_record(schema)

    def add(self, channel_id: int, sequence: int, log_time: int, publish_time: int,
            data: bytes) -> None:
        """Append one message record and its index entry."""
        if self.num_messages:
            if log_time < self.message_start_time:
                self.message_start_time = log_time
            elif log_time > self.message_end_time:
                self.message_end_time = log_time
        else:
            self.message_start_time = self.message_end_time = log_time
        index = self.message_indices.get(channel_id)
        if index is None:
            index = self.message_indices[channel_id] = _ChannelIndex(channel_id)
        buf = self._buf
        entries = index.entries
        entries.append(log_time)
        entries.append(len(buf))
        buf += _MESSAGE.pack(Opcode.MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                             sequence, log_time, publish_time)
        buf += data
        self.num_messages += 1

    def add_message(self, message: Any) -> None:
        """A ``Message`` from the Writer's own ``add_message``, which counted it in the
        statistics already: taken back here, counted again with the chunk (:meth:`reset`)."""
        stats = self._statistics
        stats.message_count -= 1
        stats.channel_message_counts[message.channel_id] -= 1
        self.add(message.channel_id, message.sequence, message.log_time,
                 message.publish_time, message.data)

    def reset(self) -> None:
        """The chunk was written: count its messages into the statistics, start empty."""
        self._commit()
        self.message_indices = {}
        self.message_start_time = self.message_end_time = 0
        self._buf = bytearray()
        self.num_messages = 0

    def _commit(self) -> None:
        """Add the open chunk's messages to the Writer's statistics."""
        n = self.num_messages
        if n == 0:
            return
        stats = self._statistics
        if stats.message_count == 0:
            stats.message_start_time = self.message_start_time
        else:
            stats.message_start_time = min(stats.message_start_time, self.message_start_time)
        stats.message_end_time = max(stats.message_end_time, self.message_end_time)
        counts = stats.channel_message_counts
        for channel_id, index in self.message_indices.items():
            counts[channel_id] += len(index.entries) // 2
        stats.message_count += n


def install(writer: Writer) -> PackedChunkBuilder | None:
    """Give ``writer`` a :class:`PackedChunkBuilder` (before its first message).

    Returns the builder, or None (the Writer then builds its chunks itself, as it would
    anyway) for an ``mcap`` version outside :data:`TESTED_MCAP`, a Writer without chunking,
    or one whose open chunk holds records already.
    """
    version = _version(getattr(mcap, '__version__', ''))
    current = getattr(writer, _BUILDER_ATTR, None)
    stats = getattr(writer, _STATISTICS_ATTR, None)
    if not TESTED_MCAP[0] <= version <= TESTED_MCAP[1]:
        _LOG.debug('mcap %s: not checked against this chunk builder; its own is kept',
                   version)
        return None
    if (current is None or getattr(current, 'num_messages', None) != 0
            or getattr(current, 'count', None) != 0
            or not hasattr(stats, 'channel_message_counts')):
        _LOG.debug('mcap Writer without an empty chunk builder: its own is kept')
        return None
    builder = PackedChunkBuilder(stats)
    setattr(writer, _BUILDER_ATTR, builder)
    return builder


class PackedChunkIndexes:
    """Stands in for the ``mcap`` Writer's list of chunk indexes: each is kept serialized.

    The Writer keeps one ``ChunkIndex`` object per chunk until ``finish()`` writes them to the
    summary: about 3 KB each (a dataclass, its dict of message index offsets, ints) at two
    chunks a second, 3.4 MiB in 10 minutes of a 1 kHz graph (+3 % of the ``crane_graph``
    process, issue 11) and 21 MiB an hour. Serialized at once, a record is 197 bytes with 12
    channels, in one ``bytearray``; the summary is byte for byte the same.
    """

    def __init__(self) -> None:
        self.records = bytearray()
        self.count = 0

    def append(self, index: Any) -> None:
        builder = RecordBuilder()
        index.write(builder)
        self.records += builder.end()
        self.count += 1

    def __len__(self) -> int:
        return self.count

    def __iter__(self) -> Iterator[PackedChunkIndexes]:
        if self.count:
            yield self      # one item whose write() emits every record

    def write(self, stream: RecordBuilder) -> None:
        stream.write(bytes(self.records))


def pack_chunk_indexes(writer: Writer) -> bool:
    """Give ``writer`` a :class:`PackedChunkIndexes`; False where its ``mcap`` version keeps
    the list elsewhere (then the objects are kept, as the library does)."""
    current = getattr(writer, _CHUNK_INDEXES_ATTR, None)
    if not isinstance(current, list) or current:
        _LOG.debug('mcap Writer without an empty %s: chunk indexes kept as objects',
                   _CHUNK_INDEXES_ATTR)
        return False
    setattr(writer, _CHUNK_INDEXES_ATTR, PackedChunkIndexes())
    return True
