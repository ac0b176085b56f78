"""The spin loop of every node process: init, create nodes, EventsExecutor, clean shutdown."""

from __future__ import annotations

from collections.abc import Callable, Sequence
import gc
import logging
import os
from pathlib import Path
import signal
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import ok, try_shutdown

from crane_ros.nodes.parameters import set_command_line
from crane_ros.nodes.sched import apply_sched_priority, SCHED_PRIORITY_ENV
from crane_ros.parameters.fields import ParameterError

__all__ = ['StepLock', 'guard_callbacks', 'node_main', 'run_nodes']


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None,
              setup: Callable[[list[Node]], None] | None = None) -> int:
    """Create the nodes, spin them in one EventsExecutor until shutdown, clean up.

    ``EventsExecutor.spin()`` does not return on SIGINT/SIGTERM in the pip wheels, so the
    executor is driven by a ``spin_once`` loop that checks :func:`rclpy.ok`. Nodes may define
    ``close()``; it is called before the node is destroyed (the recorder finalises its bag
    there).

    Hot-path settings: once the nodes exist, the objects allocated so far are moved
    out of the cyclic garbage collector's reach (``gc.freeze()``: a full collection of a node
    process costs about 15 ms, a missed step at 1 kHz; afterwards well under 1 ms). With the
    environment variable ``CRANE_SCHED_PRIORITY=N`` (1-99) every thread of the process runs
    under ``SCHED_FIFO`` priority N (see :func:`apply_sched_priority`), plus the largest
    ``sched_boost`` attribute of its nodes (the plant has 1: a FIFO thread is never preempted
    by one of equal priority, so a recorder's chunk flush must not hold the 1 kHz loop).

    ``setup(nodes)``, if given, runs once the nodes exist (``crane_graph`` wires local
    delivery there).

    A node that steps from a thread of its own (the real-time plant) has a
    ``step_lock`` and a ``start_stepping()`` method: every executor callback of the process
    then runs under that lock (:func:`guard_callbacks`), and ``start_stepping()`` is called
    once the executor exists.

    Returns
    -------
    int
        Process exit code: 0 on a clean shutdown, 2 if a parameter was refused, 1 on a crash.
    """
    from rclpy.experimental.events_executor import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    # Our own SIGINT/SIGTERM handlers only set a flag: rclpy's would shut the context down
    # (or raise KeyboardInterrupt) in the middle of a callback, which then fails publishing
    # into a dead context. The spin loop below sees the flag within 0.1 s, the nodes close
    # while the context is alive, and a second signal ends the process at once.
    stop = _StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    set_command_line(sys.argv if args is None else args)   # -p wins over --params-file
    stop.install()
    nodes: list[Node] = []
    try:
        for factory in factories:
            nodes.append(factory())
    except ParameterError as exc:
        _close(nodes)   # first: the reason is then the last line of the log (composed nodes)
        logging.getLogger('crane_ros').error('refused parameters: %s', exc)
        print(f'{_program()}: error: {exc}', file=sys.stderr, flush=True)
        try_shutdown()
        return 2
    if setup is not None:
        setup(nodes)
    _tune_process(nodes)
    executor = EventsExecutor()   # its threads inherit the main thread's scheduling
    for node in nodes:
        executor.add_node(node)
    for node in nodes:
        starter = getattr(node, 'start_stepping', None)
        if callable(starter):
            starter()
    try:
        code = _spin(executor, nodes, stop)
    finally:
        for node in nodes:   # no step after the loop: the recorder closes on the last one
            stopper = getattr(node, 'stop_stepping', None)
            if callable(stopper):
                stopper()
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        _close(nodes)
        try_shutdown()
    return code


def _program() -> str:
    """The process's name for messages: its script or module (``crane_graph``, ...)."""
    return Path(sys.argv[0]).stem if sys.argv and sys.argv[0] not in ('', '-c') else 'crane_ros'


def _tune_process(nodes: Sequence[Node]) -> None:
    """Scheduling, garbage collector and step lock of a process whose nodes exist."""
    prio = os.environ.get(SCHED_PRIORITY_ENV, '').strip()
    boost = max((int(getattr(n, 'sched_boost', 0)) for n in nodes), default=0)
    if boost and prio.isdigit() and int(prio) > 0:
        prio = str(min(int(prio) + boost, 99))
    apply_sched_priority(prio)
    gc.collect()
    gc.freeze()
    locks = [getattr(n, 'step_lock', None) for n in nodes]
    lock = next((x for x in locks if x is not None), None)
    if lock is not None:
        guard_callbacks(nodes, lock)


def _spin(executor: Any, nodes: Sequence[Node], stop: _StopFlag) -> int:
    """The ``spin_once`` loop until shutdown, a stop signal or a node's exit code."""
    code = 0
    try:
        while ok() and not stop.requested:
            executor.spin_once(timeout_sec=0.1)
            if any(getattr(n, 'exit_code', None) is not None for n in nodes):
                return max(int(getattr(n, 'exit_code', 0) or 0) for n in nodes)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if ok():
            logging.getLogger('crane_ros').exception('node crashed: %s', exc)
            code = 1
    return code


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


def guard_callbacks(nodes: Sequence[Node], lock: Any) -> int:
    """Run every subscription, timer and service callback of ``nodes`` under ``lock``.

    The hand-over to a node stepping in its own thread: executor callbacks (setpoints,
    parameter changes, disturbance edges, DDS commands, diagnostics) and the step never run
    at the same time. A callback listed in a node's ``lock_free_callbacks`` (one that
    synchronises itself, like the recorder's drain and flush, which may take a chunk
    compression's time) is left alone. Call before the nodes are added to the executor.

    Returns
    -------
    int
        The number of callbacks wrapped.
    """
    n = 0
    for node in nodes:
        free = tuple(getattr(node, 'lock_free_callbacks', ()))
        entities: list[Any] = [*node.subscriptions, *node.timers, *node.services]
        for entity in entities:
            callback = getattr(entity, 'callback', None)
            if callback is None or callback in free or getattr(callback, '_crane_guarded', False):
                continue
            entity.callback = _guarded(callback, lock)
            n += 1
    return n


def _guarded(callback: Callable[..., Any], lock: Any) -> Callable[..., Any]:
    def guarded(*args: Any) -> Any:
        with lock:
            return callback(*args)
    guarded._crane_guarded = True  # type: ignore[attr-defined]
    return guarded


class _StopFlag:
    """SIGINT/SIGTERM -> ``requested``; the second signal restores the default behaviour."""

    def __init__(self) -> None:
        self.requested = False

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            signal.signal(signum, signal.SIG_DFL)
            raise KeyboardInterrupt
        self.requested = True


def _close(nodes: Sequence[Node]) -> None:
    for node in reversed(nodes):
        closer = getattr(node, 'close', None)
        try:
            if callable(closer):
                closer()
        except Exception as exc:
            print(f'error closing {node.get_name()}: {exc}', file=sys.stderr, flush=True)
        try:
            node.destroy_node()
        except Exception:
            pass


def node_main(factory: Callable[[], Node]) -> Callable[[list[str] | None], int]:
    """Return a console-script ``main(args=None)`` that runs one node."""
    def main(args: list[str] | None = None) -> int:
        code = run_nodes([factory], args=args if args is not None else sys.argv)
        sys.exit(code)
    return main
