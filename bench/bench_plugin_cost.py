"""What a user's law may cost before real time degrades: plugins of 0-500 us a step, side by side.

One real-time ``crane-sil run`` per case, all in one invocation (the machine's speed varies
by the hour: compare the rows of one table), each case's law a plugin
(``bench/cost_law.py``: the built-in BHSMC plus a busy wait up to ``cost_us`` of CPU time a
step), in two layouts: the default (every node in one process, local delivery) and the SIL
layout (the controller in a process of its own, commands over DDS). Columns: the plant's
rate, its period p99, late and missed commands (the bag's definition,
``crane_ros.metrics.command_timing``) and the state -> command latency p99.

    python bench/bench_plugin_cost.py [--seconds 10] [--costs 0,50,200,500] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import sys
import tempfile
from typing import Any

from graph_measure import machine_load
from graph_runs import run_graph
from graph_tables import SIL_LAYOUT

LAW = str(Path(__file__).resolve().with_name('cost_law.py')) + ':CostLaw'
LAYOUTS = (('default', None), ('SIL', SIL_LAYOUT))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=10.0, help='real-time run length [s]')
    ap.add_argument('--costs', default='0,50,200,500',
                    help='CPU time of the law per step, comma-separated [us]')
    ap.add_argument('--json', type=Path, help='also write the figures as JSON')
    return ap.parse_args(argv)


def run_cases(args: argparse.Namespace, tmp: Path) -> list[dict[str, Any]]:
    rows = []
    for cost in [float(c) for c in args.costs.split(',') if c.strip()]:
        for name, layout in LAYOUTS:
            st = run_graph('realtime', args.seconds, tmp / f'{name}_{cost:g}',
                           'paper_5_1_step', layout=layout,
                           extra=['--controller', LAW, '--controller-param',
                                  f'cost_us={cost:g}'])
            rows.append({'cost_us': cost, 'layout': name, 'load': machine_load(), **st})
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    out = ['| law cost [us] | layout | rate [Hz] | period p99 [ms] | late [%] | missed [%] '
           '| latency p99 [ms] | load |', '|---|---|---|---|---|---|---|---|']
    for r in rows:
        out.append(f"| {r['cost_us']:g} | {r['layout']} | {r['rate_hz']:.0f} | "
                   f"{r['period_p99_ms']:.2f} | {r['late_pct']:.2f} | {r['missed_pct']:.2f} | "
                   f"{r['latency_p99_ms']:.2f} | {r['load'][0]:.1f} |")
    return '\n'.join(out)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    with tempfile.TemporaryDirectory(prefix='crane_plugin_cost_') as tmp:
        rows = run_cases(args, Path(tmp))
    print(table(rows))
    if args.json:
        args.json.write_text(json.dumps([{k: v for k, v in r.items() if k != 'window'}
                                         for r in rows], indent=1, default=str))
    return 0


if __name__ == '__main__':
    sys.exit(main())
