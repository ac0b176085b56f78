"""``crane_graph``: run several crane_ros nodes in one process on one EventsExecutor.

Usage: ``crane_graph plant controller [--ros-args --params-file FILE ...]``. This is where a
process of the graph is assembled: the node keys name the composed nodes, and the
:class:`~crane_ros.nodes.edges.Wiring` built from them decides once which edges are local
(:mod:`crane_ros.nodes.edges`, :mod:`crane_ros.nodes.local`: no serialisation, middleware or
executor dispatch on those edges; ``CRANE_LOCAL_DELIVERY=0`` turns it off) and which thread
steps the plant. Every message is still published on its topic for other processes. With the
plant composed, the other nodes' simulated time comes from the plant's local clock instead of
a ``/clock`` subscription each.
"""

from __future__ import annotations

import importlib
import sys

from crane_ros.nodes import local
from crane_ros.nodes.edges import NodeFactory, Wiring
from crane_ros.nodes.spin import run_nodes

__all__ = ['NODES', 'factories', 'main']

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


def factories(short_names: list[str]) -> list[NodeFactory]:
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
    wiring = Wiring(node_names, local_delivery=local.local_enabled())
    sys.exit(run_nodes(factories(node_names), args=[argv[0], *ros_args], wiring=wiring))


if __name__ == '__main__':
    main()
