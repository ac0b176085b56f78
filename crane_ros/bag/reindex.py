"""Recover the bag of a killed recorder: rebuild the MCAP index/summary and ``metadata.yaml``.

A SIGKILLed recorder leaves ``<name>_0.mcap`` without data end, summary and footer, and no
``metadata.yaml``. :func:`reindex` scans the file tolerantly (every complete, CRC-valid chunk
counts; a torn last record is dropped), rewrites it as a complete MCAP file with the same
schemas, channels, metadata, attachments and messages (bytes, times and sequence numbers
unchanged) and writes ``metadata.yaml`` from the exact counts. The original file is kept as
``<name>_0.mcap.orig`` until the new one is complete.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from pathlib import Path

from mcap.writer import CompressionType, Writer

from crane_ros import __version__
from crane_ros.bag import metadata as md
from crane_ros.bag.reader import resolve_bag
from crane_ros.bag.scan import McapScan

__all__ = ['ReindexReport', 'reindex']

_LOG = logging.getLogger(__name__)

_COMP = {'': CompressionType.NONE, 'none': CompressionType.NONE, 'lz4': CompressionType.LZ4,
         'zstd': CompressionType.ZSTD}


@dataclasses.dataclass
class ReindexReport:
    """Outcome of :func:`reindex`."""

    bag: Path
    message_count: int
    counts: dict[str, int]
    was_complete: bool
    dropped: str

    def summary(self) -> str:
        """One human-readable paragraph."""
        state = 'was complete' if self.was_complete else 'was truncated'
        text = (f'{self.bag}: {state}; rebuilt index and metadata.yaml with '
                f'{self.message_count} messages on {len(self.counts)} topics')
        if self.dropped:
            text += f' (stopped at: {self.dropped})'
        return text


class _Rewrite:
    """Copy what a :class:`McapScan` finds into a new, complete MCAP file (one pass)."""

    def __init__(self, scan: McapScan, writer: Writer) -> None:
        self.scan = scan
        self.writer = writer
        self.started = False
        self.schema_map: dict[int, int] = {}
        self.channel_map: dict[int, int] = {}
        self.counts: dict[int, int] = {}
        self.start: int | None = None
        self.end = 0
        self.n_meta = self.n_att = 0

    def ensure_started(self) -> None:
        if not self.started:
            self.writer.start(profile=self.scan.profile or 'ros2',
                              library=self.scan.library or f'crane_ros {__version__} reindex')
            self.started = True

    def ensure_channel(self, cid: int) -> int | None:
        if cid in self.channel_map:
            return self.channel_map[cid]
        ch = self.scan.channels.get(cid)
        if ch is None:
            return None
        if ch.schema_id and ch.schema_id not in self.schema_map:
            s = self.scan.schemas.get(ch.schema_id)
            if s is None:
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
            return
        self.writer.add_message(new, lt, data, pt, seq)
        self.counts[cid] = self.counts.get(cid, 0) + 1
        self.start = lt if self.start is None else min(self.start, lt)
        self.end = max(self.end, lt)

    def finish(self, mcap: Path) -> dict[str, object]:
        """Write the rest, the new ``rosbag2`` metadata record and the summary; return the
        ``metadata.yaml`` content."""
        scan = self.scan
        if scan.profile and scan.profile != 'ros2':
            raise md.BagFormatError(f'{mcap}: profile {scan.profile!r} is not ros2')
        self.ensure_started()
        self.copy_records()
        for cid in scan.channels:
            self.ensure_channel(cid)
        topics = []
        for cid, ch in scan.channels.items():
            s = scan.schemas.get(ch.schema_id)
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


def reindex(bag: Path, *, compression: str = 'zstd', keep_original: bool = False,
            chunk_size: int = 1024 * 1024) -> ReindexReport:
    """Rebuild ``metadata.yaml`` and the MCAP summary of ``bag``.

    Parameters
    ----------
    bag
        Bag directory (or its ``.mcap`` file).
    compression
        Chunk compression of the rewritten file ('none', 'lz4', 'zstd').
    keep_original
        Keep the scanned original as ``.mcap.orig``.
    chunk_size
        Chunk size of the rewritten file [B].

    Raises
    ------
    crane_ros.bag.metadata.BagFormatError
        If the file is not MCAP at all or has no ros2 profile.
    """
    bag_dir, mcap = resolve_bag(bag)
    scan = McapScan(mcap, tolerant=True)
    tmp = mcap.with_name(mcap.name + '.reindex')
    with open(tmp, 'wb') as f:
        rw = _Rewrite(scan, Writer(f, chunk_size=chunk_size, compression=_COMP[compression]))
        try:
            for cid, seq, lt, pt, data in scan.messages():
                rw.message(cid, seq, lt, pt, data)
            meta = rw.finish(mcap)
        except BaseException:
            f.close()
            tmp.unlink(missing_ok=True)
            raise
        f.flush()
        os.fsync(f.fileno())
    orig = mcap.with_name(mcap.name + '.orig')
    os.replace(mcap, orig)
    os.replace(tmp, mcap)
    if not keep_original:
        orig.unlink()
    md.write_metadata(bag_dir, meta)
    by_topic = {scan.channels[c].topic: n for c, n in rw.counts.items()}
    for ch in scan.channels.values():
        by_topic.setdefault(ch.topic, 0)
    report = ReindexReport(bag_dir, sum(rw.counts.values()), by_topic, scan.complete,
                           scan.error)
    _LOG.info('%s', report.summary())
    return report
