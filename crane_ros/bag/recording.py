"""What the recorder records and how (no rclpy): parameters, contract QoS, run info.

The node ``crane_recorder`` (:mod:`crane_ros.nodes.recorder_node`) is a thin shell around
:class:`crane_ros.bag.writer.BagWriter` configured by :class:`RecorderParams`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import datetime
from pathlib import Path
import socket
from typing import Any

import yaml

from crane_ros import __version__
from crane_ros.bag.metadata import QosSpec
from crane_ros.bag.writer import COMPRESSIONS
from crane_ros.contract import names
from crane_ros.parameters.fields import (
    ParameterError,
    require_in,
    require_nonnegative,
    require_positive,
)

__all__ = [
    'QOS_CONTRACT_DEFAULT',
    'QOS_CONTRACT_SETPOINT',
    'SUBSCRIPTION_DEPTH',
    'RecorderParams',
    'StateProgress',
    'contract_qos',
    'default_bag_path',
    'load_run_info',
    'own_run_info',
]

#: Offered QoS of the contract (docs/contract.md section 5): RELIABLE, VOLATILE, KEEP_LAST 10.
QOS_CONTRACT_DEFAULT = QosSpec(history='keep_last', depth=10, reliability='reliable',
                               durability='volatile')
#: ``/crane/setpoint`` and ``/crane/target``: TRANSIENT_LOCAL, KEEP_LAST 1.
QOS_CONTRACT_SETPOINT = QosSpec(history='keep_last', depth=1, reliability='reliable',
                                durability='transient_local')

#: History depth of the recorder's own subscriptions: deep enough for a 1 s stall at 1 kHz.
SUBSCRIPTION_DEPTH = 1000


class StateProgress:
    """The recorder's account of the states it wrote: progress reports, missing stamps.

    The plant stamps consecutive states exactly ``period_ns`` apart (both time modes), so a
    jump between two written states counts the states the bag is missing (lost before the
    recorder took them). On the first state and every ``report_every`` states after it
    :meth:`observe` says a progress report is due (``/crane/recorder/progress``, the
    lock-step back-pressure of :class:`crane_ros.plant.simulator.RecorderPacer`).

    Parameters
    ----------
    period_ns
        Stamp spacing of consecutive states [ns].
    report_every
        States between two progress reports.
    """

    def __init__(self, period_ns: int = 1_000_000, report_every: int = 50):
        self.period_ns = int(period_ns)
        self.report_every = int(report_every)
        self.last_ns: int | None = None
        self.count = 0
        self.missing = 0
        self.gaps = 0

    def observe(self, stamp_ns: int) -> bool:
        """Account for one written state; True when a progress report is due."""
        last = self.last_ns
        if last is not None:
            step = stamp_ns - last
            if step > self.period_ns:
                self.missing += round(step / self.period_ns) - 1
                self.gaps += 1
        if last is None or stamp_ns > last:
            self.last_ns = stamp_ns
        self.count += 1
        return self.count == 1 or self.count % self.report_every == 0


#: Offered QoS of the publishers of the 1 kHz topics (``names.DEEP_PUBLISHER_TOPICS``).
QOS_CONTRACT_DEEP = dataclasses.replace(QOS_CONTRACT_DEFAULT, depth=names.DEEP_PUBLISHER_DEPTH)


def contract_qos(topic: str) -> QosSpec:
    """The QoS the crane_ros publisher offers on ``topic`` (stored in the bag)."""
    if topic in names.LATCHED_TOPICS:
        return QOS_CONTRACT_SETPOINT
    if topic in names.DEEP_PUBLISHER_TOPICS:
        return QOS_CONTRACT_DEEP
    return QOS_CONTRACT_DEFAULT


@dataclasses.dataclass(frozen=True)
class RecorderParams:
    """Parameters of ``crane_recorder`` (defaults equal ``config/recorder.yaml``)."""

    bag_path: str = dataclasses.field(default='', metadata={
        'doc': "bag directory to create ('' = ./rosbag2_<UTC time>); an existing bag is "
               'never overwritten'})
    compression: str = dataclasses.field(default='zstd', metadata={
        'doc': 'MCAP chunk compression: none, lz4 or zstd'})
    chunk_size: int = dataclasses.field(default=1048576, metadata={
        'doc': 'close a chunk above this many bytes [B]'})
    flush_interval: float = dataclasses.field(default=0.5, metadata={
        'doc': 'close the chunk and flush the file at least this often [s]; bounds the loss '
               'on SIGKILL (0 = by chunk size only)'})
    topics: tuple[str, ...] = dataclasses.field(default=names.ALL_TOPICS, metadata={
        'doc': 'topics to record (contract topics only: their types are known)'})
    poll_interval: float = dataclasses.field(default=0.005, metadata={
        'doc': 'take the arrived messages this often [s wall]'})
    run_info_file: str = dataclasses.field(default='', metadata={
        'doc': "YAML file with scenario, parameters and version to embed ('' = version only)"})
    expected_publishers: tuple[str, ...] = dataclasses.field(default=(), metadata={
        'doc': "'topic=N' entries: take no state (and so let no plant start) before the "
               "subscription of each topic matched N publishers (crane-sil sets them from "
               'its layout; a volatile subscription that matches late misses what was '
               'published before)'})
    match_timeout: float = dataclasses.field(default=10.0, metadata={
        'doc': 'expected_publishers: after this long, record anyway and name what did not '
               'match [s wall]'})

    def __post_init__(self) -> None:
        require_in('compression', self.compression, sorted(COMPRESSIONS))
        require_positive('chunk_size', self.chunk_size)
        require_nonnegative('flush_interval', self.flush_interval)
        require_positive('poll_interval', self.poll_interval)
        if self.poll_interval > 0.1:
            raise ParameterError("parameter 'poll_interval' must be <= 0.1 s (the lock-step "
                                 f'plant waits for the recorder), got {self.poll_interval!r}')
        if self.flush_interval > 1.0:
            raise ParameterError("parameter 'flush_interval' must be <= 1.0 s (loss bound), "
                                 f'got {self.flush_interval!r}')
        if not self.topics:
            raise ParameterError("parameter 'topics' must name at least one topic")
        unknown = [t for t in self.topics if t not in names.TOPIC_TYPES]
        if unknown:
            raise ParameterError(f"parameter 'topics': not contract topics: {unknown} "
                                 f'(known: {list(names.TOPIC_TYPES)})')
        if len(set(self.topics)) != len(self.topics):
            raise ParameterError("parameter 'topics' lists a topic twice")
        self.publisher_counts()   # validates expected_publishers
        require_positive('match_timeout', self.match_timeout)

    def publisher_counts(self) -> dict[str, int]:
        """``expected_publishers`` as ``{topic: N}``.

        Raises
        ------
        ParameterError
            For an entry that is not ``topic=N`` with a recorded topic other than the joint
            states (their subscription is the one held back) and an integer N >= 1.
        """
        out: dict[str, int] = {}
        for entry in self.expected_publishers:
            topic, sep, count = str(entry).rpartition('=')
            try:
                n = int(count) if sep else 0
            except ValueError:
                n = 0
            if n < 1 or topic not in self.topics or topic == names.TOPIC_JOINT_STATES \
                    or topic in out:
                raise ParameterError(
                    "parameter 'expected_publishers': each entry must be 'topic=N' with a "
                    f'recorded topic other than {names.TOPIC_JOINT_STATES}, once, and N >= 1;'
                    f' got {entry!r}')
            out[topic] = n
        return out


def default_bag_path(now: datetime.datetime | None = None) -> str:
    """rosbag2's default name: ``rosbag2_YYYY_MM_DD-HH_MM_SS`` (UTC)."""
    now = now or datetime.datetime.now(datetime.timezone.utc)
    return now.strftime('rosbag2_%Y_%m_%d-%H_%M_%S')


def own_run_info(env: Mapping[str, str], argv: Sequence[str]) -> dict[str, Any]:
    """The run info of a recorder started without ``run_info_file`` (by hand): its command
    line, start time, host and domain, under the keys of the launcher's run info."""
    domain = env.get('ROS_DOMAIN_ID', '').strip()
    return {
        'command_line': list(argv),
        'started_utc': datetime.datetime.now(datetime.timezone.utc).isoformat(),
        'host': socket.gethostname(),
        'ros_domain_id': int(domain) if domain.isdigit() else 0,
    }


def load_run_info(path: str, params: RecorderParams | None = None) -> dict[str, Any]:
    """Read the launcher's run-info YAML (a mapping) and add the package version.

    Raises
    ------
    ParameterError
        Naming ``run_info_file`` if the file is missing, not YAML or not a mapping.
    """
    info: dict[str, Any] = {}
    if path:
        p = Path(path)
        try:
            data = yaml.safe_load(p.read_text(encoding='utf-8'))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
            raise ParameterError(f"parameter 'run_info_file': cannot read {p}: {exc}") from None
        if data is None:
            data = {}
        if not isinstance(data, dict):
            raise ParameterError(f"parameter 'run_info_file': {p} does not hold a mapping")
        info.update(data)
    info.setdefault('crane_ros_version', __version__)
    if params is not None:
        info.setdefault('recorder', {k: (list(v) if isinstance(v, tuple) else v)
                                     for k, v in dataclasses.asdict(params).items()})
    return info
