"""PNG plots of crane runs in the paper's figure types (matplotlib Agg, no pyplot state).

``states`` (Figs 6, 10, 13: actuated states vs reference and setpoint, swing angles, delta),
``inputs`` (Fig 7), ``phase`` (Figs 8, 11: sliding-surface phase portrait s2 over s1 per axis),
``norms`` (Figs 9, 14: Manhattan norms of s1, s2, S) and ``disturbance`` (Fig 12). With several
runs every figure overlays them (the paper's BHSMC vs AFBHSMC style). Long signals are reduced
to a min/max envelope per pixel column, which keeps chattering visible.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import math
from pathlib import Path
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from crane_ros import names
from crane_ros.metrics import manhattan_norms, SURFACES, surfaces_array

__all__ = ['FIGURES', 'decimate', 'plot_runs']

#: Figure name -> one-line description.
FIGURES = {
    'states': 'actuated states vs reference, swing angles and delta',
    'inputs': 'control inputs',
    'phase': 'sliding-surface phase portrait (s2 over s1, per axis)',
    'norms': 'Manhattan norms of s1, s2 and S',
    'disturbance': 'disturbance inputs',
}

_AXIS_LABEL = {'trolley_x': 'x [m]', 'bridge_y': 'y [m]', 'drum_psi': 'psi [rad]'}
_INPUT_LABEL = {'trolley_x': 'u_t [N]', 'bridge_y': 'u_b [N]', 'drum_psi': 'u_d [N m]'}
_DIST_LABEL = {'trolley_x': 'd_t [N]', 'bridge_y': 'd_b [N]', 'drum_psi': 'd_d [N m]'}
_MAX_POINTS = 4000


def decimate(t: np.ndarray, y: np.ndarray, max_points: int = _MAX_POINTS
             ) -> tuple[np.ndarray, np.ndarray]:
    """Reduce ``(t, y)`` to at most ~``max_points`` samples keeping each bucket's min and max."""
    n = len(t)
    if n <= max_points:
        return t, y
    buckets = max_points // 2
    size = n // buckets
    m = buckets * size
    yb = y[:m].reshape(buckets, size)
    tb = t[:m].reshape(buckets, size)
    finite = np.where(np.isfinite(yb), yb, np.nan)
    with np.errstate(invalid='ignore'):
        imin = np.nanargmin(np.where(np.isnan(finite), np.inf, finite), axis=1)
        imax = np.nanargmax(np.where(np.isnan(finite), -np.inf, finite), axis=1)
    lo, hi = np.minimum(imin, imax), np.maximum(imin, imax)
    rows = np.arange(buckets)
    tt = np.column_stack([tb[rows, lo], tb[rows, hi]]).ravel()
    yy = np.column_stack([yb[rows, lo], yb[rows, hi]]).ravel()
    return np.concatenate([tt, t[m:]]), np.concatenate([yy, y[m:]])


def _figure(nrows: int, ncols: int, title: str, size: tuple[float, float]) -> tuple[Figure, Any]:
    # A fixed layout: constrained/tight layout would cost ~40 % of the drawing time.
    fig = Figure(figsize=size, dpi=100)
    FigureCanvasAgg(fig)
    axes = fig.subplots(nrows, ncols, squeeze=False)
    # margins in inches, so that titles and labels fit whatever the figure height
    h, w = size[1], size[0]
    fig.subplots_adjust(left=1.0 / w, right=1 - 0.15 / w, bottom=0.55 / h, top=1 - 0.6 / h,
                        wspace=0.28, hspace=0.35)
    fig.suptitle(title)
    return fig, axes


def _line(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    tt, yy = decimate(np.asarray(t, float), np.asarray(y, float))
    ax.plot(tt, yy, linewidth=1.0, **kw)


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc='best')


def _t(data: Any, td: Any) -> np.ndarray:
    return (td.stamp - data.t0_ns) * 1e-9


def _states(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        js = data.get(names.TOPIC_JOINT_STATES)
        ref = data.get(names.TOPIC_REFERENCE)
        sp = data.get(names.TOPIC_SETPOINT)
        sw = data.get(names.TOPIC_SWING_STATES)
        for i, j in enumerate(names.ACTUATED_JOINTS):
            a = ax[0, i]
            if js is not None and j in js.names:
                any_data = True
                _line(a, _t(data, js), js.column('position', j), color=c, label=label)
            if ref is not None and j in ref.names:
                _line(a, _t(data, ref), ref.column('position', j), color=c, linestyle='--',
                      label=f'{label} reference' if len(runs) > 1 else 'reference')
            if sp is not None and j in sp.names and js is not None:
                col = sp.column('position', j)
                ok = np.isfinite(col)
                if ok.any():
                    t_sp = np.append(_t(data, sp)[ok], _t(data, js)[-1])
                    v_sp = np.append(col[ok], col[ok][-1])
                    labelled = 'setpoint' in a.get_legend_handles_labels()[1]
                    a.step(np.maximum(t_sp, _t(data, js)[0]), v_sp, where='post', color='k',
                           linestyle=':', linewidth=1.0,
                           label=None if labelled else 'setpoint')
            a.set_ylabel(_AXIS_LABEL[j])
        if sw is not None:
            for i, (j, scale, unit) in enumerate(
                    ((names.SWING_JOINTS[0], 180 / math.pi, 'theta_x [deg]'),
                     (names.SWING_JOINTS[1], 180 / math.pi, 'theta_y [deg]'),
                     (names.SWING_JOINTS[2], 1e3, 'delta [mm]'))):
                a = ax[1, i]
                if j in sw.names:
                    any_data = True
                    _line(a, _t(data, sw), scale * sw.column('position', j), color=c,
                          label=label)
                a.set_ylabel(unit)
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
    for a in ax[1]:
        a.set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


def _inputs(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        cmd = data.get(names.TOPIC_EFFORT_COMMAND) or data.get(names.TOPIC_JOINT_STATES)
        if cmd is None:
            continue
        for i, j in enumerate(names.ACTUATED_JOINTS):
            if j in cmd.names:
                u = cmd.column('effort', j)
                if np.isfinite(u).any():
                    any_data = True
                    _line(ax[i, 0], _t(data, cmd), u, color=c, label=label)
    for i, j in enumerate(names.ACTUATED_JOINTS):
        ax[i, 0].set_ylabel(_INPUT_LABEL[j])
        ax[i, 0].grid(True, alpha=0.3)
    ax[-1, 0].set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


def _surfaces(data: Any) -> tuple[np.ndarray, np.ndarray] | None:
    s = data.get(names.TOPIC_SURFACES)
    if s is None or s.fields['data'].ndim != 2 or s.fields['data'].shape[1] != 9:
        return None
    return _t(data, s), s.fields['data']


def _phase(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        got = _surfaces(data)
        if got is None:
            continue
        any_data = True
        s = surfaces_array(got[1])
        for i in range(3):
            x, y = s[:, 0, i], s[:, 1, i]
            step = max(1, len(x) // _MAX_POINTS)
            ax[0, i].plot(x[::step], y[::step], color=c, linewidth=0.8, label=label)
            ax[0, i].plot(x[:1], y[:1], 'o', color=c, markersize=4)
            ax[0, i].plot(x[-1:], y[-1:], 's', color=c, markersize=4)
    for i, j in enumerate(names.ACTUATED_JOINTS):
        ax[0, i].set_title(j, fontsize=9)
        ax[0, i].set_xlabel('s1')
        ax[0, i].axhline(0, color='k', linewidth=0.5)
        ax[0, i].axvline(0, color='k', linewidth=0.5)
        ax[0, i].grid(True, alpha=0.3)
    ax[0, 0].set_ylabel('s2')
    _legend(ax[0, 0])
    return any_data


def _norms(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        got = _surfaces(data)
        if got is None:
            continue
        any_data = True
        for i, (name, v) in enumerate(manhattan_norms(got[1]).items()):
            _line(ax[i, 0], got[0], v, color=c, label=label)
    for i, name in enumerate(SURFACES):
        ax[i, 0].set_ylabel(f'||{name}||_1')
        ax[i, 0].grid(True, alpha=0.3)
    ax[-1, 0].set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


def _disturbance(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        d = data.get(names.TOPIC_DISTURBANCE)
        js = data.get(names.TOPIC_JOINT_STATES)
        if d is None:
            continue
        t_end = float(_t(data, js)[-1]) if js is not None else float(_t(data, d)[-1])
        t_start = float(_t(data, js)[0]) if js is not None else 0.0
        for i, j in enumerate(names.ACTUATED_JOINTS):
            if j not in d.names:
                continue
            col = d.column('effort', j)
            ok = np.isfinite(col)
            if not ok.any():
                continue
            any_data = True
            tt = np.concatenate([[t_start], np.maximum(_t(data, d)[ok], t_start), [t_end]])
            vv = np.concatenate([[0.0], col[ok], [col[ok][-1]]])
            ax[i, 0].step(tt, vv, where='post', color=c, linewidth=1.0, label=label)
    for i, j in enumerate(names.ACTUATED_JOINTS):
        ax[i, 0].set_ylabel(_DIST_LABEL[j])
        ax[i, 0].grid(True, alpha=0.3)
    ax[-1, 0].set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


_LAYOUT: dict[str, tuple[int, int, tuple[float, float], Callable[..., bool]]] = {
    'states': (2, 3, (13, 6.5), _states),
    'inputs': (3, 1, (9, 7), _inputs),
    'phase': (1, 3, (13, 4.5), _phase),
    'norms': (3, 1, (9, 7), _norms),
    'disturbance': (3, 1, (9, 6), _disturbance),
}


def plot_runs(runs: Mapping[str, Any], out_dir: Path, *, prefix: str = '',
              figures: Sequence[str] | None = None) -> list[Path]:
    """Write the PNG figures of one run or an overlay of several.

    Parameters
    ----------
    runs
        Label -> :class:`crane_ros.bag.reader.BagData`.
    out_dir
        Created if missing.
    prefix
        File name prefix (``<prefix><figure>.png``).
    figures
        Subset of :data:`FIGURES` (default: all); a figure whose topics are absent from every
        run is skipped.

    Returns
    -------
    list of pathlib.Path
        The files written.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    colors = [f'C{i % 10}' for i in range(len(runs))]
    title_runs = ', '.join(runs)
    written = []
    for name in figures or list(FIGURES):
        nrows, ncols, size, draw = _LAYOUT[name]
        fig, ax = _figure(nrows, ncols, f'{FIGURES[name]} - {title_runs}', size)
        if draw(ax, runs, colors):
            path = out_dir / f'{prefix}{name}.png'
            fig.savefig(path)
            written.append(path)
    return written
