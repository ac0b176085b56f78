"""A linear scan of an MCAP file's data section that also reads the file of a killed writer.

The record layouts, chunk decompression and CRC checks are the ``mcap`` library's
(:mod:`mcap.records`, :func:`mcap.stream_reader.get_chunk_data_stream`). What stays here is
what the library cannot do (mcap 1.6, checked on a SIGKILLed recorder's file: data section
only, no data end, summary or footer, the last chunk torn):

* **Framing that stops at a torn record and says where.** :func:`mcap.reader.make_reader`
  cannot open such a file at all (it reads the footer from the file's end and fails with
  ``RecordLengthLimitExceeded``); :class:`mcap.stream_reader.StreamReader` yields the complete
  records but then raises a bare ``EndOfFile`` or ``struct.error`` that tells neither the byte
  offset nor whether the file was truncated or corrupted, and it silently skips reserved
  opcode 0x00 (a zeroed region of a damaged file). The loop in :meth:`McapScan._scan` checks
  every record's 9-byte header against the file size *before* parsing it, so a tolerant scan
  ends at the last complete record (``valid_end``, ``error``: "truncated record (opcode 0x06)
  at byte N ... run crane-sil bag reindex") and a strict one raises
  :class:`~crane_ros.bag.metadata.BagFormatError` with that text. Covered by
  ``test_bag_reindex.py::test_torn_chunk_is_dropped`` (the last chunk cut by 50 bytes),
  ``::test_reindex_recovers_everything_flushed`` (a writer killed after a flush) and
  ``test_bag_reader.py::test_broken_bags_raise_clear_errors`` (truncated / zeroed files);
  ``test_bag_reindex.py::test_the_mcap_library_cannot_read_a_killed_writers_file`` and
  ``::test_a_zeroed_record_header_is_corruption_not_a_record_to_skip`` pin the library's
  behaviour above (they fail once a later mcap reads such a file: then drop this framing).
* **Record offsets.** :class:`mcap.stream_reader.StreamReader` yields records without their
  byte offsets (only its private stream knows them), and a report of what was lost, or a
  resumed read, needs them. Where offsets do not matter the library reads for itself: the
  summary section of a damaged file (:func:`crane_ros.bag.salvage.trusted_summary`).
* **Reading on past damage** (``resync=True``, ``crane-sil bag reindex``): the library's
  readers stop at the first bad record. Here a corrupt record ends only the stretch it is
  in: the scan resumes at the next CRC-checked chunk after the last one it trusted
  (:func:`crane_ros.bag.salvage.next_anchor`), records the range it could not read
  (``skipped``, byte offsets and reason) and reads a chunk by whichever of its record
  length and its own fields its CRC confirms, so that a flipped length field neither loses
  the chunk nor carries the scan past intact records. A damaged magic is skipped when an
  intact chunk follows, a damaged header record alone when its length field leads to the
  next record (:func:`crane_ros.bag.salvage.header_end`). Covered by
  ``test_bag_reindex_fuzz.py`` (fuzzed flips, zeroed ranges and cuts, and a table).
* **The message records inside a chunk** (the 1 kHz bulk of every bag) are walked with two
  precompiled ``struct`` unpacks instead of one :class:`mcap.records.Message` dataclass per
  record through a ``BytesIO`` stream: measured on the 5.1 run's bag (160811 messages), the
  library's ``StreamReader`` takes 1.03 s, this scan 0.13 s; :func:`crane_ros.bag.load_bag`
  of a 100 s bag stays at about 1 s (docs/performance.md, analysis). Schemas and channels
  inside a chunk are parsed by the library.
"""

from __future__ import annotations

from collections.abc import Generator, Iterator
import io
import logging
import mmap
from pathlib import Path
import struct
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Attachment, Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import CRCValidationError, get_chunk_data_stream

from crane_ros.bag.metadata import BagFormatError
from crane_ros.bag.salvage import chunk_body_length, Damage, header_end, next_anchor

__all__ = ['MCAP_MAGIC', 'McapScan', 'ScannedMessage', 'scan_mcap']

_LOG = logging.getLogger(__name__)

#: The 8 bytes an MCAP file starts (and a closed one ends) with.
MCAP_MAGIC = b'\x89MCAP0\r\n'

#: ``(channel_id, sequence, log_time, publish_time, data)`` of one message.
ScannedMessage = tuple[int, int, int, int, bytes]

_OP_LEN = struct.Struct('<BQ')
_MSG_HDR = struct.Struct('<HIQQ')
_COMPRESSIONS = ('', 'zstd', 'lz4')


def _record(cls: Any, data: bytes) -> Any:
    """Parse one record body with the library's reader of record class ``cls``."""
    return cls.read(ReadDataStream(io.BytesIO(data)))


class _Damaged(Exception):
    """A record that cannot be read at ``offset`` (the text says why)."""

    def __init__(self, offset: int, text: str):
        super().__init__(text)
        self.offset = offset
        self.text = text


class McapScan:
    """A linear scan of an MCAP file's data section (summary not needed).

    Parameters
    ----------
    path
        The ``.mcap`` file.
    tolerant
        If True, a truncated or corrupted record ends the scan (``self.error`` says why)
        instead of raising; used to read the file of a killed recorder.
    resync
        If True (implies ``tolerant``), a corrupted record does not end the scan: it resumes
        at the next intact chunk (:func:`crane_ros.bag.salvage.next_anchor`) and the range it
        could not read goes to ``skipped``; used by ``crane-sil bag reindex``.

    Attributes
    ----------
    schemas, channels
        :class:`mcap.records.Schema` / :class:`mcap.records.Channel` by id, as found so far.
    metadata
        ``(name, mapping)`` of every metadata record.
    attachments
        ``(name, media_type, data)`` of every attachment.
    profile, library
        Of the header record.
    complete
        True if the data end record and the closing magic were found.
    error
        Why a tolerant scan stopped early ('' if it did not).
    valid_end
        Byte offset after the last complete record.
    skipped
        With ``resync``: the damaged ranges read past (:class:`~crane_ros.bag.salvage.Damage`;
        reading resumed at each one's ``end``).
    tail
        With ``resync``: the unreadable end of the file (a torn last record, a damaged
        summary or footer), None if the data section ended cleanly.
    notes
        With ``resync``: damage read around without loss (a chunk's wrong length field).
    """

    def __init__(self, path: Path, *, tolerant: bool = False, resync: bool = False) -> None:
        self.path = Path(path)
        self.tolerant = tolerant or resync
        self.resync = resync
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.attachments: list[tuple[str, str, bytes]] = []
        self.profile = ''
        self.library = ''
        self.complete = False
        self.error = ''
        self.valid_end = 0
        self.skipped: list[Damage] = []
        self.tail: Damage | None = None
        self.notes: list[str] = []
        self.chunks_read: set[int] = set()      # byte offsets of the chunks read whole
        self._in_chunk = False
        self._trusted = 8

    def _fail(self, text: str) -> None:
        msg = f'{self.path}: {text}'
        if self.tolerant:
            self.error = msg
            _LOG.debug('%s', msg)
        else:
            raise BagFormatError(msg)

    def messages(self) -> Iterator[ScannedMessage]:
        """Yield ``(channel_id, sequence, log_time, publish_time, data)`` in file order."""
        try:
            f = open(self.path, 'rb')  # noqa: SIM115  (closed by the generator's finally)
        except OSError as exc:
            raise BagFormatError(f'{self.path}: cannot open: {exc.strerror}') from None
        with f:
            try:
                buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
            except ValueError:
                raise BagFormatError(f'{self.path}: empty file, not an MCAP bag') from None
            try:
                yield from self._scan(buf)
            finally:
                buf.close()

    def _scan(self, buf: Any) -> Iterator[ScannedMessage]:
        size = len(buf)
        if size < 8 or buf[:8] != MCAP_MAGIC:
            self._bad_magic(buf)
        off: int | None = 8
        self.valid_end = self._trusted = 8
        while off is not None:
            try:
                yield from self._records(buf, off)
                off = None              # the data end: done
            except _Damaged as bad:
                off = self._damaged(buf, bad, self._trusted)
                if off is not None:
                    self._trusted = off

    def _bad_magic(self, buf: Any) -> None:
        """A file whose first 8 bytes are not the MCAP magic: refused, except by a
        resynchronising scan of a file with an intact (CRC-checked) chunk after them, which
        skips the magic and reads on from byte 8 (a damaged header is then skipped too)."""
        if not self.resync or len(buf) < 8 or next_anchor(buf, 8) is None:
            raise BagFormatError(f'{self.path}: not an MCAP file (bad magic)')
        damage = Damage(0, 8, 'damaged magic (the file has intact chunks after it)')
        self.skipped.append(damage)
        _LOG.debug('%s: %s', self.path, damage.describe())

    def _damaged(self, buf: Any, bad: _Damaged, trusted: int) -> int | None:
        """Where a resynchronising scan goes on after ``bad`` (None: it ends)."""
        if not self.resync:
            self._fail(bad.text)
            return None
        after = header_end(buf) if bad.offset == 8 == trusted else None
        if after is not None:           # the header record alone: keep what follows it
            self.skipped.append(Damage(8, after, f'{bad.text} (the header record)'))
            return after
        # from the end of the last CRC-checked record, not from the bad one: a flipped length
        # field may have moved the framing past intact chunks before the damage showed
        resume = next_anchor(buf, trusted)
        if resume == bad.offset:       # an anchor that fails when read: look further
            resume = next_anchor(buf, bad.offset + 1)
        if resume is None:
            self.tail = Damage(bad.offset, len(buf), bad.text)
            self.error = f'{self.path}: {bad.text}'
            return None
        if resume > bad.offset:
            damage = Damage(bad.offset, resume, bad.text)
        else:                          # the framing broke between ``trusted`` and ``resume``
            damage = Damage(trusted, resume, f'record framing broken (found at byte '
                                             f'{bad.offset}: {bad.text})')
        self.skipped.append(damage)
        _LOG.debug('%s: %s', self.path, damage.describe())
        return resume

    def _records(self, buf: Any, off: int) -> Generator[ScannedMessage, None, None]:
        """Read records from ``off`` until the data end or damage (raises :class:`_Damaged`).

        ``self._trusted`` follows the end of the last CRC-checked chunk: where a resumed
        read looks for the next anchor."""
        size = len(buf)
        while True:
            if off + 9 > size:
                raise _Damaged(off, f'truncated at byte {off} of {size} (no data end record; '
                                    f'the recorder was probably killed: run "crane-sil bag '
                                    f'reindex")')
            op, n = _OP_LEN.unpack_from(buf, off)
            end = off + 9 + n
            if op == Opcode.CHUNK and self.resync:
                end = self._chunk_end(buf, off, n)
            if end > size:
                raise _Damaged(off, f'truncated record (opcode 0x{op:02x}) at byte {off} of '
                                    f'{size}: run "crane-sil bag reindex"')
            if op == Opcode.DATA_END:
                self.valid_end = end
                self.complete = buf[size - 8:size] == MCAP_MAGIC
                if not self.complete:
                    self._end_damaged(end, size)
                return
            if op == 0x00 or op > Opcode.DATA_END:
                raise _Damaged(off, f'corrupted: unknown record opcode 0x{op:02x} at byte '
                                    f'{off}')
            try:
                if op == Opcode.CHUNK:
                    yield from self._chunk(_record(Chunk, buf[off + 9:end]), off)
                    self._trusted = end
                elif op == Opcode.MESSAGE:
                    m = Message.read(ReadDataStream(io.BytesIO(buf[off + 9:end])), n)
                    if self.resync and m.channel_id not in self.channels:
                        raise _Damaged(off, f'corrupted: a message record at byte {off} on '
                                            f'unknown channel {m.channel_id}')
                    yield m.channel_id, m.sequence, m.log_time, m.publish_time, m.data
                else:
                    self._other(op, buf[off + 9:end])
            except (struct.error, UnicodeDecodeError, IndexError, OverflowError, ValueError,
                    MemoryError, McapError) as exc:
                raise _Damaged(off, f'corrupted record (opcode 0x{op:02x}) at byte {off}: '
                                    f'{exc}') from None
            off = end
            self.valid_end = end

    def _chunk_end(self, buf: Any, off: int, n: int) -> int:
        """Where the chunk at ``off`` with record length ``n`` ends (its record length or its
        own fields may be damaged: :func:`crane_ros.bag.salvage.chunk_body_length`)."""
        length = chunk_body_length(buf, off)
        if length < 0:
            raise _Damaged(off, f'corrupted chunk at byte {off} (no intact reading)')
        if length != n:
            self.notes.append(f'the chunk at byte {off} has record length {n} but spans '
                              f'{length} B (a damaged length field): read as {length} B')
        return off + 9 + length

    def _end_damaged(self, end: int, size: int) -> None:
        text = 'data section ends but the file has no closing magic'
        if self.resync:
            self.tail = Damage(end, size, text + ' (summary or footer cut short or damaged)')
        else:
            self._fail(text)

    def _other(self, op: int, body: bytes) -> None:
        """Keep what a non-message record of the data section says."""
        if op in (Opcode.SCHEMA, Opcode.CHANNEL):
            self._schema_or_channel(op, body)
        elif op == Opcode.HEADER:
            h = _record(Header, body)
            self.profile, self.library = h.profile, h.library
        elif op == Opcode.METADATA:
            m = _record(Metadata, body)
            self.metadata.append((m.name, m.metadata))
        elif op == Opcode.ATTACHMENT:
            a = _record(Attachment, body)
            self.attachments.append((a.name, a.media_type, a.data))

    def _schema_or_channel(self, op: int, body: bytes) -> None:
        # outside a chunk (no CRC) a resynchronising scan never replaces a known one
        keep = self.resync and not self._in_chunk
        if op == Opcode.SCHEMA:
            s = _record(Schema, body)
            if not (keep and s.id in self.schemas):
                self.schemas[s.id] = s
        else:
            c = _record(Channel, body)
            if not (keep and c.id in self.channels):
                self.channels[c.id] = c

    def _chunk(self, chunk: Chunk, at: int) -> Iterator[ScannedMessage]:
        """The messages of one chunk, all or none (a bad chunk raises :class:`_Damaged`)."""
        if chunk.compression not in _COMPRESSIONS:
            raise _Damaged(at, f'unsupported chunk compression {chunk.compression!r}')
        try:
            stream, length = get_chunk_data_stream(chunk, validate_crc=True)
            raw = stream.read(length)
        except CRCValidationError:
            length = -1
        except Exception as exc:
            raise _Damaged(at, f'corrupted {chunk.compression} chunk at byte {at}: '
                               f'{exc}') from None
        # as the library: with a CRC (checked above) the stored size does not matter
        if length < 0 or (chunk.uncompressed_crc == 0 and length != chunk.uncompressed_size):
            raise _Damaged(at, f'corrupted chunk at byte {at} (size or CRC mismatch)')
        out = []
        p, n_raw = 0, len(raw)
        unpack_hdr = _MSG_HDR.unpack_from
        unpack_op = _OP_LEN.unpack_from
        self._in_chunk = True
        try:
            while p < n_raw:
                op, n = unpack_op(raw, p)
                b = p + 9
                p = b + n
                if p > n_raw:
                    raise _Damaged(at, f'corrupted chunk at byte {at} (record overruns)')
                if op == Opcode.MESSAGE:
                    cid, seq, lt, pt = unpack_hdr(raw, b)
                    out.append((cid, seq, lt, pt, raw[b + 22:p]))
                elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                    self._schema_or_channel(op, raw[b:p])
        finally:
            self._in_chunk = False
        self.chunks_read.add(at)
        yield from out


def scan_mcap(path: Path, *, tolerant: bool = False, resync: bool = False) -> McapScan:
    """Return a :class:`McapScan` of ``path`` (call ``.messages()`` to run it)."""
    return McapScan(path, tolerant=tolerant, resync=resync)
