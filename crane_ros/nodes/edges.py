"""The edges of the nodes of one process, decided once where the process is assembled.

A node declares what it publishes and subscribes to (topic, type, QoS, callback) through the
:class:`Edges` handed to its constructor; it never asks how it is deployed. Where each edge
goes is decided once, by the :class:`Wiring` of the process: ``crane_graph KEY...``
(:mod:`crane_ros.nodes.container`, the layout the launcher writes) builds it from the
composed node keys, a node's own executable gets one without a bus, and
:func:`crane_ros.nodes.spin.run_nodes` hands each node its :class:`Edges`:

* an input whose publisher is composed in this process (:data:`~crane_ros.nodes.local.LOCAL_EDGES`)
  is a **local** edge: its local callback gets the peer's Python object from the
  :class:`~crane_ros.nodes.local.LocalBus` and no DDS subscription exists; otherwise the node
  gets a DDS subscription with its DDS callback;
* every output is a :class:`~crane_ros.nodes.local.LocalPublisher` on DDS (skipping writes
  nobody outside hears); :meth:`Edges.sender` hands the local object to composed takers,
  and :meth:`Edges.tap` gives a composed consumer of CDR bytes (recorder, scene, live view)
  a publisher's bytes;
* which thread steps a node: a node that steps on the clock declares it
  (:meth:`Edges.step`, a :class:`SteppedNode`); the wiring steps it on a thread of its own
  (:class:`StepThread`) when it runs against wall-clock deadlines (real time), else on a 1 ms
  executor timer (lock-step). Work to do between two steps (:meth:`Edges.between_steps`, the
  composed recorder's drain) and callbacks that synchronise themselves
  (:meth:`Edges.lock_free`) are declared here too.

With one node per process (or ``CRANE_LOCAL_DELIVERY=0``) there is no bus: every edge is DDS.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from functools import partial
import sys
import threading
import time
from typing import Any, Protocol

from rclpy.clock import Clock, ROSClock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.subscription import Subscription
from rclpy.time import Time
from rclpy.time_source import TimeSource

from crane_ros.contract import names
from crane_ros.nodes import local
from crane_ros.nodes.local import LocalBus, LocalPublisher, RecordFn
from crane_ros.nodes.parameters import set_sim_time, use_sim_time
from crane_ros.nodes.sched import set_timer_slack, sleep_until

__all__ = [
    'CraneNode',
    'Edges',
    'Inlet',
    'NodeFactory',
    'StepLock',
    'StepThread',
    'SteppedNode',
    'Wiring',
]

_SWITCH_INTERVAL_S = 2e-4   # GIL hand-over to the woken step thread (CPython default 5 ms)


class CraneNode(Node):
    """A node of the graph: what the spin loop needs of every node.

    ``exit_code`` (None while running) ends the process when set; :meth:`close` runs before
    the node is destroyed (the recorder finalises its bag there).
    """

    exit_code: int | None = None

    def close(self) -> None:
        """Release what the node holds (called once, at shutdown)."""


#: What the spin loop creates a node with.
NodeFactory = Callable[['Edges'], CraneNode]


class SteppedNode(Protocol):
    """A node that steps on the clock (the plant)."""

    def on_tick(self) -> None:
        """One step (or the check before the start), every ``period``."""

    def next_deadline(self) -> float | None:
        """Steady time [s, ``time.monotonic``] the next step is due; None: not started yet
        (ticks every ``period`` then)."""

    def get_logger(self) -> Any:
        """The node's logger."""


class Inlet:
    """One declared input: a DDS subscription, or a local edge (then ``sub`` is None)."""

    def __init__(self, sub: Subscription | None, node: Node, bus: LocalBus | None,
                 local_edge: str | None, callback: Callable[[Any], None] | None):
        self.sub = sub
        #: Whether the input comes from a composed peer.
        self.local = sub is None
        self._node, self._bus, self._edge, self._callback = node, bus, local_edge, callback

    def close(self) -> None:
        """Stop taking the input (destroy the subscription or leave the local edge)."""
        if self.sub is not None:
            self._node.destroy_subscription(self.sub)
            self.sub = None
        elif self._bus is not None and self._edge is not None and self._callback is not None:
            self._bus.unsubscribe(self._edge, self._callback)
            self._callback = None


def _ignore(_obj: Any) -> None:
    """The sender of an edge no composed node takes."""


class Edges:
    """How one node (``key``: ``plant``, ``controller``, ...) reaches the graph."""

    def __init__(self, wiring: Wiring, key: str):
        self._wiring = wiring
        self.key = key
        self._bus = wiring.bus

    # ----------------------------------------------------------------- queries
    def source(self, topic: str) -> str | None:
        """The composed node this node takes DDS ``topic`` from locally, or None (DDS)."""
        bus = self._bus
        if bus is None or not bus.has(self.key):
            return None
        for t, sub, pub in local.LOCAL_EDGES:   # in order: the plant before the controller
            if t == topic and sub == self.key and bus.has(pub):
                return pub
        return None

    def takes_locally(self, topic: str) -> bool:
        """Whether this node's input ``topic`` is a local edge."""
        return self.source(topic) is not None

    def feeds(self, topic: str) -> bool:
        """Whether a composed node takes this node's output ``topic`` from it locally."""
        if self._bus is None:
            return False
        if topic == names.TOPIC_CLOCK:   # the wiring sets the other nodes' simulated time
            return self._bus.has(self.key)
        return any(t == topic and pub == self.key and self._bus.has(sub)
                   and self._wiring.edges(sub).source(topic) == self.key
                   for t, sub, pub in local.LOCAL_EDGES)

    def local_takers(self, topic: str) -> int:
        """Composed takers of ``topic``: local subscribers of its edge and CDR taps."""
        bus = self._bus
        if bus is None:
            return 0
        return bus.subscribers(local.LOCAL_OF[topic]) + bus.taps(topic)

    @property
    def local_pending(self) -> int:
        """Local deliveries queued and not done yet (0 without a bus)."""
        return 0 if self._bus is None else self._bus.pending

    # ----------------------------------------------------------------- declarations
    def publisher(self, node: Node, msg_type: type, topic: str,
                  qos: QoSProfile) -> LocalPublisher:
        """The DDS publisher of ``topic`` (it also feeds composed CDR consumers)."""
        return LocalPublisher(node.create_publisher(msg_type, topic, qos), self._bus, topic)

    def sender(self, topic: str) -> Callable[[Any], None]:
        """Hands this node's output ``topic`` as a Python object to the composed nodes that
        take it locally (a no-op where none does)."""
        if not self.feeds(topic):
            return _ignore
        assert self._bus is not None
        return partial(self._bus.publish, local.LOCAL_OF[topic])

    def subscribe(self, node: Node, msg_type: type, topic: str, qos: QoSProfile,
                  callback: Callable[[Any], None], *,
                  local_callback: Callable[[Any], None] | None = None,
                  raw: bool = False) -> Inlet:
        """Take ``topic``: ``local_callback`` gets the composed publisher's object (None: the
        object comes with another input's local edge, the swing states with the joint
        states), else ``callback`` gets each DDS message (``raw``: its CDR bytes)."""
        if self.takes_locally(topic):
            edge = local.LOCAL_OF[topic]
            if local_callback is not None and self._bus is not None:
                self._bus.subscribe(edge, local_callback)
            return Inlet(None, node, self._bus, edge, local_callback)
        return Inlet(node.create_subscription(msg_type, topic, callback, qos, raw=raw), node,
                     None, None, None)

    def tap(self, topic: str, record: RecordFn) -> bool:
        """Give ``record`` the CDR bytes of ``topic`` from its composed publisher; False
        where the publisher is elsewhere (the caller subscribes over DDS then)."""
        bus, publisher = self._bus, local.PUBLISHED_BY.get(topic)
        if bus is None or publisher is None or not bus.has(publisher):
            return False
        bus.set_recorder(topic, record)
        return True

    def between_steps(self, work: Callable[[], None]) -> None:
        """Run ``work`` after each step of a composed stepping thread, outside the step lock
        (never, where no node of this process steps on a thread)."""
        self._wiring.between.append(work)

    def lock_free(self, *callbacks: Callable[..., Any]) -> None:
        """Callbacks that synchronise themselves: not run under a step thread's lock."""
        self._wiring.lock_free.extend(callbacks)

    def sched_boost(self, levels: int) -> None:
        """With ``CRANE_SCHED_PRIORITY`` set, run this process ``levels`` above the others."""
        self._wiring.boost = max(self._wiring.boost, levels)

    def step(self, node: SteppedNode, period_s: float, *, wall_clock: bool) -> None:
        """Step ``node`` every ``period_s``: ``wall_clock`` (real time, against absolute
        deadlines) on a thread of its own, else (lock-step) on an executor timer of the
        node."""
        self._wiring.add_stepper(node, period_s, wall_clock)


class StepLock:
    """The hand-over lock between a stepping thread and the executor thread.

    A re-entrant lock; executor callbacks take it as a context manager (counted as waiting
    while they wait), the stepping thread takes :attr:`step` and calls
    :meth:`yield_to_waiters` between two steps. Python's locks are not fair: a plant that
    is behind wall time steps back to back and would re-take the lock before a woken
    executor thread gets it, so diagnostics, setpoints and the stop request would starve.
    """

    def __init__(self) -> None:
        self.step = threading.RLock()
        self._count = threading.Lock()
        self._waiting = 0

    def __enter__(self) -> StepLock:
        with self._count:
            self._waiting += 1
        try:
            self.step.acquire()
        finally:
            with self._count:
                self._waiting -= 1
        return self

    def __exit__(self, *exc: object) -> None:
        self.step.release()

    @property
    def waiting(self) -> int:
        """Callbacks waiting for the lock now."""
        return self._waiting

    def yield_to_waiters(self, timeout: float = 2e-3) -> None:
        """Called without the lock held: let waiting callbacks take it (at most ``timeout``)."""
        if not self._waiting:
            return
        end = time.monotonic() + timeout
        while self._waiting and time.monotonic() < end:
            time.sleep(2e-5)


class StepThread:
    """A node stepping from a thread of its own, sleeping to each step's deadline.

    Every executor callback of the process runs under :attr:`lock`
    (:func:`crane_ros.nodes.spin.guard_callbacks`), so a step never runs beside one. A
    deadline already past (the node is behind) returns at once. Local delivery left queued
    by a drain that spent its budget (a catch-up chain) goes on here, one budget per hold of
    the lock, so waiting executor callbacks get in between
    (:meth:`StepLock.yield_to_waiters`). After each step, outside
    the lock, the work declared with :meth:`Edges.between_steps` runs.
    """

    def __init__(self, node: SteppedNode, period_s: float, bus: LocalBus | None,
                 between: Sequence[Callable[[], None]]):
        self.node, self.period_s, self.bus, self.between = node, period_s, bus, between
        self.lock = StepLock()
        self.exit_code: int | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Start stepping (once the executor exists); idempotent."""
        if self._thread is not None:
            return
        sys.setswitchinterval(_SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._run, name='crane_plant_steps',
                                        daemon=True)
        self._thread.start()

    def _run(self) -> None:
        node, bus, between = self.node, self.bus, self.between
        lock, handover = self.lock.step, self.lock
        set_timer_slack(1000)
        try:
            while not self._stop.is_set():
                pending = bus is not None and bus.pending > 0
                if not pending:
                    due = node.next_deadline()
                    sleep_until(due if due is not None else time.monotonic() + self.period_s)
                handover.yield_to_waiters()   # a node behind wall time does not sleep
                with lock:
                    if self._stop.is_set():
                        break
                    if pending and bus is not None:
                        bus.drain()   # the rest of a catch-up chain (one budget per hold)
                    else:
                        node.on_tick()
                if between and node.next_deadline() is not None:
                    for work in between:
                        work()
        except Exception as exc:   # a crash of the step thread ends the process
            node.get_logger().error(f'step thread crashed: {exc!r}')
            self.exit_code = 1

    def stop(self) -> None:
        """Stop the thread and wait for it (idempotent)."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)


class Wiring:
    """The edges of one process: composed node keys, the local bus, the stepping thread.

    Parameters
    ----------
    composed
        Keys (``plant``, ``controller``, ...) of the nodes this process runs.
    local_delivery
        Deliver edges between composed nodes locally (``CRANE_LOCAL_DELIVERY``, read by the
        caller: :func:`crane_ros.nodes.local.local_enabled`).
    """

    def __init__(self, composed: Iterable[str] = (), *, local_delivery: bool = True):
        keys = list(composed)
        self.keys = keys
        self.bus: LocalBus | None = (LocalBus(keys) if len(keys) > 1 and local_delivery
                                     else None)
        self.between: list[Callable[[], None]] = []
        self.lock_free: list[Callable[..., Any]] = []
        self.boost = 0
        self.thread: StepThread | None = None
        self._edges: dict[str, Edges] = {}

    def edges(self, key: str) -> Edges:
        """The edges of node ``key`` of this process."""
        if key not in self._edges:
            self._edges[key] = Edges(self, key)
        return self._edges[key]

    def add_stepper(self, node: SteppedNode, period_s: float, wall_clock: bool) -> None:
        """See :meth:`Edges.step`."""
        if wall_clock:
            if self.thread is not None:
                raise RuntimeError('one node per process steps on a thread')
            self.thread = StepThread(node, period_s, self.bus, self.between)
        else:
            assert isinstance(node, Node)
            node.create_timer(period_s, node.on_tick,
                              clock=Clock(clock_type=ClockType.STEADY_TIME))

    @property
    def step_lock(self) -> StepLock | None:
        """The lock every executor callback takes while a node steps on a thread."""
        return None if self.thread is None else self.thread.lock

    @property
    def exit_code(self) -> int | None:
        """Set when the step thread crashed."""
        return None if self.thread is None else self.thread.exit_code

    def assemble(self, nodes: Sequence[Node]) -> None:
        """Executor side of local delivery once the nodes exist: the drain's restart timer,
        and the simulated time of the other nodes from the composed plant's clock edge.

        A drain that spent its budget restarts from a cancelled 1 us steady timer (the
        EventsExecutor has no guard conditions), so other callbacks run in between. With the
        plant composed, the ``/clock`` subscriptions of the other nodes are replaced by the
        plant's local clock edge (one message and one executor dispatch less per node and
        step).
        """
        bus = self.bus
        if bus is None or not nodes:
            return
        timers: list[Any] = []

        def resume() -> None:
            timers[0].cancel()
            bus.drain()
        timer = nodes[0].create_timer(1e-6, resume,
                                      clock=Clock(clock_type=ClockType.STEADY_TIME))
        timers.append(timer)
        timer.cancel()
        bus.wake = timer.reset
        if not bus.has('plant'):
            return
        # Each composed node's clock follows the plant's local clock edge: its own time
        # source is switched off (``use_sim_time`` false drops its /clock subscription) and
        # a time source without a node (so without a subscription) drives its clock.
        plant_time = TimeSource()
        plant_time.ros_time_is_active = True
        clocks: list[ROSClock] = []
        for node in nodes:
            if node.get_name() == 'crane_plant' or not use_sim_time(node):
                continue
            set_sim_time(node, False)
            clock = node.get_clock()
            if isinstance(clock, ROSClock):
                plant_time.attach_clock(clock)
                clocks.append(clock)
        if clocks:
            def on_clock(stamp: int) -> None:
                now = Time(nanoseconds=stamp, clock_type=ClockType.ROS_TIME)
                for clock in clocks:
                    clock.set_ros_time_override(now)
            bus.subscribe(local.LOCAL_CLOCK, on_clock)

    def start(self) -> None:
        """Start the step thread, if a node steps on one (the executor exists)."""
        if self.thread is not None:
            self.thread.start()

    def stop(self) -> None:
        """Stop the step thread (no step after the spin loop)."""
        if self.thread is not None:
            self.thread.stop()
