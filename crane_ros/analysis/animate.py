"""Animation of a recorded run: top view and side view of crane and payload (no rclpy).

``crane-sil animate BAG --out FILE.gif|.mp4 [--speed K] [--fps N]``: each frame shows, from
above (x-y), the rails, the bridge, the trolley, the payload and its path, and from the side
(x-z, z down), the cable and the payload, with the graph time and the setpoint in force.
GIF through matplotlib's PillowWriter (Pillow comes with matplotlib), MP4 through ffmpeg
when it is installed. The crane's parts come from :mod:`crane_ros.analysis.scene` (the geometry of
``/crane/scene``).
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import shutil
from typing import Any

import numpy as np

from crane_ros.analysis.scene import crane_segments, SceneParams
from crane_ros.bag.dataset import crane_params, payload_path, RunArrays

__all__ = ['FORMATS', 'AnimationError', 'AnimationResult', 'animate', 'frame_times']

#: Output suffix -> writer.
FORMATS = {'.gif': 'pillow', '.mp4': 'ffmpeg'}


class AnimationError(ValueError):
    """Refused options or output (the message names the option)."""


@dataclasses.dataclass(frozen=True)
class AnimationResult:
    """What :func:`animate` wrote."""

    path: Path
    frames: int
    fps: int
    speed: float
    duration: float          # graph seconds shown
    size_bytes: int


def frame_times(t_start: float, t_end: float, speed: float, fps: int) -> np.ndarray:
    """Graph times of the frames: every ``speed / fps`` s from ``t_start``, ``t_end`` last.

    Raises
    ------
    AnimationError
        On a speed or fps that is not finite and positive.
    """
    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise AnimationError(f'--speed must be a finite number > 0, got {speed!r}')
    if not (isinstance(fps, int) and 1 <= fps <= 60):
        raise AnimationError(f'--fps must be an integer in [1, 60], got {fps!r}')
    step = speed / fps
    n = math.floor((t_end - t_start) / step + 1e-9) + 1
    times = t_start + step * np.arange(max(n, 1))
    if times[-1] < t_end - 1e-9:
        times = np.append(times, t_end)
    return times


def _check_output(out: Path) -> str:
    suffix = out.suffix.lower()
    if suffix not in FORMATS:
        raise AnimationError(f'--out {out}: the file must end in .gif or .mp4')
    if FORMATS[suffix] == 'ffmpeg' and shutil.which('ffmpeg') is None:
        raise AnimationError(f'--out {out}: MP4 needs ffmpeg, which is not installed (no '
                             "'ffmpeg' on PATH); install it or write a .gif")
    if out.is_dir():
        raise AnimationError(f'--out {out}: is a directory')
    return FORMATS[suffix]


def _extent(values: list[np.ndarray], margin: float) -> tuple[float, float]:
    v = np.concatenate([np.ravel(a)[np.isfinite(np.ravel(a))] for a in values] or [np.zeros(1)])
    if not len(v):
        v = np.zeros(1)
    lo, hi = float(v.min()), float(v.max())
    if hi - lo < 1.0:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.5, mid + 0.5
    return lo - margin, hi + margin


@dataclasses.dataclass(frozen=True)
class _Frames:
    """What the frames show: complete states only, the axes' extents, the frame indices."""

    t: np.ndarray            # graph time of each complete state [s]
    x: np.ndarray            # its state
    pay: np.ndarray          # payload position
    sp: np.ndarray           # setpoint in force
    sp_depth: np.ndarray     # depth of the payload at the setpoint
    idx: np.ndarray          # state index of each frame
    xlim: tuple[float, float]
    ylim: tuple[float, float]
    zhi: float
    shown: float             # graph seconds shown


def _frames(run: RunArrays, speed: float, fps: int,
            t_range: tuple[float, float] | None) -> _Frames:
    pay_all = payload_path(run)
    # frames show complete states only (a bag's tail may hold a joint state without swing)
    ok = np.isfinite(run.x[:, :6]).all(axis=1) & np.isfinite(pay_all).all(axis=1)
    if not ok.any():
        raise AnimationError(f'{run.path}: no complete states (joint, swing and payload) to '
                             'animate')
    t_all = run.t[ok]
    t0, t1 = float(t_all[0]), float(t_all[-1])
    if t_range is not None:
        t0, t1 = max(t0, float(t_range[0])), min(t1, float(t_range[1]))
        if not t0 < t1:
            raise AnimationError(f'time window {t_range} holds no states of the run '
                                 f'({t_all[0]:.3f}-{t_all[-1]:.3f} s)')
    times = frame_times(t0, t1, speed, fps)
    x = run.x[ok]
    pay = pay_all[ok]
    sp = run.setpoint[ok]
    crane = crane_params(run.run_info)
    from crane_ros.plant.model import payload_position
    sp_depth = np.array([payload_position([s[0], s[1], s[2], 0, 0, 0], crane)[2]
                         if np.isfinite(s).all() else np.nan for s in sp])
    idx = np.clip(np.searchsorted(t_all, times, side='right') - 1, 0, len(t_all) - 1)
    return _Frames(t_all, x, pay, sp, sp_depth, idx,
                   _extent([x[:, 0], pay[:, 0], sp[:, 0]], 1.5),
                   _extent([x[:, 1], pay[:, 1], sp[:, 1]], 1.5),
                   _extent([pay[:, 2], sp_depth], 0.8)[1], t1 - t0)


def _figure(run: RunArrays, f: _Frames, size: tuple[float, float], dpi: int
            ) -> tuple[Any, dict[str, Any]]:
    """The figure with its static parts, and the artists each frame updates."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    (xlo, xhi), (ylo, yhi), zhi = f.xlim, f.ylim, f.zhi
    geo = SceneParams(x_range=(xlo + 0.5, xhi - 0.5), y_range=(ylo, yhi), rail_depth=0.0)
    fig = Figure(figsize=size, dpi=dpi)
    FigureCanvasAgg(fig)
    top, side = fig.subplots(1, 2, gridspec_kw={'width_ratios': [1, 1.25]})
    fig.subplots_adjust(left=0.08, right=0.98, bottom=0.21, top=0.85, wspace=0.25)
    title = ' / '.join(s for s in (run.scenario, run.controller) if s) or run.path.name
    fig.suptitle(title, fontsize=10)
    for ax in (top, side):
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    top.set(xlim=(xlo, xhi), ylim=(ylo, yhi), xlabel='x [m]', ylabel='y [m]')
    top.set_aspect('equal', adjustable='box')
    top.set_title('from above', fontsize=8)
    side.set(xlim=(xlo, xhi), ylim=(zhi, -1.0), xlabel='x [m]', ylabel='z [m] (down)')
    side.set_title('from the side (y-axis into the page)', fontsize=8)
    for a in (top.xaxis.label, top.yaxis.label, side.xaxis.label, side.yaxis.label):
        a.set_fontsize(8)
    # static: rails (top view), bridge beam (side view)
    for s in crane_segments(f.x[0, 0], f.x[0, 1], f.pay[0], geo):
        if s.part == 'rail':
            top.plot([s.a[0], s.b[0]], [s.a[1], s.b[1]], color='0.45', linewidth=3)
    side.plot([xlo, xhi], [0, 0], color='0.45', linewidth=3)
    art = {
        'bridge_top': top.plot([], [], color='#f2a61a', linewidth=4, solid_capstyle='butt')[0],
        'trail_top': top.plot([], [], color='C3', linewidth=0.8, alpha=0.7)[0],
        'trolley_top': top.plot([], [], 's', color='#3366cc', markersize=7)[0],
        'payload_top': top.plot([], [], 'o', color='C3', markersize=6)[0],
        'target_top': top.plot([], [], 'x', color='k', markersize=8, mew=1.5,
                               label='setpoint')[0],
        'cable_side': side.plot([], [], color='k', linewidth=1.2)[0],
        'trail_side': side.plot([], [], color='C3', linewidth=0.8, alpha=0.7)[0],
        'trolley_side': side.plot([], [], 's', color='#3366cc', markersize=7)[0],
        'payload_side': side.plot([], [], 'o', color='C3', markersize=7)[0],
        'target_side': side.plot([], [], 'x', color='k', markersize=8, mew=1.5)[0],
        'clock': fig.text(0.01, 0.02, '', fontsize=8, family='monospace'),
    }
    top.legend(loc='upper left', fontsize=7, handlelength=1)
    return fig, art


def _draw(art: dict[str, Any], f: _Frames, k: int, speed: float) -> None:
    """Set the artists to state ``k``."""
    x, pay = f.x, f.pay
    xt, yt = float(x[k, 0]), float(x[k, 1])
    pc = pay[k]
    art['bridge_top'].set_data(list(f.xlim), [yt, yt])
    art['trolley_top'].set_data([xt], [yt])
    art['payload_top'].set_data([pc[0]], [pc[1]])
    art['trail_top'].set_data(pay[:k + 1, 0], pay[:k + 1, 1])
    art['cable_side'].set_data([xt, pc[0]], [0.0, pc[2]])
    art['trolley_side'].set_data([xt], [0.0])
    art['payload_side'].set_data([pc[0]], [pc[2]])
    art['trail_side'].set_data(pay[:k + 1, 0], pay[:k + 1, 2])
    s = f.sp[k]
    if np.isfinite(s).all():
        art['target_top'].set_data([s[0]], [s[1]])
        art['target_side'].set_data([s[0]], [f.sp_depth[k]])
        target = f'setpoint x {s[0]:.2f} m  y {s[1]:.2f} m  psi {s[2]:.2f} rad'
    else:
        art['target_top'].set_data([], [])
        art['target_side'].set_data([], [])
        target = 'setpoint n/a'
    swing = math.degrees(math.hypot(x[k, 3], x[k, 4])) if np.isfinite(
        x[k, 3:5]).all() else math.nan
    art['clock'].set_text(f't = {f.t[k]:6.2f} s   (x{speed:g})   {target}   '
                          f'swing {swing:.2f} deg')


def animate(run: RunArrays, out: Path, *, speed: float = 1.0, fps: int = 10,
            size: tuple[float, float] = (8.0, 3.8), dpi: int = 80,
            t_range: tuple[float, float] | None = None) -> AnimationResult:
    """Write the animation of ``run`` to ``out`` (``.gif`` or ``.mp4``).

    Parameters
    ----------
    run
        From :func:`crane_ros.bag.load_bag`.
    out
        Output file; its suffix picks the writer.
    speed
        Graph seconds per second of video (2: twice as fast).
    fps
        Frames per second of the video (1-60).
    size, dpi
        Figure size [in] and resolution (a GIF grows with both).
    t_range
        Only this graph-time window [s] (default: the whole run).

    Returns
    -------
    AnimationResult

    Raises
    ------
    AnimationError
        On a bad option, an unknown suffix, MP4 without ffmpeg, or a run without states.
    """
    from matplotlib import animation

    out = Path(out)
    writer_name = _check_output(out)
    f = _frames(run, speed, fps, t_range)
    fig, art = _figure(run, f, size, dpi)
    writer_cls: Any = animation.PillowWriter if writer_name == 'pillow' else \
        animation.FFMpegWriter
    writer = writer_cls(fps=fps)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        with writer.saving(fig, str(out), dpi):
            for k in f.idx:
                _draw(art, f, int(k), speed)
                writer.grab_frame()
    except (OSError, RuntimeError) as exc:
        raise AnimationError(f'--out {out}: cannot write: {exc}') from None
    return AnimationResult(out, len(f.idx), fps, float(speed), f.shown, out.stat().st_size)
