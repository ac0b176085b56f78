"""The spin loop of every node process: init, create nodes, EventsExecutor, clean shutdown."""

from __future__ import annotations

from collections.abc import Callable, Sequence
import gc
import logging
import os
from pathlib import Path
import signal
import sys
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.utilities import ok, try_shutdown

from crane_ros.nodes.edges import CraneNode, NodeFactory, StepLock, Wiring
from crane_ros.nodes.parameters import set_command_line
from crane_ros.nodes.sched import apply_sched_priority, SCHED_PRIORITY_ENV
from crane_ros.parameters.fields import ParameterError

__all__ = ['StepLock', 'guard_callbacks', 'node_main', 'process_priority', 'run_nodes']


def run_nodes(factories: Sequence[NodeFactory], args: list[str] | None = None,
              wiring: Wiring | None = None) -> int:
    """Create the nodes, spin them in one EventsExecutor until shutdown, clean up.

    Each factory gets the node's :class:`~crane_ros.nodes.edges.Edges` from ``wiring`` (the
    composition of this process: node keys in the order of ``factories``, local delivery;
    default: one node alone, every edge over DDS). ``EventsExecutor.spin()`` does not return
    on SIGINT/SIGTERM in the pip wheels, so the executor is driven by a ``spin_once`` loop
    that checks :func:`rclpy.ok`. Each node's ``close()`` is called before it is destroyed
    (the recorder finalises its bag there); a node's ``exit_code`` (or a crashed step thread)
    ends the loop.

    Hot-path settings: once the nodes exist, the objects allocated so far are moved
    out of the cyclic garbage collector's reach (``gc.freeze()``: a full collection of a node
    process costs about 15 ms, a missed step at 1 kHz; afterwards well under 1 ms). With the
    environment variable ``CRANE_SCHED_PRIORITY=N`` (1-99) every thread of the process runs
    under ``SCHED_FIFO`` priority N (see :func:`apply_sched_priority`), plus the largest
    boost a node asked for (:meth:`~crane_ros.nodes.edges.Edges.sched_boost`; the plant has
    1: a FIFO thread is never preempted by one of equal priority, so a recorder's chunk flush
    must not hold the 1 kHz loop).

    A node stepping from a thread of its own (the real-time plant,
    :meth:`~crane_ros.nodes.edges.Edges.step`): every executor callback of the process then
    runs under the wiring's step lock (:func:`guard_callbacks`), and the thread starts once
    the executor exists.

    Returns
    -------
    int
        Process exit code: 0 on a clean shutdown, 2 if a parameter was refused, 1 on a crash.
    """
    from rclpy.experimental.events_executor import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    wiring = wiring if wiring is not None else Wiring()
    keys = wiring.keys or [''] * len(factories)
    # Our own SIGINT/SIGTERM handlers only set a flag: rclpy's would shut the context down
    # (or raise KeyboardInterrupt) in the middle of a callback, which then fails publishing
    # into a dead context. The spin loop below sees the flag within 0.1 s, the nodes close
    # while the context is alive, and a second signal ends the process at once.
    stop = _StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    set_command_line(sys.argv if args is None else args)   # -p wins over --params-file
    stop.install()
    nodes: list[CraneNode] = []
    try:
        for key, factory in zip(keys, factories):
            nodes.append(factory(wiring.edges(key)))
    except ParameterError as exc:
        _close(nodes)   # first: the reason is then the last line of the log (composed nodes)
        logging.getLogger('crane_ros').error('refused parameters: %s', exc)
        print(f'{_program()}: error: {exc}', file=sys.stderr, flush=True)
        try_shutdown()
        return 2
    wiring.assemble(nodes)
    _tune_process(nodes, wiring)
    executor = EventsExecutor()   # its threads inherit the main thread's scheduling
    for node in nodes:
        executor.add_node(node)
    wiring.start()
    try:
        code = _spin(executor, nodes, wiring, stop)
    finally:
        wiring.stop()   # no step after the loop: the recorder closes on the last one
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


def _tune_process(nodes: Sequence[Node], wiring: Wiring) -> None:
    """Scheduling, garbage collector and step lock of a process whose nodes exist."""
    apply_sched_priority(process_priority(os.environ.get(SCHED_PRIORITY_ENV, ''), wiring.boost))
    gc.collect()
    gc.freeze()
    if wiring.step_lock is not None:
        guard_callbacks(nodes, wiring.step_lock, wiring.lock_free)


def process_priority(value: str, boost: int) -> str:
    """The ``SCHED_FIFO`` priority of a process: ``CRANE_SCHED_PRIORITY`` (``value``) plus the
    largest boost its nodes asked for, at most 99; anything but a positive number unchanged
    (:func:`apply_sched_priority` refuses or ignores it)."""
    prio = value.strip()
    if boost and prio.isdigit() and int(prio) > 0:
        return str(min(int(prio) + boost, 99))
    return prio


def _spin(executor: Any, nodes: Sequence[CraneNode], wiring: Wiring, stop: _StopFlag) -> int:
    """The ``spin_once`` loop until shutdown, a stop signal or a node's exit code."""
    code = 0
    try:
        while ok() and not stop.requested:
            executor.spin_once(timeout_sec=0.1)
            codes = [n.exit_code for n in nodes] + [wiring.exit_code]
            if any(c is not None for c in codes):
                return max(c or 0 for c in codes)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if ok():
            logging.getLogger('crane_ros').exception('node crashed: %s', exc)
            code = 1
    return code


def guard_callbacks(nodes: Sequence[Node], lock: Any,
                    free: Sequence[Callable[..., Any]] = ()) -> int:
    """Run every subscription, timer and service callback of ``nodes`` under ``lock``.

    The hand-over to a node stepping in its own thread: executor callbacks (setpoints,
    parameter changes, disturbance edges, DDS commands, diagnostics) and the step never run
    at the same time. A callback in ``free`` (one that synchronises itself, like the
    recorder's drain and flush, which may take a chunk compression's time:
    :meth:`~crane_ros.nodes.edges.Edges.lock_free`) is left alone. Call before the nodes are
    added to the executor.

    Returns
    -------
    int
        The number of callbacks wrapped.
    """
    n = 0
    for node in nodes:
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


def _close(nodes: Sequence[CraneNode]) -> None:
    for node in reversed(nodes):
        try:
            node.close()
        except Exception as exc:
            print(f'error closing {node.get_name()}: {exc}', file=sys.stderr, flush=True)
        try:
            node.destroy_node()
        except Exception:
            pass


def node_main(factory: NodeFactory) -> Callable[[list[str] | None], int]:
    """Return a console-script ``main(args=None)`` that runs one node."""
    def main(args: list[str] | None = None) -> int:
        code = run_nodes([factory], args=args if args is not None else sys.argv)
        sys.exit(code)
    return main
