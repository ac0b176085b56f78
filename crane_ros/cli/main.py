"""crane-sil: run, record and analyse software-in-the-loop runs of the 6-DOF crane.

Each sub-command lives in its own module under ``crane_ros.cli`` and registers itself with
``register(subparsers)``; a module sets ``func(args) -> int`` on its parser.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ['build_parser', 'main']

#: Modules that contribute sub-commands, in help order.
COMMAND_MODULES = (
    'crane_ros.cli.launch',     # run, up, setpoint, status
    'crane_ros.cli.analysis',   # analyze, compare, replay, bag info / reindex
    'crane_ros.cli.sweep',      # sweep
)


def build_parser() -> argparse.ArgumentParser:
    """Build the ``crane-sil`` argument parser with every available sub-command."""
    from crane_ros import __version__

    parser = argparse.ArgumentParser(prog='crane-sil', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--version', action='version', version=f'crane_ros {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND')
    for modname in COMMAND_MODULES:
        try:
            module = importlib.import_module(modname)
        except ModuleNotFoundError as exc:
            if exc.name != modname:
                raise
            continue
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``crane-sil``; returns the process exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, 'func', None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == '__main__':
    sys.exit(main())
