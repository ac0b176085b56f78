"""rosbag2-compatible MCAP bag writer on the ``mcap`` package's public records (no rclpy).

A bag is a directory ``<name>/`` with ``<name>_0.mcap`` and ``metadata.yaml``. The MCAP file has
profile ``ros2``, message encoding ``cdr``, ``ros2msg`` schemas with the full definition
(:mod:`crane_ros.bag.msgdefs`), channel metadata ``offered_qos_profiles`` and
``topic_type_hash``, log time = receive time and publish time = ``header.stamp`` (parsed from
the CDR bytes; the receive time for types without a header). A ``crane_ros`` metadata record
and a ``run_info.yaml`` attachment (scenario, parameters, version) are written at the start,
so they survive a killed recorder; the ``rosbag2`` metadata record (``serialized_metadata``)
is written by :meth:`BagWriter.close`.

The file is written by :class:`crane_ros.bag.mcap_file.ChunkedMcapWriter` (what the ``mcap``
Writer writes, with one ``struct.pack`` per message).

Loss bound: a chunk is closed when it exceeds ``chunk_size`` bytes and the file is flushed at
least every ``flush_interval`` seconds (:meth:`BagWriter.write` and :meth:`BagWriter.tick`),
so a SIGKILL loses at most the last ``flush_interval`` of data; ``crane-sil bag reindex``
recovers the rest.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import io
import logging
from pathlib import Path
import time
from typing import Any

import yaml

from crane_ros import __version__
from crane_ros.bag import metadata as md
from crane_ros.bag.mcap_file import ChunkedMcapWriter
from crane_ros.bag.mcap_file import COMPRESSIONS as _MCAP_COMPRESSIONS
from crane_ros.bag.msgdefs import message_definition, type_hash
from crane_ros.contract.cdr import stamp_from_cdr

__all__ = [
    'COMPRESSIONS',
    'RUN_INFO_ATTACHMENT',
    'RUN_INFO_METADATA',
    'STAMPED_TYPES',
    'BagExistsError',
    'BagWriter',
    'mcap_file_name',
    'stamp_from_cdr',
]

_LOG = logging.getLogger(__name__)

#: the writer's compression options (and their names in the file)
COMPRESSIONS = dict(_MCAP_COMPRESSIONS)

#: Types whose CDR payload starts with a ``builtin_interfaces/Time`` (header.stamp or clock).
STAMPED_TYPES = frozenset({
    'sensor_msgs/msg/JointState', 'geometry_msgs/msg/PointStamped',
    'geometry_msgs/msg/Vector3Stamped', 'rosgraph_msgs/msg/Clock', 'std_msgs/msg/Header',
    'geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/TwistStamped',
    'geometry_msgs/msg/WrenchStamped', 'sensor_msgs/msg/Imu',
})

RUN_INFO_METADATA = 'crane_ros'
RUN_INFO_ATTACHMENT = 'run_info.yaml'


class BagExistsError(FileExistsError):
    """The bag directory already holds a bag; the writer never overwrites one."""


def mcap_file_name(bag_dir: Path) -> str:
    """File name of the bag's MCAP file: ``<name>_0.mcap``."""
    return f'{Path(bag_dir).name}_0.mcap'


@dataclasses.dataclass
class _Topic:
    channel_id: int
    info: md.TopicInfo
    stamped: bool
    sequence: int = 0
    first_ns: int | None = None


class BagWriter:
    """Write one rosbag2 MCAP bag.

    Parameters
    ----------
    bag_dir
        Directory to create; refused (:class:`BagExistsError`) if it holds a bag already.
    compression
        Chunk compression: ``'none'``, ``'lz4'`` or ``'zstd'``.
    chunk_size
        Close a chunk when it exceeds this many (uncompressed) bytes.
    flush_interval
        Close the chunk and flush the file at least this often [s] (0: only by size).
    run_info
        Scenario, parameters etc.; stored as YAML in a ``crane_ros`` metadata record and a
        ``run_info.yaml`` attachment, with the package version added.
    clock
        Wall-clock function [ns] used for flush timing and default log times.
    auto_flush
        True: :meth:`write` closes a chunk when it is full or ``flush_interval`` has passed.
        False: :meth:`write` only appends (it never compresses); the owner calls
        :meth:`tick` (which then also closes a full chunk), e.g. from another thread than the
        writes, under its own lock. The recorder does this so a chunk's compression never
        runs on a real-time plant's step thread.

    Examples
    --------
    >>> with BagWriter(tmp / 'run1') as bag:                       # doctest: +SKIP
    ...     bag.add_topic('/crane/fault', 'std_msgs/msg/String', md.QosSpec())
    ...     bag.write('/crane/fault', cdr_bytes, log_time_ns)
    """

    def __init__(self, bag_dir: Path, *, compression: str = 'zstd',
                 chunk_size: int = 1024 * 1024, flush_interval: float = 0.5,
                 run_info: Mapping[str, Any] | None = None,
                 clock: Any = time.time_ns, auto_flush: bool = True) -> None:
        if compression not in COMPRESSIONS:
            raise ValueError(f'compression must be one of {sorted(COMPRESSIONS)}, '
                             f'got {compression!r}')
        if chunk_size <= 0:
            raise ValueError(f'chunk_size must be > 0, got {chunk_size}')
        if flush_interval < 0:
            raise ValueError(f'flush_interval must be >= 0, got {flush_interval}')
        self.bag_dir = Path(bag_dir)
        self.path = self.bag_dir / mcap_file_name(self.bag_dir)
        if (self.bag_dir / md.METADATA_FILE).exists() or self.path.exists():
            raise BagExistsError(f'{self.bag_dir} already holds a bag; refusing to overwrite')
        self.bag_dir.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._flush_ns = int(flush_interval * 1e9)
        # Owned by the writer until close() (a context manager cannot span the recording).
        self._file = open(self.path, 'xb', buffering=io.DEFAULT_BUFFER_SIZE)  # noqa: SIM115
        self._auto_flush = auto_flush
        self._chunk_size = int(chunk_size)
        self._chunk_bytes = 0          # message bytes since the last flush
        # Deferred: the file writer's own size limit is only a cap far above chunk_size
        # (tick() closes the chunk at chunk_size).
        self._chunk_cap = int(chunk_size) * (1 if auto_flush else 64)
        self._writer = ChunkedMcapWriter(self._file, chunk_size=self._chunk_cap,
                                         compression=compression)
        self._writer.start(profile='ros2', library=f'crane_ros {__version__} (mcap python)')
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._start_ns: int | None = None
        self._end_ns = 0
        self._last_flush = time.monotonic_ns()
        self._closed = False
        self.compression = compression
        self.run_info = dict(run_info or {})
        self.run_info.setdefault('crane_ros_version', __version__)
        text = yaml.safe_dump(self.run_info, sort_keys=False)
        self._writer.add_metadata(RUN_INFO_METADATA, {
            'crane_ros_version': __version__, 'run_info': text})
        self._writer.add_attachment(create_time=clock(), log_time=clock(),
                                    name=RUN_INFO_ATTACHMENT, media_type='application/yaml',
                                    data=text.encode('utf-8'))
        self.flush()

    # -- topics ---------------------------------------------------------------------------------
    def add_topic(self, topic: str, msgtype: str,
                  qos: md.QosSpec | list[md.QosSpec] | None = None) -> int:
        """Register a topic (schema + channel) and return its channel id.

        Raises
        ------
        ValueError
            If the topic was registered with another type.
        crane_ros.bag.msgdefs.MessageDefinitionError
            If the type's interface files are not installed.
        """
        if topic in self._topics:
            known = self._topics[topic]
            if known.info.type != msgtype:
                raise ValueError(f'{topic} registered as {known.info.type}, not {msgtype}')
            return known.channel_id
        if msgtype not in self._schemas:
            self._schemas[msgtype] = self._writer.register_schema(
                name=msgtype, encoding='ros2msg',
                data=message_definition(msgtype).encode('utf-8'))
        profiles = [] if qos is None else ([qos] if isinstance(qos, md.QosSpec) else list(qos))
        qos_text = md.qos_to_yaml(profiles)
        thash = type_hash(msgtype)
        meta = {'offered_qos_profiles': qos_text}
        if thash:
            meta['topic_type_hash'] = thash
        cid = self._writer.register_channel(topic=topic, message_encoding='cdr',
                                            schema_id=self._schemas[msgtype], metadata=meta)
        self._topics[topic] = _Topic(cid, md.TopicInfo(topic, msgtype, qos_text, thash),
                                     msgtype in STAMPED_TYPES)
        return cid

    @property
    def topics(self) -> list[md.TopicInfo]:
        """Registered topics with their current message counts."""
        return [t.info for t in self._topics.values()]

    @property
    def message_count(self) -> int:
        """Messages written so far."""
        return sum(t.info.message_count for t in self._topics.values())

    # -- messages -------------------------------------------------------------------------------
    def write(self, topic: str, data: bytes, log_time_ns: int | None = None,
              publish_time_ns: int | None = None) -> None:
        """Append one serialized (CDR) message of a registered topic.

        Parameters
        ----------
        topic
            A topic registered with :meth:`add_topic`.
        data
            The CDR bytes, stored unchanged.
        log_time_ns
            Receive time [ns]; default: the writer's clock now.
        publish_time_ns
            Default: the header stamp for stamped types (a MarkerArray: its first marker's),
            else the log time.
        """
        t = self._topics[topic]
        if log_time_ns is None:
            log_time_ns = self._clock()
        if publish_time_ns is None:
            if t.stamped:
                publish_time_ns = stamp_from_cdr(data)
            elif t.info.type == 'visualization_msgs/msg/MarkerArray' and len(data) >= 16:
                # no header of its own: the stamp of its first marker (after the count)
                publish_time_ns = stamp_from_cdr(data[:4] + data[8:16])
            if publish_time_ns is None or publish_time_ns < 0:
                publish_time_ns = log_time_ns
        # closes the chunk beyond the size cap, as the mcap Writer's add_message does
        self._writer.add(t.channel_id, t.sequence, log_time_ns, publish_time_ns, data)
        t.sequence += 1
        t.info.message_count += 1
        if self._start_ns is None or log_time_ns < self._start_ns:
            self._start_ns = log_time_ns
        if log_time_ns > self._end_ns:
            self._end_ns = log_time_ns
        self._chunk_bytes += len(data)
        if (self._auto_flush and self._flush_ns
                and time.monotonic_ns() - self._last_flush >= self._flush_ns):
            self.flush()

    def tick(self) -> None:
        """Flush if ``flush_interval`` has passed (or, ``auto_flush=False``, the chunk is full).

        Call from a timer: when traffic stops, and always with ``auto_flush=False``.
        """
        if self._closed:
            return
        if ((self._flush_ns and time.monotonic_ns() - self._last_flush >= self._flush_ns)
                or (not self._auto_flush and self._chunk_bytes >= self._chunk_size)):
            self.flush()

    def flush(self) -> None:
        """Close the current chunk and flush the file to the OS."""
        if self._closed:
            return
        self._writer.flush()
        self._last_flush = time.monotonic_ns()
        self._chunk_bytes = 0

    # -- finalisation ---------------------------------------------------------------------------
    def metadata(self) -> dict[str, Any]:
        """The ``metadata.yaml`` mapping for the messages written so far."""
        return md.build_metadata(self.path.name, self.topics, self._start_ns or 0,
                                 self._end_ns, custom_data={'crane_ros_version': __version__})

    def close(self) -> Path:
        """Write summary, ``rosbag2`` metadata record and ``metadata.yaml``; return the dir.

        Idempotent.
        """
        if self._closed:
            return self.bag_dir
        meta = self.metadata()
        self._writer.add_metadata('rosbag2', {
            'serialized_metadata': md.metadata_to_yaml(meta), 'ROS_DISTRO': md.ROS_DISTRO})
        self._writer.finish()
        self._file.flush()
        self._file.close()
        self._closed = True
        md.write_metadata(self.bag_dir, meta)
        _LOG.info('closed bag %s: %d messages', self.bag_dir, self.message_count)
        return self.bag_dir

    @property
    def closed(self) -> bool:
        """True once :meth:`close` ran."""
        return self._closed

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
