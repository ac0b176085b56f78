"""``crane-sil`` analysis sub-commands: analyze, compare, animate, replay, bag info/reindex.

Thin wrappers over :mod:`crane_ros.analysis.report` (pure), :mod:`crane_ros.analysis.animate`,
:mod:`crane_ros.bag` and :mod:`crane_ros.nodes.replay`. A problem is one
``crane-sil: error: ...`` line, never a traceback; the exit code is 2 for refused input (a
missing, non-bag or damaged bag path, a bag without states, a bad option: as the
launcher's), 1 for a command that failed (``bag info`` found a problem, an I/O error). Only
``replay`` needs rclpy (imported when it runs).
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import logging
import math
from pathlib import Path
import sys
from typing import Any

from crane_ros.analysis.report import (
    ANALYSIS_TOPICS,
    analyze_bag,
    compare_bags,
    export_csv,
    info_text,
)
from crane_ros.bag.metadata import BagFormatError
from crane_ros.bag.reader import resolve_bag
from crane_ros.contract import names
from crane_ros.nodes.replay import replay
from crane_ros.parameters.fields import ParameterError

# the analysis API stays importable from here (the CLI is a thin layer over it)
__all__ = [
    'ANALYSIS_TOPICS',
    'analyze_bag',
    'compare_bags',
    'export_csv',
    'info_text',
    'register',
    'replay',
]

_LOG = logging.getLogger(__name__)

# ---------------------------------------------------------------------------------------------
# argparse wiring
# ---------------------------------------------------------------------------------------------
EXIT_FAILED, EXIT_USAGE = 1, 2     # as crane_ros.launcher.options (README: exit codes)
#: Refused input (exit 2): a missing, non-bag or damaged bag, a bad option, an output that
#: exists or is a directory.
_REFUSED = (BagFormatError, ParameterError, FileNotFoundError, FileExistsError,
            IsADirectoryError, NotADirectoryError)


def _error(exc: BaseException) -> None:
    print(f'crane-sil: error: {exc}', file=sys.stderr)


def _guard(fn: Callable[[argparse.Namespace], int]) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        try:
            return fn(args)
        except _REFUSED as exc:
            _error(exc)
            return EXIT_USAGE
        except BrokenPipeError:         # the output's reader went: crane_ros.cli.main
            raise
        except OSError as exc:          # permissions, I/O: the command failed
            _error(exc)
            return EXIT_FAILED
    return run


def _cmd_analyze(args: argparse.Namespace) -> int:
    text, plots = analyze_bag(Path(args.bag), args.plots, args.csv)
    print(text, end='')
    for p in plots:
        print(f'plot: {p}')
    if args.csv:
        print(f'csv:  {args.csv}')
    return 0


def _cmd_compare(args: argparse.Namespace) -> int:
    text, plots = compare_bags([Path(b) for b in args.bags], args.plots, args.labels)
    print(text, end='')
    for p in plots:
        print(f'plot: {p}')
    return 0


def _cmd_replay(args: argparse.Namespace) -> int:
    if args.rate < 0 or not math.isfinite(args.rate):
        raise ParameterError(f'--rate must be >= 0, got {args.rate}')
    n = replay(Path(args.bag), rate=args.rate, topics=args.topics, loop=args.loop,
               wait_subscribers=args.wait_subscribers,
               progress=lambda s: print(s, flush=True), domain_id=args.domain)
    print(f'published {n} messages', flush=True)
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    text, ok = info_text(Path(args.bag))
    print(text, end='')
    return 0 if ok else 1


def _cmd_reindex(args: argparse.Namespace) -> int:
    """``bag reindex``: 0 for a full recovery, 1 for a partial one (the report says what
    is missing), 2 for refused input; the input bag is never written to."""
    from crane_ros.bag.reindex import reindex
    resolve_bag(Path(args.bag))
    report = reindex(Path(args.bag), out=args.out, compression=args.compression)
    print(report.summary())
    return report.exit_code


def _first_line(fn: Callable[..., Any]) -> str:
    return (fn.__doc__ or '').strip().split('\n')[0]


def _cmd_animate(args: argparse.Namespace) -> int:
    """``animate``: refused input (path, bag without states, options) is exit code 2; the
    rest goes through :func:`_guard` as every sub-command's."""
    from crane_ros.analysis.animate import animate, AnimationError
    from crane_ros.bag.dataset import load_bag as load_run

    try:
        if not math.isfinite(args.speed) or args.speed <= 0:
            raise AnimationError(f'--speed must be a finite number > 0, got {args.speed}')
        run = load_run(Path(args.bag), topics=[
            names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_PAYLOAD,
            names.TOPIC_SETPOINT, names.TOPIC_TARGET])
        res = animate(run, Path(args.out), speed=args.speed, fps=args.fps)
    except (AnimationError, BagFormatError) as exc:
        _error(exc)
        return EXIT_USAGE
    print(f'animation: {res.path} ({res.frames} frames, {res.fps} fps, x{res.speed:g}, '
          f'{res.duration:.1f} s of graph time, {res.size_bytes / 1e6:.2f} MB)')
    return 0


def register(subparsers: Any) -> None:
    """Add ``analyze``, ``compare``, ``replay`` and ``bag {info,reindex}`` to ``crane-sil``."""
    p = subparsers.add_parser('analyze', help='metrics table, plots and CSV of a run or bag',
                              description=_first_line(analyze_bag))
    p.add_argument('bag', help='bag directory (or its .mcap), or a run directory (uses its bag/)')
    p.add_argument('--plots', type=Path, metavar='DIR', help='write PNG figures here')
    p.add_argument('--csv', type=Path, metavar='DIR', help='write one CSV per topic here')
    p.set_defaults(func=_guard(_cmd_analyze))

    p = subparsers.add_parser('compare', help='side-by-side metrics and overlay plots of bags',
                              description=_first_line(compare_bags))
    p.add_argument('bags', nargs='+', metavar='bag',
                   help='bag directories (or their .mcap files, or run directories); the '
                        'first is the reference of the deviations')
    p.add_argument('--plots', type=Path, metavar='DIR', help='write overlay PNGs here')
    p.add_argument('--labels', nargs='+', metavar='LABEL',
                   help='one label per bag, in order (default: the run or bag names)')
    p.set_defaults(func=_guard(_cmd_compare))

    p = subparsers.add_parser(
        'animate', help='GIF/MP4 of a bag: crane and payload from above and from the side',
        description='Animate a recorded run: a top view (x-y) and a side view (x-z) of crane '
        'and payload, with the graph time and the setpoint in force. GIF via Pillow, MP4 via '
        'ffmpeg (if installed). Exit code 2 on refused input.')
    p.add_argument('bag', help='bag directory (or its .mcap, or a run directory)')
    p.add_argument('--out', required=True, metavar='FILE', help='output file, .gif or .mp4')
    p.add_argument('--speed', type=float, default=1.0, metavar='K',
                   help='graph seconds per video second (default 1)')
    p.add_argument('--fps', type=int, default=10, metavar='N',
                   help='frames per second, 1-60 (default 10)')
    p.set_defaults(func=_guard(_cmd_animate))

    p = subparsers.add_parser('replay', help='republish a bag with its timing and QoS (for '
                                             'RViz, Foxglove, your own nodes)',
                              description=_first_line(replay))
    p.add_argument('bag', help='bag directory (or its .mcap), or a run directory (uses its bag/)')
    p.add_argument('--rate', type=float, default=1.0, help='time scale (0: as fast as possible)')
    p.add_argument('--topics', nargs='+', help='only these topics')
    p.add_argument('--loop', action='store_true', help='repeat until Ctrl-C')
    p.add_argument('--wait-subscribers', type=float, default=0.0, metavar='S',
                   help='wait up to S seconds for a subscriber on every topic')
    p.add_argument('--domain', type=int, metavar='ID',
                   help='ROS_DOMAIN_ID to publish on (default: $ROS_DOMAIN_ID, else 0); keep '
                        'it apart from a running graph, or its nodes get both streams')
    p.set_defaults(func=_guard(_cmd_replay))

    _register_bag_tools(subparsers)


def _register_bag_tools(subparsers: Any) -> None:
    """Add ``bag info`` and ``bag reindex``."""
    p = subparsers.add_parser('bag', help='bag tools: info (with a file check), reindex (a '
                                          'repaired copy of a killed or damaged recording)',
                              description='Bag tools: "info" prints what a bag holds and checks '
                                          'its file, "reindex" writes a repaired copy of a '
                                          'killed or damaged recording beside it.')
    sub = p.add_subparsers(dest='bag_command', metavar='{info,reindex}')
    q = sub.add_parser('info', help='graph duration, counts per topic, run info, file check',
                       description='Print what a bag holds: its graph-time duration (header '
                                   'stamps), message counts per topic, the run it comes from, '
                                   'and a check of the file against metadata.yaml (exit 1 '
                                   'when the file is truncated or its counts differ).')
    q.add_argument('bag', help='bag directory (or its .mcap), or a run directory (uses its bag/)')
    q.set_defaults(func=_guard(_cmd_info))
    q = sub.add_parser(
        'reindex', help='write a repaired copy of a killed or damaged recording beside it',
        description='Read a bag that a killed recorder or a damaged disk left behind and write '
                    'everything readable as a complete bag (index, summary, metadata.yaml) into a'
                    ' new directory, by default <bag>.reindexed next to it. The input is only '
                    'read, never changed. A corrupt chunk is skipped up to the next intact one, a'
                    ' damaged magic or header record alone where the framing allows; each skipped'
                    ' byte range is reported. The repaired metadata.yaml holds the message count '
                    'of every topic and the SHA-256 of the data file ("crane-sil bag info" checks'
                    ' both). Exit code 0: full recovery: nothing skipped, and every message and '
                    'chunk that the input claims (its metadata.yaml, a CRC-valid summary and its '
                    'chunk indexes, the rosbag2 record) recovered; a killed recording (cut short,'
                    ' no summary or footer) exits 0 when every chunk it completed was read: its '
                    'torn last chunk, which no record claims, is named but not counted as a loss.'
                    ' 1: partial (bytes skipped, or fewer messages or chunks than the input '
                    'claims). 2: refused input (not MCAP: no intact chunk anywhere; an existing '
                    '--out).')
    q.add_argument('bag', help='bag directory (or its .mcap, or a run directory); only read')
    q.add_argument('--out', type=Path, metavar='DIR',
                   help='the new bag directory (must not exist; default: <bag>.reindexed)')
    q.add_argument('--compression', choices=['none', 'lz4', 'zstd'], default='zstd',
                   help='chunk compression of the repaired file (default zstd)')
    q.set_defaults(func=_guard(_cmd_reindex))
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
