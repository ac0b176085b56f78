"""``/diagnostics`` publisher of a node: copies the values of
:class:`crane_ros.contract.diagnostics.Status` into ``diagnostic_msgs/DiagnosticArray``
messages (the only rclpy part of the diagnostics)."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from crane_ros.contract import names
from crane_ros.contract.diagnostics import DIAGNOSTICS_PERIOD, Status
from crane_ros.nodes.qos import QOS_DEFAULT

__all__ = ['DiagnosticsPublisher', 'to_message']


def to_message(statuses: Sequence[Status], stamp_ns: int) -> DiagnosticArray:
    """A ``DiagnosticArray`` stamped ``stamp_ns`` holding ``statuses``."""
    msg = DiagnosticArray()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(stamp_ns), 1_000_000_000)
    for s in statuses:
        st = DiagnosticStatus()
        st.level = bytes([s.level])
        st.name = s.name
        st.message = s.message
        st.hardware_id = s.hardware_id
        st.values = [KeyValue(key=k, value=v) for k, v in s.values]
        msg.status.append(st)
    return msg


class DiagnosticsPublisher:
    """Publishes ``build()`` on ``/diagnostics`` every ``period`` seconds of wall time
    (steady clock, so also in lock-step, where graph time may run at any speed) and on
    :meth:`publish_now` (e.g. at shutdown)."""

    def __init__(self, node: Node, build: Callable[[], Sequence[Status]],
                 period: float = DIAGNOSTICS_PERIOD):
        self._node = node
        self._build = build
        self.pub = node.create_publisher(DiagnosticArray, names.TOPIC_DIAGNOSTICS, QOS_DEFAULT)
        self.timer = node.create_timer(period, self.publish_now,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))

    def publish_now(self) -> None:
        """Build the statuses and publish them (stamped with the node's clock)."""
        self.pub.publish(to_message(self._build(), self._node.get_clock().now().nanoseconds))
