"""The command-line options that choose the controller (``run``, ``up``, ``evaluate``).

``--controller SPEC`` names the law (a registered name, ``package.module:Class``,
``path/file.py:Class``; :mod:`crane_ros.control.registry`), ``--controller-param KEY=VALUE``
sets one of its constructor's parameters (VALUE parsed as YAML), ``--gain-set`` and
``--trajectory`` choose the built-in gains and the reference shape. All are checked where
the scenario is built, before anything starts.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping
import re
from typing import Any

import yaml

from crane_ros.parameters import choices

__all__ = ['add_command_option', 'add_options', 'controller_command', 'law_params',
           'parse_controller_params']


def add_options(p: argparse.ArgumentParser, *, default_help: str = "the scenario's") -> None:
    """Add ``--controller``, ``--controller-param``, ``--gain-set`` and ``--trajectory``."""
    p.add_argument('--controller', metavar='SPEC',
                   help=f'control law (default: {default_help}): bhsmc | afbhsmc | lqr | an '
                        "installed plugin's name | package.module:Class | path/file.py:Class "
                        '| external (docs/controllers.md)')
    p.add_argument('--controller-param', action='append', default=[], metavar='KEY=VALUE',
                   help="a parameter of the law's constructor (repeatable; VALUE is YAML: "
                        '2.5, [1, 2], true, text); with --controller it replaces the '
                        "scenario's parameters, else adds to them")
    p.add_argument('--gain-set', choices=choices.GAIN_SET_NAMES,
                   help=f'gain set of bhsmc / afbhsmc (default: {default_help})')
    p.add_argument('--trajectory', choices=choices.TRAJECTORIES,
                   help=f"reference shape (default: {default_help}; step = the paper's raw "
                        'set-point)')


def parse_controller_params(items: list[str]) -> dict[str, Any]:
    """``['gain=2.5', 'name=x']`` -> ``{'gain': 2.5, 'name': 'x'}`` (values as YAML).

    Raises
    ------
    ValueError
        For an item without ``=``, an empty or repeated key, or a value YAML cannot read.
    """
    out: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition('=')
        key = key.strip()
        if not sep or not re.fullmatch(r'[A-Za-z_][A-Za-z0-9_]*', key):
            raise ValueError(f'--controller-param {item!r}: expected KEY=VALUE with KEY a '
                             'Python identifier')
        if key in out:
            raise ValueError(f'--controller-param {key}: given twice')
        try:
            out[key] = yaml.safe_load(text) if text.strip() else ''
        except yaml.YAMLError as exc:
            raise ValueError(f'--controller-param {key}: cannot read the value: {exc}'
                             ) from None
    return out


def law_params(args: argparse.Namespace, current: Mapping[str, Any]) -> dict[str, Any] | None:
    """The law's parameters the options ask for (None: ``current``, the scenario's, as is).

    ``--controller`` starts from none (the scenario's belong to its own law), each
    ``--controller-param KEY=VALUE`` adds one (:func:`parse_controller_params`).

    Raises
    ------
    ValueError
        A malformed ``--controller-param`` (the command refuses it, exit code 2).
    """
    given: list[str] = getattr(args, 'controller_param', None) or []
    if getattr(args, 'controller', None) is None and not given:
        return None
    params = {} if args.controller is not None else dict(current)
    params.update(parse_controller_params(given))
    return params


def add_command_option(p: argparse.ArgumentParser) -> None:
    """Add ``--controller-command`` (``run``, ``up``)."""
    p.add_argument('--controller-command', metavar='"CMD ARGS"',
                   help='with --controller external: start this process (any executable; '
                        "split like a shell would) as the controller, in the graph's "
                        "environment, its output in the run's logs/, its early death a "
                        'failure (README, "Your own controller node")')


def controller_command(args: argparse.Namespace, controller_type: str) -> str | None:
    """``--controller-command``, checked (None: not given).

    Raises
    ------
    ValueError
        Without ``--controller external``, or an executable that is not found (exit 2).
    """
    from crane_ros.control.registry import EXTERNAL
    from crane_ros.launcher.external import command_argv

    command: str | None = getattr(args, 'controller_command', None)
    if command is None:
        return None
    if controller_type != EXTERNAL:
        raise ValueError('--controller-command: needs --controller external (the scenario '
                         f'runs {controller_type!r})')
    command_argv(command)   # refused here, naming the executable
    return command
