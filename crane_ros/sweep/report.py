"""Sweep summaries: ``summary.md`` (a table per varied key) and plots (no rclpy).

Per varied key, one row per value (numeric random keys: 4 equal-count bins) with the number
of cases, how many are not ``ok``, and mean / worst of the main figures over the ``ok``
cases. Plots (matplotlib Agg): box plots of the main figures per controller
(``boxplots.png``) and, when the grid varies two numeric keys, a heat map of their cell means
per controller (``heatmap_<figure>.png``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ['MAIN_FIGURES', 'boxplots', 'heatmap', 'summary_markdown', 'write_report']

#: (column, label, worst = max) of the figures the summary reports.
MAIN_FIGURES: tuple[tuple[str, str], ...] = (
    ('settling_max_s', 'settling (slowest axis) [s]'),
    ('overshoot_max_pct', 'overshoot (largest axis) [%]'),
    ('swing_max_deg', 'max spatial swing [deg]'),
    ('swing_residual_deg', 'residual swing [deg]'),
    ('delta_max_mm', 'max abs(delta) [mm]'),
    ('u_peak_max_pct', 'peak effort [% of u_max]'),
)
_U_MAX = (10e3, 15e3, 30e3)
_CONTROLLER = 'controller.type'


def _f(r: Mapping[str, Any], k: str) -> float:
    try:
        return float(r.get(k, '') or 'nan')
    except (TypeError, ValueError):
        return math.nan


def derived(r: Mapping[str, Any]) -> dict[str, float]:
    """The summary figures of one row (slowest settling, largest overshoot, effort in %).

    A settling time that is NaN for an axis that moved (never settled) counts as inf.
    """
    out: dict[str, float] = {}
    st = []
    for a in ('x', 'y', 'psi'):
        s = _f(r, f'settling_{a}_s')
        moved = math.isfinite(_f(r, f'overshoot_{a}_pct'))
        st.append(s if math.isfinite(s) else (math.inf if moved else math.nan))
    st_ok = [s for s in st if not math.isnan(s)]
    out['settling_max_s'] = max(st_ok) if st_ok else math.nan
    os_ = [v for v in (_f(r, f'overshoot_{a}_pct') for a in ('x', 'y', 'psi'))
           if math.isfinite(v)]
    out['overshoot_max_pct'] = max(os_) if os_ else math.nan
    for k in ('swing_max_deg', 'swing_residual_deg', 'delta_max_mm'):
        out[k] = _f(r, k)
    up = [_f(r, f'u_peak_{a}') / m * 100 for a, m in zip(('x', 'y', 'psi'), _U_MAX)]
    up = [v for v in up if math.isfinite(v)]
    out['u_peak_max_pct'] = max(up) if up else math.nan
    return out


def _fmt(v: float) -> str:
    if math.isnan(v):
        return '-'
    if math.isinf(v):
        return 'never'
    return f'{v:.3g}' if abs(v) < 1000 else f'{v:.0f}'


def _short(v: str) -> str:
    try:
        f = float(v)
    except ValueError:
        return v
    return str(int(f)) if f.is_integer() and abs(f) < 1e12 and '.' not in v else f'{f:.4g}'


def _stats(values: Sequence[float]) -> tuple[float, float]:
    """Mean over finite values and worst (max, inf included)."""
    fin = [v for v in values if math.isfinite(v)]
    vals = [v for v in values if not math.isnan(v)]
    return (float(np.mean(fin)) if fin else math.nan, max(vals) if vals else math.nan)


def _groups(rows: Sequence[Mapping[str, str]], key: str, numeric_bins: bool
            ) -> list[tuple[str, list[Mapping[str, str]]]]:
    vals = [r.get(key, '') for r in rows]
    nums = []
    for v in vals:
        try:
            nums.append(float(v))
        except ValueError:
            nums = []
            break
    distinct = sorted(set(vals), key=lambda v: (float(v) if nums else 0, v))
    if not (numeric_bins and nums and len(distinct) > 6):
        return [(v, [r for r in rows if r.get(key, '') == v]) for v in distinct]
    edges = np.quantile(nums, [0.0, 0.25, 0.5, 0.75, 1.0])
    out = []
    for i in range(4):
        lo, hi = edges[i], edges[i + 1]
        sel = [r for r, x in zip(rows, nums)
               if (lo <= x < hi) or (i == 3 and x == hi)]
        out.append((f'[{lo:.4g}, {hi:.4g}{"]" if i == 3 else ")"}', sel))
    return out


def summary_markdown(rows: Sequence[Mapping[str, str]], varied: Sequence[str],
                     random_keys: Sequence[str] = (), title: str = 'sweep') -> str:
    """The summary: overall counts, per-status counts, then a table per varied key."""
    n = len(rows)
    status: dict[str, int] = {}
    for r in rows:
        status[r.get('status', '?')] = status.get(r.get('status', '?'), 0) + 1
    lines = [f'# Sweep `{title}`: summary', '',
             f'{n} cases; status: ' + ', '.join(f'`{k}` {v}' for k, v in sorted(status.items())),
             '', 'Mean / worst over the `ok` cases of each group (worst = largest; '
             '"never": an axis did not settle within the run). Not ok = faulted or raised '
             '(their rows: `results.csv`).', '']
    head = '| value | cases | not ok | ' + ' | '.join(lab for _, lab in MAIN_FIGURES) + ' |'
    sep = '|---|---|---|' + '---|' * len(MAIN_FIGURES)

    def table(groups: list[tuple[str, list[Mapping[str, str]]]]) -> list[str]:
        out = [head, sep]
        for label, group in groups:
            ok = [derived(r) for r in group if r.get('status') == 'ok']
            cells = []
            for col, _ in MAIN_FIGURES:
                mean, worst = _stats([d[col] for d in ok])
                cells.append(f'{_fmt(mean)} / {_fmt(worst)}')
            bad = sum(1 for r in group if r.get('status') != 'ok')
            out.append(f'| {label} | {len(group)} | {bad} | ' + ' | '.join(cells) + ' |')
        return [*out, '']
    draws = sorted({tuple(r.get(k, '') for k in random_keys) for r in rows})
    for key in varied:
        if key in random_keys and len(random_keys) > 1 and len(draws) <= 12:
            continue    # few joint draws: one table of the draws below
        lines += [f'## `{key}`', '', *table(_groups(rows, key, key in random_keys))]
    if len(random_keys) > 1 and len(draws) <= 12:
        lines += ['## Random draws (' + ', '.join(f'`{k}`' for k in random_keys) + ')', '',
                  *table([(', '.join(_short(v) for v in d),
                           [r for r in rows if tuple(r.get(k, '') for k in random_keys) == d])
                          for d in draws])]
    faults = [r for r in rows if r.get('status') != 'ok']
    if faults:
        lines += ['## Cases not ok', '', '| case | status | ' + ' | '.join(varied) + ' | fault |',
                  '|---|---|' + '---|' * len(varied) + '---|']
        for r in faults[:50]:
            lines.append(f'| {r.get("case")} | `{r.get("status")}` | '
                         + ' | '.join(str(r.get(k, '')) for k in varied)
                         + f' | {str(r.get("fault", ""))[:120]} |')
        if len(faults) > 50:
            lines.append(f'| ... {len(faults) - 50} more | | ' + '| ' * len(varied) + '|')
        lines.append('')
    return '\n'.join(lines)


def _figure(w: float, h: float) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    return fig


def boxplots(rows: Sequence[Mapping[str, str]], path: Path, title: str = '') -> Path | None:
    """Box plots of the main figures per controller (``ok`` cases; one box if not varied)."""
    ok = [r for r in rows if r.get('status') == 'ok']
    if not ok:
        return None
    ctls = sorted({r.get(_CONTROLLER, '') or 'all' for r in ok})
    fig = _figure(4.2 * 3, 3.4 * 2)
    axs = fig.subplots(2, 3).ravel()
    for ax, (col, label) in zip(axs, MAIN_FIGURES):
        data, ticks = [], []
        for c in ctls:
            vals = [derived(r)[col] for r in ok if (r.get(_CONTROLLER, '') or 'all') == c]
            data.append([v for v in vals if math.isfinite(v)] or [math.nan])
            never = sum(1 for v in vals if math.isinf(v))
            ticks.append(c + (f'\n({never} never)' if never else ''))
        ax.boxplot(data, showmeans=True)
        ax.set_xticks(range(1, len(ctls) + 1), ticks, fontsize=8)
        ax.set_title(label, fontsize=9)
        ax.grid(True, axis='y', lw=0.3)
    bad = len(rows) - len(ok)
    fig.suptitle(f'{title}: {len(ok)} ok cases, per controller (never: did not settle)'
                 + (f' ({bad} not ok, not shown)' if bad else ''), fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=80)
    return Path(path)


def heatmap(rows: Sequence[Mapping[str, str]], kx: str, ky: str, col: str, label: str,
            path: Path, title: str = '') -> Path | None:
    """Cell means of ``col`` over the grid ``kx`` x ``ky`` (one panel per controller).

    Cells with a case that is not ok are hatched and show the count of such cases.
    """
    try:
        xs = sorted({float(r[kx]) for r in rows})
        ys = sorted({float(r[ky]) for r in rows})
    except (KeyError, ValueError):
        return None
    ctls = sorted({r.get(_CONTROLLER, '') or 'all' for r in rows})
    fig = _figure(4.0 * len(ctls) + 1.0, 3.6)
    axs = np.atleast_1d(fig.subplots(1, len(ctls)))
    grids = []
    for c in ctls:
        g = np.full((len(ys), len(xs)), math.nan)
        bad = np.zeros((len(ys), len(xs)), int)
        for i, y in enumerate(ys):
            for j, x in enumerate(xs):
                cell = [r for r in rows if (r.get(_CONTROLLER, '') or 'all') == c
                        and float(r[kx]) == x and float(r[ky]) == y]
                vals = [derived(r)[col] for r in cell if r.get('status') == 'ok']
                vals = [v for v in vals if math.isfinite(v)]
                g[i, j] = float(np.mean(vals)) if vals else math.nan
                bad[i, j] = sum(1 for r in cell if r.get('status') != 'ok')
        grids.append((g, bad))
    finite = [v for g, _ in grids for v in g.ravel() if math.isfinite(v)]
    vmin, vmax = (min(finite), max(finite)) if finite else (0.0, 1.0)
    im = None
    for ax, c, (g, bad) in zip(axs, ctls, grids):
        im = ax.imshow(g, origin='lower', aspect='auto', cmap='viridis', vmin=vmin, vmax=vmax)
        for i in range(len(ys)):
            for j in range(len(xs)):
                txt = _fmt(g[i, j]) + (f'\n{bad[i, j]} not ok' if bad[i, j] else '')
                ax.text(j, i, txt, ha='center', va='center', fontsize=8,
                        color='w' if not math.isfinite(g[i, j]) or g[i, j] < (vmin + vmax) / 2
                        else 'k')
        ax.set_xticks(range(len(xs)), [f'{v:.4g}' for v in xs], fontsize=8)
        ax.set_yticks(range(len(ys)), [f'{v:.4g}' for v in ys], fontsize=8)
        ax.set_xlabel(kx, fontsize=8)
        ax.set_title(c, fontsize=9)
    axs[0].set_ylabel(ky, fontsize=8)
    fig.subplots_adjust(left=0.08, right=0.86, bottom=0.18, top=0.85, wspace=0.25)
    if im is not None:
        fig.colorbar(im, ax=list(axs), label=label)
    fig.suptitle(f'{title}: mean {label} over the ok cases of each cell', fontsize=10)
    fig.savefig(path, dpi=80)
    return Path(path)


def write_report(rows: Sequence[Mapping[str, str]], out_dir: Path, grid_keys: Sequence[str],
                 random_keys: Sequence[str], title: str = 'sweep') -> list[Path]:
    """Write ``summary.md``, ``boxplots.png`` and the heat maps; returns the paths."""
    out_dir = Path(out_dir)
    varied = [*grid_keys, *random_keys]
    md = summary_markdown(rows, varied, random_keys, title)
    written = []
    box = boxplots(rows, out_dir / 'boxplots.png', title)
    numeric = []
    for k in grid_keys:
        try:
            {float(r[k]) for r in rows}
            numeric.append(k)
        except (KeyError, ValueError):
            pass
    maps = []
    if len(numeric) >= 2:
        for col, label in (MAIN_FIGURES[2], MAIN_FIGURES[0]):
            p = heatmap(rows, numeric[0], numeric[1], col, label,
                        out_dir / f'heatmap_{col}.png', title)
            if p is not None:
                maps.append(p)
    pics = ([box] if box else []) + maps
    if pics:
        md += '\n## Plots\n\n' + '\n\n'.join(f'![{p.stem}]({p.name})' for p in pics) + '\n'
    (out_dir / 'summary.md').write_text(md, encoding='utf-8')
    written.append(out_dir / 'summary.md')
    return written + pics
