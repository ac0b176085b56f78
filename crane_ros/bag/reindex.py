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
from crane_ros.bag.reader import McapScan, resolve_bag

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
    counts: dict[int, int] = {}
    start, end = None, 0
    with open(tmp, 'wb') as f:
        writer = Writer(f, chunk_size=chunk_size, compression=_COMP[compression])
        started = False
        schema_map: dict[int, int] = {}
        channel_map: dict[int, int] = {}

        def ensure_started() -> None:
            nonlocal started
            if not started:
                writer.start(profile=scan.profile or 'ros2',
                             library=scan.library or f'crane_ros {__version__} reindex')
                started = True

        def ensure_channel(cid: int) -> int | None:
            if cid in channel_map:
                return channel_map[cid]
            ch = scan.channels.get(cid)
            if ch is None:
                return None
            if ch.schema_id and ch.schema_id not in schema_map:
                s = scan.schemas.get(ch.schema_id)
                if s is None:
                    return None
                schema_map[ch.schema_id] = writer.register_schema(s.name, s.encoding, s.data)
            channel_map[cid] = writer.register_channel(
                ch.topic, ch.message_encoding, schema_map.get(ch.schema_id, 0), ch.metadata)
            return channel_map[cid]

        n_meta = n_att = 0
        try:
            for cid, seq, lt, pt, data in scan.messages():
                ensure_started()
                while n_meta < len(scan.metadata):
                    name, meta = scan.metadata[n_meta]
                    if name != 'rosbag2':
                        writer.add_metadata(name, meta)
                    n_meta += 1
                while n_att < len(scan.attachments):
                    name, media, blob = scan.attachments[n_att]
                    writer.add_attachment(0, 0, name, media, blob)
                    n_att += 1
                new = ensure_channel(cid)
                if new is None:
                    continue
                writer.add_message(new, lt, data, pt, seq)
                counts[cid] = counts.get(cid, 0) + 1
                start = lt if start is None else min(start, lt)
                end = max(end, lt)
            if scan.profile and scan.profile != 'ros2':
                raise md.BagFormatError(f'{mcap}: profile {scan.profile!r} is not ros2')
            ensure_started()
            for name, meta in scan.metadata[n_meta:]:
                if name != 'rosbag2':
                    writer.add_metadata(name, meta)
            for name, media, blob in scan.attachments[n_att:]:
                writer.add_attachment(0, 0, name, media, blob)
            for cid in scan.channels:
                ensure_channel(cid)
            topics = []
            for cid, ch in scan.channels.items():
                s = scan.schemas.get(ch.schema_id)
                topics.append(md.TopicInfo(
                    ch.topic, s.name if s else '', ch.metadata.get('offered_qos_profiles', ''),
                    ch.metadata.get('topic_type_hash', ''), counts.get(cid, 0)))
            meta = md.build_metadata(mcap.name, topics, start or 0, end,
                                     custom_data={'crane_ros_version': __version__,
                                                  'reindexed': 'true'})
            writer.add_metadata('rosbag2', {'serialized_metadata': md.metadata_to_yaml(meta),
                                            'ROS_DISTRO': md.ROS_DISTRO})
            writer.finish()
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
    by_topic = {scan.channels[c].topic: n for c, n in counts.items()}
    for ch in scan.channels.values():
        by_topic.setdefault(ch.topic, 0)
    report = ReindexReport(bag_dir, sum(counts.values()), by_topic, scan.complete, scan.error)
    _LOG.info('%s', report.summary())
    return report
