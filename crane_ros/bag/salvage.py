"""What a damaged MCAP file still lets a reader trust: the next intact chunk, a checked summary.

Used by :class:`crane_ros.bag.scan.McapScan` with ``resync=True`` (``crane-sil bag reindex``)
to read on past a corrupt region instead of stopping there.

* :func:`next_anchor` finds, from a byte offset on, the next record a reader can resume at:
  a chunk whose framing is consistent (compression name, record lengths) and whose
  decompressed records match its stored size and CRC, or the data end record that the
  file's footer points at. Nothing weaker is an anchor: a bit flip in a record's length
  field moves the framing of everything after it, and inside an uncompressed chunk the
  message records are themselves well-framed records, so only a CRC-checked chunk tells a
  resumed read that it stands on a record boundary again. This is hand framing on purpose:
  the ``mcap`` library's readers stop at the first bad record and cannot look for the next
  good one.
* :func:`trusted_summary` reads the summary section (statistics, schemas, channels) with the
  ``mcap`` library's :class:`~mcap.stream_reader.StreamReader`, but only when the footer's
  summary CRC matches: a damaged summary is not believed (its counts would be false claims,
  its channels could carry a flipped topic name).
"""

from __future__ import annotations

import dataclasses
import io
import re
import struct
from typing import Any
import zlib

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, ChunkIndex, Footer, Schema, Statistics
from mcap.stream_reader import get_chunk_data_stream, StreamReader

__all__ = ['Damage', 'TrustedSummary', 'chunk_body_length', 'chunk_length', 'header_end',
           'next_anchor', 'trusted_summary', 'valid_chunk_at']

_OP_LEN = struct.Struct('<BQ')
#: message start and end time, uncompressed size, CRC, length of the compression name
_CHUNK_HEAD = struct.Struct('<QQQII')
_U64 = struct.Struct('<Q')
_COMPRESSIONS = (b'', b'zstd', b'lz4')
#: the largest chunk (uncompressed) a resumed read believes [B]
_MAX_CHUNK = 1 << 32
_FOOTER_SIZE = 9 + 20          # opcode, length, summary start, summary offset start, CRC
_MAGIC_SIZE = 8
#: a chunk or data end opcode followed by a length below 2**40 (its top three bytes zero):
#: the candidates :func:`next_anchor` checks (lookahead: overlapping matches)
_CANDIDATE = re.compile(rb'(?=[\x06\x0f][\x00-\xff]{5}\x00\x00\x00)')


@dataclasses.dataclass(frozen=True)
class Damage:
    """A byte range of the file that was not read, and why.

    ``end`` is where reading resumed (the file size for a damaged or torn end of file).
    """

    start: int
    end: int
    reason: str

    @property
    def size(self) -> int:
        """Bytes in the range."""
        return self.end - self.start

    def describe(self) -> str:
        """``bytes S-E (N B): reason``."""
        return f'bytes {self.start}-{self.end} ({self.size} B): {self.reason}'


def chunk_length(buf: Any, p: int) -> int:
    """The length a chunk record at ``p`` has by its own fields (a plausible compression
    name and sizes, within the file), else -1; its record length field is not used.

    The ``mcap`` library's reader reads a chunk by its fields too (and then skips whatever
    its record length leaves over). A resumed read goes on where the fields end: a flipped
    length field would otherwise carry it past the records that follow or into the chunk
    (where a leftover was real padding, the next record is found again by
    :func:`next_anchor`).
    """
    size = len(buf)
    if p + 9 > size:
        return -1
    body = p + 9
    limit = size
    if buf[p] != Opcode.CHUNK or body + _CHUNK_HEAD.size > limit:
        return -1
    # the message time range is not checked: the library reads a chunk whose times are
    # damaged (its CRC covers the records only)
    _, _, usize, _, clen = _CHUNK_HEAD.unpack_from(buf, body)
    if clen > 4 or usize > _MAX_CHUNK:
        return -1
    at = body + _CHUNK_HEAD.size
    if at + clen + 8 > limit or bytes(buf[at:at + clen]) not in _COMPRESSIONS:
        return -1
    (rlen,) = _U64.unpack_from(buf, at + clen)
    length = _CHUNK_HEAD.size + clen + 8 + int(rlen)
    return length if body + length <= limit else -1


def _intact(buf: Any, p: int, length: int) -> bool:
    """The chunk record at ``p`` read as ``length`` body bytes decompresses and matches its
    CRC (without a CRC: its stored size)."""
    try:
        chunk = Chunk.read(ReadDataStream(io.BytesIO(buf[p + 9:p + 9 + length])))
        stream, n = get_chunk_data_stream(chunk, validate_crc=True)
        raw: bytes = stream.read(n)
    except Exception:   # a decompressor's or the CRC's complaint: not intact
        return False
    # with a CRC, as the library does, a damaged size field does not matter
    return bool(chunk.uncompressed_crc != 0 or len(raw) == chunk.uncompressed_size)


def _record_starts_at(buf: Any, p: int) -> bool:
    """A record header with a known opcode and a length within the file at ``p``."""
    if p + 9 > len(buf):
        return False
    op, n = _OP_LEN.unpack_from(buf, p)
    return bool(0 < op <= Opcode.DATA_END and p + 9 + n <= len(buf))


def header_end(buf: Any) -> int | None:
    """Where the record after a damaged header record (at byte 8) starts, if its length field
    leads to a record a reader can take (a known opcode, a length within the file), else
    None. The records between the header and the first chunk (run info, schemas, channels)
    are then kept; a damaged length field gives None (or a record that fails when read,
    after which the scan resumes at the next intact chunk as for any damage)."""
    if len(buf) < 17:
        return None
    (n,) = _U64.unpack_from(buf, 9)
    end = 17 + int(n)
    return end if _record_starts_at(buf, end) else None


def chunk_body_length(buf: Any, p: int) -> int:
    """How many body bytes the intact chunk record at ``p`` spans, else -1.

    Its record length field and its own fields (see :func:`chunk_length`) may each be
    damaged; each that stays within the file and gives an intact chunk is a candidate (a
    zstd frame decompresses with trailing bytes after it, so a too long reading can pass).
    Of two, the one after which a record starts wins, the record length first (the
    library's reading).
    """
    size = len(buf)
    if p + 9 > size or buf[p] != Opcode.CHUNK:
        return -1
    (n,) = _U64.unpack_from(buf, p + 1)
    candidates: list[int] = []
    for length in (int(n), chunk_length(buf, p)):
        if (length >= 0 and p + 9 + length <= size and length not in candidates
                and _intact(buf, p, length)):
            candidates.append(length)
    if len(candidates) < 2:
        return candidates[0] if candidates else -1
    for length in candidates:
        if _record_starts_at(buf, p + 9 + length):
            return length
    return candidates[-1]


def valid_chunk_at(buf: Any, p: int) -> bool:
    """An intact chunk record at ``p`` (see :func:`chunk_body_length`)."""
    return chunk_body_length(buf, p) >= 0


def _footer(buf: Any) -> tuple[int, Footer] | None:
    """``(offset, footer)`` of the footer record before the closing magic, if it parses."""
    size = len(buf)
    at = size - _MAGIC_SIZE - _FOOTER_SIZE
    if at < _MAGIC_SIZE:
        return None
    op, n = _OP_LEN.unpack_from(buf, at)
    if op != Opcode.FOOTER or n != _FOOTER_SIZE - 9:
        return None
    footer = Footer.read(ReadDataStream(io.BytesIO(buf[at + 9:at + _FOOTER_SIZE])))
    if footer.summary_start > at:
        return None
    return at, footer


def _data_end_at(buf: Any, p: int) -> bool:
    """A data end record at ``p`` that the footer confirms (the summary starts right after
    it, or, without a summary, the footer does)."""
    size = len(buf)
    if p + 13 > size:
        return False
    op, n = _OP_LEN.unpack_from(buf, p)
    if op != Opcode.DATA_END or n != 4:
        return False
    found = _footer(buf)
    if found is None:
        return False
    at, footer = found
    return footer.summary_start == p + 13 or (footer.summary_start == 0 and at == p + 13)


def next_anchor(buf: Any, start: int) -> int | None:
    """The first offset ``>= start`` of an intact chunk or the confirmed data end record."""
    for m in _CANDIDATE.finditer(buf, start):
        p = m.start()
        if buf[p] == Opcode.CHUNK:
            if valid_chunk_at(buf, p):
                return p
        elif _data_end_at(buf, p):
            return p
    return None


@dataclasses.dataclass
class TrustedSummary:
    """The summary section of a file whose footer CRC matches (see :func:`trusted_summary`).

    ``start`` is its byte offset; ``error`` says why a summary was not trusted (then the
    other fields are empty); ``chunks``: ``(offset, length)`` of every chunk its chunk
    indexes list (a claim: each of them is in the file).
    """

    start: int = 0
    statistics: Statistics | None = None
    chunks: list[tuple[int, int]] = dataclasses.field(default_factory=list)
    schemas: dict[int, Schema] = dataclasses.field(default_factory=dict)
    channels: dict[int, Channel] = dataclasses.field(default_factory=dict)
    error: str = ''


def trusted_summary(buf: Any) -> TrustedSummary:
    """Read the summary section if the footer is intact and the summary CRC matches."""
    found = _footer(buf)
    if found is None:
        return TrustedSummary(error='no intact footer (the file is cut short or its end '
                                    'is damaged)')
    at, footer = found
    if footer.summary_start == 0:
        return TrustedSummary(error='the file has no summary section')
    if footer.summary_crc != 0:
        crc = zlib.crc32(buf[footer.summary_start:at + _FOOTER_SIZE - 4])
        if crc != footer.summary_crc:
            return TrustedSummary(error=f'the summary at byte {footer.summary_start} fails '
                                        f'its CRC (damaged): not believed')
    out = TrustedSummary(start=footer.summary_start)
    try:
        stream = io.BytesIO(buf[footer.summary_start:])   # to the footer and magic
        for rec in StreamReader(stream, skip_magic=True).records:
            if isinstance(rec, Statistics):
                out.statistics = rec
            elif isinstance(rec, Schema):
                out.schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                out.channels[rec.id] = rec
            elif isinstance(rec, ChunkIndex):
                out.chunks.append((rec.chunk_start_offset, rec.chunk_length))
    except (McapError, struct.error, UnicodeDecodeError, ValueError) as exc:
        return TrustedSummary(error=f'the summary at byte {footer.summary_start} cannot be '
                                    f'read ({exc!r}): not believed')
    return out
