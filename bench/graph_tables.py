"""Markdown tables of bench_graph.py: real time, lock-step, before/after, the target table."""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import math
from typing import Any

from _util import table
from echo_graph import DEFAULT_LAYOUT
import numpy as np

__all__ = [
    'BEFORE_LAYOUT',
    'SIL_LAYOUT',
    'compare_table',
    'full_only_table',
    'lockstep_table',
    'realtime_table',
    'target_table',
]

#: main's layout before local delivery: three processes, every edge over DDS.
BEFORE_LAYOUT = 'plant,controller;fuzzy_tuner,disturbance;recorder'
#: the SIL case: the controller (and its tuner) in a process of its own, over DDS.
SIL_LAYOUT = 'plant,disturbance,recorder,scene;controller,fuzzy_tuner'


def _ok(value: float, target: float, higher: bool = True) -> str:
    good = value >= target if higher else value <= target
    return 'yes' if good else '**no**'


def realtime_table(rt: dict[str, Any], seconds: float) -> str:
    """Markdown tables of a real-time run."""
    total = sum(p['cpu_pct'] for p in rt['procs'].values())
    graph_only = sum(p['cpu_pct'] for k, p in rt['procs'].items()
                     if not k.startswith('crane-sil'))
    rows = [
        f"| mean rate (states / wall s) | {rt['rate_hz']:.1f} Hz | >= 999 Hz | "
        f"{_ok(rt['rate_hz'], 999.0)} |",
        f"| period p50 / p99 / max | {rt['period_p50_ms']:.3f} / {rt['period_p99_ms']:.3f} / "
        f"{rt['period_max_ms']:.1f} ms | p99 <= 1.1 ms | {_ok(rt['period_p99_ms'], 1.1, False)} |",
        f"| skipped plant steps (stamp gaps) | {rt['steps_skipped']} in {rt['stamp_gaps']} gaps "
        f"of {rt['steps']} | - | - |",
        f"| state-to-command latency p50 / p99 / max | {rt['latency_p50_ms']:.3f} / "
        f"{rt['latency_p99_ms']:.3f} / {rt['latency_max_ms']:.1f} ms | - | - |",
        f"| late commands (bag) | {rt['late']} ({rt['late_pct']:.3f} %) | <= 0.1 % | "
        f"{_ok(rt['late_pct'], 0.1, False)} |",
        f"| missed commands (bag) | {rt['missed']} ({rt['missed_pct']:.3f} %) | - | - |",
        f"| plant's late-command counter | {rt['plant'].get('late_commands', '?')} of "
        f"{rt['plant'].get('steps', '?')} steps | - | - |",
        f"| publish period at the plant p50 / p99 / max | {rt['plant'].get('period_p50_us', '?')}"
        f" / {rt['plant'].get('period_p99_us', '?')} / {rt['plant'].get('period_max_us', '?')} "
        f"us | - | - |",
        f'| total CPU, graph + launcher | {total / 100:.2f} cores | <= 1.2 cores | '
        f'{_ok(total / 100, 1.2, False)} |',
        f'| total CPU, graph only | {graph_only / 100:.2f} cores | - | - |',
    ]
    out = [table([f'real-time graph, recording, {seconds:g} s', 'measured', 'target', 'met'],
                 rows), '']
    prows = [f"| {k} | {p['cpu_pct']:.1f} | {p['rss_first']:.0f} | {p['rss_last']:.0f} | "
             f"{p['rss_max']:.0f} | {p['anon_first']:.0f} / {p['anon_last']:.0f} |"
             for k, p in rt['procs'].items()]
    out.append(table(['process (real time)', 'CPU [% core]', 'RSS first [MiB]',
                      'RSS last [MiB]', 'RSS max [MiB]', 'RssAnon first / last [MiB]'], prows))
    return '\n'.join(out)


def _cpu_per_step(st: dict[str, Any]) -> str:
    """'name CPU% (us/step)' per process."""
    parts = []
    for k, p in st['procs'].items():
        us = p['cpu_pct'] / 100 * 1e6 / st['rate_hz'] if st['rate_hz'] > 0 else math.nan
        parts.append(f"{k.split(' [')[0]} {p['cpu_pct']:.0f} % ({us:.0f} us)")
    return ', '.join(parts)


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _span(values: Sequence[float]) -> str:
    if len(values) < 2:
        return ''
    return f' ({min(values):.0f}-{max(values):.0f})'


def lockstep_table(reps: Sequence[dict[str, Any]], seconds: float, layout: str) -> str:
    """Markdown tables of the lock-step comparison: medians over repeats (range in brackets).

    Each repeat ran the full graph, the echo graph and the pure loop one after the other.
    """
    full = [r['full']['rate_hz'] for r in reps]
    echo = [r['echo']['rate_hz'] for r in reps]
    pure_names = list(reps[0]['pure'])
    f_med, e_med = _median(full), _median(echo)
    rows = [
        f'| full graph, recording (crane-sil run --mode lockstep) | {f_med:.0f}{_span(full)} | '
        f'{f_med / 1000:.2f} | >= 2000 | {_ok(f_med, 2000.0)} |',
        f'| (a) bare rclpy echo graph, same layout/topics/recorder, no maths | '
        f'{e_med:.0f}{_span(echo)} | {e_med / 1000:.2f} | - | - |',
    ]
    for name in pure_names:
        vals = [r['pure'][name] for r in reps]
        m = _median(vals)
        rows.append(f'| (b) pure Python loop, no ROS: {name} | {m:.0f}{_span(vals)} | '
                    f'{m / 1000:.2f} | - | - |')
    ratio_e = _median([r['full']['rate_hz'] / r['echo']['rate_hz'] for r in reps])
    rows.append(f'| ratio full / echo (cost of the maths and node logic) | {ratio_e:.2f} | - | '
                f'>= 0.75 | {_ok(ratio_e, 0.75)} |')
    ratio_p = _median([r['full']['rate_hz'] / r['pure'][pure_names[0]] for r in reps])
    rows.append(f'| ratio full / pure ({pure_names[0]}; cost of ROS) | {ratio_p:.3f} | - | - '
                f'| - |')
    text = table([f'lock-step, {seconds:g} s graph time, layout `{layout}`, '
                  f'{len(reps)} repeat(s)', 'steps/s', 'RTF', 'target', 'met'], rows)
    extra = []
    mid = sorted(reps, key=lambda r: r['full']['rate_hz'])[len(reps) // 2]
    for label, st in (('full graph', mid['full']), ('echo graph', mid['echo'])):
        extra.append(f"| {label} | {st['period_p50_ms']:.3f} | {st['period_p99_ms']:.3f} | "
                     f"{st['latency_p50_ms']:.3f} | {st['latency_p99_ms']:.3f} | "
                     f"{st['steps_skipped']} | {_cpu_per_step(st)} |")
    head = ['lock-step detail (median repeat)', 'step p50 [ms]', 'step p99 [ms]',
            'state->cmd p50 [ms]', 'p99 [ms]', 'unrecorded steps',
            'CPU [% core] (CPU per step) per process']
    text += '\n\n' + table(head, extra)
    return text


#: main's layout before local delivery: three processes, every edge over DDS.

def _cpu_us(st: dict[str, Any]) -> float:
    """CPU per step of all processes (launcher included) [us]."""
    total = sum(p['cpu_pct'] for p in st['procs'].values())
    return total / 100 * 1e6 / st['rate_hz'] if st['rate_hz'] > 0 else math.nan


def compare_table(reps: Sequence[dict[str, Any]], rt: dict[str, Any],
                  args: argparse.Namespace) -> str:
    """Markdown before/after tables (medians over repeats, range in brackets)."""
    def col(key: str, f: Callable[[dict[str, Any]], float]) -> list[float]:
        return [f(r[key]) for r in reps]
    def lat(key: str, q: str) -> str:
        return f"{_median(col(key, lambda s: s[f'latency_{q}_ms'])):.3f}"
    pure = [r['pure'] for r in reps]
    rate_b, rate_a = col('before', lambda s: s['rate_hz']), col('after', lambda s: s['rate_hz'])
    echo = col('echo', lambda s: s['rate_hz'])
    ratio_b = [r['before']['rate_hz'] / r['pure'] for r in reps]
    ratio_a = [r['after']['rate_hz'] / r['pure'] for r in reps]
    after_layout = args.after_layout or 'default'
    rows = [
        f'| full graph, recording [steps/s] | {_median(rate_b):.0f}{_span(rate_b)} | '
        f'{_median(rate_a):.0f}{_span(rate_a)} | - |',
        f'| full / pure loop (same repeat) | {_median(ratio_b):.3f} | {_median(ratio_a):.3f} | '
        '- |',
        f"| CPU per step, all processes [us] | {_median(col('before', _cpu_us)):.0f} | "
        f"{_median(col('after', _cpu_us)):.0f} | - |",
        f'| state -> command p50 / p99 [ms] | {lat("before", "p50")} / {lat("before", "p99")} | '
        f'{lat("after", "p50")} / {lat("after", "p99")} | - |',
        f'| (a) echo graph (`{DEFAULT_LAYOUT}`), no maths [steps/s] | '
        f'{_median(echo):.0f}{_span(echo)} | - | - |',
        f'| (b) pure loop: plant + afbhsmc + tuner [steps/s] | {_median(pure):.0f}{_span(pure)} | '
        f'(same) | - |',
    ]
    out = [table([f'lock-step, {args.lockstep_seconds:g} s, {len(reps)} repeat(s)',
                  f'before (`{BEFORE_LAYOUT}`, DDS)', f'after (`{after_layout}`)', 'target'],
                 rows)]
    mid = sorted(reps, key=lambda r: r['after']['rate_hz'])[len(reps) // 2]
    out.append(table(['lock-step CPU (median repeat)', 'per process [% core] (CPU per step)'],
                     [f"| before | {_cpu_per_step(mid['before'])} |",
                      f"| after | {_cpu_per_step(mid['after'])} |"]))
    if rt:
        def cores(st: dict[str, Any]) -> float:
            return sum(p['cpu_pct'] for p in st['procs'].values()) / 100
        b, a = rt['before'], rt['after']
        rrows = [
            f"| rate [Hz] | {b['rate_hz']:.1f} | {a['rate_hz']:.1f} | >= 999 "
            f"{_ok(a['rate_hz'], 999.0)} |",
            f"| period p99 / max [ms] | {b['period_p99_ms']:.3f} / {b['period_max_ms']:.1f} | "
            f"{a['period_p99_ms']:.3f} / {a['period_max_ms']:.1f} | p99 <= 1.1 "
            f"{_ok(a['period_p99_ms'], 1.1, False)} |",
            f"| late commands (bag) | {b['late_pct']:.3f} % | {a['late_pct']:.3f} % | <= 0.1 % "
            f"{_ok(a['late_pct'], 0.1, False)} |",
            f"| state -> command p99 [ms] | {b['latency_p99_ms']:.3f} | "
            f"{a['latency_p99_ms']:.3f} | <= 0.5 {_ok(a['latency_p99_ms'], 0.5, False)} |",
            f"| plant's late-command counter | {b['plant'].get('late_commands', '?')} | "
            f"{a['plant'].get('late_commands', '?')} | - |",
            f'| CPU, graph + launcher [cores] | {cores(b):.2f} | {cores(a):.2f} | <= 1.0 '
            f'{_ok(cores(a), 1.0, False)} |',
        ]
        out.append(table([f'real time, {args.realtime_seconds:g} s, recording', 'before',
                          'after', 'target'], rrows))
        out.append(table(['real-time CPU', 'per process [% core]'],
                         [f'| before | {_cpu_per_step(b)} |', f'| after | {_cpu_per_step(a)} |']))
    return '\n\n'.join(out)


def full_only_table(reps: Sequence[dict[str, Any]]) -> str:
    """One row per lock-step run of the full graph (``--full-only``)."""
    rows = [f"| {i} | {r['full']['rate_hz']:.0f} | {r['full']['period_p50_ms']:.3f} | "
            f"{r['full']['period_p99_ms']:.2f} | {r['full']['steps_skipped']} | "
            f"{_cpu_per_step(r['full'])} |" for i, r in enumerate(reps)]
    return table(['lock-step run', 'steps/s', 'step p50 [ms]', 'step p99 [ms]',
                  'unrecorded steps', 'CPU [% core] (CPU per step) per process'], rows)



def _cores(st: dict[str, Any]) -> float:
    """CPU of all sampled processes (launcher included) [cores]."""
    return sum(p['cpu_pct'] for p in st['procs'].values()) / 100


def _cell(value: float, fmt: str, target: float | None, higher: bool) -> tuple[str, str]:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return '-', '-'
    return format(value, fmt), '-' if target is None else _ok(value, target, higher)


#: (label, key of the condition's results, value function, format, quiet target, busy
#: target, higher is better)
_TARGETS: tuple[tuple[str, str, Callable[[dict[str, Any]], float], str, float | None,
                      float | None, bool], ...] = (
    ('real time: rate, recorder log times [Hz]', 'rt', lambda s: s['rate_hz'], '.1f',
     999.0, 990.0, True),
    ('real time: period p99 (log times) [ms]', 'rt', lambda s: s['period_p99_ms'], '.3f',
     1.1, 2.0, False),
    ('real time: late commands [%]', 'rt', lambda s: s['late_pct'], '.3f', 0.1, 1.0, False),
    ('real time: state -> command latency p99 [ms]', 'rt', lambda s: s['latency_p99_ms'],
     '.3f', 0.5, None, False),
    ('real time: CPU, graph + launcher [cores]', 'rt', _cores, '.2f', 1.0, None, False),
    ('real time, controller in its own process (SIL): late commands [%]', 'sil',
     lambda s: s['late_pct'], '.3f', 1.0, 3.0, False),
    ('real time, SIL: period p99 [ms]', 'sil', lambda s: s['period_p99_ms'], '.3f', None,
     None, False),
    ('lock-step, full graph with recording [steps/s]', 'full', lambda s: s['rate_hz'], '.0f',
     None, None, True),
    # no target: the pure loop is compiled, so the share is the graph's message cost alone
    ('lock-step, full graph / pure loop (same condition) [%]', 'ratio', lambda s: s['pct'],
     '.1f', None, None, True),
    ('(beside) pure loop: plant + afbhsmc + tuner [steps/s]', 'pure', lambda s: s['rate'],
     '.0f', None, None, True),
    ('(beside) echo graph, no maths [steps/s]', 'echo', lambda s: s['rate_hz'], '.0f', None,
     None, True),
    ('(beside) bare thread, 1 ms deadlines, no ROS: wake p99 [ms]', 'wake',
     lambda s: s['p99_ms'], '.3f', None, None, False),
    ('(beside) SIL floor, echo plant + echo controller over DDS, no maths: late [%]',
     'floor', lambda s: s['late_pct'], '.3f', None, None, False),
)


def target_table(res: dict[str, dict[str, Any]], seconds: float) -> str:
    """The target table: one row per figure, the quiet and the busy-core column.

    ``res[condition][key]`` holds the bag statistics of a run (``rt``, ``sil``, ``full``,
    ``echo``), ``pure`` ({'rate': steps/s}), ``ratio`` ({'pct': full / pure [%]}) and
    ``wake`` (:func:`graph_measure.bare_wake`), ``floor`` (:func:`sil_floor.run_floor`);
    conditions ``quiet`` and ``busy`` (one ``while True`` process beside the graph).
    """
    rows = []
    for label, key, fn, fmt, t_quiet, t_busy, higher in _TARGETS:
        cells = []
        for cond, target in (('quiet', t_quiet), ('busy', t_busy)):
            entry = res.get(cond, {}).get(key)
            value, met = _cell(fn(entry), fmt, target, higher) if entry else ('-', '-')
            tgt = '-' if target is None else f"{'>=' if higher else '<='} {target:g}"
            cells += [value, tgt, met]
        rows.append(f"| {label} | {' | '.join(cells)} |")
    rows.append('| RSS growth over 10 min, every process | bench/soak.py | < 5 % | - '
                '| - | - | - |')
    loads = ', '.join(f"{c} {res[c].get('load', (math.nan,))[0]:.2f}" for c in res)
    return table([f'targets ({seconds:g} s real time; load average at the start: '
                  f'{loads})', 'quiet', 'target', 'met', 'one core busy', 'target', 'met'],
                 rows)
