"""ROS 2 node ``crane_recorder``: records contract topics into a rosbag2-compatible MCAP bag.

Raw (serialized) subscriptions with the contract types, no discovery needed; each message's
CDR bytes go unchanged into the bag with log time = receive time and publish time = header
stamp. ``close()`` (called by :func:`crane_ros.nodes.common.run_nodes` on SIGINT / SIGTERM)
writes the summary and ``metadata.yaml``. After a SIGKILL,
``crane-sil bag reindex`` recovers everything up to the last flush (at most ``flush_interval``
s lost).

The recorder also accounts for the states it wrote
(:class:`crane_ros.bag.recording.StateProgress`): on the first and every 50 states it
publishes the latest stamp on ``/crane/recorder/progress`` (the plant paces a lock-step run on
it, so nothing is lost there), and on close it reports states missing from the bag (real
time: lost when the recorder lagged by more than the publishers' history).

Log time is ``time.time_ns()`` when the callback runs (the EventsExecutor cannot pass
``MessageInfo``), so the file is in log-time order. Cost: rclpy's per-message dispatch (about
25 us) dominates, which puts the recorder above its 15 % CPU target at 8-10 k messages/s (see
``bench/bench_recorder.py``). Draining plain rcl subscriptions from a timer with
``take_message`` was 2x cheaper, but lost up to 17 % of the messages of a real lock-step graph
(fine with a simple publisher), so it is not used.
"""

from __future__ import annotations

import importlib
import logging
import time
from typing import Any, Callable

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from crane_ros import names
from crane_ros.bag.cdr import clock as encode_clock, stamp_from_cdr
from crane_ros.bag.recording import (
    contract_qos, default_bag_path, load_run_info, RecorderParams, StateProgress,
    SUBSCRIPTION_DEPTH)
from crane_ros.bag.writer import BagExistsError, BagWriter
from crane_ros.nodes.common import declare_dataclass, node_main, QOS_LATCHED
from crane_ros.params import ParameterError, to_dict

__all__ = ['RecorderNode', 'main', 'msg_class', 'subscription_qos']

_LOG = logging.getLogger(__name__)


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
        self._subs: list[Any] = []
        self.exit_code: int | None = None
        self.progress = StateProgress()
        self._pub_progress = self.create_publisher(ClockMsg, names.TOPIC_RECORDER_PROGRESS,
                                                   QOS_LATCHED)
        for topic in p.topics:
            msgtype = names.TOPIC_TYPES[topic]
            self.writer.add_topic(topic, msgtype, contract_qos(topic))
            self._subscribe(topic, msg_class(msgtype))
        self.writer.flush()
        self._pub_progress.publish(encode_clock(0))   # recording, nothing written yet
        # Steady clock: with use_sim_time a sim-time timer would stop when /clock stops.
        period = p.flush_interval / 2 if p.flush_interval > 0 else 0.5
        self._timer = self.create_timer(period, self._tick,
                                        clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(
            f'recording {len(p.topics)} topics into {self.writer.bag_dir} '
            f'({p.compression}, chunk {p.chunk_size} B, flush {p.flush_interval} s)')

    def _subscribe(self, topic: str, cls: type) -> None:
        self._subs.append(self.create_subscription(
            cls, topic, self._callback(topic), subscription_qos(topic), raw=True))

    def _callback(self, topic: str) -> Callable[[bytes], None]:
        write = self.writer.write
        clock = time.time_ns

        def on_message(data: bytes) -> None:
            try:
                write(topic, data, clock())
            except OSError as exc:
                self._fail(exc)

        if topic != names.TOPIC_JOINT_STATES:
            return on_message
        observe = self.progress.observe
        publish = self._pub_progress.publish

        def on_state(data: bytes) -> None:
            on_message(data)
            stamp = stamp_from_cdr(data)
            if stamp is not None and observe(stamp):
                publish(encode_clock(stamp))
        return on_state

    def _fail(self, exc: OSError) -> None:
        if self.exit_code is None:
            self.get_logger().error(f'cannot write the bag: {exc}')
        self.exit_code = 1

    def _tick(self) -> None:
        """Flush on the steady clock even when no message arrives."""
        try:
            self.writer.tick()
        except OSError as exc:
            self._fail(exc)

    def close(self) -> None:
        """Finalise the bag (summary + metadata.yaml); idempotent."""
        if getattr(self, 'writer', None) is None or self.writer.closed:
            return
        path = self.writer.close()
        counts = {t.name: t.message_count for t in self.writer.topics}
        _LOG.info('bag %s closed: %s', path, counts)
        print(f'crane_recorder: wrote {path} ({sum(counts.values())} messages)', flush=True)
        if self.progress.missing:
            print(f'crane_recorder: warning: the bag misses {self.progress.missing} states '
                  f'of {names.TOPIC_JOINT_STATES} in {self.progress.gaps} gap(s) (lost before '
                  'the recorder took them: it fell behind)', flush=True)


def main(args: Any = None) -> int:
    """Console entry point ``crane_recorder``."""
    return node_main(RecorderNode)(args)


if __name__ == '__main__':
    main()
