"""PNG plots of crane runs in the paper's figure types (matplotlib Agg, no pyplot state).

``states`` (Figs 6, 10, 13: actuated states vs reference and the setpoint from t = 0, swing
angles, delta), ``inputs`` (Fig 7, with the saturation limits of the run), ``lambda1`` (the
fuzzy-tuned a, b, c), ``path`` (payload path from above and the cable from the side),
``phase`` (Figs 8, 11: sliding-surface phase portrait s2 over s1 per axis; not for LQR),
``norms`` (Figs 9, 14: Manhattan norms of s1, s2, S; not for LQR) and ``disturbance``
(Fig 12). Disturbance windows (from the ``/crane/disturbance`` edges) are shaded on states and
inputs; legends and titles name controller and scenario (from the bag's run info). With
several runs every figure overlays them (the paper's BHSMC vs AFBHSMC style). Long signals
are reduced to a min/max envelope per pixel column, which keeps chattering visible.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import math
from pathlib import Path
import textwrap
from typing import Any

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
import numpy as np

from crane_ros.bag.dataset import (
    controller_name,
    crane_params,
    disturbance_windows,
    effort_limits,
    scenario_name,
    setpoint_steps,
)
from crane_ros.contract import names
from crane_ros.metrics import manhattan_norms, SURFACES, surfaces_array

__all__ = ['FIGURES', 'decimate', 'plot_runs']

#: Figure name -> one-line description.
FIGURES = {
    'states': 'actuated states vs reference, swing angles and delta',
    'inputs': 'control inputs',
    'lambda1': 'fuzzy-tuned lambda1 = diag(a, b, c)',
    'path': 'payload path from above and cable from the side',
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
    # a title wider than the figure is wrapped (about 9 characters an inch at its size)
    lines = textwrap.wrap(title, width=max(40, int(w * 9))) or ['']
    fig.subplots_adjust(left=1.0 / w, right=1 - 0.15 / w, bottom=0.55 / h,
                        top=1 - (0.4 + 0.22 * len(lines)) / h, wspace=0.28, hspace=0.35)
    fig.suptitle('\n'.join(lines))
    return fig, axes


def _line(ax: Any, t: np.ndarray, y: np.ndarray, **kw: Any) -> None:
    tt, yy = decimate(np.asarray(t, float), np.asarray(y, float))
    ax.plot(tt, yy, linewidth=1.0, **kw)


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc='best')


def _t(data: Any, td: Any) -> np.ndarray:
    return np.asarray((td.stamp - data.t0_ns) * 1e-9, dtype=float)


def _run_label(label: str, data: Any) -> str:
    """Legend label: the controller (and the run label where it says more than 'bag')."""
    ctrl = controller_name(data.run_info)
    if not ctrl:
        return label
    return ctrl if label in ('', 'bag') or label == ctrl else f'{label} ({ctrl})'


def _title(name: str, runs: Mapping[str, Any]) -> str:
    scen = sorted({scenario_name(d.run_info) for d in runs.values()} - {''})
    ctrls = [_run_label(lab, d) for lab, d in runs.items()]
    parts = [FIGURES[name]]
    if scen:
        parts.append(', '.join(scen))
    parts.append(' vs '.join(ctrls) if len(ctrls) > 1 else ctrls[0] if ctrls else '')
    return ' - '.join(p for p in parts if p)


def _shade(axes: Sequence[Any], windows: Sequence[tuple[float, float]], labelled: bool = False
           ) -> None:
    for a in axes:
        for k, (t_on, t_off) in enumerate(windows):
            a.axvspan(t_on, t_off, color='tab:red', alpha=0.08, linewidth=0,
                      label='disturbance' if labelled and k == 0 else None)


def _all_windows(data: Any) -> tuple[dict[str, list[tuple[float, float]]],
                                    list[tuple[float, float]]]:
    win = disturbance_windows(data)
    merged = sorted(w for ws in win.values() for w in ws)
    return win, merged


def _targets(data: Any) -> tuple[np.ndarray, np.ndarray] | None:
    """Target changes in seconds since t0 (from t = 0, see setpoint_steps)."""
    st, rows = setpoint_steps(data)
    if not len(st):
        return None
    return (st - data.t0_ns) * 1e-9, rows


def _states(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    shaded = False
    for (label, data), c in zip(runs.items(), colors):
        js = data.get(names.TOPIC_JOINT_STATES)
        ref = data.get(names.TOPIC_REFERENCE)
        sw = data.get(names.TOPIC_SWING_STATES)
        tg = _targets(data)
        lab = _run_label(label, data)
        win, merged = _all_windows(data)
        if not shaded and merged:
            for i, j in enumerate(names.ACTUATED_JOINTS):
                _shade([ax[0, i]], win[j], labelled=i == 0)
            _shade(list(ax[1]), merged)
            shaded = True
        for i, j in enumerate(names.ACTUATED_JOINTS):
            a = ax[0, i]
            if js is not None and j in js.names:
                any_data = True
                _line(a, _t(data, js), js.column('position', j), color=c, label=lab)
            if ref is not None and j in ref.names:
                _line(a, _t(data, ref), ref.column('position', j), color=c, linestyle='--',
                      label=f'{lab} reference' if len(runs) > 1 else 'reference')
            if tg is not None and js is not None:
                t_sp, rows = tg
                col = rows[:, i]
                ok = np.isfinite(col)
                if ok.any():
                    t_js = _t(data, js)
                    tt = np.append(np.maximum(t_sp[ok], t_js[0]), t_js[-1])
                    vv = np.append(col[ok], col[ok][-1])
                    labelled = 'setpoint' in a.get_legend_handles_labels()[1]
                    a.step(tt, vv, where='post', color='k', linestyle=':', linewidth=1.2,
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
                          label=lab)
                a.set_ylabel(unit)
    for a in ax.ravel():
        a.grid(True, alpha=0.3)
    for a in ax[1]:
        a.set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


def _inputs(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    limits: list[tuple[float, float, float]] = []
    shaded = False
    for (label, data), c in zip(runs.items(), colors):
        cmd = data.get(names.TOPIC_EFFORT_COMMAND) or data.get(names.TOPIC_JOINT_STATES)
        if cmd is None:
            continue
        win, _ = _all_windows(data)
        if not shaded and any(win.values()):
            for i, j in enumerate(names.ACTUATED_JOINTS):
                _shade([ax[i, 0]], win[j], labelled=True)
            shaded = True
        lim = effort_limits(data.run_info)
        if lim is not None and lim not in limits:
            limits.append(lim)
        for i, j in enumerate(names.ACTUATED_JOINTS):
            if j in cmd.names:
                u = cmd.column('effort', j)
                if np.isfinite(u).any():
                    any_data = True
                    _line(ax[i, 0], _t(data, cmd), u, color=c, label=_run_label(label, data))
    for k, lim in enumerate(limits):
        for i in range(3):
            a = ax[i, 0]
            lo, hi = a.get_ylim()
            for v in (-lim[i], lim[i]):
                a.axhline(v, color='tab:red', linestyle='--', linewidth=0.9,
                          label='saturation limit' if v > 0 and k == 0 else None)
            a.set_ylim(min(lo, -1.08 * lim[i]), max(hi, 1.08 * lim[i]))
    for i, j in enumerate(names.ACTUATED_JOINTS):
        ax[i, 0].set_ylabel(_INPUT_LABEL[j])
        ax[i, 0].grid(True, alpha=0.3)
        _legend(ax[i, 0])
    ax[-1, 0].set_xlabel('t [s]')
    return any_data


def _lambda1(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        lam = data.get(names.TOPIC_LAMBDA1)
        if lam is None or 'vector' not in lam.fields:
            continue
        v = lam.fields['vector']
        if not np.isfinite(v).any():
            continue
        any_data = True
        for i in range(3):
            _line(ax[i, 0], _t(data, lam), v[:, i], color=c, label=_run_label(label, data))
    for i, name in enumerate(('a (trolley)', 'b (bridge)', 'c (drum)')):
        ax[i, 0].set_ylabel(f'lambda1 {name} [1/s]', fontsize=9)
        ax[i, 0].ticklabel_format(axis='y', useOffset=False, style='plain')
        ax[i, 0].grid(True, alpha=0.3)
    ax[-1, 0].set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


def _path(ax: Any, runs: Mapping[str, Any], colors: Sequence[str]) -> bool:
    from crane_ros.plant.model import payload_position

    top, side = ax[0, 0], ax[0, 1]
    any_data = False
    for (label, data), c in zip(runs.items(), colors):
        js = data.get(names.TOPIC_JOINT_STATES)
        pl = data.get(names.TOPIC_PAYLOAD)
        if js is None or pl is None or 'trolley_x' not in js.names \
                or 'bridge_y' not in js.names:
            continue
        ia, ib = np.intersect1d(js.stamp, pl.stamp, return_indices=True)[1:]
        if not len(ia):
            continue
        any_data = True
        lab = _run_label(label, data)
        crane = crane_params(data.run_info)
        xt, yt = js.column('position', 'trolley_x')[ia], js.column('position', 'bridge_y')[ia]
        pc = pl.fields['point'][ib]
        step = max(1, len(ia) // _MAX_POINTS)
        top.plot(pc[::step, 0], pc[::step, 1], color=c, linewidth=1.0, label=f'{lab} payload')
        top.plot(xt[::step], yt[::step], color=c, linewidth=0.8, linestyle='--', alpha=0.7,
                 label=f'{lab} trolley')
        top.plot(pc[:1, 0], pc[:1, 1], 'o', color=c, markersize=4)
        top.plot(pc[-1:, 0], pc[-1:, 1], 's', color=c, markersize=4)
        side.plot(pc[::step, 0], pc[::step, 2], color=c, linewidth=1.0, label=f'{lab} payload')
        # the cable at 8 instants spread over the trolley's travel, darker with time
        travel = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(xt), np.diff(yt)))])
        if travel[-1] > 0.5:
            picks = np.searchsorted(travel, np.linspace(0, travel[-1], 8)).clip(0, len(ia) - 1)
        else:
            picks = np.linspace(0, len(ia) - 1, 8).astype(int)
        last_x = -np.inf
        for k, n in enumerate(picks):   # the cable leaves the drum at its rim, r past x
            side.plot([xt[n] + crane.r, pc[n, 0]], [0.0, pc[n, 2]], color=c, linewidth=0.8,
                      alpha=0.25 + 0.75 * k / 7)
            side.plot([xt[n]], [0.0], 's', color=c, markersize=3, alpha=0.25 + 0.75 * k / 7)
            if len(runs) == 1 and abs(xt[n] - last_x) > 0.04 * (abs(xt).max() + 1.0):
                last_x = xt[n]
                side.annotate(f'{(js.stamp[ia[n]] - data.t0_ns) * 1e-9:.1f} s',
                              (xt[n], 0.0), xytext=(0, 4 + 7 * (k % 2)),
                              textcoords='offset points', fontsize=6, ha='center',
                              color='0.35')
        if len(runs) == 1:   # the offset at rest, said in the legend
            top.plot([], [], ' ', label=f'at rest the payload hangs r = {crane.r:g} m in +x of '
                                        'the trolley:\nthe cable leaves the hoisting drum '
                                        'at its rim (drum radius r)')
        tg = _targets(data)
        if tg is not None:
            rows = tg[1].copy()
            for r in range(len(rows)):   # a NaN entry keeps the previous target
                prev = rows[r - 1] if r else np.array([xt[0], yt[0], np.nan])
                rows[r] = np.where(np.isfinite(rows[r]), rows[r], prev)
            ok = np.isfinite(rows[:, :2]).all(axis=1)
            labelled = 'setpoint' in top.get_legend_handles_labels()[1]
            top.plot(rows[ok, 0], rows[ok, 1], 'kx', markersize=7, mew=1.5,
                     label=None if labelled else 'setpoint')
            depth = [payload_position([r[0], r[1], r[2], 0, 0, 0], crane)[2]
                     for r in rows if np.isfinite(r).all()]
            xs = [r[0] for r in rows if np.isfinite(r).all()]
            side.plot(xs, depth, 'kx', markersize=7, mew=1.5,
                      label=None if labelled else 'setpoint')
    top.set(xlabel='x [m]', ylabel='y [m]', title='from above')
    top.set_aspect('equal', adjustable='datalim')
    side.set(xlabel='x [m]', ylabel='z [m] (down)',
             title='from the side (cable at 8 instants, from the drum rim at x + r)')
    if any_data:
        lo, hi = side.get_ylim()
        side.set_ylim(max(lo, hi) + 0.3, min(lo, hi, 0.0) - 0.5)   # z down: 0 at the top
    for a in (top, side):
        a.grid(True, alpha=0.3)
        _legend(a)
    return any_data


def _surfaces(data: Any) -> tuple[np.ndarray, np.ndarray] | None:
    s = data.get(names.TOPIC_SURFACES)
    if s is None or s.fields['data'].ndim != 2 or s.fields['data'].shape[1] != 9:
        return None
    if not np.any(s.fields['data']):
        return None   # a law without sliding surfaces (LQR, most users' laws): zeros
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
            ax[0, i].plot(x[::step], y[::step], color=c, linewidth=0.8,
                          label=_run_label(label, data))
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
        for i, v in enumerate(manhattan_norms(got[1]).values()):
            _line(ax[i, 0], got[0], v, color=c, label=_run_label(label, data))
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
            ax[i, 0].step(tt, vv, where='post', color=c, linewidth=1.0,
                          label=_run_label(label, data))
    for i, j in enumerate(names.ACTUATED_JOINTS):
        ax[i, 0].set_ylabel(_DIST_LABEL[j])
        ax[i, 0].grid(True, alpha=0.3)
    ax[-1, 0].set_xlabel('t [s]')
    _legend(ax[0, 0])
    return any_data


_LAYOUT: dict[str, tuple[int, int, tuple[float, float], Callable[..., bool]]] = {
    'states': (2, 3, (13, 6.5), _states),
    'inputs': (3, 1, (9, 7), _inputs),
    'lambda1': (3, 1, (9, 6), _lambda1),
    'path': (1, 2, (13, 5.5), _path),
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
        Label -> :class:`crane_ros.bag.arrays.BagData`.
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
    written = []
    for name in figures or list(FIGURES):
        nrows, ncols, size, draw = _LAYOUT[name]
        fig, ax = _figure(nrows, ncols, _title(name, runs), size)
        if draw(ax, runs, colors):
            path = out_dir / f'{prefix}{name}.png'
            fig.savefig(path)
            written.append(path)
    return written
