#!/usr/bin/env python3
"""The SIL layout in real time, before/after: A/B runs alternating in one invocation.

The controller under test (with its tuner) in a process of its own, over DDS:
``plant,disturbance,recorder,scene;controller,fuzzy_tuner``. Each case is a ``crane-sil run
SCENARIO --mode realtime --keep-going`` (recording on; ``--keep-going`` so a run that falls
behind is measured to its end instead of stopping at its 21st command time-out); the cases
alternate, ``--repeat`` rounds, so a slow minute of a shared machine hits every case alike.

Cases: ``before`` (the code at ``--base``, a checkout run with ``PYTHONPATH``; the runs then
start from a neutral working directory), ``after`` (this code), and with ``--decimation N``
``after, decimation N`` (this code with ``reference_decimation`` and ``surfaces_decimation`` N,
through the scenario's ``parameters:``), and with ``--env-case LABEL:VAR=VALUE,...`` this code
with those environment variables (e.g. ``shm:CRANE_DDS_TRANSPORT=shm``). Per run, from the
bag (``graph_measure.bag_stats``: recorder log times): rate, late and missed commands and
the share answered on time (a controller that skips stale states turns late answers into
missed ones: compare the three together), state -> command latency p50/p99,
period p99; from ``/proc``: CPU per process; from the logs: the plant's late counter, the
controller's skipped states, nominal-lambda1 fallbacks and control-law fault.

    python bench/bench_sil.py --base /tmp/base [--seconds 20] [--repeat 2]
                              [--decimation 10] [--env-case LABEL:VAR=VALUE,...]
                              [--busy] [--json FILE] [--keep DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path
import re
import statistics
import tempfile
from typing import Any

from graph_measure import (
    busy_core,
    machine_load,
)
from graph_runs import run_graph
from graph_tables import SIL_LAYOUT

__all__ = ['main']

_FIGURES = (('rate [Hz]', 'rate_hz', '.1f'), ('late commands [%]', 'late_pct', '.2f'),
            ('missed commands (states not answered) [%]', 'missed_pct', '.2f'),
            ('on time (answered before the next state) [%]', 'on_time_pct', '.2f'),
            ('state -> command p50 [ms]', 'latency_p50_ms', '.3f'),
            ('state -> command p99 [ms]', 'latency_p99_ms', '.2f'),
            ('period p99 [ms]', 'period_p99_ms', '.2f'),
            ('CPU, plant process [% core]', 'cpu_plant', '.1f'),
            ('CPU, controller process [% core]', 'cpu_controller', '.1f'),
            ('CPU, launcher [% core]', 'cpu_launcher', '.1f'),
            ('controller: skipped states', 'skipped_states', '.0f'),
            ('controller: nominal lambda1', 'nominal_fallbacks', '.0f'),
            ('controller: control-law fault', 'fault', 's'))


def _scenario_with(tmp: Path, scenario: str, decimation: int) -> str:
    """A copy of the shipped scenario with both controller decimations set."""
    import yaml

    from crane_ros.runconfig.paths import config_dir
    src = config_dir() / 'scenarios' / f'{scenario}.yaml'
    data = yaml.safe_load(src.read_text())
    params = data.setdefault('parameters', {})
    params.setdefault('crane_controller', {}).update(
        reference_decimation=decimation, surfaces_decimation=decimation)
    path = tmp / f'{scenario}_decimation_{decimation}.yaml'
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return str(path)


def _log_counters(run_dir: Path) -> dict[str, Any]:
    """The controller's closing counters (its process's log)."""
    out: dict[str, Any] = {'skipped_states': float('nan'), 'nominal_fallbacks': float('nan'),
                           'fault': '?'}
    for log in (run_dir / 'logs').glob('*.log'):
        m = re.search(r'\[crane_controller\] (.*)', log.read_text(errors='replace'))
        if m:
            vals = dict(re.findall(r'(\w+)=(\S+)', m.group(1)))
            out['skipped_states'] = float(vals.get('skipped_states', 'nan'))
            out['nominal_fallbacks'] = float(vals.get('nominal_fallbacks', 'nan'))
            out['fault'] = vals.get('fault', '?')
    return out


def _cpu(procs: dict[str, dict[str, float]]) -> dict[str, float]:
    """CPU [% core] of the plant process, the controller process and the launcher."""
    out = dict.fromkeys(('cpu_plant', 'cpu_controller', 'cpu_launcher'), float('nan'))
    for label, p in procs.items():
        if label.startswith('crane-sil'):
            out['cpu_launcher'] = p['cpu_pct']
        elif 'plant' in label:
            out['cpu_plant'] = p['cpu_pct']
        elif 'controller' in label:
            out['cpu_controller'] = p['cpu_pct']
    return out


def _env_case(spec: str) -> tuple[str, dict[str, str]]:
    """``LABEL:VAR=VALUE[,VAR=VALUE...]`` -> (label, environment additions)."""
    label, sep, assignments = spec.partition(':')
    env = dict(a.split('=', 1) for a in assignments.split(',') if '=' in a)
    if not sep or not label or not env:
        raise SystemExit(f'--env-case: expected LABEL:VAR=VALUE[,VAR=VALUE], got {spec!r}')
    return label, env


def _one(case: str, args: argparse.Namespace, tmp: Path, scenarios: dict[str, str],
         env_cases: dict[str, dict[str, str]]) -> dict[str, Any]:
    env = {'PYTHONPATH': str(args.base)} if case == 'before' else dict(env_cases.get(case, {}))
    st = run_graph('realtime', args.seconds, tmp, scenarios[case], layout=SIL_LAYOUT,
                   extra=('--keep-going',), env_extra=env, cpu_tail_s=1.0)
    st.update(_cpu(st['procs']))
    # a controller that skips stale states leaves them unanswered (missed), not late
    st['on_time_pct'] = 100.0 - st['late_pct'] - st['missed_pct']
    st.update(_log_counters(Path(st['run_dir'])))
    st['load'] = machine_load()[0]
    return st


def _cell(values: list[Any], fmt: str) -> str:
    if fmt == 's':
        return ', '.join(str(v) for v in values)
    nums = [float(v) for v in values]
    med = statistics.median(nums)
    if len(nums) == 1:
        return format(med, fmt)
    return f'{format(med, fmt)} ({format(min(nums), fmt)}-{format(max(nums), fmt)})'


def _table(runs: dict[str, list[dict[str, Any]]], args: argparse.Namespace) -> str:
    cases = list(runs)
    lines = [f'| SIL layout, real time, {args.seconds:g} s, median (range) of {args.repeat} | '
             + ' | '.join(cases) + ' |', '|---' * (len(cases) + 1) + '|']
    for label, key, fmt in _FIGURES:
        lines.append(f'| {label} | ' + ' | '.join(
            _cell([r[key] for r in runs[c]], fmt) for c in cases) + ' |')
    lines.append('| load average (1 min) after each run | ' + ' | '.join(
        ', '.join(f"{r['load']:.1f}" for r in runs[c]) for c in cases) + ' |')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run the A/B cases alternating; print the table."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--base', type=Path, help='checkout of the code before (PYTHONPATH)')
    ap.add_argument('--seconds', type=float, default=20.0)
    ap.add_argument('--repeat', type=int, default=1)
    ap.add_argument('--scenario', default='paper_5_1_step')
    ap.add_argument('--decimation', type=int, default=0,
                    help='also run "after" with reference/surfaces decimation N')
    ap.add_argument('--env-case', action='append', default=[], metavar='LABEL:VAR=VALUE,...',
                    help='also run this code with these environment variables (repeatable), '
                         'e.g. "shm:CRANE_DDS_TRANSPORT=shm"')
    ap.add_argument('--busy', action='store_true', help="one 'while True' core busy beside")
    ap.add_argument('--json', type=Path)
    ap.add_argument('--keep', type=Path, help='keep the run directories here (else a temp dir)')
    args = ap.parse_args(argv)
    if args.keep:
        args.keep.mkdir(parents=True, exist_ok=True)
    with (contextlib.nullcontext(str(args.keep.resolve())) if args.keep
          else tempfile.TemporaryDirectory(prefix='crane_bench_sil_')) as d:
        tmp = Path(d)
        scenarios = {'after': args.scenario}
        if args.base:
            scenarios = {'before': args.scenario, **scenarios}
            os.chdir(tmp)   # the checkout's crane_ros, not the one of the current directory
        if args.decimation > 1:
            scenarios[f'after, decimation {args.decimation}'] = _scenario_with(
                tmp, args.scenario, args.decimation)
        env_cases = dict(_env_case(spec) for spec in args.env_case)
        scenarios.update(dict.fromkeys(env_cases, args.scenario))
        load0 = machine_load()[0]
        runs: dict[str, list[dict[str, Any]]] = {c: [] for c in scenarios}
        with busy_core(1) if args.busy else contextlib.nullcontext():
            for i in range(max(args.repeat, 1)):
                for n, case in enumerate(scenarios):
                    runs[case].append(_one(case, args, tmp / f'{i}_{n}', scenarios,
                                          env_cases))
    extra = 'one core busy' if args.busy else 'no extra load'
    print(f'SIL benchmark ({os.cpu_count()} cores; {extra}; load average before {load0:.2f}, '
          f'after {machine_load()[0]:.2f})\n')
    print(_table(runs, args))
    if args.json:
        args.json.write_text(json.dumps(runs, indent=1, default=str))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
