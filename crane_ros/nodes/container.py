"""``crane_graph``: run several crane_ros nodes in one process on one EventsExecutor.

Usage: ``crane_graph plant controller [--ros-args --params-file FILE ...]``. Keeping the 1 kHz
plant-controller loop in one process avoids a process hop per step on a 2-core machine.
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import sys

from rclpy.node import Node

from crane_ros.nodes.common import run_nodes

__all__ = ['NODES', 'factories', 'main']

#: short name -> (module, class)
NODES: dict[str, tuple[str, str]] = {
    'plant': ('crane_ros.nodes.plant_node', 'PlantNode'),
    'controller': ('crane_ros.nodes.controller_node', 'ControllerNode'),
    'fuzzy_tuner': ('crane_ros.nodes.fuzzy_tuner_node', 'FuzzyTunerNode'),
    'disturbance': ('crane_ros.nodes.disturbance_node', 'DisturbanceNode'),
    'recorder': ('crane_ros.nodes.recorder_node', 'RecorderNode'),
    'scene': ('crane_ros.nodes.scene_node', 'SceneNode'),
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
    sys.exit(run_nodes(factories(node_names), args=[argv[0], *ros_args]))


if __name__ == '__main__':
    main()
