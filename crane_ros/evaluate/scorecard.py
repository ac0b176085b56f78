"""The scorecard of an evaluation: pass criteria, ``scorecard.md``, ``.csv`` and ``.png``.

Input: the rows of ``results.csv`` (:func:`crane_ros.sweep.runner.run_cases` with
:func:`crane_ros.evaluate.figures.score_case`) and the battery. Each row is judged against
its case's criteria (:func:`judge`); the summary per controller gives the cases passed, the
median yardstick ratio and the worst swing.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import csv
import dataclasses
import math
from pathlib import Path
import statistics
from typing import Any

import numpy as np

from crane_ros.evaluate.battery import Battery, CRITERIA
from crane_ros.evaluate.figures import SCORE_COLUMNS

__all__ = ['Judged', 'judge', 'scorecard_csv', 'scorecard_markdown', 'scorecard_plot',
           'summary', 'write_scorecard']


@dataclasses.dataclass(frozen=True)
class Judged:
    """One row (case x controller) with its verdict: ``failed`` criteria, empty: passed."""

    case: str
    controller: str
    status: str
    row: Mapping[str, str]
    failed: tuple[str, ...]

    @property
    def passed(self) -> bool:
        """Whether every criterion of the case holds."""
        return not self.failed

    def f(self, key: str) -> float:
        """Figure ``key`` as a float (NaN: empty or not a number)."""
        return _num(self.row.get(key, ''))


def _num(v: Any) -> float:
    try:
        return float(v) if v not in ('', None) else math.nan
    except (TypeError, ValueError):
        return math.nan


def judge(rows: Sequence[Mapping[str, str]], battery: Battery,
          controllers: Sequence[str] = ()) -> list[Judged]:
    """Each row against its case's criteria, in battery order then controller order.

    A criterion bounds its figure from above; a missing figure (NaN: the case faulted
    before it, or the axis never settled: inf) fails it. ``no_fault`` fails any status but
    ``ok``.
    """
    crit = {c.name: c.criteria for c in battery.cases}
    order = {c.name: i for i, c in enumerate(battery.cases)}
    out = []
    for r in rows:
        name = r.get('battery_case', '')
        failed = []
        for key, limit in crit.get(name, {}).items():
            if key == 'no_fault':
                if limit and r.get('status') != 'ok':
                    failed.append(key)
                continue
            v = _num(r.get(CRITERIA[key][0], ''))
            if not v <= float(limit):
                failed.append(key)
        out.append(Judged(name, r.get('controller', ''), r.get('status', ''), r,
                          tuple(failed)))
    rank = {c: i for i, c in enumerate(controllers)}
    return sorted(out, key=lambda j: (order.get(j.case, len(order)),
                                      rank.get(j.controller, len(rank))))


def summary(judged: Sequence[Judged], controllers: Sequence[str]) -> list[dict[str, Any]]:
    """Per controller: cases, passed, faults, median yardstick ratio, worst swing (and its
    case), median CPU per step p99."""
    out = []
    for ctl in controllers:
        mine = [j for j in judged if j.controller == ctl]
        ratios = [j.f('yardstick_ratio') for j in mine if not math.isnan(j.f('yardstick_ratio'))]
        swings = [(j.f('swing_max_deg'), j.case) for j in mine
                  if math.isfinite(j.f('swing_max_deg'))]
        cpu = [j.f('cpu_p99_us') for j in mine if math.isfinite(j.f('cpu_p99_us'))]
        worst = max(swings) if swings else (math.nan, '')
        out.append({'controller': ctl, 'cases': len(mine),
                    'passed': sum(j.passed for j in mine),
                    'faults': sum(j.status != 'ok' for j in mine),
                    'median_ratio': statistics.median(ratios) if ratios else math.nan,
                    'worst_swing_deg': worst[0], 'worst_swing_case': worst[1],
                    'cpu_p99_us': statistics.median(cpu) if cpu else math.nan})
    return out


def _fmt(v: float, digits: int = 3) -> str:
    if math.isnan(v):
        return '-'
    if math.isinf(v):
        return 'never'
    return f'{v:.{digits}g}' if abs(v) < 1000 else f'{v:.0f}'


#: (column, header, digits) of the markdown table.
_TABLE = (
    ('settling_s', 'settling [s]', 3), ('yardstick_s', 'yardstick [s]', 3),
    ('yardstick_ratio', 'ratio', 3), ('overshoot_pct', 'overshoot [%]', 2),
    ('swing_max_deg', 'swing max [deg]', 3), ('swing_residual_deg', 'residual [deg]', 2),
    ('delta_max_mm', 'abs(delta) [mm]', 3), ('u_peak_pct', 'peak effort [%]', 3),
    ('saturation_s', 'saturated [s]', 2), ('energy_kj', 'energy [kJ]', 3),
    ('final_error_mm', 'final error [mm]', 2), ('cpu_p50_us', 'CPU p50 [us]', 3),
    ('cpu_p99_us', 'CPU p99 [us]', 3), ('fault_time_s', 'fault at [s]', 4),
)
#: criterion -> the column it judges, for marking failed cells.
_MARK = {key: col for key, (col, _) in CRITERIA.items()}


def scorecard_markdown(judged: Sequence[Judged], battery: Battery, controllers: Sequence[str],
                       info: Mapping[str, str]) -> str:
    """``scorecard.md``: summary, the table of every case and controller, the criteria."""
    lines = [f'# Scorecard: `{controllers[0]}` on the `{battery.name}` battery', '']
    lines += [f'- {k}: {v}' for k, v in info.items()] + ['']
    lines += ['## Summary', '',
              '| controller | cases passed | faults | median yardstick ratio | worst swing '
              '[deg] (case) | CPU per step p99 [us] (median) |', '|---|---|---|---|---|---|']
    for s in summary(judged, controllers):
        lines.append(f'| `{s["controller"]}` | {s["passed"]} / {s["cases"]} | {s["faults"]} | '
                     f'{_fmt(s["median_ratio"])} | {_fmt(s["worst_swing_deg"])} '
                     f'({s["worst_swing_case"] or "-"}) | {_fmt(s["cpu_p99_us"])} |')
    lines += ['', '## Cases', '',
              'Failed criteria are named in the verdict and their figures are in bold '
              '("never": did not settle; "-": no figure). Definitions: `docs/scorecard.md`.',
              '', '| case | controller | status | verdict | '
              + ' | '.join(h for _, h, _ in _TABLE) + ' |',
              '|---|---|---|---|' + '---|' * len(_TABLE)]
    for j in judged:
        bold = {_MARK[k] for k in j.failed}
        cells = []
        for col, _, dig in _TABLE:
            text = _fmt(j.f(col), dig)
            cells.append(f'**{text}**' if col in bold else text)
        verdict = 'pass' if j.passed else 'FAIL: ' + ', '.join(j.failed)
        status = j.status if j.status == 'ok' else f'`{j.status}`'
        lines.append(f'| {j.case} | `{j.controller}` | {status} | {verdict} | '
                     + ' | '.join(cells) + ' |')
    lines += ['', '## Criteria', '', '| case | ' + ' | '.join(CRITERIA) + ' |',
              '|---|' + '---|' * len(CRITERIA)]
    for c in battery.cases:
        lines.append(f'| {c.name} | ' + ' | '.join(
            ('yes' if c.criteria[k] else 'no') if k == 'no_fault' and k in c.criteria
            else (f'<= {c.criteria[k]:g}' if k in c.criteria else '-') for k in CRITERIA)
            + ' |')
    faults = [j for j in judged if j.status != 'ok']
    if faults:
        lines += ['', '## Faults', '', '| case | controller | fault |', '|---|---|---|']
        lines += [f'| {j.case} | `{j.controller}` | {str(j.row.get("fault", ""))[:160]} |'
                  for j in faults]
    lines += ['', '![scorecard](scorecard.png)', '']
    return '\n'.join(lines)


def scorecard_csv(judged: Sequence[Judged], path: Path) -> Path:
    """``scorecard.csv``: one row per case and controller, verdict first, then figures."""
    head = ['battery_case', 'controller', 'status', 'passed', 'failed_criteria',
            *SCORE_COLUMNS, 'fault', 'wall_s', 'bag']
    with open(path, 'w', newline='', encoding='utf-8') as f:
        w = csv.writer(f)
        w.writerow(head)
        for j in judged:
            w.writerow([j.case, j.controller, j.status, int(j.passed), ' '.join(j.failed),
                        *(j.row.get(k, '') for k in SCORE_COLUMNS),
                        j.row.get('fault', ''), j.row.get('wall_s', ''), j.row.get('bag', '')])
    return Path(path)


#: (column, label, criterion) of the plot's panels.
_PANELS = (
    ('yardstick_ratio', 'settling / yardstick', 'yardstick_ratio'),
    ('swing_max_deg', 'swing max [deg]', 'swing_max_deg'),
    ('overshoot_pct', 'overshoot [%]', 'overshoot_pct'),
    ('final_error_mm', 'final error [mm]', 'final_error_mm'),
    ('u_peak_pct', 'peak effort [% of limit]', 'u_peak_pct'),
    ('energy_kj', 'energy [kJ]', ''),
)


def scorecard_plot(judged: Sequence[Judged], battery: Battery, controllers: Sequence[str],
                   path: Path) -> Path:
    """``scorecard.png``: per figure a panel of grouped bars, per case the controllers side
    by side (the one evaluated first, drawn solid); a faulted case has an x instead of a bar,
    the battery's default criterion is a dashed line."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cases = [c.name for c in battery.cases]
    by = {(j.case, j.controller): j for j in judged}
    fig = Figure(figsize=(min(20.0, max(9.0, 0.3 * len(cases) * max(1, len(controllers))
                                        + 3)), 2.0 * len(_PANELS) + 1.2))
    FigureCanvasAgg(fig)
    axs = fig.subplots(len(_PANELS), 1, sharex=True)
    width = 0.8 / max(1, len(controllers))
    colors = ['#d62728', '#1f77b4', '#7f7f7f', '#2ca02c', '#9467bd', '#8c564b']
    x = np.arange(len(cases))
    for ax, (col, label, crit) in zip(np.atleast_1d(axs), _PANELS):
        for k, ctl in enumerate(controllers):
            vals, bad, never = [], [], []
            for c in cases:
                j = by.get((c, ctl))
                v = j.f(col) if j is not None else math.nan
                faulted = j is not None and j.status != 'ok'
                # a faulted case's figures stop at the fault: no bar, an x
                vals.append(v if math.isfinite(v) and not faulted else math.nan)
                bad.append(faulted)
                never.append(math.isinf(v) and not faulted)
            pos = x - 0.4 + width * (k + 0.5)
            ax.bar(pos, np.nan_to_num(vals, nan=0.0), width, color=colors[k % len(colors)],
                   alpha=1.0 if k == 0 else 0.55, label=ctl,
                   edgecolor='k' if k == 0 else 'none', linewidth=0.6)
            for p, v, b, inf in zip(pos, vals, bad, never):
                if b:
                    ax.plot([p], [0], 'kx', ms=7, mew=2)
                elif inf:
                    ax.text(p, 0, 'never', ha='center', va='bottom', fontsize=6,
                            rotation=90)
                elif math.isnan(v):
                    ax.text(p, 0, '-', ha='center', va='bottom', fontsize=7)
        limit = battery.criteria.get(crit) if crit else None
        if isinstance(limit, float):
            ax.axhline(limit, color='k', ls='--', lw=0.8)
        ax.set_ylabel(label, fontsize=8)
        ax.grid(True, axis='y', lw=0.3)
        ax.tick_params(labelsize=7)
    axs0 = np.atleast_1d(axs)
    axs0[0].legend(fontsize=7, ncol=len(controllers), loc='upper left')
    axs0[-1].set_xticks(x, cases, rotation=35, ha='right', fontsize=7)
    fig.suptitle(f'{battery.name} battery: {controllers[0]} (solid) beside '
                 f'{", ".join(controllers[1:]) or "no baseline"}; x: fault, dashed: '
                 'criterion', fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    fig.savefig(path, dpi=80)
    return Path(path)


def write_scorecard(rows: Sequence[Mapping[str, str]], battery: Battery,
                    controllers: Sequence[str], out_dir: Path,
                    info: Mapping[str, str]) -> tuple[list[Judged], list[Path]]:
    """Judge the rows and write ``scorecard.md``, ``scorecard.csv``, ``scorecard.png``."""
    out_dir = Path(out_dir)
    judged = judge(rows, battery, controllers)
    md = out_dir / 'scorecard.md'
    md.write_text(scorecard_markdown(judged, battery, controllers, info), encoding='utf-8')
    paths = [md, scorecard_csv(judged, out_dir / 'scorecard.csv'),
             scorecard_plot(judged, battery, controllers, out_dir / 'scorecard.png')]
    return judged, paths
