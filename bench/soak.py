#!/usr/bin/env python3
"""Real-time soak of the full graph with recording (not run in CI).

Runs ``crane-sil run SCENARIO --mode realtime --duration MINUTES*60 --no-analysis`` (default:
the operator cycle, 10 minutes), samples CPU and RSS of the launcher and every graph process
from ``/proc`` every ``--sample`` seconds, and afterwards reads the bag. Prints Markdown
tables: per minute the achieved rate, period p99, late and missed commands and the RSS of each
process; then RSS at the start, after the first minute and at the end with the growth (target:
< 5 % over 10 minutes, measured from the one-minute sample so start-up allocations do not
count, and also from the first sample).

    python bench/soak.py [--minutes 10] [--scenario operator_cycle] [--sample 5]
                         [--json FILE] [--keep DIR]
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import tempfile
from typing import Any

from _util import table
from graph_measure import launcher_children, ProcSampler
import numpy as np

__all__ = ['main', 'per_minute', 'rss_growth']


def per_minute(bag: Path) -> list[dict[str, Any]]:
    """Rate, period p99, late and missed commands per minute of graph time."""
    from crane_ros.bag.reader import read_bag
    from crane_ros.contract import names
    from crane_ros.metrics import command_timing

    data = read_bag(bag, [names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND])
    js, cmd = data[names.TOPIC_JOINT_STATES], data[names.TOPIC_EFFORT_COMMAND]
    st, lt = js.stamp.astype(np.int64), js.log_time.astype(np.int64)
    cs, cl = cmd.stamp.astype(np.int64), cmd.log_time.astype(np.int64)
    out = []
    minute = 60_000_000_000
    for m in range(int((st[-1] - st[0]) // minute) + 1):
        a, b = st[0] + m * minute, st[0] + (m + 1) * minute
        k = (st >= a) & (st < b)
        if k.sum() < 10 or st[-1] < b - minute // 2:
            continue   # nothing, or the last half-empty minute (the run's end)
        s, t = st[k], lt[k]
        ck = (cs >= a) & (cs < b)
        timing = command_timing(s, t, cs[ck], cl[ck])
        span = (t[-1] - t[0]) * 1e-9
        out.append({'minute': m + 1, 'states': int(k.sum()),
                    'rate_hz': (len(s) - 1) / span if span > 0 else float('nan'),
                    'period_p99_ms': float(np.percentile(np.diff(t) * 1e-6, 99)),
                    'late': timing.late, 'missed': timing.missed,
                    'late_pct': 100.0 * timing.late / max(timing.states - 1, 1),
                    't0': t[0] * 1e-9, 't1': t[-1] * 1e-9})
    return out


def rss_growth(sampler: ProcSampler, t_start: float,
               t_end: float = float('inf')) -> list[dict[str, Any]]:
    """Per process: RSS and RssAnon at the first sample after ``t_start``, +60 s, the end.

    The end is the last sample up to ``t_end`` (the last recorded state: a sample taken while
    the graph stops is not the run's, its nodes are being destroyed).
    """
    rows = []
    samples = [(t, s) for t, s in sampler.samples if t_start <= t <= t_end]
    if not samples:
        return rows
    # every process seen, each over its own samples: the graph's children exit before the
    # launcher's last sample (an intersection with it dropped them from the table)
    pids = sorted({pid for _, s in samples for pid in s})
    for pid in pids:
        if sum(1 for _, s in samples if pid in s) < 2:
            continue
        row: dict[str, Any] = {'process': f'{sampler.labels.get(pid, pid)} [{pid}]'}
        for key, idx in (('rss', 1), ('anon', 2)):
            series = [(t, s[pid][idx]) for t, s in samples if pid in s]
            first = series[0][1]
            after = next((r for t, r in series if t >= series[0][0] + 60), series[-1][1])
            last = series[-1][1]
            row.update({f'{key}_first': first, f'{key}_one_min': after, f'{key}_last': last,
                        f'{key}_max': max(r for _, r in series),
                        f'{key}_growth_pct': 100.0 * (last - after) / after,
                        f'{key}_growth_from_first_pct': 100.0 * (last - first) / first})
        rows.append(row)
    return rows


def _print_rss(growth: list[dict[str, Any]]) -> None:
    """The table of RSS growth per process (:func:`rss_growth`) and the verdict."""
    worst = max((g['rss_growth_pct'] for g in growth), default=float('nan'))
    worst_anon = max((g['anon_growth_pct'] for g in growth), default=float('nan'))
    rows = [f"| {g['process']} | {g['rss_first']:.1f} | {g['rss_one_min']:.1f} | "
            f"{g['rss_last']:.1f} | {g['rss_max']:.1f} | {g['rss_growth_pct']:+.2f} % | "
            f"{g['rss_growth_from_first_pct']:+.2f} % | {g['anon_first']:.1f} / "
            f"{g['anon_one_min']:.1f} / {g['anon_last']:.1f} | {g['anon_growth_pct']:+.2f} % |"
            for g in growth]
    print(table(['process', 'RSS start [MiB]', 'after 1 min', 'end', 'max',
                 'RSS growth from 1 min (target < 5 %)', 'from start',
                 'RssAnon start / 1 min / end [MiB]', 'RssAnon growth from 1 min'], rows))
    print(f'\nworst growth from the one-minute sample: RSS {worst:+.2f} % '
          f'({"met" if worst < 5 else "NOT met"}), RssAnon {worst_anon:+.2f} % (RSS includes '
          "the middleware's shared-memory pages as they are touched)")


def main(argv: list[str] | None = None) -> int:
    """Run the soak and print the tables."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--minutes', type=float, default=10.0)
    ap.add_argument('--scenario', default='operator_cycle')
    ap.add_argument('--sample', type=float, default=5.0, help='/proc sampling period [s]')
    ap.add_argument('--json', type=Path)
    ap.add_argument('--keep', type=Path, help='keep the run directory under DIR')
    args = ap.parse_args(argv)
    seconds = args.minutes * 60.0
    tmp = Path(tempfile.mkdtemp(prefix='crane_soak_'))
    out_dir = args.keep or tmp
    argv_run = [str(Path(sys.executable).parent / 'crane-sil'), 'run', args.scenario,
                '--mode', 'realtime', '--duration', str(seconds), '--no-analysis',
                '--out', str(out_dir), '--progress', 'plain']
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    load0 = os.getloadavg()
    log_path = tmp / 'soak.log'
    with open(log_path, 'wb') as log:
        proc = subprocess.Popen(argv_run, env=env, stdout=log, stderr=subprocess.STDOUT)
        sampler = ProcSampler(lambda: [proc.pid, *launcher_children(proc.pid)],
                              period=args.sample).start()
        try:
            code = proc.wait(timeout=seconds * 3 + 300)
        except (subprocess.TimeoutExpired, KeyboardInterrupt):
            proc.send_signal(signal.SIGINT)
            code = proc.wait(timeout=60)
        finally:
            sampler.stop()
    runs = sorted(p for p in Path(out_dir).glob(f'{args.scenario}-*/') if p.is_dir())
    if not runs or not (runs[-1] / 'bag' / 'metadata.yaml').is_file():
        print(log_path.read_text(errors='replace')[-3000:], file=sys.stderr)
        print(f'soak: the run failed (exit {code}); RSS from the /proc samples (from 5 s '
              f'after the first; load average now {os.getloadavg()[0]:.2f}):\n')
        first = next((t for t, s in sampler.samples if len(s) > 1), 0.0)
        _print_rss(rss_growth(sampler, first + 5.0))
        return 1
    minutes = per_minute(runs[-1] / 'bag')
    t_start = minutes[0]['t0'] if minutes else 0.0
    growth = rss_growth(sampler, t_start, minutes[-1]['t1'] if minutes else float('inf'))
    by_minute = []
    for m in minutes:
        snap = min(sampler.samples, key=lambda s: abs(s[0] - m['t1']))[1]
        rss = ', '.join(f'{sampler.labels.get(pid, pid).split()[0]} {v[1]:.0f}'
                        for pid, v in sorted(snap.items()))
        by_minute.append(f"| {m['minute']} | {m['rate_hz']:.1f} | {m['period_p99_ms']:.3f} | "
                         f"{m['late']} ({m['late_pct']:.3f} %) | {m['missed']} | {rss} |")
    load1 = os.getloadavg()
    print(f'Soak: {args.scenario}, real time, recording, {args.minutes:g} min ({os.cpu_count()} '
          f'cores; load average before {load0[0]:.2f}, after {load1[0]:.2f}; exit {code})\n')
    print(table(['minute', 'rate [Hz]', 'period p99 [ms]', 'late commands', 'missed',
                 'RSS [MiB] per process'], by_minute))
    print()
    _print_rss(growth)
    if args.json:
        args.json.write_text(json.dumps({'minutes': minutes, 'rss': growth,
                                         'load': [load0, load1], 'exit_code': code,
                                         'labels': sampler.labels,
                                         'samples': sampler.samples},
                                        indent=1, default=str))
    if args.keep is None:
        shutil.rmtree(tmp, ignore_errors=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
