"""rosbag2 ``metadata.yaml`` and QoS text of a crane_ros bag (no rclpy).

The bag directory holds ``metadata.yaml`` with the top key ``rosbag2_bagfile_information``,
``storage_identifier: mcap`` and ``version: 8`` (the last version whose
``offered_qos_profiles`` is a YAML *string*). That string is written byte for byte as the
``offered_qos_profiles`` channel metadata of the MCAP file: readers such as Ternaris
``rosbags`` match topics by it and silently yield nothing on a mismatch.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import yaml

__all__ = [
    'METADATA_FILE',
    'METADATA_VERSION',
    'ROS_DISTRO',
    'SHA256_KEY',
    'BagFormatError',
    'QosSpec',
    'TopicInfo',
    'build_metadata',
    'file_sha256',
    'metadata_to_yaml',
    'qos_from_yaml',
    'qos_to_yaml',
    'read_metadata',
    'write_metadata',
]

METADATA_FILE = 'metadata.yaml'
METADATA_VERSION = 8
ROS_DISTRO = 'jazzy'

#: rmw's "infinite" duration as rosbag2 serialises it.
INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807

# rmw enum values as rosbag2 (version <= 8) writes them.
HISTORY = {'system_default': 0, 'keep_last': 1, 'keep_all': 2, 'unknown': 3}
RELIABILITY = {'system_default': 0, 'reliable': 1, 'best_effort': 2, 'unknown': 3,
               'best_available': 4}
DURABILITY = {'system_default': 0, 'transient_local': 1, 'volatile': 2, 'unknown': 3,
              'best_available': 4}
LIVELINESS = {'system_default': 0, 'automatic': 1, 'manual_by_node': 2,
              'manual_by_topic': 3, 'unknown': 4, 'best_available': 5}


class BagFormatError(ValueError):
    """A bag or its metadata is missing, truncated, corrupted or not a crane_ros/rosbag2 bag."""


@dataclasses.dataclass(frozen=True)
class QosSpec:
    """A QoS profile in rosbag2's vocabulary (lower-case policy names, durations in ns).

    ``None`` durations mean infinite (rmw default).
    """

    history: str = 'keep_last'
    depth: int = 10
    reliability: str = 'reliable'
    durability: str = 'volatile'
    liveliness: str = 'automatic'
    deadline_ns: int | None = None
    lifespan_ns: int | None = None
    liveliness_lease_duration_ns: int | None = None
    avoid_ros_namespace_conventions: bool = False

    def __post_init__(self) -> None:
        for name, table in (('history', HISTORY), ('reliability', RELIABILITY),
                            ('durability', DURABILITY), ('liveliness', LIVELINESS)):
            if getattr(self, name) not in table:
                raise BagFormatError(f'QoS {name} must be one of {sorted(table)}, '
                                     f'got {getattr(self, name)!r}')
        if self.depth < 0:
            raise BagFormatError(f'QoS depth must be >= 0, got {self.depth}')


def _dur(ns: int | None) -> tuple[int, int]:
    if ns is None:
        return INFINITE_SEC, INFINITE_NSEC
    return divmod(int(ns), 1_000_000_000)


def qos_to_yaml(profiles: Sequence[QosSpec]) -> str:
    """Serialise QoS profiles exactly the way rosbag2 (metadata version <= 8) does.

    Returns
    -------
    str
        A YAML sequence of mappings with integer enum values; '' for no profiles.
    """
    lines: list[str] = []
    for q in profiles:
        lines.append(f'- history: {HISTORY[q.history]}')
        lines.append(f'  depth: {int(q.depth)}')
        lines.append(f'  reliability: {RELIABILITY[q.reliability]}')
        lines.append(f'  durability: {DURABILITY[q.durability]}')
        for key, ns in (('deadline', q.deadline_ns), ('lifespan', q.lifespan_ns)):
            sec, nsec = _dur(ns)
            lines += [f'  {key}:', f'    sec: {sec}', f'    nsec: {nsec}']
        lines.append(f'  liveliness: {LIVELINESS[q.liveliness]}')
        sec, nsec = _dur(q.liveliness_lease_duration_ns)
        lines += ['  liveliness_lease_duration:', f'    sec: {sec}', f'    nsec: {nsec}']
        lines.append('  avoid_ros_namespace_conventions: '
                     + ('true' if q.avoid_ros_namespace_conventions else 'false'))
    return '\n'.join(lines)


def _enum(table: Mapping[str, int], value: Any, what: str) -> str:
    if isinstance(value, bool):
        raise BagFormatError(f'QoS {what}: bad value {value!r}')
    if isinstance(value, int):
        for k, v in table.items():
            if v == value:
                return k
        raise BagFormatError(f'QoS {what}: unknown value {value!r}')
    if isinstance(value, str) and value.lower() in table:
        return value.lower()
    raise BagFormatError(f'QoS {what}: unknown value {value!r}')


def _from_dur(d: Any) -> int | None:
    sec, nsec = int(d['sec']), int(d['nsec'])
    if (sec, nsec) == (INFINITE_SEC, INFINITE_NSEC) or sec >= 2 ** 31 - 1:
        return None
    return sec * 1_000_000_000 + nsec


def qos_from_yaml(text: str | Sequence[Mapping[str, Any]]) -> list[QosSpec]:
    """Parse rosbag2 QoS profiles (version <= 8 string or version 9 list).

    Raises
    ------
    BagFormatError
        If the text is not a list of QoS mappings.
    """
    if isinstance(text, str):
        if not text.strip():
            return []
        try:
            items = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise BagFormatError(f'offered_qos_profiles is not YAML: {exc}') from None
    else:
        items = list(text)
    if not isinstance(items, list):
        raise BagFormatError('offered_qos_profiles is not a list')
    out = []
    try:
        for it in items:
            out.append(QosSpec(
                history=_enum(HISTORY, it['history'], 'history'),
                depth=int(it['depth']),
                reliability=_enum(RELIABILITY, it['reliability'], 'reliability'),
                durability=_enum(DURABILITY, it['durability'], 'durability'),
                liveliness=_enum(LIVELINESS, it.get('liveliness', 1), 'liveliness'),
                deadline_ns=_from_dur(it['deadline']),
                lifespan_ns=_from_dur(it['lifespan']),
                liveliness_lease_duration_ns=_from_dur(it['liveliness_lease_duration']),
                avoid_ros_namespace_conventions=bool(
                    it.get('avoid_ros_namespace_conventions', False)),
            ))
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, BagFormatError):
            raise
        raise BagFormatError(f'bad offered_qos_profiles entry: {exc!r}') from None
    return out


@dataclasses.dataclass
class TopicInfo:
    """One topic of a bag: name, type, QoS text (as stored), type hash and message count."""

    name: str
    type: str
    offered_qos_profiles: str = ''
    type_description_hash: str = ''
    message_count: int = 0
    serialization_format: str = 'cdr'


#: ``custom_data`` key of a repaired bag's ``metadata.yaml``: the SHA-256 (hex) of its data file
#: (``crane-sil bag reindex`` writes it, ``crane-sil bag info`` checks it)
SHA256_KEY = 'data_file_sha256'


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, hex (read in 1 MiB blocks)."""
    h = hashlib.sha256()
    with open(path, 'rb') as f:
        for block in iter(lambda: f.read(1 << 20), b''):
            h.update(block)
    return h.hexdigest()


def build_metadata(relative_file: str, topics: Sequence[TopicInfo], start_ns: int,
                   end_ns: int, *, custom_data: Mapping[str, str] | None = None
                   ) -> dict[str, Any]:
    """Build the ``rosbag2_bagfile_information`` mapping of a one-file MCAP bag.

    Parameters
    ----------
    relative_file
        File name of the ``.mcap`` relative to the bag directory.
    topics
        Topics with exact message counts.
    start_ns, end_ns
        First and last log time [ns] (ignored if there are no messages).
    custom_data
        String key/value pairs stored as ``custom_data``.
    """
    total = sum(t.message_count for t in topics)
    if total == 0:
        start_ns = end_ns = 0
    duration = max(0, int(end_ns) - int(start_ns))
    info = {
        'version': METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
        'message_count': total,
        'topics_with_message_count': [
            {'topic_metadata': {
                'name': t.name,
                'type': t.type,
                'serialization_format': t.serialization_format,
                'offered_qos_profiles': t.offered_qos_profiles,
                'type_description_hash': t.type_description_hash,
            }, 'message_count': int(t.message_count)}
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [relative_file],
        'files': [{
            'path': relative_file,
            'starting_time': {'nanoseconds_since_epoch': int(start_ns)},
            'duration': {'nanoseconds': duration},
            'message_count': total,
        }],
        'custom_data': dict(custom_data) if custom_data else None,
        'ros_distro': ROS_DISTRO,
    }
    return {'rosbag2_bagfile_information': info}


def metadata_to_yaml(metadata: Mapping[str, Any]) -> str:
    """Dump a metadata mapping as YAML text (key order kept)."""
    return yaml.safe_dump(dict(metadata), sort_keys=False, default_flow_style=False, width=1000)


def write_metadata(bag_dir: Path, metadata: Mapping[str, Any]) -> Path:
    """Write ``metadata.yaml`` atomically (temporary file + rename); return its path."""
    path = Path(bag_dir) / METADATA_FILE
    tmp = path.with_suffix('.yaml.tmp')
    tmp.write_text(metadata_to_yaml(metadata), encoding='utf-8')
    tmp.replace(path)
    return path


def read_metadata(bag_dir: Path) -> dict[str, Any]:
    """Read and check ``<bag_dir>/metadata.yaml``; return ``rosbag2_bagfile_information``.

    Raises
    ------
    BagFormatError
        If the file is missing, not YAML, or lacks the rosbag2 keys.
    """
    path = Path(bag_dir) / METADATA_FILE
    if not path.is_file():
        raise BagFormatError(
            f'{path}: missing (a recorder that was killed leaves none: '
            f'run "crane-sil bag reindex {bag_dir}")')
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BagFormatError(f'{path}: cannot be read as YAML: {exc}') from None
    if not isinstance(data, dict) or 'rosbag2_bagfile_information' not in data:
        raise BagFormatError(f'{path}: no rosbag2_bagfile_information')
    info: dict[str, Any] = data['rosbag2_bagfile_information']
    try:
        if info['storage_identifier'] != 'mcap':
            raise BagFormatError(
                f"{path}: storage_identifier {info['storage_identifier']!r} is not 'mcap'")
        if int(info['version']) > 9:
            raise BagFormatError(f"{path}: version {info['version']} is not supported")
        if not info['relative_file_paths']:
            raise BagFormatError(f'{path}: no relative_file_paths')
        for t in info.get('topics_with_message_count') or []:
            _ = t['topic_metadata']['name'], t['topic_metadata']['type'], t['message_count']
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, BagFormatError):
            raise
        raise BagFormatError(f'{path}: malformed metadata ({exc!r})') from None
    return info
