"""Polled raw subscriptions: taken in batches by a timer, never dispatched by an executor."""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import QoSProfile

__all__ = ['create_polled_subscription', 'take_all']


def _never_called(_msg: bytes) -> None:
    raise AssertionError('a polled subscription was spun by an executor')


def create_polled_subscription(poll_node: Node, msg_type: type, topic: str,
                               qos: QoSProfile) -> Any:
    """A raw subscription that is *taken* (:func:`take_all`), never dispatched.

    ``poll_node`` must be a node no executor spins: its subscriptions then cost no executor
    dispatch per message (about 25 us), only about 3 us a message when taken in a batch. Used
    for the 1 kHz topics by the recorder and the launcher's monitor.
    """
    return poll_node.create_subscription(msg_type, topic, _never_called, qos, raw=True)


def take_all(sub: Any) -> list[tuple[bytes, int]]:
    """Every message waiting in ``sub`` as ``(CDR bytes, middleware receive time [ns])``.

    The receive time falls back to ``time.time_ns()`` where the middleware gives none.
    """
    out: list[tuple[bytes, int]] = []
    handle = sub.handle
    with handle:
        while True:
            taken = handle.take_message(sub.msg_type, True)
            if taken is None:
                return out
            data, info = taken
            out.append((data, info.get('received_timestamp') or time.time_ns()))
