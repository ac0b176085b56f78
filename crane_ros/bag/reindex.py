"""Repair a bag without touching it: everything readable, as a complete bag written beside it.

A SIGKILLed recorder leaves ``<name>_0.mcap`` without data end, summary and footer, and no
``metadata.yaml``; a damaged disk or copy leaves a corrupt chunk in the middle of a file.
:func:`reindex` reads the input only (it is opened read-only and never truncated, renamed or
rewritten) with a resynchronising :class:`~crane_ros.bag.scan.McapScan`: every intact,
CRC-valid chunk counts, a corrupt one is skipped up to the next intact chunk
(:mod:`crane_ros.bag.salvage`) and its byte range reported, a torn last record is dropped.
What it finds (schemas, channels, metadata, attachments, messages: bytes, times and sequence
numbers unchanged) goes into a new bag directory, by default ``<bag>.reindexed/`` next to the
input, with the input's file name and a ``metadata.yaml`` from the exact counts. The new
directory appears complete or not at all (written under a temporary name, then renamed).

The report compares what was recovered with what the input claims: its ``metadata.yaml``,
the summary statistics and chunk indexes (only if the summary's CRC matches) and the
``rosbag2`` metadata record of a closed file. A recovery is *full* (CLI exit 0) when
nothing was skipped, no topic has fewer messages than claimed and every indexed chunk was
read; otherwise it is partial (exit 1), and the report says which bytes were skipped and
what is missing. A killed recorder's file claims nothing and loses only its torn tail (the
chunk being written when it died: at most ``flush_interval``): full, exit 0, the tail named.
A damaged magic (the first 8 bytes) is skipped like any damaged range when an intact chunk
follows (a file with none is refused as not MCAP), and a damaged header record alone when
its length field leads to the next record (:func:`~crane_ros.bag.salvage.header_end`: the
run info, schemas and channels after it are kept). The new ``metadata.yaml`` holds the exact
count per topic and the SHA-256 of the new data file (``custom_data``
:data:`~crane_ros.bag.metadata.SHA256_KEY`), which ``crane-sil bag info`` checks.
"""

from __future__ import annotations

import dataclasses
import logging
import mmap
import os
from pathlib import Path
import shutil
import tempfile
from typing import Any

from mcap.records import Channel, Schema
from mcap.writer import CompressionType, Writer
import yaml

from crane_ros import __version__
from crane_ros.bag import metadata as md
from crane_ros.bag.reader import resolve_bag
from crane_ros.bag.salvage import Damage, trusted_summary, TrustedSummary
from crane_ros.bag.scan import McapScan

__all__ = ['REINDEXED_SUFFIX', 'ReindexReport', 'default_output', 'reindex']

_LOG = logging.getLogger(__name__)

_COMP = {'': CompressionType.NONE, 'none': CompressionType.NONE, 'lz4': CompressionType.LZ4,
         'zstd': CompressionType.ZSTD}

#: ``<bag>`` + this: where the repaired copy goes without ``out``
REINDEXED_SUFFIX = '.reindexed'


def default_output(bag_dir: Path) -> Path:
    """``<bag_dir>.reindexed``, next to the bag directory."""
    return bag_dir.with_name(bag_dir.name + REINDEXED_SUFFIX)


@dataclasses.dataclass
class ReindexReport:
    """Outcome of :func:`reindex`.

    Attributes
    ----------
    bag, mcap
        The input bag directory and file (unchanged).
    out
        The repaired bag directory; None when nothing was recovered (nothing written).
    counts
        Messages recovered per topic.
    claimed
        Per topic, the most messages any record of the input claims (empty: no claim).
    claim_sources
        Which records made claims (``metadata.yaml``, ``summary``, ``rosbag2 record``).
    skipped
        Damaged ranges read past (reading resumed after each).
    tail
        The unreadable end of the file (a torn last record), None if none.
    was_complete
        The input had its data end record and closing magic.
    notes
        Other findings (a summary not believed, ...).
    unlabelled
        Messages on channels whose definition was in a damaged range (not recoverable).
    unread_chunks
        ``(offset, length)`` of the chunks a trusted summary's chunk indexes list but that
        were not read whole (a claim not met).
    """

    bag: Path
    mcap: Path
    out: Path | None
    counts: dict[str, int]
    claimed: dict[str, int]
    claim_sources: list[str]
    skipped: list[Damage]
    tail: Damage | None
    was_complete: bool
    notes: list[str]
    unlabelled: int = 0
    unread_chunks: list[tuple[int, int]] = dataclasses.field(default_factory=list)

    @property
    def message_count(self) -> int:
        """Messages recovered."""
        return sum(self.counts.values())

    @property
    def shortfall(self) -> dict[str, tuple[int, int]]:
        """``{topic: (recovered, claimed)}`` where fewer were recovered than claimed."""
        return {t: (self.counts.get(t, 0), n) for t, n in sorted(self.claimed.items())
                if self.counts.get(t, 0) < n}

    @property
    def full(self) -> bool:
        """Nothing skipped, nothing lost against the claims."""
        return (not self.skipped and not self.shortfall and not self.unlabelled
                and not self.unread_chunks)

    @property
    def exit_code(self) -> int:
        """0 for a full recovery, 1 for a partial one (the CLI's exit code)."""
        return 0 if self.full else 1

    def summary(self) -> str:
        """What was read, skipped and written, and how to use the repaired bag."""
        size = self.mcap.stat().st_size if self.mcap.exists() else 0
        state = 'complete' if self.was_complete else 'not closed (no data end or summary)'
        lines = [f'{self.mcap}: {size} B, {state}']
        lines += [f'  skipped {d.describe()}' for d in self.skipped]
        if self.tail is not None:
            lines.append(f'  not readable at its end: {self.tail.describe()}')
        lines += [f'  note: {n}' for n in self.notes]
        claimed = sum(self.claimed.values())
        claim = (f' of {claimed} claimed ({", ".join(self.claim_sources)})'
                 if self.claimed else ' (the file claims no count)')
        lines.append(f'recovered {self.message_count} messages{claim} on '
                     f'{len(self.counts)} topics')
        lines += [f'  {t}: {have} of {want}' for t, (have, want) in self.shortfall.items()]
        lines += [f'  the chunk at byte {at} ({n} B) that the summary indexes: not recovered'
                  for at, n in self.unread_chunks]
        if self.unlabelled:
            lines.append(f'  {self.unlabelled} messages on channels whose definition was '
                         f'in a damaged range: lost')
        lines += self._where()
        lines.append('result: ' + ('full recovery' if self.full else
                                   'PARTIAL recovery (exit code 1): see above'))
        return '\n'.join(lines)

    def _where(self) -> list[str]:
        if self.out is None:
            return ['nothing recovered: no bag written (the original is unchanged)']
        return [f'repaired bag: {self.out} (the original is unchanged)',
                f'  use it as it is (crane-sil analyze {self.out}), or once checked in place'
                f' of the original: mv {self.bag} {self.bag}.damaged && mv {self.out} '
                f'{self.bag}']


class _Rewrite:
    """Copy what a :class:`McapScan` finds into a new, complete MCAP file (one pass).

    Channels and schemas come from the scan (CRC-checked chunks) or, for one defined in a
    damaged range, from a trusted summary.
    """

    def __init__(self, scan: McapScan, summary: TrustedSummary, writer: Writer) -> None:
        self.scan = scan
        self.summary = summary
        self.writer = writer
        self.started = False
        self.schema_map: dict[int, int] = {}
        self.channel_map: dict[int, int | None] = {}
        self.counts: dict[int, int] = {}
        self.unlabelled = 0
        self.start: int | None = None
        self.end = 0
        self.n_meta = self.n_att = 0

    def ensure_started(self) -> None:
        if not self.started:
            # any other profile is refused at the end (_check_profile)
            self.writer.start(profile='ros2',
                              library=self.scan.library or f'crane_ros {__version__} reindex')
            self.started = True

    def channel(self, cid: int) -> Channel | None:
        return self.scan.channels.get(cid) or self.summary.channels.get(cid)

    def schema(self, sid: int) -> Schema | None:
        return self.scan.schemas.get(sid) or self.summary.schemas.get(sid)

    def ensure_channel(self, cid: int) -> int | None:
        if cid in self.channel_map:
            return self.channel_map[cid]
        ch = self.channel(cid)
        if ch is None:
            return None         # not yet known: maybe defined later in the file
        if ch.schema_id and ch.schema_id not in self.schema_map:
            s = self.schema(ch.schema_id)
            if s is None:
                self.channel_map[cid] = None
                return None
            self.schema_map[ch.schema_id] = self.writer.register_schema(s.name, s.encoding,
                                                                        s.data)
        self.channel_map[cid] = self.writer.register_channel(
            ch.topic, ch.message_encoding, self.schema_map.get(ch.schema_id, 0), ch.metadata)
        return self.channel_map[cid]

    def copy_records(self) -> None:
        """Metadata (but the old ``rosbag2`` record) and attachments found so far."""
        while self.n_meta < len(self.scan.metadata):
            name, meta = self.scan.metadata[self.n_meta]
            if name != 'rosbag2':
                self.writer.add_metadata(name, meta)
            self.n_meta += 1
        while self.n_att < len(self.scan.attachments):
            name, media, blob = self.scan.attachments[self.n_att]
            self.writer.add_attachment(0, 0, name, media, blob)
            self.n_att += 1

    def message(self, cid: int, seq: int, lt: int, pt: int, data: bytes) -> None:
        self.ensure_started()
        self.copy_records()
        new = self.ensure_channel(cid)
        if new is None:
            self.unlabelled += 1
            return
        self.writer.add_message(new, lt, data, pt, seq)
        self.counts[cid] = self.counts.get(cid, 0) + 1
        self.start = lt if self.start is None else min(self.start, lt)
        self.end = max(self.end, lt)

    def topics(self) -> dict[str, int]:
        """Messages written per topic (every known channel, 0 if none)."""
        out: dict[str, int] = {}
        for cid in {*self.scan.channels, *self.summary.channels}:
            ch = self.channel(cid)
            if ch is not None:
                out[ch.topic] = out.get(ch.topic, 0) + self.counts.get(cid, 0)
        return out

    def finish(self, mcap: Path) -> dict[str, Any]:
        """Write the rest, the new ``rosbag2`` metadata record and the summary; return the
        ``metadata.yaml`` content."""
        self.ensure_started()
        self.copy_records()
        topics = []
        for cid in sorted({*self.scan.channels, *self.summary.channels}):
            if self.ensure_channel(cid) is None:
                continue
            ch = self.channel(cid)
            s = self.schema(ch.schema_id) if ch else None
            if ch is not None:
                topics.append(md.TopicInfo(
                    ch.topic, s.name if s else '', ch.metadata.get('offered_qos_profiles', ''),
                    ch.metadata.get('topic_type_hash', ''), self.counts.get(cid, 0)))
        meta = md.build_metadata(mcap.name, topics, self.start or 0, self.end,
                                 custom_data={'crane_ros_version': __version__,
                                              'reindexed': 'true'})
        self.writer.add_metadata('rosbag2', {'serialized_metadata': md.metadata_to_yaml(meta),
                                             'ROS_DISTRO': md.ROS_DISTRO})
        self.writer.finish()
        return meta


def _metadata_counts(info: Any) -> dict[str, int]:
    """Per-topic counts of a ``rosbag2_bagfile_information`` mapping ({} if malformed)."""
    try:
        return {t['topic_metadata']['name']: int(t['message_count'])
                for t in info.get('topics_with_message_count') or []}
    except (AttributeError, KeyError, TypeError, ValueError):
        return {}


def _claims(bag_dir: Path, scan: McapScan, summary: TrustedSummary
            ) -> tuple[dict[str, int], list[str]]:
    """What the input claims per topic (the most of any source) and the sources."""
    sources: dict[str, dict[str, int]] = {}
    try:
        sources[md.METADATA_FILE] = _metadata_counts(md.read_metadata(bag_dir))
    except md.BagFormatError:
        pass
    stats = summary.statistics
    if stats is not None:
        by_topic: dict[str, int] = {}
        for cid, n in stats.channel_message_counts.items():
            ch = scan.channels.get(cid) or summary.channels.get(cid)
            topic = ch.topic if ch is not None else f'<channel {cid}>'
            by_topic[topic] = by_topic.get(topic, 0) + n
        sources['summary'] = by_topic
    for name, meta in scan.metadata:
        if name == 'rosbag2' and 'serialized_metadata' in meta:
            try:
                doc = yaml.safe_load(meta['serialized_metadata'])
                sources['rosbag2 record'] = _metadata_counts(
                    doc.get('rosbag2_bagfile_information', {}))
            except (yaml.YAMLError, AttributeError):
                pass
    claimed: dict[str, int] = {}
    for counts in sources.values():
        for topic, n in counts.items():
            claimed[topic] = max(claimed.get(topic, 0), n)
    return claimed, [s for s, c in sources.items() if c]


def _read_summary(mcap: Path) -> TrustedSummary:
    with open(mcap, 'rb') as f:
        try:
            buf = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except ValueError:
            return TrustedSummary(error='empty file')
        try:
            return trusted_summary(buf)
        finally:
            buf.close()


def _check_output(bag_dir: Path, out: Path) -> None:
    """Refuse an output that exists or lies inside the input bag."""
    if out.exists() or out.is_symlink():
        raise FileExistsError(f'{out} exists: remove it or give another --out')
    if out.resolve().is_relative_to(bag_dir.resolve()):
        raise md.BagFormatError(f'--out {out} lies inside the bag {bag_dir}: the input bag '
                                f'is never written to; pick a directory outside it')


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _check_profile(scan: McapScan, summary: TrustedSummary) -> None:
    """Refuse a bag of another profile; a header (no CRC) whose profile is damaged but whose
    channels are all ROS 2 (cdr) is a ros2 bag, with a note."""
    if not scan.profile or scan.profile == 'ros2':
        return
    channels = [*scan.channels.values(), *summary.channels.values()]
    if any(c.message_encoding != 'cdr' for c in channels):
        raise md.BagFormatError(f'{scan.path}: profile {scan.profile!r} is not ros2')
    scan.notes.append(f'the header names profile {scan.profile!r} but every channel is ROS 2 '
                      f'(cdr): a damaged header, written as ros2')


def _write(scan: McapScan, summary: TrustedSummary, dest: Path, *, compression: str,
           chunk_size: int) -> tuple[_Rewrite, dict[str, Any]]:
    """Scan the input and write the repaired MCAP file ``dest`` (fsynced)."""
    with open(dest, 'xb') as f:
        rw = _Rewrite(scan, summary, Writer(f, chunk_size=chunk_size,
                                            compression=_COMP[compression]))
        for cid, seq, lt, pt, data in scan.messages():
            rw.message(cid, seq, lt, pt, data)
        _check_profile(scan, summary)
        meta = rw.finish(scan.path)
        f.flush()
        os.fsync(f.fileno())
    return rw, meta


def reindex(bag: Path, *, out: Path | None = None, compression: str = 'zstd',
            chunk_size: int = 1024 * 1024) -> ReindexReport:
    """Write a repaired copy of ``bag`` (index, summary, ``metadata.yaml``) beside it.

    Parameters
    ----------
    bag
        Bag directory (or its ``.mcap`` file, or a run directory); only read.
    out
        The new bag directory (must not exist; default ``<bag>.reindexed``).
    compression
        Chunk compression of the written file ('none', 'lz4', 'zstd').
    chunk_size
        Chunk size of the written file [B].

    Raises
    ------
    crane_ros.bag.metadata.BagFormatError
        If the file is not MCAP at all, has no ros2 profile, or ``out`` lies in the bag.
    FileExistsError
        If ``out`` exists.
    """
    bag_dir, mcap = resolve_bag(bag)
    out = Path(out) if out is not None else default_output(bag_dir)
    _check_output(bag_dir, out)
    out.parent.mkdir(parents=True, exist_ok=True)
    summary = _read_summary(mcap)
    scan = McapScan(mcap, resync=True)
    tmp = Path(tempfile.mkdtemp(prefix=f'.{out.name}.', suffix='.partial', dir=out.parent))
    os.chmod(tmp, bag_dir.stat().st_mode & 0o777)   # as the input bag's (mkdtemp: 0700)
    try:
        rw, meta = _write(scan, summary, tmp / mcap.name, compression=compression,
                          chunk_size=chunk_size)
        # the counts per topic are there already; the checksum lets `bag info` check the file
        meta['rosbag2_bagfile_information']['custom_data'][md.SHA256_KEY] = md.file_sha256(
            tmp / mcap.name)
        md.write_metadata(tmp, meta)
        claimed, sources = _claims(bag_dir, scan, summary)
        notes = [summary.error] if summary.error and scan.complete else []
        notes += scan.notes
        report = ReindexReport(bag_dir, mcap, out, rw.topics(), claimed, sources,
                               scan.skipped, scan.tail, scan.complete, notes, rw.unlabelled,
                               [c for c in summary.chunks if c[0] not in scan.chunks_read])
        if summary.chunks:
            sources.append('chunk indexes')
        if report.message_count == 0 and not report.full:
            report.out = None
            shutil.rmtree(tmp)
        else:
            _fsync_dir(tmp)
            os.rename(tmp, out)
            _fsync_dir(out.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    _LOG.info('%s', report.summary())
    return report
