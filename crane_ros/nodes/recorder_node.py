"""ROS 2 node ``crane_recorder``: records contract topics into a rosbag2-compatible MCAP bag.

Raw (serialized) subscriptions with the contract types, no discovery needed; each message's
CDR bytes go unchanged into the bag with log time = receive time and publish time = header
stamp. ``close()`` (called by :func:`crane_ros.nodes.common.run_nodes` on SIGINT / SIGTERM)
drains what is queued and writes the summary and ``metadata.yaml``. After a SIGKILL,
``crane-sil bag reindex`` recovers everything up to the last flush (at most ``flush_interval``
s lost).

Cost: dispatching each of ~8000 messages/s through the executor costs about 25 us each in
rclpy, more than the 15 % CPU budget allows. The subscriptions are therefore plain rcl
subscriptions on this node's handle that a 5 ms timer drains with ``take_message`` (about 8 us
each); the receive time is the middleware's ``received_timestamp`` (wall clock, ns), so the
polling adds no timing error. Each batch is written in log-time order; messages received in the
last ``ORDER_MARGIN_NS`` are held for the next batch so the file stays in log-time order. If
that rclpy internal is unavailable, ordinary raw subscriptions with callbacks are used.
"""

from __future__ import annotations

import importlib
import logging
import time
from typing import Any, Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from crane_ros import names
from crane_ros.bag.recording import (
    contract_qos, default_bag_path, load_run_info, RecorderParams, SUBSCRIPTION_DEPTH)
from crane_ros.bag.writer import BagExistsError, BagWriter
from crane_ros.nodes.common import declare_dataclass, node_main
from crane_ros.params import ParameterError, to_dict

__all__ = ['RecorderNode', 'main', 'msg_class', 'subscription_qos', 'DRAIN_PERIOD',
           'ORDER_MARGIN_NS']

_LOG = logging.getLogger(__name__)

#: Period of the timer that takes queued messages [s].
DRAIN_PERIOD = 0.005
#: Messages received this recently are written with the next batch (log-time order) [ns].
ORDER_MARGIN_NS = 2_000_000


def msg_class(msgtype: str) -> type:
    """Import the Python class of ``pkg/msg/Type``."""
    pkg, _, name = msgtype.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def subscription_qos(topic: str) -> QoSProfile:
    """The recorder's subscription QoS: the contract's, with a deep history."""
    spec = contract_qos(topic)
    durable = spec.durability == 'transient_local'
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=spec.depth if durable else SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)


class RecorderNode(Node):
    """``crane_recorder``: one raw subscription per recorded topic, one bag."""

    def __init__(self) -> None:
        super().__init__('crane_recorder')
        self.params: RecorderParams = declare_dataclass(self, RecorderParams)
        p = self.params
        bag_path = p.bag_path or default_bag_path()
        run_info = load_run_info(p.run_info_file, p)
        run_info['recorder'] = dict(to_dict(p), bag_path=bag_path)
        try:
            self.writer = BagWriter(bag_path, compression=p.compression,
                                    chunk_size=p.chunk_size, flush_interval=p.flush_interval,
                                    run_info=run_info)
        except BagExistsError as exc:
            raise ParameterError(f"parameter 'bag_path': {exc}") from None
        except OSError as exc:
            raise ParameterError(f"parameter 'bag_path': cannot create {bag_path}: {exc}") \
                from None
        self._taps: list[tuple[str, Any, type]] = []
        self._subs: list[Any] = []
        self._pending: list[tuple[int, str, bytes]] = []
        self._last_ts: dict[str, int] = {}
        for topic in p.topics:
            msgtype = names.TOPIC_TYPES[topic]
            self.writer.add_topic(topic, msgtype, contract_qos(topic))
            self._subscribe(topic, msg_class(msgtype))
        self.writer.flush()
        self.exit_code: int | None = None
        # Steady clock: with use_sim_time a sim-time timer would stop when /clock stops.
        self._timer = self.create_timer(DRAIN_PERIOD, self._drain,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'recording {len(p.topics)} topics into {self.writer.bag_dir} '
            f'({p.compression}, chunk {p.chunk_size} B, flush {p.flush_interval} s)')

    def _subscribe(self, topic: str, cls: type) -> None:
        qos = subscription_qos(topic)
        try:
            from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
            from rclpy.type_support import check_is_valid_msg_type

            check_is_valid_msg_type(cls)
            with self.handle:
                handle = _rclpy.Subscription(self.handle, cls, topic, qos.get_c_qos_profile())
            self._taps.append((topic, handle, cls))
        except (ImportError, AttributeError, TypeError) as exc:
            _LOG.info('rcl tap unavailable (%s): using callbacks for %s', exc, topic)
            self._subs.append(self.create_subscription(cls, topic, self._callback(topic), qos,
                                                       raw=True))

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        pending = self._pending
        clock = time.time_ns

        def on_message(data: bytes) -> None:
            pending.append((clock(), topic, data))
        return on_message

    def _take_all(self) -> None:
        pending = self._pending
        last = self._last_ts
        for topic, handle, cls in self._taps:
            prev = last.get(topic, 0)
            while True:
                taken = handle.take_message(cls, True)
                if taken is None:
                    break
                data, info = taken
                ts = info.get('received_timestamp') or time.time_ns()
                if ts < prev:
                    ts = prev
                prev = ts
                pending.append((ts, topic, data))
            last[topic] = prev

    def _drain(self, final: bool = False) -> None:
        """Take queued messages and write those older than the ordering margin."""
        try:
            cutoff = time.time_ns() - ORDER_MARGIN_NS
            self._take_all()
            pending = self._pending
            if pending:
                pending.sort(key=_ts_key)
                if final:
                    n = len(pending)
                else:
                    n = 0
                    for n, item in enumerate(pending):  # noqa: B007 - index is the result
                        if item[0] >= cutoff:
                            break
                    else:
                        n = len(pending)
                write = self.writer.write
                for ts, topic, data in pending[:n]:
                    write(topic, data, ts)
                del pending[:n]
            self.writer.tick()
        except OSError as exc:
            self.get_logger().error(f'cannot write the bag: {exc}')
            self.exit_code = 1

    def close(self) -> None:
        """Drain, finalise the bag (summary + metadata.yaml), release subscriptions."""
        if getattr(self, 'writer', None) is None or self.writer.closed:
            return
        self._drain(final=True)
        for _, handle, _ in self._taps:
            try:
                handle.destroy_when_not_in_use()
            except Exception:  # noqa: BLE001 - best effort at shutdown
                pass
        self._taps.clear()
        path = self.writer.close()
        counts = {t.name: t.message_count for t in self.writer.topics}
        _LOG.info('bag %s closed: %s', path, counts)
        print(f'crane_recorder: wrote {path} ({sum(counts.values())} messages)', flush=True)


def _ts_key(item: tuple[int, str, bytes]) -> int:
    return item[0]


def main(args: Any = None) -> int:
    """Console entry point ``crane_recorder``."""
    return node_main(RecorderNode)(args)


if __name__ == '__main__':
    main()
