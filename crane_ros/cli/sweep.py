"""``crane-sil sweep``: parameter sweeps and Monte Carlo runs of a scenario.

``crane-sil sweep SPEC.yaml --out DIR [--workers N] [--scheduler tcp://HOST:PORT]
[--engine simulate|graph]`` expands the spec (:mod:`crane_ros.sweep.spec`), refuses it before
anything runs if a case would be refused (exit 2, naming the key), runs the cases on a local
process pool or an existing Dask cluster, appends one row per case to ``DIR/results.csv``
(resumable: the same ``--out`` skips finished cases) and writes ``DIR/summary.md`` and plots.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Any

__all__ = ['add_runner_options', 'register', 'sweep_main']

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_SIGINT = 0, 1, 2, 130

#: ``crane-sil sweep --help``: what the command does, for its users (the module docstring is
#: for readers of the code).
DESCRIPTION = (
    'Run a parameter sweep or Monte Carlo study of a scenario. The spec (YAML, examples in '
    'config/sweeps/) is expanded into cases and checked before anything runs: a case that '
    'would be refused stops the sweep with exit code 2, naming the key. The cases run on a '
    'local process pool, or on an existing Dask cluster with --scheduler. Each finished case '
    'appends a row to DIR/results.csv; a rerun with the same --out skips the finished cases. '
    'At the end DIR/summary.md and plots are written.')


def register(sub: Any) -> None:
    """Add the ``sweep`` sub-command to ``crane-sil``."""
    p = sub.add_parser('sweep', help='parameter sweep / Monte Carlo study of a scenario',
                       description=DESCRIPTION)
    p.add_argument('spec', type=Path, help='sweep spec (YAML; see config/sweeps/)')
    p.add_argument('--out', type=Path, required=True, metavar='DIR',
                   help='results directory (rerun with the same DIR to resume)')
    p.add_argument('--engine', choices=('simulate', 'graph'), default='simulate',
                   help='simulate: pure closed loop (default); graph: lock-step SIL graphs '
                        'with recording, bags kept per case')
    add_runner_options(p)
    p.add_argument('--dry-run', action='store_true',
                   help='expand and check the cases, list them, run nothing')
    p.set_defaults(func=sweep_main)


def sweep_main(args: argparse.Namespace) -> int:
    """Run ``crane-sil sweep``; returns the exit code."""
    from crane_ros.sweep.report import write_report
    from crane_ros.sweep.runner import run_cases
    from crane_ros.sweep.spec import expand, load_spec, SweepError

    say = sys.stderr
    if args.workers is not None and args.workers < 1:
        say.write('crane-sil sweep: error: --workers must be >= 1\n')
        return EXIT_USAGE
    try:
        spec = load_spec(args.spec)
        cases = expand(spec, args.engine)
    except SweepError as exc:
        where = f'{exc.key}: ' if exc.key else ''   # the file itself: its path says it
        say.write(f'crane-sil sweep: error: {args.spec}: {where}{exc.reason}\n')
        return EXIT_USAGE
    grid_keys = [k for k, _ in spec.grid]
    random_keys = [k for k, _, _ in spec.random]
    say.write(f'crane-sil sweep: {spec.name}: {len(cases)} cases ({args.engine} engine; '
              f'grid {" x ".join(str(len(v)) for _, v in spec.grid) or "-"}, '
              f'{spec.n_random or "no"} random draws) -> {args.out}\n')
    if args.dry_run:
        for c in cases:
            print(c.case_id, ' '.join(f'{k}={v!r}' for k, v in c.values.items()))
        return EXIT_OK
    if args.scheduler:
        try:
            import distributed  # noqa: F401
        except ImportError:
            say.write("crane-sil sweep: error: --scheduler needs dask.distributed: pip install "
                      "'crane_ros[cluster]'\n")
            return EXIT_USAGE
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / 'spec.yaml').write_text(args.spec.read_text(encoding='utf-8'),
                                        encoding='utf-8')
    tty = None if args.progress == 'auto' else args.progress == 'bar'
    try:
        res = run_cases(cases, spec.varied, args.out, engine=args.engine,
                        workers=args.workers, scheduler=args.scheduler, tty=tty,
                        timeout=args.timeout)
    except (ValueError, OSError) as exc:
        say.write(f'crane-sil sweep: error: {exc}\n')
        return EXIT_USAGE
    paths = write_report(res.rows, args.out, grid_keys, random_keys, spec.name)
    bad = sum(1 for r in res.rows if r.get('status') != 'ok')
    say.write(f'crane-sil sweep: {len(res.rows)}/{res.total} cases in {res.results_csv} '
              f'({res.ran} run now in {res.wall_s:.1f} s, {res.skipped} skipped, {bad} not ok)'
              f'; {", ".join(str(p) for p in paths)}\n')
    if res.interrupted:
        say.write(f'crane-sil sweep: interrupted; rerun the same command to finish the '
                  f'{res.total - len(res.rows)} remaining cases\n')
        return EXIT_SIGINT
    return EXIT_FAILED if res.broken else EXIT_OK


def add_runner_options(p: argparse.ArgumentParser) -> None:
    """The options of the case runner that ``sweep`` and ``evaluate`` share: local workers or
    a Dask cluster, the graph engine's time limit, the progress display."""
    p.add_argument('--workers', type=int, metavar='N',
                   help='local parallel cases (default: CPU count; graph: 1)')
    p.add_argument('--scheduler', metavar='ADDRESS',
                   help='run on an existing Dask cluster, e.g. tcp://10.0.0.5:8786 '
                        "(needs the 'cluster' extra)")
    p.add_argument('--timeout', type=float, metavar='S',
                   help='graph engine: wall-clock limit per case [s]')
    p.add_argument('--progress', choices=('auto', 'bar', 'plain'), default='auto',
                   help='progress display (auto: a bar on a terminal)')
