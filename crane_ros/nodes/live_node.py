"""ROS 2 node ``crane_live``: the running graph served to Foxglove over WebSocket.

A thin shell over :mod:`crane_ros.live`: a ``foxglove-sdk`` WebSocket server
(:class:`~crane_ros.live.server.LiveServer`, ``ws://127.0.0.1:8765`` by default) with one
channel per contract topic in the bag's schemas and encoding, fed by a
:class:`~crane_ros.live.feed.LiveFeed` (the 1 kHz topics decimated to ``rate``, 50 Hz; the
others whole).

Where the messages come from: composed with their publisher in a ``crane_graph`` process (the
default layout), the CDR bytes of the plant's, controller's, tuner's and scene's topics from
the local delivery's tap, as the recorder takes them (``LocalBus.set_recorder``): on the
producing thread, about 1 us a message, never a lock or I/O there; the feed's own thread
hands them to the server, whose per-client queues are bounded (a stalled client loses its
oldest messages and holds nothing else back). Everything else (targets, setpoints, faults,
``/diagnostics``, and the 1 kHz topics of a publisher in another process) from polled DDS
subscriptions taken every :data:`POLL_S` (best effort, depth 1 for the 1 kHz ones: a reader
that can never hold a writer back). Of the token topics (:mod:`crane_ros.contract.sources`) only
the run's own messages reach the clients (and stamp their setpoints); the rest is counted as
``foreign <topic>`` in ``crane_live: view`` on ``/diagnostics``.

Client publish: a setpoint a client sends on ``/crane/setpoint``
(:class:`~crane_ros.live.client_input.ClientInput`: checked by the controller's rule) is
published on the graph's ``/crane/setpoint``, stamped just after the latest state as
``crane-sil setpoint`` stamps it; the controller's answer (``/crane/target`` or a
``setpoint_rejected`` fault with that stamp) is logged and shown to the clients. Refused
input is logged with the reason and publishes nothing.
"""

from __future__ import annotations

from collections import deque
import os
import sys
from typing import Any

import rclpy
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from crane_ros.contract import names
from crane_ros.contract.cdr import CdrError, Cursor, decode_joint_state, stamp_from_cdr
from crane_ros.contract.diagnostics import LIVE_SOURCES, live_status, Status
from crane_ros.contract.sources import run_token, TopicSources
from crane_ros.live.client_input import ClientInput
from crane_ros.live.config import DECIMATED_TOPICS, is_loopback, LiveParams, served_topics
from crane_ros.live.feed import LiveFeed
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.messages import make_joint_state
from crane_ros.nodes.parameters import declare_dataclass
from crane_ros.nodes.polling import create_polled_subscription, take_all
from crane_ros.nodes.qos import QOS_SETPOINT
from crane_ros.nodes.recorder_node import msg_class
from crane_ros.nodes.spin import run_nodes
from crane_ros.parameters.fields import ParameterError

__all__ = ['POLL_S', 'LiveNode', 'main']

#: How often the DDS subscriptions are taken and client setpoints published [s wall].
POLL_S = 0.01
#: Offset of a client's setpoint stamp after the latest state [ns]: off the millisecond grid
#: of the launcher's setpoints (it applies at the next state, as ``crane-sil setpoint``'s).
SETPOINT_OFFSET_NS = 777_777


def _dds_qos(topic: str) -> QoSProfile:
    if topic in DECIMATED_TOPICS:
        return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.BEST_EFFORT,
                          durability=DurabilityPolicy.VOLATILE)
    latched = topic in names.LATCHED_TOPICS
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10 if latched else 100,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched
                      else DurabilityPolicy.VOLATILE)


class LiveNode(CraneNode):
    """``crane_live``: the WebSocket server, its feed, and the clients' setpoints."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_live')
        self.params: LiveParams = declare_dataclass(self, LiveParams)
        p = self.params
        self._log = self.get_logger()
        self._accepted: deque[tuple[dict[str, float], int]] = deque(maxlen=16)
        self._pending: dict[int, tuple[str, int]] = {}   # stamp -> (targets text, client)
        self._latest_state: bytes | None = None
        self._last_stamp = 0
        self.input = ClientInput(self._accept, self._refuse)
        try:
            from crane_ros.live.server import LiveServer
            self.server = LiveServer(p, served_topics(), self.input)
        except ImportError as exc:
            raise ParameterError(f'the live view needs the foxglove-sdk package ({exc}): '
                                 'pip install -e ".[ros]"') from None
        except OSError as exc:
            raise ParameterError(f"parameters 'host', 'port': {exc}") from None
        self.feed = LiveFeed(self.server.send, dict.fromkeys(DECIMATED_TOPICS, p.period_ns),
                             p.queue)
        self._poll: Node | None = rclpy.create_node(f'{self.get_name()}_poll',
                                                    context=self.context)
        self._subs: list[tuple[str, Any]] = []
        self.local_topics: list[str] = []
        for topic in self.server.channels:
            if edges.tap(topic, self._tap_state if topic == names.TOPIC_JOINT_STATES
                         else self.feed.tap):
                self.local_topics.append(topic)
            else:
                self._subs.append((topic, create_polled_subscription(
                    self._poll, msg_class(names.TOPIC_TYPES[topic]), topic, _dds_qos(topic))))
        self.pub_setpoint = self.create_publisher(JointState, names.TOPIC_SETPOINT,
                                                  QOS_SETPOINT)
        self._sources = TopicSources(run_token(os.environ), LIVE_SOURCES)   # the run's only
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(POLL_S, self.tick, clock=steady)
        self.feed.start()
        if not is_loopback(p.host):
            self._log.warning(f'the live view listens on {p.host}: anyone on that network can '
                              'watch and command the crane')
        self._log.info(f'live view on {p.url}: {len(self.server.channels)} topics, the 1 kHz '
                       f'ones at most {p.rate:g} Hz ({len(self.local_topics)} from the local '
                       f'delivery); missing types: {self.server.missing or "none"}')
        print(f'crane_live: Foxglove live view on {p.url}', flush=True)

    # ----------------------------------------------------------------- graph -> clients
    def _tap_state(self, topic: str, data: bytes, log_time: int) -> None:
        self._latest_state = data
        self.feed.offer(topic, data, log_time)

    def tick(self) -> None:
        """Take the DDS subscriptions; publish accepted setpoints; log the answers."""
        ours = self._sources.admit
        for topic, sub in self._subs:
            for data, recv in take_all(sub):
                if not ours(topic, data):
                    continue            # not the run's: counted, never shown or used
                if topic == names.TOPIC_JOINT_STATES:
                    self._latest_state = data
                elif self._pending and topic in (names.TOPIC_TARGET, names.TOPIC_FAULT):
                    self._answer(topic, data)
                self.feed.offer(topic, data, recv)
        while self._accepted:
            targets, client = self._accepted.popleft()
            self._publish_setpoint(targets, client)

    def health(self) -> list[Status]:
        """The live view's /diagnostics status."""
        return [live_status(served=len(self.server.channels), foreign=self._sources.foreign())]

    # ----------------------------------------------------------------- clients -> graph
    def _accept(self, targets: dict[str, float], client: int) -> None:
        """A checked setpoint (server thread): published by the next :meth:`tick`."""
        self._accepted.append((targets, client))

    def _refuse(self, text: str) -> None:
        self._log.warning(f'live view: {text}')
        self._status(text, warning=True)

    def _status(self, text: str, warning: bool = False) -> None:
        try:
            self.server.status(text, warning)
        except Exception:   # a stopped server: the log has it
            pass

    def _publish_setpoint(self, targets: dict[str, float], client: int) -> None:
        latest = None if self._latest_state is None else stamp_from_cdr(self._latest_state)
        stamp = max((latest or 0) + SETPOINT_OFFSET_NS, self._last_stamp + 1)
        self._last_stamp = stamp
        text = ', '.join(f'{j}={v:g}' for j, v in targets.items())
        self._pending[stamp] = (text, client)
        while len(self._pending) > 64:
            self._pending.pop(next(iter(self._pending)))
        self.pub_setpoint.publish(make_joint_state(stamp, list(targets), targets.values()))
        self._log.info(f'live view: client {client}: setpoint {text} published '
                       f'(stamp {stamp} ns)')

    def _answer(self, topic: str, data: bytes) -> None:
        """Log the controller's answer to a client's setpoint (target or rejection)."""
        from crane_ros.contract.faults import parse_fault
        try:
            if topic == names.TOPIC_TARGET:
                js = decode_joint_state(data)
                stamp, verdict = js.stamp_ns, 'accepted -> target ' + ', '.join(
                    f'{j}={v:g}' for j, v in zip(js.name, js.position))
            else:
                fault = parse_fault(Cursor(data).string())
                if not fault.rejection or fault.setpoint_stamp is None:
                    return
                stamp, verdict = fault.setpoint_stamp, f'rejected: {fault.text}'
        except (CdrError, ValueError):
            return
        entry = self._pending.pop(stamp, None)
        if entry is None:
            return
        text = f'client {entry[1]}: setpoint {entry[0]} {verdict}'
        rejected = verdict.startswith('rejected')
        (self._log.warning if rejected else self._log.info)(f'live view: {text}')
        self._status(text, warning=rejected)

    def close(self) -> None:
        """Stop the feed and the server, destroy the polling node (idempotent)."""
        self.feed.stop()
        self.server.stop()
        poll: Any = self._poll
        self._poll = None
        if poll is not None:
            try:
                poll.destroy_node()
            except Exception:
                pass
        print(f'crane_live: {self.feed.sent} messages handed to the server '
              f'({self.feed.dropped} dropped while queued); client setpoints: '
              f'{self.input.accepted} passed on, '
              f'{self.input.refused} refused', flush=True)


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_live``."""
    sys.exit(run_nodes([LiveNode], args=args))


if __name__ == '__main__':
    main()

