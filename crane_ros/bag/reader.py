"""Read crane_ros / rosbag2 MCAP bags without rclpy: raw and typed generators, NumPy arrays.

:func:`read_raw` and :func:`read_messages` are generators over one bag; :func:`read_bag` turns
the contract topics into per-topic NumPy arrays (:mod:`crane_ros.bag.arrays`: vectorised CDR
extraction, :func:`join_on_stamp`, :func:`hold`); :func:`bag_info` and :func:`check_bag` say
what a bag's ``metadata.yaml`` and its file hold. The file is read with
:class:`~crane_ros.bag.scan.McapScan` (the ``mcap`` library's records; it needs no summary, so it
also reads the file of a killed recorder, see :mod:`crane_ros.bag.reindex`).

Every problem with a bag (missing directory, missing ``metadata.yaml``, truncated or corrupted
``.mcap``, unknown types) raises :class:`~crane_ros.bag.metadata.BagFormatError` with a message
meant for a user; the CLI prints it without a traceback.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator
import dataclasses
from pathlib import Path
from typing import Any

import yaml

from crane_ros.bag.arrays import BagData, topics_to_arrays
from crane_ros.bag.metadata import (
    BagFormatError,
    file_sha256,
    METADATA_FILE,
    read_metadata,
    SHA256_KEY,
)
from crane_ros.bag.scan import MCAP_MAGIC, McapScan

__all__ = [
    'BagCheck',
    'BagInfo',
    'RawMessage',
    'bag_info',
    'check_bag',
    'read_bag',
    'read_messages',
    'read_raw',
    'resolve_bag',
]


@dataclasses.dataclass(frozen=True)
class RawMessage:
    """One recorded message: topic, type, times [ns], sequence and the unchanged CDR bytes."""

    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    sequence: int
    data: bytes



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



def _require_mcap_magic(path: Path) -> None:
    """Refuse a file that does not start with the MCAP magic bytes."""
    try:
        with open(path, 'rb') as f:
            head = f.read(len(MCAP_MAGIC))
    except OSError as exc:
        raise BagFormatError(f'{path}: cannot read: {exc.strerror or exc}') from None
    if head != MCAP_MAGIC:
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
    with open(mcap, 'rb') as f:
        magic = f.read(8)
    if magic != MCAP_MAGIC:
        raise BagFormatError(f'{mcap}: not an MCAP file (bad magic; a bag whose first bytes '
                             f'are damaged: crane-sil bag reindex {bag_dir} salvages its '
                             'intact chunks)')
    scan = _head_records(mcap)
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
    sha256_checked
        ``metadata.yaml`` holds the data file's SHA-256 (a repaired bag) and it was compared.
    """

    counts: dict[str, int]
    first_stamp_ns: dict[str, int]
    last_stamp_ns: dict[str, int]
    complete: bool
    error: str
    problems: list[str]
    sha256_checked: bool = False

    def graph_duration_ns(self, topic: str | None = None) -> int | None:
        """Graph time between the first and the last stamp of ``topic`` (default: the joint
        states, else ``/clock``, else every topic), None without messages."""
        from crane_ros.contract import names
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
    custom = info.metadata.get('custom_data') or {}
    want_sha = custom.get(SHA256_KEY) if isinstance(custom, dict) else None
    if want_sha and file_sha256(info.mcap) != want_sha:
        problems.append(f'{info.mcap.name}: its SHA-256 is not the {SHA256_KEY} of '
                        f'{METADATA_FILE} (the file changed after it was written)')
    return BagCheck(counts, first, last, scan.complete and not scan.error, scan.error,
                    problems, bool(want_sha))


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
                dec = factory.decoder_for(ch.message_encoding, sch)
            except Exception as exc:
                raise BagFormatError(f'{mcap}: cannot parse schema {sch.name}: {exc}') from None
            if dec is None:
                raise BagFormatError(f'{mcap}: no decoder for {ch.message_encoding}/'
                                     f'{sch.encoding} on {ch.topic}')
            decoders[cid] = dec
        yield RawMessage(ch.topic, sch.name if sch else '', lt, pt, seq, data), dec(data)




def read_bag(bag: Path, topics: Iterable[str] | None = None, *,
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
    return topics_to_arrays(info.path, buckets, info.run_info, info,
                            strict_types=strict_types)
