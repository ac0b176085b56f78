"""``crane-sil evaluate``: score a controller on a battery of cases beside the baselines.

``crane-sil evaluate --controller X [--battery standard | FILE.yaml] [--against bhsmc,lqr]
[--out DIR] [--workers N] [--scheduler ADDRESS] [--engine simulate|graph]`` runs every case
of the battery (:mod:`crane_ros.evaluate.battery`) with X and with each baseline (the same
documents, seeds and draws), on the sweep's local pool or a Dask cluster, and writes
``DIR/results.csv`` (resumable), ``DIR/scorecard.md``, ``scorecard.csv`` and
``scorecard.png``. Exit 0 when evaluated (failed cases are results), 1 when the evaluation
itself broke (a case could not be computed, a worker died), 2 for refused input.
"""

from __future__ import annotations

import argparse
import datetime
from pathlib import Path
import re
import sys
from typing import Any

from crane_ros.cli.controller_args import parse_controller_params
from crane_ros.cli.sweep import add_runner_options

__all__ = ['evaluate_main', 'register']

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_SIGINT = 0, 1, 2, 130

#: ``crane-sil evaluate --help``: what the command does, for its users (the module docstring is
#: for readers of the code).
DESCRIPTION = (
    'Score controller X on a battery of cases beside the baselines. Every case of the battery '
    '(a shipped name from config/batteries/ or a file) runs with X and with each baseline: '
    'the same documents, seeds and draws, on a local process pool or an existing Dask '
    'cluster with --scheduler. Written to DIR: results.csv (a rerun with the same --out '
    'skips the finished cases), scorecard.md, scorecard.csv and scorecard.png. Exit code 0 '
    'when evaluated (failed cases are results), 1 when the evaluation itself broke (a case '
    'could not be computed, a worker died), 2 for refused input.')


def register(sub: Any) -> None:
    """Add the ``evaluate`` sub-command to ``crane-sil``."""
    p = sub.add_parser('evaluate', help='scorecard of a controller on a battery of cases, '
                                        'beside the baselines',
                       description=DESCRIPTION)
    p.add_argument('--controller', required=True, metavar='X',
                   help='the controller to evaluate: a name (bhsmc, afbhsmc, lqr) or a '
                        'plugin spec, put into each case as controller.type')
    p.add_argument('--controller-param', action='append', default=[], metavar='KEY=VALUE',
                   help='a parameter of the evaluated controller (controller.params; the '
                        'value is read as YAML: 2.5, true, [1, 2]); repeat for several')
    p.add_argument('--battery', default='standard', metavar='NAME|FILE',
                   help='shipped battery name (config/batteries/) or a battery file '
                        '(default: standard)')
    p.add_argument('--against', default='bhsmc,lqr', metavar='A,B',
                   help="baselines, comma separated (default: bhsmc,lqr; '' for none)")
    p.add_argument('--out', type=Path, metavar='DIR',
                   help='output directory (default: runs/scorecard-<battery>-<controller>-'
                        '<UTC time>; rerun with the same DIR to resume)')
    p.add_argument('--engine', choices=('simulate', 'graph'), default='simulate',
                   help='simulate: pure closed loop (default); graph: every case as a '
                        'lock-step SIL graph with its bag kept')
    add_runner_options(p)
    p.set_defaults(func=evaluate_main)


def _controllers(args: argparse.Namespace) -> list[str]:
    ctl = args.controller.strip()
    if not ctl:
        raise ValueError('--controller: empty')
    against = [a.strip() for a in args.against.split(',') if a.strip()]
    return [ctl, *[a for i, a in enumerate(against) if a != ctl and a not in against[:i]]]


def _slug(text: str) -> str:
    return re.sub(r'[^A-Za-z0-9_.-]+', '_', text).strip('_')[-40:] or 'controller'


def evaluate_main(args: argparse.Namespace) -> int:
    """Run ``crane-sil evaluate``; returns the exit code."""
    from crane_ros.evaluate.battery import BatteryError, expand_battery, load_battery

    say = sys.stderr
    try:
        if args.workers is not None and args.workers < 1:
            raise ValueError('--workers must be >= 1')
        controllers = _controllers(args)
        params = parse_controller_params(args.controller_param)
        battery = load_battery(args.battery)
        cases = expand_battery(battery, controllers, params, args.engine)
    except (ValueError, BatteryError) as exc:
        say.write(f'crane-sil evaluate: error: {exc}\n')
        return EXIT_USAGE
    if args.scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            say.write("crane-sil evaluate: error: --scheduler needs dask.distributed: pip "
                      "install 'crane_ros[cluster]'\n")
            return EXIT_USAGE
    out = args.out
    if out is None:
        stamp = datetime.datetime.now(datetime.timezone.utc).strftime('%Y%m%dT%H%M%SZ')
        out = Path('runs') / f'scorecard-{battery.name}-{_slug(controllers[0])}-{stamp}'
    say.write(f'crane-sil evaluate: {controllers[0]} against {", ".join(controllers[1:]) or "-"}'
              f' on the {battery.name} battery: {len(battery.cases)} cases x '
              f'{len(controllers)} controllers ({args.engine} engine) -> {out}\n')
    return _run(args, battery, controllers, cases, out)


def _run(args: argparse.Namespace, battery: Any, controllers: list[str], cases: list[Any],
         out: Path) -> int:
    from crane_ros.evaluate.figures import score_case, SCORE_COLUMNS
    from crane_ros.evaluate.scorecard import summary, write_scorecard
    from crane_ros.sweep.runner import run_cases

    say = sys.stderr
    tty = None if args.progress == 'auto' else args.progress == 'bar'
    try:
        out.mkdir(parents=True, exist_ok=True)
        res = run_cases(cases, ['battery_case', 'controller'], out, engine=args.engine,
                        workers=args.workers, scheduler=args.scheduler, tty=tty,
                        timeout=args.timeout, case_fn=score_case,
                        metric_columns=SCORE_COLUMNS, label='evaluate')
    except (ValueError, OSError) as exc:
        say.write(f'crane-sil evaluate: error: {exc}\n')
        return EXIT_USAGE
    info = {'battery': f'`{battery.name}` ({battery.source}), {len(battery.cases)} cases',
            'engine': args.engine, 'baselines': ', '.join(f'`{c}`' for c in controllers[1:])
            or 'none', 'controller parameters': ', '.join(
                f'{k}={v!r}' for k, v in (cases[0].doc['controller'].get('params') or {}
                                          ).items()) or 'none',
            'wall time': f'{res.wall_s:.1f} s for {res.ran} runs ({res.skipped} resumed)'}
    try:
        judged, paths = write_scorecard(res.rows, battery, controllers, out, info)
    except (OSError, ValueError) as exc:
        say.write(f'crane-sil evaluate: error: the scorecard failed: {exc}\n')
        return EXIT_FAILED
    for s in summary(judged, controllers):
        say.write(f'crane-sil evaluate: {s["controller"]}: {s["passed"]}/{s["cases"]} cases '
                  f'passed, {s["faults"]} faults, median yardstick ratio '
                  f'{s["median_ratio"]:.3g}, worst swing {s["worst_swing_deg"]:.3g} deg '
                  f'({s["worst_swing_case"] or "-"})\n')
    say.write(f'crane-sil evaluate: {", ".join(str(p) for p in paths)}\n')
    if res.interrupted:
        say.write('crane-sil evaluate: interrupted; rerun the same command (same --out) to '
                  'finish\n')
        return EXIT_SIGINT
    errors = [r for r in res.rows if r.get('status') == 'error']
    for r in errors:
        say.write(f'crane-sil evaluate: error: {r.get("battery_case")} / '
                  f'{r.get("controller")} could not be evaluated: {r.get("fault")}\n')
    return EXIT_FAILED if res.broken or errors or len(res.rows) < res.total else EXIT_OK
