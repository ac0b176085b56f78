"""Local delivery between nodes composed in one ``crane_graph`` process.

What rclcpp's intra-process communication and rosbag2's composable recorder do, for rclpy:
nodes that share a process pass state, command, reference, lambda1, disturbance and recorder
progress as Python objects through a :class:`LocalBus` (no serialisation, no middleware, no
executor dispatch on that edge), and a composed recorder takes the CDR bytes the publishers
build anyway, with the publish time as log time (:meth:`LocalBus.record`).

Which edges are local is decided once, when the process is composed
(:class:`crane_ros.nodes.edges.Wiring`, from :data:`LOCAL_EDGES`): a node declares its inputs
through its :class:`~crane_ros.nodes.edges.Edges`, which subscribes a local edge to the bus and
creates no DDS subscription for it, so no message is handled twice. Every message is still
published on its DDS topic for other processes (:class:`LocalPublisher` skips the DDS write
while the topic has no subscriber elsewhere; the count is cached for :data:`COUNT_CACHE_S`).

Delivery is breadth-first from a queue, drained by the first publisher outside a drain:
a callback that publishes (the plant stepping on a command) only enqueues, so a lock-step
loop never recurses. A drain yields to the executor after :data:`DRAIN_BUDGET_S` (a cancelled
1 us steady timer restarts it), so timers, setpoints and signals are served while a lock-step
run goes as fast as it can. ``CRANE_LOCAL_DELIVERY=0`` turns local delivery off (every edge
over DDS, as with one node per process).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterable
import os
import time
from typing import Any

from crane_ros.contract import names

__all__ = [
    'COUNT_CACHE_S',
    'DRAIN_BUDGET_S',
    'LOCAL_CLOCK',
    'LOCAL_COMMAND',
    'LOCAL_DELIVERY_ENV',
    'LOCAL_DISTURBANCE',
    'LOCAL_EDGES',
    'LOCAL_LAMBDA1',
    'LOCAL_OF',
    'LOCAL_PROGRESS',
    'LOCAL_REFERENCE',
    'LOCAL_STATE',
    'PUBLISHED_BY',
    'LocalBus',
    'LocalPublisher',
    'local_enabled',
    'local_subscriptions',
]

LOCAL_DELIVERY_ENV = 'CRANE_LOCAL_DELIVERY'
"""Environment variable: ``0`` turns local delivery off in ``crane_graph`` processes."""

#: Local edges (bus topics) and their payloads.
LOCAL_STATE = 'state'               # (stamp [ns], x: list[float] (12,)) from the plant
#                                     (or, without a plant here, each state the controller
#                                     answered, for a composed tuner)
LOCAL_CLOCK = 'clock'               # stamp [ns] (lock-step graph time) from the plant
LOCAL_COMMAND = 'command'           # (stamp, (u_x, u_y, u_psi)) from the controller
LOCAL_REFERENCE = 'reference'       # (stamp, ref_pos (3,), ref_vel (3,)) from the controller
LOCAL_LAMBDA1 = 'lambda1'           # (stamp, (a, b, c)) from the tuner
LOCAL_DISTURBANCE = 'disturbance'   # (stamp, (f_x, f_y, tau_psi)) from crane_disturbance
LOCAL_PROGRESS = 'progress'         # stamp of the latest recorded state, from the recorder

#: The local edge (bus topic) that carries each DDS topic between composed nodes.
LOCAL_OF: dict[str, str] = {
    names.TOPIC_JOINT_STATES: LOCAL_STATE,    # with the swing states: one object
    names.TOPIC_SWING_STATES: LOCAL_STATE,
    names.TOPIC_CLOCK: LOCAL_CLOCK,
    names.TOPIC_EFFORT_COMMAND: LOCAL_COMMAND,
    names.TOPIC_REFERENCE: LOCAL_REFERENCE,
    names.TOPIC_LAMBDA1: LOCAL_LAMBDA1,
    names.TOPIC_DISTURBANCE: LOCAL_DISTURBANCE,
    names.TOPIC_RECORDER_PROGRESS: LOCAL_PROGRESS,
}

#: DDS topics whose only publisher is the given node: a composed recorder takes them locally.
PUBLISHED_BY: dict[str, str] = {
    names.TOPIC_JOINT_STATES: 'plant',
    names.TOPIC_SWING_STATES: 'plant',
    names.TOPIC_PAYLOAD: 'plant',
    names.TOPIC_CLOCK: 'plant',
    names.TOPIC_EFFORT_COMMAND: 'controller',
    names.TOPIC_REFERENCE: 'controller',
    names.TOPIC_SURFACES: 'controller',
    names.TOPIC_LAMBDA1: 'fuzzy_tuner',
    names.TOPIC_DISTURBANCE: 'disturbance',
    names.TOPIC_SCENE: 'scene',
}

#: (DDS topic, subscribing node, publishing node) of the edges a composed process delivers
#: locally; the subscriber then creates no DDS subscription of the topic. Where two
#: publishers of a topic are composed with a subscriber, the first listed one feeds it.
LOCAL_EDGES: tuple[tuple[str, str, str], ...] = (
    (names.TOPIC_JOINT_STATES, 'controller', 'plant'),
    (names.TOPIC_SWING_STATES, 'controller', 'plant'),
    (names.TOPIC_JOINT_STATES, 'fuzzy_tuner', 'plant'),
    (names.TOPIC_JOINT_STATES, 'fuzzy_tuner', 'controller'),   # the states it answered
    (names.TOPIC_JOINT_STATES, 'disturbance', 'plant'),
    (names.TOPIC_EFFORT_COMMAND, 'plant', 'controller'),
    (names.TOPIC_REFERENCE, 'fuzzy_tuner', 'controller'),
    (names.TOPIC_LAMBDA1, 'controller', 'fuzzy_tuner'),
    (names.TOPIC_DISTURBANCE, 'plant', 'disturbance'),
    (names.TOPIC_RECORDER_PROGRESS, 'plant', 'recorder'),
    (names.TOPIC_JOINT_STATES, 'scene', 'plant'),   # CDR bytes (a tap, like the recorder's)
    (names.TOPIC_PAYLOAD, 'scene', 'plant'),
)


def local_subscriptions(group: Iterable[str], recorded: Iterable[str] = ()) -> list[str]:
    """DDS subscriptions (one entry per subscription) the process ``group`` does not create.

    ``recorded`` are the recorder's topics (they count when the recorder and the topic's
    publisher share the group). Empty for a single node or with local delivery off.
    """
    keys = set(group)
    if len(keys) < 2 or not local_enabled():
        return []
    edges = dict.fromkeys((topic, sub) for topic, sub, pub in LOCAL_EDGES
                          if sub in keys and pub in keys)   # one per subscription
    out = [topic for topic, _ in edges]
    if 'recorder' in keys:
        out += [t for t in recorded if PUBLISHED_BY.get(t) in keys]
    return out


DRAIN_BUDGET_S = 0.001
"""A drain yields to the executor after this much wall time [s]."""

COUNT_CACHE_S = 0.02
"""How long a DDS subscription count is reused by :class:`LocalPublisher` [s]."""

Callback = Callable[[Any], None]
#: ``record(topic, cdr_bytes, log_time_ns)``
RecordFn = Callable[[str, bytes, int], None]


class LocalBus:
    """In-process channel of the nodes composed in one process.

    Parameters
    ----------
    composed
        Node keys (``plant``, ``controller``, ...) of this process.
    """

    def __init__(self, composed: Iterable[str]):
        self.composed = frozenset(composed)
        self._subs: dict[str, list[Callback]] = {}
        self._queue: deque[tuple[list[Callback], Any]] = deque()
        self._draining = False
        self._recorders: dict[str, list[RecordFn]] = {}
        self._record_fn: dict[str, RecordFn] = {}
        self.wake: Callable[[], None] | None = None   # schedules drain() from the executor
        self.delivered = 0
        self.yields = 0

    def has(self, key: str) -> bool:
        """Whether node ``key`` runs in this process."""
        return key in self.composed

    # ----------------------------------------------------------------- objects
    def subscribe(self, topic: str, callback: Callback) -> None:
        """Deliver every object published on the local edge ``topic`` to ``callback``."""
        self._subs.setdefault(topic, []).append(callback)

    def unsubscribe(self, topic: str, callback: Callback) -> None:
        """Stop delivering ``topic`` to ``callback`` (no error if it was not subscribed)."""
        subs = self._subs.get(topic, [])
        if callback in subs:
            self._subs[topic] = [c for c in subs if c is not callback]

    def subscribers(self, topic: str) -> int:
        """Number of local subscribers of ``topic``."""
        return len(self._subs.get(topic, ()))

    def publish(self, topic: str, obj: Any) -> None:
        """Queue ``obj`` for the subscribers of ``topic``; drain unless a drain is running."""
        subs = self._subs.get(topic)
        if not subs:
            return
        self._queue.append((subs, obj))
        if not self._draining:
            self.drain()

    @property
    def pending(self) -> int:
        """Objects queued and not delivered yet."""
        return len(self._queue)

    def drain(self) -> None:
        """Deliver queued objects in order until the queue is empty or the budget is spent."""
        if self._draining:
            return
        self._draining = True
        queue = self._queue
        deadline = time.monotonic() + DRAIN_BUDGET_S
        n = 0
        try:
            while queue:
                subs, obj = queue.popleft()
                for callback in subs:
                    callback(obj)
                n += 1
                if queue and self.wake is not None and time.monotonic() > deadline:
                    self.yields += 1
                    self.wake()
                    break
        finally:
            self.delivered += n
            self._draining = False

    # ----------------------------------------------------------------- recording
    def set_recorder(self, topic: str, record: RecordFn) -> None:
        """A composed consumer of CDR bytes (the recorder, the scene node) takes ``topic``
        from its local publisher (several may: each gets every message)."""
        fns = [*self._recorders.get(topic, ()), record]
        if len(fns) == 1:
            self._record_fn[topic] = record
        else:
            chain = tuple(fns)

            def fan_out(t: str, data: bytes, log_time: int) -> None:
                for fn in chain:
                    fn(t, data, log_time)
            self._record_fn[topic] = fan_out
        # counted by taps() (the plant's start) only once the bytes reach the new consumer:
        # a consumer added from another thread (the recorder's held-back state tap) gets
        # the first state
        self._recorders[topic] = fns

    def recorder(self, topic: str) -> RecordFn | None:
        """What takes the CDR bytes of ``topic`` locally (all its consumers), if anything."""
        return self._record_fn.get(topic)

    def taps(self, topic: str) -> int:
        """Number of composed consumers of the CDR bytes of ``topic``."""
        return len(self._recorders.get(topic, ()))


class LocalPublisher:
    """A DDS publisher that also feeds a composed recorder and skips unheard DDS writes.

    Parameters
    ----------
    pub
        The rclpy publisher (raw bytes are published).
    bus
        The process's bus, or None (plain publisher).
    topic
        Its DDS topic.
    """

    def __init__(self, pub: Any, bus: LocalBus | None, topic: str):
        self.pub = pub
        self.topic = topic
        self._bus = bus
        self._count = 0
        self._count_at = -1.0
        self.skipped = 0

    def _record(self) -> RecordFn | None:
        return None if self._bus is None else self._bus.recorder(self.topic)

    def remote(self) -> bool:
        """Whether some DDS subscription (another process, a tool) takes the topic."""
        if self._bus is None:
            return True
        now = time.monotonic()
        if now - self._count_at > COUNT_CACHE_S:
            self._count = self.pub.get_subscription_count()
            self._count_at = now
        return self._count > 0

    def wanted(self) -> bool:
        """Whether the bytes are needed at all (a recorder here, or DDS subscribers)."""
        return self._record() is not None or self.remote()

    def publish(self, data: bytes) -> None:
        """Record ``data`` locally (log time: now) and write it to DDS if anyone listens."""
        record = self._record()
        if record is not None:
            record(self.topic, data, time.time_ns())
        if self.remote():
            self.pub.publish(data)
        else:
            self.skipped += 1


def local_enabled() -> bool:
    """False when ``CRANE_LOCAL_DELIVERY=0`` (or ``off``/``false``/``no``)."""
    return os.environ.get(LOCAL_DELIVERY_ENV, '1').strip().lower() not in (
        '0', 'off', 'false', 'no')
