"""Benchmark: analysing a long bag (all topics at 1 kHz) with metrics, plots and CSV.

Writes a synthetic bag (``test/bag_synth.py``) of ``--seconds`` (default 100) and times
``analyze_bag`` with plots (target <= 5 s for 100 s), split into load, metrics and plots, and
optionally CSV export. Prints a Markdown table.

    python bench/bench_analysis.py [--seconds 100] [--csv]
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import tempfile
import time

from _util import load_test_helper

from crane_ros.analysis.plots import plot_runs
from crane_ros.analysis.report import _load, analyze_bag
from crane_ros.bag.reader import bag_info
from crane_ros.metrics import run_metrics

write_synthetic_bag = load_test_helper('bag_synth').write_synthetic_bag


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--seconds', type=float, default=100.0)
    ap.add_argument('--csv', action='store_true', help='also time the CSV export')
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as d:
        bag = Path(d) / 'long'
        t = time.perf_counter()
        write_synthetic_bag(bag, args.seconds)
        rows.append(('write synthetic bag (not part of the target)', time.perf_counter() - t))
        info = bag_info(bag)
        size_mb = info.mcap.stat().st_size / 1e6
        t = time.perf_counter()
        data = _load(bag)
        rows.append(('load (analysis topics)', time.perf_counter() - t))
        t = time.perf_counter()
        run_metrics(data)
        rows.append(('metrics', time.perf_counter() - t))
        t = time.perf_counter()
        plot_runs({'long': data}, Path(d) / 'plots_only')
        rows.append(('plots', time.perf_counter() - t))
        t = time.perf_counter()
        _, plots = analyze_bag(bag, Path(d) / 'plots')
        total = time.perf_counter() - t
        rows.append((f'**analyze_bag with {len(plots)} plots (target <= 5 s)**', total))
        if args.csv:
            t = time.perf_counter()
            analyze_bag(bag, None, Path(d) / 'csv')
            rows.append(('analyze_bag with CSV (all topics)', time.perf_counter() - t))
    print(f'Analysis of a {args.seconds:.0f} s bag: {info.message_count} messages, '
          f'{size_mb:.1f} MB\n')
    print('| step | time [s] |')
    print('|---|---|')
    for name, sec in rows:
        print(f'| {name} | {sec:.2f} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
