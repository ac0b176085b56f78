"""crane-sil reset, and the latched faults ``crane-sil status`` shows.

Two faults latch (:mod:`crane_ros.plant.fault_reset`): the controller's law faults (commanding
stopped) and the plant's model faults (integration stopped). While one holds, the controller
refuses every setpoint naming it. ``crane-sil reset`` publishes ``/crane/reset``; the plant
and the controller each clear theirs where the state allows and answer on ``/crane/fault``
(``<node>: reset: ...`` or ``<node>: reset_refused: <why>``).
"""

from __future__ import annotations

import argparse
import os
import sys
from typing import Any

from crane_ros.cli.graph_client import Client, target_graph
from crane_ros.contract import names
from crane_ros.contract.diagnostics import PLANT_STATUS_NAME

__all__ = ['cmd_reset', 'latched_lines', 'register', 'watch_faults']

_CONTROLLER_STATUS = 'crane_controller: control'
_NODES = ('crane_plant', 'crane_controller')


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``reset``."""
    p = subparsers.add_parser(
        'reset', help='clear latched faults of a running graph where the state allows',
        description='Ask the plant and the controller of a running graph to clear their '
                    'latched faults (a controller fault such as "diverged", a plant model '
                    'fault). Each clears it where the state allows (finite, the model valid, '
                    'swing below the bound); the plant resumes from the held positions at '
                    'rest, the controller restarts from there. Exit 0 when both cleared (or '
                    'had nothing to clear), 1 when one refused (its reason printed) or did '
                    'not answer.')
    p.add_argument('--domain', type=int, metavar='ID', help='ROS_DOMAIN_ID of the graph')
    p.add_argument('--run', metavar='DIR',
                   help="the graph's run directory (its run_info.yaml names the domain)")
    p.add_argument('--timeout', type=float, default=5.0, metavar='S',
                   help='seconds to wait for the answers (default 5)')
    p.set_defaults(func=cmd_reset)


def watch_faults(node: Any) -> dict[str, str]:
    """Subscribe ``node`` to ``/diagnostics``; the returned dict fills with node -> latched
    fault ('' none) from the plant's and the controller's status."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    seen: dict[str, str] = {}

    def on_diag(msg: Any) -> None:
        for st in msg.status:
            if st.name in (PLANT_STATUS_NAME, _CONTROLLER_STATUS):
                values = {kv.key: kv.value for kv in st.values}
                seen[st.name.split(':')[0]] = values.get('fault', '')
    node.create_subscription(DiagnosticArray, names.TOPIC_DIAGNOSTICS, on_diag,
                             QoSProfile(depth=10))
    return seen


def latched_lines(seen: dict[str, str]) -> list[str]:
    """One line per latched fault in ``seen`` (:func:`watch_faults`)."""
    return [f'LATCHED FAULT: {node}: {seen[node]}: nothing commands the crane; '
            '"crane-sil reset" clears it where the state allows'
            for node in _NODES if seen.get(node)]


def cmd_reset(args: argparse.Namespace) -> int:
    """``crane-sil reset``: publish ``/crane/reset``, print both nodes' answers."""
    try:
        domain_id, info = target_graph(args)
    except LookupError as exc:
        print(f'crane-sil: error: {exc}', file=sys.stderr)
        return 2
    from std_msgs.msg import String

    from crane_ros.nodes.qos import QOS_DEFAULT

    answers: dict[str, tuple[str, str]] = {}

    def on_fault(msg: Any) -> None:
        parts = [p.strip() for p in str(msg.data).split(':', 2)]
        if len(parts) == 3 and parts[0] in _NODES and parts[1] in ('reset', 'reset_refused'):
            answers[parts[0]] = (parts[1], parts[2])

    with Client(domain_id, info, f'crane_sil_reset_{os.getpid()}') as c:
        c.node.create_subscription(String, names.TOPIC_FAULT, on_fault, QOS_DEFAULT)
        pub = c.node.create_publisher(String, names.TOPIC_RESET, QOS_DEFAULT)
        matched = c.spin_until(lambda: pub.get_subscription_count() >= len(_NODES)
                               and c.node.count_publishers(names.TOPIC_FAULT) >= len(_NODES),
                               args.timeout)
        if matched:
            msg = String()
            msg.data = f'crane-sil reset (pid {os.getpid()})'
            pub.publish(msg)
            c.spin_until(lambda: len(answers) == len(_NODES), args.timeout)
    code = 0
    for node in _NODES:
        kind, text = answers.get(node, ('', ''))
        if kind == 'reset':
            print(f'{node}: {text}')
        else:
            code = 1
            print(f'{node}: ' + (f'reset refused: {text}' if kind else
                                 f'no answer within {args.timeout:g} s'), file=sys.stderr)
    return code
