"""``crane_graph``: run several crane_ros nodes in one process on one EventsExecutor.

Usage: ``crane_graph plant controller [--ros-args --params-file FILE ...]``. Nodes composed in
one process pass their messages to each other through the local bus
(:mod:`crane_ros.nodes.local`: no serialisation, middleware or executor dispatch on those
edges; ``CRANE_LOCAL_DELIVERY=0`` turns it off) and still publish every message on its topic
for other processes. With the plant composed, the other nodes' simulated time comes from the
plant's local clock instead of a ``/clock`` subscription each.
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import sys
from typing import Any

from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.time import Time

from crane_ros.nodes import local
from crane_ros.nodes.spin import run_nodes

__all__ = ['NODES', 'factories', 'main', 'wire_local']

#: short name -> (module, class)
NODES: dict[str, tuple[str, str]] = {
    'plant': ('crane_ros.nodes.plant_node', 'PlantNode'),
    'controller': ('crane_ros.nodes.controller_node', 'ControllerNode'),
    'fuzzy_tuner': ('crane_ros.nodes.fuzzy_tuner_node', 'FuzzyTunerNode'),
    'disturbance': ('crane_ros.nodes.disturbance_node', 'DisturbanceNode'),
    'recorder': ('crane_ros.nodes.recorder_node', 'RecorderNode'),
    'scene': ('crane_ros.nodes.scene_node', 'SceneNode'),
    'live': ('crane_ros.nodes.live_node', 'LiveNode'),
}


def factories(short_names: list[str]) -> list[Callable[[], Node]]:
    """Resolve short node names to node classes (import on demand)."""
    out = []
    for name in short_names:
        if name not in NODES:
            raise SystemExit(f'crane_graph: unknown node {name!r}; choose from {list(NODES)}')
        module, cls = NODES[name]
        out.append(getattr(importlib.import_module(module), cls))
    return out


def wire_local(bus: local.LocalBus, nodes: list[Node]) -> None:
    """Executor side of local delivery: the drain's restart timer and the local sim time.

    A drain that spent its budget restarts from a cancelled 1 us steady timer (the
    EventsExecutor has no guard conditions), so other callbacks run in between. With the
    plant composed, the ``/clock`` subscriptions of the other nodes are replaced by the
    plant's local clock edge (one message and one executor dispatch less per node and step).
    """
    if not nodes:
        return
    timers: list[Any] = []

    def resume() -> None:
        timers[0].cancel()
        bus.drain()
    timer = nodes[0].create_timer(1e-6, resume, clock=Clock(clock_type=ClockType.STEADY_TIME))
    timers.append(timer)
    timer.cancel()
    bus.wake = timer.reset
    if not bus.has('plant'):
        return
    clocks = []
    for node in nodes:
        source = getattr(node, '_time_source', None)
        sub = getattr(source, '_clock_sub', None)
        if node.get_name() == 'crane_plant' or source is None or sub is None:
            continue
        node.destroy_subscription(sub)
        source._clock_sub = None
        clocks.extend(source._associated_clocks)
    if clocks:
        def on_clock(stamp: int) -> None:
            now = Time(nanoseconds=stamp, clock_type=ClockType.ROS_TIME)
            for clock in clocks:
                clock.set_ros_time_override(now)
        bus.subscribe(local.LOCAL_CLOCK, on_clock)


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_graph``."""
    argv = list(sys.argv if args is None else args)
    if '--ros-args' in argv:
        i = argv.index('--ros-args')
        node_names, ros_args = argv[1:i], argv[i:]
    else:
        node_names, ros_args = argv[1:], []
    if not node_names:
        raise SystemExit(f'usage: crane_graph NODE [NODE...] [--ros-args ...]; NODE in '
                         f'{list(NODES)}')
    bus = local.compose(node_names) if len(node_names) > 1 else None
    setup = None if bus is None else (lambda nodes: wire_local(bus, nodes))
    sys.exit(run_nodes(factories(node_names), args=[argv[0], *ros_args], setup=setup))


if __name__ == '__main__':
    main()
