#!/usr/bin/env python3
"""Benchmark of ``crane-sil sweep``: cases/s in one process, on the local process
pool and on a Dask ``LocalCluster``, and the cost per case.

The same ``--cases`` cases (the paper's 5.1 move cut to ``--duration`` s, BHSMC / AFBHSMC /
LQR in turn, distinct seeds) run three ways, one after the other (the same load):

* serial: :func:`crane_ros.sweep.engine.run_case` in a loop in this process;
* pool: :func:`crane_ros.sweep.runner.run_cases` on a process pool of ``--workers``;
* dask: the same on ``distributed.LocalCluster(n_workers=--workers, processes=True)``
  (cluster start-up timed separately).

Per way: wall time, cases/s, the mean wall time of one case inside its worker, and the
overhead per case (``wall x workers / cases - mean case time``: scheduling, pickling, CSV).

    python bench/bench_sweep.py [--cases 12] [--duration 2.0] [--workers 2] [--repeat 2]
"""

from __future__ import annotations

import argparse
import io
import os
from pathlib import Path
import tempfile
import time

from _util import table

from crane_ros.sweep import engine, runner
from crane_ros.sweep import spec as sp

HERE = Path(__file__).resolve().parent


def _cases(n: int, duration: float) -> tuple[list[sp.Case], list[str]]:
    s = sp.parse_spec({'base': 'paper_5_1_step', 'duration': duration,
                       'vary': {'controller.type': ['bhsmc', 'afbhsmc', 'lqr'],
                                'seed': list(range(1, (n + 2) // 3 + 1))}})
    return sp.expand(s)[:n], s.varied


def _row(name: str, wall: float, n: int, workers: int, case_s: list[float],
         sim_s: float) -> str:
    mean = sum(case_s) / len(case_s)
    overhead = wall * workers / n - mean
    return (f'| {name} | {workers} | {n} | {wall:.2f} | {n / wall:.3f} | {mean:.3f} | '
            f'{overhead:+.3f} | {sim_s / mean:.2f} |')


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--cases', type=int, default=12)
    ap.add_argument('--duration', type=float, default=2.0, help='graph seconds per case')
    ap.add_argument('--workers', type=int, default=2)
    ap.add_argument('--skip-dask', action='store_true')
    ap.add_argument('--repeat', type=int, default=1, help='interleaved repetitions')
    args = ap.parse_args(argv)
    cases, varied = _cases(args.cases, args.duration)
    n = len(cases)
    rows = []
    load0 = os.getloadavg()[0]

    startup = None
    for rep in range(args.repeat):   # interleaved: the load drifts between the ways
        tag = f' #{rep + 1}' if args.repeat > 1 else ''
        t = time.perf_counter()
        serial = [engine.run_case(c.doc) for c in cases]
        rows.append(_row('serial (one process)' + tag, time.perf_counter() - t, n, 1,
                         [r.wall_s for r in serial], args.duration))
        with tempfile.TemporaryDirectory() as tmp:
            t = time.perf_counter()
            res = runner.run_cases(cases, varied, Path(tmp) / 'pool', workers=args.workers,
                                   stream=io.StringIO())
            rows.append(_row('local process pool' + tag, time.perf_counter() - t, n,
                             args.workers, [float(r['wall_s']) for r in res.rows],
                             args.duration))
            if args.skip_dask:
                continue
            import distributed
            t = time.perf_counter()
            with distributed.LocalCluster(n_workers=args.workers, threads_per_worker=1,
                                          processes=True, dashboard_address=None) as cl, \
                    distributed.Client(cl) as client:
                startup = time.perf_counter() - t
                t = time.perf_counter()
                res = runner.run_cases(cases, varied, Path(tmp) / 'dask', scheduler=client,
                                       stream=io.StringIO())
                rows.append(_row('Dask LocalCluster' + tag, time.perf_counter() - t, n,
                                 args.workers, [float(r['wall_s']) for r in res.rows],
                                 args.duration))
    print(f'Sweep benchmark: {n} cases of {args.duration:g} s (paper_5_1_step; bhsmc, '
          f'afbhsmc, lqr), {os.cpu_count()} cores, load average {load0:.2f} before, '
          f'{os.getloadavg()[0]:.2f} after'
          + (f'; Dask LocalCluster start-up {startup:.2f} s (not in its wall time)'
             if startup is not None else '') + '\n')
    print(table(['executor', 'workers', 'cases', 'wall [s]', 'cases/s', 'case [s] (mean)',
                 'overhead/case [s]', 'x real time (per case)'], rows))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
