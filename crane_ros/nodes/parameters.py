"""Declare a parameter dataclass as ROS parameters and build it (``declare_dataclass``).

A ``-p name:=value`` (or ``-p node:name:=value``) on the command line wins over every
``--params-file`` entry, the node-specific ones included, wherever it stands, as the user
means it to. With rclpy alone (measured with the Jazzy wheels) the node's entry in a file
that also has a ``/**`` section, as the run's ``params.yaml`` has, beat ``-p mode:=lockstep``
given after the file, and a file given after a ``-p`` beat it too.
:func:`set_command_line` (called by :func:`crane_ros.nodes.spin.run_nodes`) records them.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import typing
from typing import Any, TypeVar

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
import yaml

from crane_ros.parameters.fields import from_dict, ParameterError, unset_to_none

__all__ = ['command_line_parameters', 'declare_dataclass', 'set_command_line', 'set_sim_time',
           'use_sim_time']

if typing.TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar('T', bound='DataclassInstance')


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


#: ``{node name or '': {parameter: value}}`` of the process's ``-p`` arguments.
_COMMAND_LINE: dict[str, dict[str, Any]] = {}


def command_line_parameters(args: Sequence[str]) -> dict[str, dict[str, Any]]:
    """The ``-p``/``--param`` rules in the ``--ros-args`` sections of ``args``:
    ``{node name ('' for every node): {name: value}}``, values parsed as YAML (as rcl
    does); later rules win."""
    out: dict[str, dict[str, Any]] = {}
    in_ros = False
    items = list(args)
    for i, arg in enumerate(items):
        if arg == '--ros-args':
            in_ros = True
        elif arg == '--':
            in_ros = False
        elif in_ros and arg in ('-p', '--param') and i + 1 < len(items):
            rule = items[i + 1]
            name, sep, text = rule.partition(':=')
            if not sep:
                continue
            node, _, pname = name.rpartition(':')
            try:
                value = yaml.safe_load(text)
            except yaml.YAMLError:
                value = text
            out.setdefault(node.lstrip('/'), {})[pname] = value
    return out


def set_command_line(args: Sequence[str]) -> None:
    """Record the process's command line (its ``-p`` rules, :func:`command_line_parameters`)."""
    _COMMAND_LINE.clear()
    _COMMAND_LINE.update(command_line_parameters(args))


def _command_line_value(node: Node, pname: str) -> tuple[bool, Any]:
    found, value = False, None
    for key in ('', node.get_name()):   # a rule naming the node wins over a general one
        rules = _COMMAND_LINE.get(key, {})
        if pname in rules:
            found, value = True, rules[pname]
    return found, value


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
            given, cli_value = _command_line_value(node, pname)
            if given and cli_value != value:
                # the command line wins (module docstring); the node then serves that value
                node.set_parameters([Parameter(pname, value=_ros_default(
                    tuple(cli_value) if isinstance(cli_value, list) else cli_value))])
                value = node.get_parameter(pname).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise ParameterError(f"parameter '{pname}': {exc}") from None
        values[f.name] = unset_to_none(hint, value)
    return from_dict(cls, values, prefix=prefix)


def use_sim_time(node: Node) -> bool:
    """Return the node's ``use_sim_time`` parameter (declared by rclpy itself)."""
    if not node.has_parameter('use_sim_time'):
        return False
    return bool(node.get_parameter('use_sim_time').value)


def set_sim_time(node: Node, enabled: bool) -> None:
    """Set ``use_sim_time`` on a node (used by the single-process container)."""
    node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, enabled)])
