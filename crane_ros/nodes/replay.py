"""``crane-sil replay``: republish a recorded bag on a ROS 2 graph (rclpy).

Messages go out with their recorded timing (scaled) and their recorded offered QoS, so RViz,
Foxglove or a node of your own sees the run as it happened.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
import time
from typing import Any

from crane_ros.bag.metadata import BagFormatError, qos_from_yaml, QosSpec
from crane_ros.bag.reader import bag_info, read_raw
from crane_ros.parameters.fields import ParameterError

__all__ = ['REPLAY_DEPTH', 'replay']

#: History depth of replay publishers on volatile topics: a local setting, compatible with any
#: subscriber, deep enough that a briefly starved subscriber can still NACK-recover samples.
REPLAY_DEPTH = 1000


def _rclpy_qos(specs: list[QosSpec]) -> Any:
    """rclpy QoS for a replay publisher: the recorded offered QoS (volatile: deeper history)."""
    from rclpy.duration import Duration
    from rclpy.qos import (
        DurabilityPolicy,
        HistoryPolicy,
        LivelinessPolicy,
        QoSProfile,
        ReliabilityPolicy,
    )

    q = specs[0] if specs else QosSpec()
    kw: dict[str, Any] = {
        'history': HistoryPolicy.KEEP_ALL if q.history == 'keep_all' else
        HistoryPolicy.KEEP_LAST,
        'depth': max(1, q.depth) if q.durability == 'transient_local' else
        max(q.depth, REPLAY_DEPTH),
        'reliability': ReliabilityPolicy.BEST_EFFORT if q.reliability == 'best_effort' else
        ReliabilityPolicy.RELIABLE,
        'durability': DurabilityPolicy.TRANSIENT_LOCAL if q.durability == 'transient_local'
        else DurabilityPolicy.VOLATILE,
        'liveliness': LivelinessPolicy.AUTOMATIC,
    }
    for name, ns in (('deadline', q.deadline_ns), ('lifespan', q.lifespan_ns)):
        if ns:
            kw[name] = Duration(nanoseconds=ns)
    return QoSProfile(**kw)


def _publish_pass(msgs: Sequence[tuple[int, str, bytes]], pubs: dict[str, Any], rate: float,
                  progress: Callable[[str], None] | None) -> int:
    """Publish ``msgs`` once at their recorded pace (scaled by ``rate``; 0: at once)."""
    first = msgs[0][0]
    t0 = time.monotonic()
    for log, topic, data in msgs:
        if rate > 0:
            delay = t0 + (log - first) * 1e-9 / rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
        pubs[topic].publish(data)
    if progress:
        progress(f'pass took {time.monotonic() - t0:.3f} s for '
                 f'{(msgs[-1][0] - first) * 1e-9:.3f} s recorded')
    return len(msgs)


def replay(bag: Path, *, rate: float = 1.0, topics: Sequence[str] | None = None,
           loop: bool = False, wait_subscribers: float = 0.0,
           progress: Callable[[str], None] | None = None, domain_id: int | None = None) -> int:
    """Republish a bag's messages with their recorded timing and QoS.

    Parameters
    ----------
    rate
        Time scale (2.0: twice as fast); 0 publishes as fast as possible.
    topics
        Only these topics (default: all recorded).
    loop
        Start over at the end until interrupted.
    wait_subscribers
        Wait up to this long [s] until every publisher has a subscriber.
    domain_id
        ``ROS_DOMAIN_ID`` to publish on (default: the environment's).

    Returns
    -------
    int
        Messages published.
    """
    import rclpy
    from rclpy.node import Node

    from crane_ros.nodes.recorder_node import msg_class

    info = bag_info(bag)
    chosen = list(topics) if topics else list(info.topics)
    unknown = [t for t in chosen if t not in info.topics]
    if unknown:
        raise ParameterError(f'--topics: not in the bag: {unknown}')
    qos_text = {t['topic_metadata']['name']: t['topic_metadata'].get('offered_qos_profiles', '')
                for t in info.metadata.get('topics_with_message_count') or []}
    msgs = [(m.log_time, m.topic, m.data) for m in read_raw(bag, chosen)]
    msgs.sort(key=lambda m: m[0])
    if domain_id is not None and not 0 <= domain_id <= 232:
        raise ParameterError(f'--domain: ROS_DOMAIN_ID must be 0-232, got {domain_id}')
    rclpy.init(args=None, domain_id=domain_id)
    published = 0
    try:
        node = Node('crane_replay')
        pubs = {}
        for t in chosen:
            try:
                cls = msg_class(info.topics[t])
            except (ImportError, AttributeError, ValueError):
                raise BagFormatError(f'{t}: message type {info.topics[t]} is not installed') \
                    from None
            pubs[t] = node.create_publisher(cls, t, _rclpy_qos(qos_from_yaml(qos_text.get(t, ''))))
        if wait_subscribers > 0:
            deadline = time.monotonic() + wait_subscribers
            while time.monotonic() < deadline and not all(
                    p.get_subscription_count() for p in pubs.values()):
                time.sleep(0.05)
            time.sleep(0.2)
        if progress:
            progress(f'replaying {len(msgs)} messages on {len(pubs)} topics')
        while msgs:
            published += _publish_pass(msgs, pubs, rate, progress)
            if not loop:
                break
        time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        rclpy.try_shutdown()
    return published
