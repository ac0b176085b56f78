"""Shared ROS 2 plumbing of the crane_ros nodes: names, QoS, stamps, parameters, spinning.

Everything node-specific lives in the node modules; everything ROS-free lives in the core.
"""

from __future__ import annotations

import dataclasses
import logging
import sys
import typing
from typing import Any, Callable, Iterable, Sequence, TypeVar

from builtin_interfaces.msg import Time as TimeMsg
import rclpy
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rcl_interfaces.msg import ParameterDescriptor
from sensor_msgs.msg import JointState

from crane_ros import names
from crane_ros.params import ParameterError, from_dict

__all__ = [
    'QOS_DEFAULT', 'QOS_SETPOINT', 'QOS_PUBLISH_DEEP', 'ns_to_stamp', 'stamp_to_ns',
    'declare_dataclass', 'make_joint_state', 'run_nodes', 'node_main', 'ParameterError', 'names',
]

T = TypeVar('T')

QOS_DEFAULT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""Contract default: RELIABLE, VOLATILE, KEEP_LAST 10."""

QOS_SETPOINT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""`/crane/setpoint`: TRANSIENT_LOCAL depth 1, so a late-joining controller gets the last one."""

QOS_PUBLISH_DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
"""For *publishers* of 1 kHz topics: QOS_DEFAULT with a 1 s resend history (compatible with every
contract subscriber). With depth 10, a subscriber process stalled for more than 10 ms (CPU
contention, a chunk flush) loses samples for good: measured, a 0.3 s stall of crane_recorder
lost 46 of 3000 messages at depth 10 and none at depth 1000 (reliable repair needs the samples
still in the writer's history)."""


def ns_to_stamp(ns: int) -> TimeMsg:
    """Convert integer nanoseconds to a ``builtin_interfaces/Time``."""
    msg = TimeMsg()
    msg.sec, msg.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


def stamp_to_ns(stamp: TimeMsg) -> int:
    """Convert a ``builtin_interfaces/Time`` to integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def make_joint_state(stamp_ns: int, joint_names: Sequence[str],
                     position: Iterable[float] | None = None,
                     velocity: Iterable[float] | None = None,
                     effort: Iterable[float] | None = None) -> JointState:
    """Build a ``sensor_msgs/JointState`` (fields left empty where ``None``)."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(joint_names)
    if position is not None:
        msg.position = [float(v) for v in position]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if effort is not None:
        msg.effort = [float(v) for v in effort]
    return msg


def _ros_default(value: Any) -> Any:
    if value is None:
        return ''
    if isinstance(value, tuple):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def _array_type(hint: Any) -> Parameter.Type:
    args = typing.get_args(hint)
    item = args[0] if args else float
    return {float: Parameter.Type.DOUBLE_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
            str: Parameter.Type.STRING_ARRAY, bool: Parameter.Type.BOOL_ARRAY}.get(
                item, Parameter.Type.DOUBLE_ARRAY)


def declare_dataclass(node: Node, cls: type[T], prefix: str = '',
                      defaults: T | None = None) -> T:
    """Declare one ROS parameter per field of the parameter dataclass ``cls`` and build it.

    Parameters are declared with ``dynamic_typing`` so that YAML integers are accepted for
    float fields; ``from_dict`` coerces and validates. A field whose default is ``None`` is
    declared as the empty string, which maps back to ``None`` (e.g. ``static_stretch: ''`` or
    ``auto``).

    Raises
    ------
    ParameterError
        Naming the parameter, if a value is refused.
    """
    base = defaults if defaults is not None else cls()
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        pname = prefix + f.name
        desc = ParameterDescriptor(description=str(f.metadata.get('doc', '')),
                                   dynamic_typing=True)
        hint = hints[f.name]
        default = _ros_default(getattr(base, f.name))
        try:
            if default == []:
                # An empty list has no ROS type: declare the type from the annotation (a
                # typed declaration cannot be dynamically typed).
                desc.dynamic_typing = False
                node.declare_parameter(pname, _array_type(hint), desc)
                try:
                    value = node.get_parameter(pname).value
                except ParameterUninitializedException:
                    value = None  # no override, or an empty list in YAML
                value = () if value is None else value
            else:
                node.declare_parameter(pname, default, desc)
                value = node.get_parameter(pname).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise ParameterError(f"parameter '{pname}': {exc}") from None
        optional = type(None) in typing.get_args(hint)
        if optional and value in ('', 'auto', 'none', 'None'):
            value = None
        values[f.name] = value
    return from_dict(cls, values, prefix=prefix)


def use_sim_time(node: Node) -> bool:
    """Return the node's ``use_sim_time`` parameter (declared by rclpy itself)."""
    if not node.has_parameter('use_sim_time'):
        return False
    return bool(node.get_parameter('use_sim_time').value)


def set_sim_time(node: Node, enabled: bool) -> None:
    """Set ``use_sim_time`` on a node (used by the single-process container)."""
    node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, enabled)])


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> int:
    """Create the nodes, spin them in one EventsExecutor until shutdown, clean up.

    ``EventsExecutor.spin()`` does not return on SIGINT/SIGTERM in the pip wheels, so the
    executor is driven by a ``spin_once`` loop that checks :func:`rclpy.ok`. Nodes may define
    ``close()``; it is called before the node is destroyed (the recorder finalises its bag
    there).

    Returns
    -------
    int
        Process exit code: 0 on a clean shutdown, 2 if a parameter was refused, 1 on a crash.
    """
    from rclpy.experimental import EventsExecutor

    rclpy.init(args=args)
    nodes: list[Node] = []
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
    except ParameterError as exc:
        logging.getLogger('crane_ros').error('refused parameters: %s', exc)
        print(f'error: {exc}', file=sys.stderr, flush=True)
        _close(nodes)
        rclpy.try_shutdown()
        return 2
    executor = EventsExecutor()
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
            if any(getattr(n, 'exit_code', None) is not None for n in nodes):
                code = max(int(getattr(n, 'exit_code', 0) or 0) for n in nodes)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:  # noqa: BLE001 - keep shutdown clean, report, non-zero exit
        if rclpy.ok():
            logging.getLogger('crane_ros').exception('node crashed: %s', exc)
            code = 1
    finally:
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:  # noqa: BLE001
            pass
        _close(nodes)
        rclpy.try_shutdown()
    return code


def _close(nodes: Sequence[Node]) -> None:
    for node in reversed(nodes):
        closer = getattr(node, 'close', None)
        try:
            if callable(closer):
                closer()
        except Exception as exc:  # noqa: BLE001
            print(f'error closing {node.get_name()}: {exc}', file=sys.stderr, flush=True)
        try:
            node.destroy_node()
        except Exception:  # noqa: BLE001
            pass


def node_main(factory: Callable[[], Node]) -> Callable[[list[str] | None], int]:
    """Return a console-script ``main(args=None)`` that runs one node."""
    def main(args: list[str] | None = None) -> int:
        code = run_nodes([factory], args=args if args is not None else sys.argv)
        sys.exit(code)
    return main
