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
* **The message records inside a chunk** (the 1 kHz bulk of every bag) are walked with two
  precompiled ``struct`` unpacks instead of one :class:`mcap.records.Message` dataclass per
  record through a ``BytesIO`` stream: measured on the 5.1 run's bag (160811 messages), the
  library's ``StreamReader`` takes 1.03 s, this scan 0.13 s; :func:`crane_ros.bag.load_bag`
  of a 100 s bag stays at about 1 s (docs/performance.md, analysis). Schemas and channels
  inside a chunk are parsed by the library.
"""

from __future__ import annotations

from collections.abc import Iterator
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


class McapScan:
    """A linear scan of an MCAP file's data section (summary not needed).

    Parameters
    ----------
    path
        The ``.mcap`` file.
    tolerant
        If True, a truncated or corrupted record ends the scan (``self.error`` says why)
        instead of raising; used to recover the file of a killed recorder.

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
    """

    def __init__(self, path: Path, *, tolerant: bool = False) -> None:
        self.path = Path(path)
        self.tolerant = tolerant
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.metadata: list[tuple[str, dict[str, str]]] = []
        self.attachments: list[tuple[str, str, bytes]] = []
        self.profile = ''
        self.library = ''
        self.complete = False
        self.error = ''
        self.valid_end = 0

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
            raise BagFormatError(f'{self.path}: not an MCAP file (bad magic)')
        off = 8
        self.valid_end = off
        while True:
            if off + 9 > size:
                self._fail(f'truncated at byte {off} of {size} (no data end record; the '
                           f'recorder was probably killed: run "crane-sil bag reindex")')
                return
            op, n = _OP_LEN.unpack_from(buf, off)
            end = off + 9 + n
            if end > size:
                self._fail(f'truncated record (opcode 0x{op:02x}) at byte {off} of {size}: '
                           f'run "crane-sil bag reindex"')
                return
            if op == Opcode.DATA_END:
                self.valid_end = end
                self.complete = buf[size - 8:size] == MCAP_MAGIC
                if not self.complete:
                    self._fail('data section ends but the file has no closing magic')
                return
            if op == 0x00 or op > Opcode.DATA_END:
                self._fail(f'corrupted: unknown record opcode 0x{op:02x} at byte {off}')
                return
            try:
                if op == Opcode.CHUNK:
                    yield from self._chunk(_record(Chunk, buf[off + 9:end]), off)
                elif op == Opcode.MESSAGE:
                    m = Message.read(ReadDataStream(io.BytesIO(buf[off + 9:end])), n)
                    yield m.channel_id, m.sequence, m.log_time, m.publish_time, m.data
                else:
                    self._other(op, buf[off + 9:end])
            except (struct.error, UnicodeDecodeError, IndexError, McapError) as exc:
                self._fail(f'corrupted record (opcode 0x{op:02x}) at byte {off}: {exc}')
                return
            off = end
            self.valid_end = end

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
        if op == Opcode.SCHEMA:
            s = _record(Schema, body)
            self.schemas[s.id] = s
        else:
            c = _record(Channel, body)
            self.channels[c.id] = c

    def _chunk(self, chunk: Chunk, at: int) -> Iterator[ScannedMessage]:
        """The messages of one chunk, all or none (a bad chunk yields nothing)."""
        if chunk.compression not in _COMPRESSIONS:
            self._fail(f'unsupported chunk compression {chunk.compression!r}')
            return
        try:
            stream, length = get_chunk_data_stream(chunk, validate_crc=True)
            raw = stream.read(length)
        except CRCValidationError:
            length = -1
        except Exception as exc:
            self._fail(f'corrupted {chunk.compression} chunk at byte {at}: {exc}')
            return
        if length != chunk.uncompressed_size:
            self._fail(f'corrupted chunk at byte {at} (size or CRC mismatch)')
            return
        out = []
        p, n_raw = 0, len(raw)
        unpack_hdr = _MSG_HDR.unpack_from
        unpack_op = _OP_LEN.unpack_from
        while p < n_raw:
            op, n = unpack_op(raw, p)
            b = p + 9
            p = b + n
            if p > n_raw:
                self._fail(f'corrupted chunk at byte {at} (record overruns)')
                return
            if op == Opcode.MESSAGE:
                cid, seq, lt, pt = unpack_hdr(raw, b)
                out.append((cid, seq, lt, pt, raw[b + 22:p]))
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL):
                self._schema_or_channel(op, raw[b:p])
        yield from out


def scan_mcap(path: Path, *, tolerant: bool = False) -> McapScan:
    """Return a :class:`McapScan` of ``path`` (call ``.messages()`` to run it)."""
    return McapScan(path, tolerant=tolerant)
