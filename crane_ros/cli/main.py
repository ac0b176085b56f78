"""crane-sil: run, record and analyse software-in-the-loop runs of the 6-DOF crane.

Each sub-command lives in its own module under ``crane_ros.cli`` and registers itself with
``register(subparsers)``; a module sets ``func(args) -> int`` on its parser.
"""

from __future__ import annotations

import argparse
import importlib
import os
import select
import sys

__all__ = ['build_parser', 'main', 'stdout_gone']

#: Exit code when the output's reader went (128 + SIGPIPE, as a shell reports it).
EXIT_BROKEN_PIPE = 141

#: What ``crane-sil --help`` says (the module docstring is for developers).
DESCRIPTION = """\
Simulate the 6-DOF overhead crane of the paper with its BHSMC / AFBHSMC / LQR controllers as a
ROS 2 node graph, record every run as a bag, and analyse the bags.

Start here:
  crane-sil run paper_5_1_step      run the paper's Section 5.1 scenario: records a bag under
                                    runs/<scenario>-<controller>-<UTC time>/, prints the metrics
                                    table and writes the plots next to it
  crane-sil analyze runs/<run dir>  metrics and plots of a recorded run (or of its bag)
  crane-sil evaluate --controller X a scorecard of controller X on the standard battery of
                                    cases, beside the bhsmc and lqr baselines

Drive a crane yourself: "crane-sil up" in one terminal, then "crane-sil setpoint --trolley 5"
(it prints "accepted: ..." or why the controller refused it) and "crane-sil status" in another.
Watch it in Foxglove: open ws://127.0.0.1:8765 (the live view of "up") and import the layout
that "crane-sil layout" prints.
"""

EPILOG = """\
Exit codes: 0 success, 1 the run or command failed (the reason is printed), 2 refused input,
130/143 interrupted. "crane-sil COMMAND --help" describes each command and its options.
"""

#: Modules that contribute sub-commands, in help order.
COMMAND_MODULES = (
    'crane_ros.cli.launch',     # run, up, setpoint, status
    'crane_ros.cli.faults',     # reset
    'crane_ros.cli.analysis',   # analyze, compare, replay, bag info / reindex
    'crane_ros.cli.sweep',      # sweep
    'crane_ros.cli.live',       # layout (and the live view's options of run / up)
    'crane_ros.cli.evaluate',   # evaluate
)


def build_parser() -> argparse.ArgumentParser:
    """Build the ``crane-sil`` argument parser with every available sub-command."""
    from crane_ros import __version__

    parser = argparse.ArgumentParser(prog='crane-sil', description=DESCRIPTION, epilog=EPILOG,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--version', action='version', version=f'crane_ros {__version__}')
    sub = parser.add_subparsers(dest='command', metavar='COMMAND', title='commands')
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
        code = int(args.func(args) or 0)
        sys.stdout.flush()   # a pipe's buffered output fails here, not at the exit
        return code
    except KeyboardInterrupt:
        return 130
    except BrokenPipeError:
        if not stdout_gone():
            raise     # another pipe or socket of the command: a failure, not the reader
        # the reader of the output went (``crane-sil status | head``): end as a pipe writer
        # does, without a traceback (and without a second one when the interpreter flushes)
        devnull = os.open(os.devnull, os.O_WRONLY)
        try:
            os.dup2(devnull, sys.stdout.fileno())
        finally:
            os.close(devnull)
        return EXIT_BROKEN_PIPE


def stdout_gone() -> bool:
    """Whether the reader of stdout went (a pipe or socket whose other end is closed)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):   # replaced by a non-file (a test capture)
        return False
    poller = select.poll()
    poller.register(fd, select.POLLOUT)
    return any(ev & (select.POLLERR | select.POLLHUP) for _, ev in poller.poll(0))


if __name__ == '__main__':
    sys.exit(main())
