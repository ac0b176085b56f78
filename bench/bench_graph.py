#!/usr/bin/env python3
"""Benchmark of the whole node graph: real time and lock-step, recording on.

Real time: ``crane-sil run SCENARIO --mode realtime`` for ``--realtime-seconds`` of graph time;
from the bag (log time = receive time in the recorder, stamps = plant step times): achieved
rate, period p50/p99/max, stamp gaps (skipped plant steps), state-to-command latency p50/p99,
late/missed commands (:func:`crane_ros.metrics.command_timing`) and the plant's own late
counter; from ``/proc`` (sampled every 0.5 s): CPU [% of one core] and RSS per process of the
launcher and its children, over the window of recorded states.

Lock-step, in the same invocation and one after the other (the same load): the full graph
with recording; (a) a bare rclpy echo graph with the same layout, topics, types and QoS and
the real recorder, no maths (``echo_graph.py``); (b) the plant + controller (+ tuner) loop
in pure Python without ROS (:func:`crane_ros.control.simulate.simulate`). Steps/s of both graphs
come from the bags (states over the log-time span, the first second left out).

Modes (Markdown tables on stdout):

* default: the real-time table and the lock-step comparison;
* ``--targets``: the target table of docs/performance.md, quiet and with one busy core (this
  script starts a ``while True`` loop process at normal priority for the second column), with
  the pure loop's and the echo graph's speed beside;
* ``--compare``: before/after local delivery (lock-step and real time).

    python bench/bench_graph.py [--realtime-seconds 60] [--lockstep-seconds 20]
                                [--targets | --compare] [--repeat N]
                                [--skip-realtime] [--skip-lockstep] [--json FILE]

Modules: ``graph_measure`` (/proc, bags, busy core), ``echo_graph``, ``graph_runs``,
``graph_tables`` (siblings of this file; ``python bench/bench_graph.py`` puts this folder on
``sys.path``).
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import sys
import tempfile
from typing import Any

from echo_graph import DEFAULT_LAYOUT, run_echo
from graph_measure import machine_load
from graph_runs import compare_runs, pure_loop, run_graph, SCHED_ENV, target_runs
from graph_tables import (
    full_only_table,
    lockstep_table,
    realtime_table,
    target_table,
)

__all__ = ['main', 'parse_args']


def parse_args(argv: list[str]) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--realtime-seconds', type=float, default=60.0)
    ap.add_argument('--lockstep-seconds', type=float, default=20.0)
    ap.add_argument('--repeat', type=int, default=1,
                    help='repeats (lock-step: full, echo, pure in turn; --compare: '
                    'alternating runs); medians are reported')
    ap.add_argument('--layout', default=None,
                    help="process layout of both graphs (default: the launcher's for the full "
                    f'graph, {DEFAULT_LAYOUT!r} for the echo graph, which has no local delivery)')
    ap.add_argument('--skip-realtime', action='store_true')
    ap.add_argument('--skip-lockstep', action='store_true')
    ap.add_argument('--full-only', action='store_true',
                    help='lock-step: the full graph only, no echo graph or pure loop (A/B runs)')
    ap.add_argument('--scenario', default='paper_5_1_step')
    ap.add_argument('--priority', type=int, default=0,
                    help=f'{SCHED_ENV} for every node process (SCHED_FIFO; 0 = normal)')
    ap.add_argument('--json', type=Path, help='also write the raw numbers here')
    ap.add_argument('--targets', action='store_true',
                    help='the target table: quiet and one busy core, in one run')
    ap.add_argument('--compare', action='store_true',
                    help='before/after local delivery in one run (lock-step and real time)')
    ap.add_argument('--base', type=Path,
                    help='--compare: checkout of the code before (run with PYTHONPATH); '
                    'default: this code with CRANE_LOCAL_DELIVERY=0')
    ap.add_argument('--after-layout', help='--compare: layout of "after" (default: the '
                    "launcher's default layout)")
    return ap.parse_args(argv)


def _lockstep(args: argparse.Namespace, tmp: Path) -> tuple[list[dict[str, Any]], str]:
    reps = []
    for i in range(max(args.repeat, 1)):
        sub = tmp / f'ls{i}'
        full = run_graph('lockstep', args.lockstep_seconds, sub, args.scenario,
                         layout=args.layout, priority=args.priority)
        if args.full_only:
            reps.append({'full': full})
            continue
        echo = run_echo(full['wall_s'], sub, args.layout or DEFAULT_LAYOUT, args.priority)
        pure = pure_loop(min(args.lockstep_seconds, 5.0))
        reps.append({'full': full, 'echo': echo, 'pure': pure})
    text = (full_only_table(reps) if args.full_only else
            lockstep_table(reps, args.lockstep_seconds, args.layout or 'default'))
    return reps, text


def _run(args: argparse.Namespace, tmp: Path, results: dict[str, Any]) -> list[str]:
    """The runs the options ask for; their tables."""
    if args.targets:
        results['targets'] = target_runs(args, tmp)
        return [target_table(results['targets'], args.realtime_seconds)]
    texts = []
    if args.compare:
        results['compare'], text = compare_runs(args, tmp)
        return [text]
    if not args.skip_realtime:
        rt = run_graph('realtime', args.realtime_seconds, tmp / 'rt', args.scenario,
                       layout=args.layout, priority=args.priority)
        results['realtime'] = rt
        texts.append(realtime_table(rt, args.realtime_seconds))
    if not args.skip_lockstep:
        results['lockstep'], text = _lockstep(args, tmp)
        texts.append(text)
    return texts


def _strip(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items()}
    if isinstance(d, tuple):
        return list(d)
    return d


def main(argv: list[str] | None = None) -> int:
    """Run the graph benchmarks and print the tables."""
    args = parse_args(list(sys.argv[1:] if argv is None else argv))
    results: dict[str, Any] = {'load_before': machine_load(), 'layout': args.layout,
                               'priority': args.priority}
    with tempfile.TemporaryDirectory(prefix='crane_bench_graph_') as d:
        texts = _run(args, Path(d), results)
    results['load_after'] = machine_load()
    la, lb = results['load_before'], results['load_after']
    sched = (f'{SCHED_ENV}={args.priority} (SCHED_FIFO)' if args.priority else
             'normal scheduling')
    latency = os.environ.get('CRANE_CPU_DMA_LATENCY', '').strip()   # held by each real-time run
    if latency:
        sched += f'; CPU wake-up latency request CRANE_CPU_DMA_LATENCY={latency} us'
    print(f'Graph benchmark ({os.cpu_count()} cores; {sched}; load average before '
          f'{la[0]:.2f}, after {lb[0]:.2f})\n')
    print('\n\n'.join(texts))
    if args.json:
        args.json.write_text(json.dumps(_strip(results), indent=1, default=str))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
