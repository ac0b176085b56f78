"""Endpoint census for ``test_contract.py``: every publisher and subscription the graph's
node classes create, with the QoS they ask for, as JSON lines on stdout.

Run as ``python contract_census.py PARAMS_FILE KEY,KEY,... [--launcher lockstep|realtime]``
in a process of its own on a domain of its own. It builds the nodes of ``crane_graph KEY...``
one by one (not composed: every edge is a DDS endpoint) from a run's parameter file, and with
``--launcher`` the launcher's monitor node and its start gate, without spinning them: the
graph query of a running graph cannot see history depths (rmw reports them as unknown), this
process reads them from the endpoints themselves. Nodes a node creates itself (the polled
subscriptions' ``*_poll`` nodes, the gate) are found by recording every ``Node`` built.
"""

from __future__ import annotations

import json
import sys
from typing import Any

import rclpy
from rclpy.node import Node


def type_name(msg_type: type) -> str:
    """``sensor_msgs/msg/JointState`` of a message class."""
    return f'{msg_type.__module__.split(".")[0]}/msg/{msg_type.__name__}'


def endpoint(node: Node, kind: str, ep: Any) -> dict[str, str]:
    q = ep.qos_profile
    return {'topic': ep.topic_name, 'type': type_name(ep.msg_type), 'node': node.get_name(),
            'endpoint': kind, 'reliability': q.reliability.name.lower(),
            'durability': q.durability.name.lower(),
            'history': f'{q.history.name.lower()} {q.depth}'}


def main(argv: list[str]) -> int:
    params_file, keys = argv[1], [k for k in argv[2].split(',') if k]
    launcher = argv[argv.index('--launcher') + 1] if '--launcher' in argv else None
    built: list[Node] = []
    node_init = Node.__init__

    def recording_init(self: Node, *args: Any, **kwargs: Any) -> None:
        node_init(self, *args, **kwargs)
        built.append(self)

    Node.__init__ = recording_init  # type: ignore[method-assign]
    rclpy.init(args=['contract_census', '--ros-args', '--params-file', params_file])
    from crane_ros.nodes.container import factories
    from crane_ros.nodes.edges import Wiring
    wiring = Wiring(keys, local_delivery=False)   # every edge an endpoint
    nodes = [factory(wiring.edges(key)) for key, factory in zip(keys, factories(keys))]
    if launcher is not None:
        from crane_ros.launcher.monitor import Monitor
        # the launcher's own process: no parameter file (its node has no use_sim_time)
        context = rclpy.Context()
        rclpy.init(context=context, args=['crane-sil'])
        monitor = Monitor(lockstep=launcher == 'lockstep', context=context)
        monitor.open_gate()
        nodes.append(monitor)
    for node in built:
        for kind, eps in (('pub', node.publishers), ('sub', node.subscriptions)):
            for ep in eps:
                print(json.dumps(endpoint(node, kind, ep)), flush=True)
    for node in reversed(nodes):
        close = getattr(node, 'close', None)
        if callable(close):
            close()
        node.destroy_node()
    if launcher is not None:
        rclpy.try_shutdown(context=context)
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv))
