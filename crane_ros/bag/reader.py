"""Read crane_ros / rosbag2 MCAP bags without rclpy: raw and typed generators, NumPy arrays.

:func:`scan_mcap` walks the data section of an ``.mcap`` file record by record (it needs no
summary, so it also reads the file of a killed recorder, see :mod:`crane_ros.bag.reindex`).
:func:`read_raw` and :func:`read_messages` are generators over one bag; :func:`load_bag` turns
the contract topics into per-topic NumPy arrays (vectorised CDR extraction when all messages of
a topic share one layout, which is the case at 1 kHz) that are aligned on the header stamps with
:func:`join_on_stamp` and :func:`hold`.

Every problem with a bag (missing directory, missing ``metadata.yaml``, truncated or corrupted
``.mcap``, unknown types) raises :class:`~crane_ros.bag.metadata.BagFormatError` with a message
meant for a user; the CLI prints it without a traceback.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator, Sequence
import dataclasses
import logging
import mmap
from pathlib import Path
import struct
from typing import Any
import zlib

import numpy as np
import yaml

from crane_ros.bag.metadata import BagFormatError, METADATA_FILE, read_metadata
from crane_ros.cdr import CdrError, decode_layout

__all__ = [
    'MCAP_MAGIC',
    'BagCheck',
    'BagData',
    'BagFormatError',
    'BagInfo',
    'McapScan',
    'RawMessage',
    'TopicData',
    'bag_info',
    'check_bag',
    'decode_cdr_layout',
    'hold',
    'join_on_stamp',
    'load_bag',
    'read_messages',
    'read_raw',
    'resolve_bag',
    'scan_mcap',
]

_LOG = logging.getLogger(__name__)

MCAP_MAGIC = b'\x89MCAP0\r\n'

_U16 = struct.Struct('<H')
_U32 = struct.Struct('<I')
_U64 = struct.Struct('<Q')
_OP_LEN = struct.Struct('<BQ')
_MSG_HDR = struct.Struct('<HIQQ')
_CHUNK_HDR = struct.Struct('<QQQI')


@dataclasses.dataclass(frozen=True)
class RawMessage:
    """One recorded message: topic, type, times [ns], sequence and the unchanged CDR bytes."""

    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes


@dataclasses.dataclass
class _Schema:
    id: int
    name: str
    encoding: str
    data: bytes


@dataclasses.dataclass
class _Channel:
    id: int
    schema_id: int
    topic: str
    message_encoding: str
    metadata: dict[str, str]


def _string(buf: Any, off: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    return bytes(buf[off:off + n]).decode('utf-8'), off + n


def _map(buf: Any, off: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, off)
    off += 4
    end = off + n
    out = {}
    while off < end:
        k, off = _string(buf, off)
        v, off = _string(buf, off)
        out[k] = v
    return out, end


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
        By id, as found so far.
    metadata
        ``(name, mapping)`` of every metadata record.
    attachments
        ``(name, media_type, data)`` of every attachment.
    complete
        True if the data end record and the closing magic were found.
    error
        Why a tolerant scan stopped early ('' if it did not).
    """

    def __init__(self, path: Path, *, tolerant: bool = False) -> None:
        self.path = Path(path)
        self.tolerant = tolerant
        self.schemas: dict[int, _Schema] = {}
        self.channels: dict[int, _Channel] = {}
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

    def messages(self) -> Iterator[tuple[int, int, int, int, bytes]]:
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

    def _scan(self, buf: Any) -> Iterator[tuple[int, int, int, int, bytes]]:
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
            body = off + 9
            end = body + n
            if end > size:
                self._fail(f'truncated record (opcode 0x{op:02x}) at byte {off} of {size}: '
                           f'run "crane-sil bag reindex"')
                return
            try:
                if op == 0x06:
                    yield from self._chunk(buf, body, end)
                elif op == 0x05:
                    cid, seq, lt, pt = _MSG_HDR.unpack_from(buf, body)
                    yield cid, seq, lt, pt, bytes(buf[body + 22:end])
                elif op in (0x03, 0x04):
                    self._schema_or_channel(op, buf, body)
                elif op == 0x01:
                    self.profile, o = _string(buf, body)
                    self.library, _ = _string(buf, o)
                elif op == 0x0C:
                    name, o = _string(buf, body)
                    meta, _ = _map(buf, o)
                    self.metadata.append((name, meta))
                elif op == 0x09:
                    o = body + 16
                    name, o = _string(buf, o)
                    media, o = _string(buf, o)
                    (dn,) = _U64.unpack_from(buf, o)
                    self.attachments.append((name, media, bytes(buf[o + 8:o + 8 + dn])))
                elif op == 0x0F:
                    self.valid_end = end
                    self.complete = size >= 8 and buf[size - 8:size] == MCAP_MAGIC
                    if not self.complete:
                        self._fail('data section ends but the file has no closing magic')
                    return
                elif op == 0x00 or op > 0x0F:
                    self._fail(f'corrupted: unknown record opcode 0x{op:02x} at byte {off}')
                    return
            except (struct.error, UnicodeDecodeError, IndexError) as exc:
                self._fail(f'corrupted record (opcode 0x{op:02x}) at byte {off}: {exc}')
                return
            off = end
            self.valid_end = end

    def _schema_or_channel(self, op: int, buf: Any, o: int) -> None:
        if op == 0x03:
            (sid,) = _U16.unpack_from(buf, o)
            name, o = _string(buf, o + 2)
            enc, o = _string(buf, o)
            (dn,) = _U32.unpack_from(buf, o)
            self.schemas[sid] = _Schema(sid, name, enc, bytes(buf[o + 4:o + 4 + dn]))
        else:
            cid, sid = struct.unpack_from('<HH', buf, o)
            topic, o = _string(buf, o + 4)
            enc, o = _string(buf, o)
            meta, _ = _map(buf, o)
            self.channels[cid] = _Channel(cid, sid, topic, enc, meta)

    def _chunk(self, buf: Any, body: int, end: int) -> Iterator[tuple[int, int, int, int, bytes]]:
        _, _, usize, crc = _CHUNK_HDR.unpack_from(buf, body)
        comp, o = _string(buf, body + 28)
        (csize,) = _U64.unpack_from(buf, o)
        o += 8
        if o + csize > end:
            raise struct.error('chunk data longer than its record')
        data = bytes(buf[o:o + csize])
        try:
            if comp == '':
                raw = data
            elif comp == 'zstd':
                import zstandard
                raw = zstandard.ZstdDecompressor().decompress(data, max_output_size=usize)
            elif comp == 'lz4':
                import lz4.frame
                raw = lz4.frame.decompress(data)
            else:
                self._fail(f'unsupported chunk compression {comp!r}')
                return
        except Exception as exc:
            self._fail(f'corrupted {comp} chunk at byte {body - 9}: {exc}')
            return
        if len(raw) != usize or (crc and zlib.crc32(raw) != crc):
            self._fail(f'corrupted chunk at byte {body - 9} (size or CRC mismatch)')
            return
        # Parse the whole chunk before yielding, so a bad chunk yields nothing.
        out = []
        p, n_raw = 0, len(raw)
        unpack_hdr = _MSG_HDR.unpack_from
        unpack_op = _OP_LEN.unpack_from
        while p < n_raw:
            op, n = unpack_op(raw, p)
            b = p + 9
            p = b + n
            if p > n_raw:
                self._fail(f'corrupted chunk at byte {body - 9} (record overruns)')
                return
            if op == 0x05:
                cid, seq, lt, pt = unpack_hdr(raw, b)
                out.append((cid, seq, lt, pt, raw[b + 22:p]))
            elif op in (0x03, 0x04):
                self._schema_or_channel(op, raw, b)
        yield from out


def scan_mcap(path: Path, *, tolerant: bool = False) -> McapScan:
    """Return a :class:`McapScan` of ``path`` (call ``.messages()`` to run it)."""
    return McapScan(path, tolerant=tolerant)


def resolve_bag(bag: Path) -> tuple[Path, Path]:
    """Return ``(bag_dir, mcap_file)`` for a bag directory or its ``.mcap`` file.

    A run directory of ``crane-sil run`` / ``up`` (no ``.mcap`` of its own, a ``bag/``
    inside) stands for its bag.

    Raises
    ------
    BagFormatError
        If the path does not exist or holds no ``.mcap`` file.
    """
    bag = Path(bag)
    if not bag.exists():
        raise BagFormatError(f'{bag}: no such bag (directory or .mcap file)')
    if bag.is_file():
        _require_mcap_magic(bag)
        return bag.parent, bag
    cands = sorted(bag.glob('*.mcap'))
    preferred = bag / f'{bag.name}_0.mcap'
    if preferred.is_file():
        return bag, preferred
    if not cands and (bag / 'bag').is_dir() and (bag / 'run_info.yaml').is_file():
        return resolve_bag(bag / 'bag')
    if not cands:
        raise BagFormatError(f'{bag}: holds no .mcap file' + (
            ' (a run directory without a bag: recorded with --no-record?)'
            if (bag / 'run_info.yaml').is_file() else ''))
    return bag, cands[0]


_MCAP_MAGIC = b'\x89MCAP0\r\n'


def _require_mcap_magic(path: Path) -> None:
    """Refuse a file that does not start with the MCAP magic bytes."""
    try:
        with open(path, 'rb') as f:
            head = f.read(len(_MCAP_MAGIC))
    except OSError as exc:
        raise BagFormatError(f'{path}: cannot read: {exc.strerror or exc}') from None
    if head != _MCAP_MAGIC:
        raise BagFormatError(f'{path}: not an MCAP file (no MCAP magic at its start)')


@dataclasses.dataclass
class BagInfo:
    """What ``metadata.yaml`` and the file say about a bag."""

    path: Path
    mcap: Path
    topics: dict[str, str]
    counts: dict[str, int]
    start_ns: int
    duration_ns: int
    message_count: int
    run_info: dict[str, Any]
    metadata: dict[str, Any]


def _run_info_from(scan: McapScan) -> dict[str, Any]:
    for name, meta in scan.metadata:
        if name == 'crane_ros' and 'run_info' in meta:
            try:
                info = yaml.safe_load(meta['run_info'])
            except yaml.YAMLError:
                return {}
            return info if isinstance(info, dict) else {}
    return {}


def _head_records(mcap: Path) -> McapScan:
    """Scan only until the first chunk/message (schemas, run info written at the start)."""
    scan = McapScan(mcap, tolerant=True)
    for _ in scan.messages():
        break
    return scan


def bag_info(bag: Path) -> BagInfo:
    """Read a bag's ``metadata.yaml`` (checked against the file's presence) and run info.

    Raises
    ------
    BagFormatError
        For a missing bag, metadata.yaml or .mcap file, or malformed metadata.
    """
    bag_dir, mcap = resolve_bag(bag)
    info = read_metadata(bag_dir)
    files = [bag_dir / Path(p).name for p in info['relative_file_paths']]
    missing = [str(p) for p in files if not p.is_file()]
    if missing:
        raise BagFormatError(f'{bag_dir}: {METADATA_FILE} names missing file(s) {missing}')
    mcap = files[0]
    topics, counts = {}, {}
    for t in info.get('topics_with_message_count') or []:
        tm = t['topic_metadata']
        topics[tm['name']] = tm['type']
        counts[tm['name']] = int(t['message_count'])
    scan = _head_records(mcap)
    if mcap.stat().st_size < 8 or mcap.read_bytes()[:8] != MCAP_MAGIC:
        raise BagFormatError(f'{mcap}: not an MCAP file (bad magic)')
    return BagInfo(bag_dir, mcap, topics, counts, int(info['starting_time'][
        'nanoseconds_since_epoch']), int(info['duration']['nanoseconds']),
        int(info['message_count']), _run_info_from(scan), info)


@dataclasses.dataclass
class BagCheck:
    """What a full scan of a bag's file says, checked against its ``metadata.yaml``.

    Attributes
    ----------
    counts
        Messages per topic found in the file.
    first_stamp_ns, last_stamp_ns
        Per topic, the first and last publish time (= header stamp: graph time).
    complete
        The file ends with its data-end record and magic (a closed recording).
    error
        Why the scan stopped early ('' if it did not: a truncated or corrupted file).
    problems
        Human-readable mismatches against ``metadata.yaml`` (empty: consistent).
    """

    counts: dict[str, int]
    first_stamp_ns: dict[str, int]
    last_stamp_ns: dict[str, int]
    complete: bool
    error: str
    problems: list[str]

    def graph_duration_ns(self, topic: str | None = None) -> int | None:
        """Graph time between the first and the last stamp of ``topic`` (default: the joint
        states, else ``/clock``, else every topic), None without messages."""
        from crane_ros import names
        for t in ([topic] if topic else [names.TOPIC_JOINT_STATES, names.TOPIC_CLOCK]):
            if t in self.first_stamp_ns:
                return self.last_stamp_ns[t] - self.first_stamp_ns[t]
        if topic is None and self.first_stamp_ns:
            return max(self.last_stamp_ns.values()) - min(self.first_stamp_ns.values())
        return None


def check_bag(bag: Path, info: BagInfo | None = None) -> BagCheck:
    """Scan the whole file of a bag and compare it with its ``metadata.yaml``.

    Never raises for a damaged file: a truncated file, a count that differs from the
    metadata, a topic missing from either side are listed in ``problems``.

    Raises
    ------
    BagFormatError
        If the bag or its metadata cannot be found or read at all (see :func:`bag_info`).
    """
    info = info or bag_info(bag)
    scan = McapScan(info.mcap, tolerant=True)
    counts: dict[str, int] = {}
    first: dict[str, int] = {}
    last: dict[str, int] = {}
    by_cid: dict[int, str] = {}
    for cid, _, _, pt, _ in scan.messages():
        topic = by_cid.get(cid)
        if topic is None:
            ch = scan.channels.get(cid)
            topic = ch.topic if ch is not None else f'<channel {cid}>'
            by_cid[cid] = topic
        counts[topic] = counts.get(topic, 0) + 1
        if topic not in first or pt < first[topic]:
            first[topic] = pt
        if topic not in last or pt > last[topic]:
            last[topic] = pt
    problems = []
    if scan.error:
        problems.append(f'the file is truncated or corrupted: {scan.error}')
    elif not scan.complete:
        problems.append('the file has no end (the recorder did not close it)')
    for topic in sorted(set(info.counts) | set(counts)):
        want, have = info.counts.get(topic), counts.get(topic, 0)
        if want is None:
            problems.append(f'{topic}: {have} messages in the file, not in {METADATA_FILE}')
        elif want != have:
            problems.append(f'{topic}: {METADATA_FILE} says {want} messages, the file has '
                            f'{have}')
    return BagCheck(counts, first, last, scan.complete and not scan.error, scan.error,
                    problems)


def read_raw(bag: Path, topics: Iterable[str] | None = None, *,
             require_metadata: bool = True) -> Iterator[RawMessage]:
    """Yield the recorded messages of a bag in file (= receive) order, bytes unchanged.

    Parameters
    ----------
    bag
        Bag directory or ``.mcap`` file.
    topics
        Only these topics (default: all).
    require_metadata
        Refuse a bag without ``metadata.yaml`` (the sign of a killed recorder).

    Raises
    ------
    BagFormatError
        On a missing, truncated or corrupted bag.
    """
    bag_dir, mcap = resolve_bag(bag)
    if require_metadata:
        read_metadata(bag_dir)
    wanted = set(topics) if topics is not None else None
    scan = McapScan(mcap)
    cache: dict[int, tuple[str, str] | None] = {}
    for cid, seq, lt, pt, data in scan.messages():
        if cid in cache:
            entry = cache[cid]
        else:
            ch = scan.channels.get(cid)
            if ch is None:
                raise BagFormatError(f'{mcap}: message on unknown channel {cid}')
            sch = scan.schemas.get(ch.schema_id)
            entry = (ch.topic, sch.name if sch else '')
            if wanted is not None and ch.topic not in wanted:
                entry = None
            cache[cid] = entry
        if entry is None:
            continue
        yield RawMessage(entry[0], entry[1], lt, pt, seq, data)


def read_messages(bag: Path, topics: Iterable[str] | None = None
                  ) -> Iterator[tuple[RawMessage, Any]]:
    """Yield ``(raw, decoded)`` pairs, decoded with the ``mcap_ros2`` dynamic CDR decoder.

    Raises
    ------
    BagFormatError
        On a bad bag or a schema that cannot be parsed.
    """
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    bag_dir, mcap = resolve_bag(bag)
    read_metadata(bag_dir)
    factory = DecoderFactory()
    scan = McapScan(mcap)
    decoders: dict[int, Callable[[bytes], Any]] = {}
    wanted = set(topics) if topics is not None else None
    for cid, seq, lt, pt, data in scan.messages():
        ch = scan.channels.get(cid)
        if ch is None:
            raise BagFormatError(f'{mcap}: message on unknown channel {cid}')
        if wanted is not None and ch.topic not in wanted:
            continue
        dec = decoders.get(cid)
        sch = scan.schemas.get(ch.schema_id)
        if dec is None:
            if sch is None:
                raise BagFormatError(f'{mcap}: topic {ch.topic} has no schema')
            try:
                dec = factory.decoder_for(ch.message_encoding,
                                          Schema(id=sch.id, name=sch.name, encoding=sch.encoding,
                                                 data=sch.data))
            except Exception as exc:
                raise BagFormatError(f'{mcap}: cannot parse schema {sch.name}: {exc}') from None
            if dec is None:
                raise BagFormatError(f'{mcap}: no decoder for {ch.message_encoding}/'
                                     f'{sch.encoding} on {ch.topic}')
            decoders[cid] = dec
        yield RawMessage(ch.topic, sch.name if sch else '', lt, pt, seq, data), dec(data)


# ---------------------------------------------------------------------------------------------
# CDR -> NumPy
# ---------------------------------------------------------------------------------------------
def decode_cdr_layout(msgtype: str, buf: bytes
                      ) -> tuple[dict[str, Any], dict[str, tuple[int, int]]]:
    """Parse one message of a contract type (:func:`crane_ros.cdr.decode_layout`).

    Returns
    -------
    tuple
        ``(meta, floats)``: ``meta`` holds non-numeric content (``names``, ``labels``,
        ``sizes``, ``text``, ``frame_id``, ``stamp``); ``floats`` maps a field name to
        ``(byte offset, count)`` of its float64 values in ``buf``.

    Raises
    ------
    BagFormatError
        For an unsupported type or a malformed payload.
    """
    try:
        return decode_layout(msgtype, buf)
    except (CdrError, struct.error) as exc:
        raise BagFormatError(f'malformed {msgtype} payload: {exc}') from None


@dataclasses.dataclass
class TopicData:
    """One topic as arrays.

    Attributes
    ----------
    topic, msgtype
        Names.
    log_time, stamp
        int64 [ns]: receive time and header stamp (log time for types without one).
    names
        JointState column names (union in order of appearance), Float64MultiArray labels.
    fields
        ``position``/``velocity``/``effort`` (n, len(names)) with NaN where a message lacks a
        value; ``point``/``vector`` (n, 3); ``data`` (n, m); ``text`` (list of str).
    """

    topic: str
    msgtype: str
    log_time: np.ndarray
    stamp: np.ndarray
    names: tuple[str, ...] = ()
    fields: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def column(self, field: str, name: str) -> np.ndarray:
        """Return the column of joint/label ``name`` of ``field`` (KeyError if absent)."""
        if name not in self.names:
            raise KeyError(f'{self.topic}: no column {name!r} (have {list(self.names)})')
        out: np.ndarray = self.fields[field][:, self.names.index(name)]
        return out


@dataclasses.dataclass
class BagData:
    """A bag loaded into arrays: ``topics[name] -> TopicData``; times relative to ``t0_ns``."""

    path: Path
    topics: dict[str, TopicData]
    t0_ns: int
    run_info: dict[str, Any]
    info: BagInfo | None = None

    def __getitem__(self, topic: str) -> TopicData:
        return self.topics[topic]

    def get(self, topic: str) -> TopicData | None:
        """The topic's data, or None if it has no messages."""
        td = self.topics.get(topic)
        return td if td is not None and len(td) else None

    def t(self, topic: str, which: str = 'stamp') -> np.ndarray:
        """Seconds since ``t0_ns`` of the topic's stamps (or ``which='log_time'``)."""
        td = self.topics[topic]
        out: np.ndarray = (getattr(td, which) - self.t0_ns) * 1e-9
        return out


def _empty(topic: str, msgtype: str) -> TopicData:
    z = np.zeros(0, dtype=np.int64)
    return TopicData(topic, msgtype, z, z.copy())


def _to_arrays(topic: str, msgtype: str, logs: list[int], pubs: list[int],
               datas: list[bytes]) -> TopicData:
    n = len(datas)
    if n == 0:
        return _empty(topic, msgtype)
    log_time = np.asarray(logs, dtype=np.int64)
    stamp = np.asarray(pubs, dtype=np.int64)
    if msgtype == 'std_msgs/msg/String':
        texts = [decode_cdr_layout(msgtype, d)[0]['text'] for d in datas]
        return TopicData(topic, msgtype, log_time, stamp, (), {'text': texts})
    if msgtype not in _ARRAY_TYPES:
        raise BagFormatError(f'{topic}: unsupported message type {msgtype!r}')
    lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=n)
    meta0, floats0 = decode_cdr_layout(msgtype, datas[0])
    uniform = bool((lengths == lengths[0]).all()) and datas[0][1] & 1
    if uniform:
        length = int(lengths[0])
        mat = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(n, length)
        mask = np.ones(length, dtype=bool)
        if 'stamp' in meta0:
            mask[4:12] = False
        for off, cnt in floats0.values():
            mask[off:off + 8 * cnt] = False
        uniform = bool((mat[:, mask] == mat[0, mask]).all())
    names: tuple[str, ...] = tuple(meta0.get('names', meta0.get('labels', ())))
    fields: dict[str, Any] = {}
    if uniform:
        for f, (off, cnt) in floats0.items():
            fields[f] = np.ascontiguousarray(mat[:, off:off + 8 * cnt]).view('<f8').reshape(n, cnt)
        if 'stamp' in meta0:
            sec = np.ascontiguousarray(mat[:, 4:8]).view('<i4').reshape(n).astype(np.int64)
            nsec = np.ascontiguousarray(mat[:, 8:12]).view('<u4').reshape(n).astype(np.int64)
            stamp_hdr = sec * 1_000_000_000 + nsec
        else:
            stamp_hdr = None
    else:
        stamp_hdr, fields, names = _slow_arrays(msgtype, datas)
    if msgtype == 'rosgraph_msgs/msg/Clock' and stamp_hdr is not None:
        fields['clock'] = stamp_hdr
    if stamp_hdr is not None:
        stamp = stamp_hdr
    if msgtype == 'sensor_msgs/msg/JointState' and uniform:
        for f in ('position', 'velocity', 'effort'):
            if fields[f].shape[1] != len(names):
                fields[f] = np.full((n, len(names)), np.nan)
    return TopicData(topic, msgtype, log_time, stamp, names, fields)


def _slow_arrays(msgtype: str, datas: Sequence[bytes]
                 ) -> tuple[np.ndarray | None, dict[str, Any], tuple[str, ...]]:
    metas, floats = [], []
    for d in datas:
        m, fl = decode_cdr_layout(msgtype, d)
        e = '<' if d[1] & 1 else '>'
        vals = {f: np.frombuffer(d, dtype=e + 'f8', count=cnt, offset=off) if cnt else
                np.zeros(0) for f, (off, cnt) in fl.items()}
        metas.append(m)
        floats.append(vals)
    n = len(datas)
    stamp = (np.asarray([m['stamp'] for m in metas], dtype=np.int64)
             if 'stamp' in metas[0] else None)
    fields: dict[str, Any] = {}
    names: list[str] = []
    if msgtype == 'sensor_msgs/msg/JointState':
        for m in metas:
            for nm in m['names']:
                if nm not in names:
                    names.append(nm)
        col = {nm: i for i, nm in enumerate(names)}
        for f in ('position', 'velocity', 'effort'):
            arr = np.full((n, len(names)), np.nan)
            for i, (m, v) in enumerate(zip(metas, floats)):
                got = v[f]
                if len(got) == len(m['names']):
                    arr[i, [col[nm] for nm in m['names']]] = got
            fields[f] = arr
    elif msgtype == 'std_msgs/msg/Float64MultiArray':
        width = max(len(v['data']) for v in floats)
        arr = np.full((n, width), np.nan)
        for i, v in enumerate(floats):
            arr[i, :len(v['data'])] = v['data']
        fields['data'] = arr
        names = list(metas[0]['labels'])
    else:
        for f in floats[0]:
            fields[f] = np.vstack([v[f] for v in floats])
    return stamp, fields, tuple(names)


_ARRAY_TYPES = frozenset({
    'sensor_msgs/msg/JointState', 'geometry_msgs/msg/PointStamped',
    'geometry_msgs/msg/Vector3Stamped', 'std_msgs/msg/Float64MultiArray',
    'rosgraph_msgs/msg/Clock', 'std_msgs/msg/String', 'std_msgs/msg/Header',
})


def load_bag(bag: Path, topics: Iterable[str] | None = None, *,
             strict_types: bool = False) -> BagData:
    """Load a bag into per-topic arrays.

    Parameters
    ----------
    bag
        Bag directory or ``.mcap`` file.
    topics
        Topics to load (default: all recorded). A requested topic without messages is present
        with zero rows.
    strict_types
        Raise on topics of types without an array form; by default they are skipped with a
        warning.

    Returns
    -------
    BagData
        ``t0_ns`` is the first ``/crane/joint_states`` stamp (else the first stamp of any topic).
        Topics without a header (surfaces, faults) get as ``stamp`` the stamp of the latest
        joint state received before them, so all topics share the stamp time base.

    Raises
    ------
    BagFormatError
        On a bad bag.
    """
    info = bag_info(bag)
    wanted = list(topics) if topics is not None else list(info.topics)
    buckets: dict[str, tuple[str, list[int], list[int], list[bytes]]] = {}
    for name in wanted:
        buckets[name] = (info.topics.get(name, ''), [], [], [])
    scan = McapScan(info.mcap)
    route: dict[int, Any] = {}
    for cid, _, lt, pt, data in scan.messages():
        b = route.get(cid, False)
        if b is False:
            ch = scan.channels.get(cid)
            b = buckets.get(ch.topic) if ch else None
            if b is not None and ch is not None and not b[0]:
                sch = scan.schemas.get(ch.schema_id)
                b = (sch.name if sch else '', b[1], b[2], b[3])
                buckets[ch.topic] = b
            route[cid] = b
        if b is not None:
            b[1].append(lt)
            b[2].append(pt)
            b[3].append(data)
    out: dict[str, TopicData] = {}
    for name, (msgtype, logs, pubs, datas) in buckets.items():
        if msgtype and msgtype not in _ARRAY_TYPES:
            if strict_types:
                raise BagFormatError(f'{name}: unsupported message type {msgtype!r}')
            _LOG.warning('skipping %s: no array form for %s', name, msgtype)
            continue
        out[name] = _to_arrays(name, msgtype, logs, pubs, datas)
    t0 = 0
    js = out.get('/crane/joint_states')
    if js is not None and len(js):
        t0 = int(js.stamp[0])
        for td in out.values():
            if len(td) and td.msgtype in _UNSTAMPED:
                td.stamp = _stamp_from_states(td.log_time, js)
    else:
        firsts = [int(td.stamp[0]) for td in out.values() if len(td)]
        t0 = min(firsts) if firsts else 0
    return BagData(info.path, out, t0, info.run_info, info)


_UNSTAMPED = frozenset({'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/String'})


def _stamp_from_states(log_time: np.ndarray, js: TopicData) -> np.ndarray:
    """Stamp domain for messages without a header: the stamp of the latest joint state
    received at or before each message (the state a controller output answers); before the
    first state, the first stamp shifted by the log-time difference."""
    order = np.argsort(js.log_time, kind='stable')
    logs, stamps = js.log_time[order], js.stamp[order]
    idx = np.searchsorted(logs, log_time, side='right') - 1
    early = stamps[0] - (logs[0] - log_time)
    return np.where(idx >= 0, stamps[np.clip(idx, 0, None)], early).astype(np.int64)


def join_on_stamp(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ia, ib)`` of equal stamps in ``a`` and ``b`` (first occurrence of each)."""
    _, ia, ib = np.intersect1d(np.asarray(a), np.asarray(b), assume_unique=False,
                               return_indices=True)
    return ia, ib


def hold(stamps: np.ndarray, values: np.ndarray, at: np.ndarray,
         initial: float | np.ndarray = np.nan) -> np.ndarray:
    """Zero-order hold: the last value whose stamp is <= each of ``at`` (``initial`` before).

    ``values`` has one row per stamp; NaN entries keep the previous value per column (a
    setpoint that names only some joints leaves the others in force).
    """
    stamps = np.asarray(stamps)
    vals = np.asarray(values, dtype=float)
    at = np.asarray(at)
    if vals.ndim == 1:
        vals = vals[:, None]
        squeeze = True
    else:
        squeeze = False
    order = np.argsort(stamps, kind='stable')
    stamps, vals = stamps[order], vals[order].copy()
    init = np.broadcast_to(np.asarray(initial, dtype=float), (vals.shape[1],)).copy()
    for i in range(len(vals)):
        prev = vals[i - 1] if i else init
        bad = np.isnan(vals[i])
        vals[i, bad] = prev[bad]
    idx = np.searchsorted(stamps, at, side='right') - 1
    out = np.empty((len(at), vals.shape[1]))
    out[:] = init
    ok = idx >= 0
    out[ok] = vals[idx[ok]]
    return out[:, 0] if squeeze else out
