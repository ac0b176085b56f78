"""Performance metrics of crane runs, computed on arrays (pure: no rclpy, no file access).

Step-response metrics per actuated axis (rise time, overshoot, settling time, steady-state
error against the final setpoint), swing and axial-oscillation measures, input effort and
chattering (total variation), Manhattan norms of the sliding surfaces, the deviation a
disturbance causes between two runs, and late / missed command counts from the log times.
:func:`run_metrics` gathers them all from a :class:`crane_ros.bag.reader.BagData`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import math
from typing import Any

import numpy as np

from crane_ros import names
from crane_ros.params import ParameterError, require_positive, require_range

__all__ = [
    'SURFACES',
    'CommandTiming',
    'MetricsConfig',
    'RunMetrics',
    'StepMetrics',
    'abs_stats',
    'command_timing',
    'deviation',
    'manhattan_norms',
    'metric_table',
    'missing_samples',
    'overshoot',
    'rise_time',
    'run_deviation',
    'run_metrics',
    'settling_time',
    'steady_state_error',
    'step_metrics',
    'surfaces_array',
    'targets_from_setpoints',
    'total_variation',
]

SURFACES = ('s1', 's2', 'S')


@dataclasses.dataclass(frozen=True)
class MetricsConfig:
    """Definitions used by the metrics.

    Attributes
    ----------
    band
        Settling band as a fraction of the step size (0.02 = 2 %).
    rise_low, rise_high
        Rise time from ``rise_low`` to ``rise_high`` of the step.
    final_window
        Steady-state error: mean error over the last ``final_window`` seconds [s].
    min_step
        Steps smaller than this [m or rad] get no step metrics (NaN).
    """

    band: float = 0.02
    rise_low: float = 0.1
    rise_high: float = 0.9
    final_window: float = 1.0
    min_step: float = 1e-6

    def __post_init__(self) -> None:
        require_range('band', self.band, 1e-6, 0.5)
        require_range('rise_low', self.rise_low, 0.0, 1.0)
        require_range('rise_high', self.rise_high, 0.0, 1.0)
        if self.rise_low >= self.rise_high:
            raise ParameterError("parameter 'rise_low' must be < 'rise_high'")
        require_positive('final_window', self.final_window)
        require_positive('min_step', self.min_step)


@dataclasses.dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics of one axis (times relative to the step start) [s], [%]."""

    target: float
    initial: float
    rise_time: float
    overshoot_pct: float
    peak_time: float
    settling_time: float
    steady_state_error: float
    t_start: float = math.nan

    @property
    def settled_at(self) -> float:
        """Absolute settling instant (``t_start + settling_time``) [s]."""
        return self.t_start + self.settling_time


def _first_crossing(t: np.ndarray, e: np.ndarray, level: float) -> float:
    """First time the normalised response ``e`` reaches ``level`` (linear interpolation)."""
    idx = np.flatnonzero(e >= level)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    e0, e1 = e[i - 1], e[i]
    frac = (level - e0) / (e1 - e0) if e1 != e0 else 0.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def rise_time(t: np.ndarray, y: np.ndarray, target: float, initial: float,
              low: float = 0.1, high: float = 0.9) -> float:
    """Time from ``low`` to ``high`` of the way from ``initial`` to ``target`` [s] (NaN if
    never reached)."""
    span = target - initial
    if span == 0:
        return math.nan
    e = (np.asarray(y, dtype=float) - initial) / span
    return _first_crossing(t, e, high) - _first_crossing(t, e, low)


def overshoot(y: np.ndarray, target: float, initial: float) -> tuple[float, int]:
    """Overshoot beyond the target in % of the step, and the index of the peak."""
    span = target - initial
    if span == 0 or len(y) == 0:
        return math.nan, -1
    e = (np.asarray(y, dtype=float) - initial) / span
    i = int(np.argmax(e))
    return max(0.0, float(e[i] - 1.0) * 100.0), i


def settling_time(t: np.ndarray, y: np.ndarray, target: float, initial: float,
                  band: float = 0.02) -> float:
    """Time after which ``y`` stays within ``band * |target - initial|`` of the target [s].

    The instant is interpolated between the last sample outside and the first inside the
    band. Returns NaN if the last sample is outside the band, and ``t[0]`` if all are inside.
    """
    span = abs(target - initial)
    if span == 0 or len(y) == 0:
        return math.nan
    err = np.abs(np.asarray(y, dtype=float) - target)
    tol = band * span
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        return float(t[0])
    i = int(outside[-1])
    if i == len(err) - 1:
        return math.nan
    e0, e1 = err[i], err[i + 1]
    frac = (e0 - tol) / (e0 - e1) if e0 != e1 else 1.0
    return float(t[i] + frac * (t[i + 1] - t[i]))


def steady_state_error(t: np.ndarray, y: np.ndarray, target: float,
                       window: float = 1.0) -> float:
    """Mean of ``target - y`` over the last ``window`` seconds."""
    if len(y) == 0:
        return math.nan
    t = np.asarray(t, dtype=float)
    sel = t >= t[-1] - window
    return float(np.mean(target - np.asarray(y, dtype=float)[sel]))


def step_metrics(t: np.ndarray, y: np.ndarray, target: float, *, t_start: float | None = None,
                 initial: float | None = None,
                 config: MetricsConfig = MetricsConfig()) -> StepMetrics:
    """All step metrics of a response ``y(t)`` to a step to ``target`` at ``t_start``.

    Parameters
    ----------
    t, y
        Samples (time ascending) [s], [m or rad].
    target
        Final setpoint.
    t_start
        Step instant (default ``t[0]``); samples before it are ignored and times are relative
        to it.
    initial
        Value before the step (default: ``y`` at ``t_start``).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) == 0:
        return StepMetrics(target, math.nan, *([math.nan] * 5))
    if t_start is None:
        t_start = float(t[0])
    sel = t >= t_start
    t, y = t[sel] - t_start, y[sel]
    if len(t) == 0:
        return StepMetrics(target, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                           t_start=t_start)
    y0 = float(y[0]) if initial is None else float(initial)
    sse = steady_state_error(t, y, target, config.final_window)
    if abs(target - y0) < config.min_step:
        return StepMetrics(target, y0, math.nan, math.nan, math.nan, math.nan, sse, t_start)
    os_pct, ipk = overshoot(y, target, y0)
    return StepMetrics(
        target=target, initial=y0,
        rise_time=rise_time(t, y, target, y0, config.rise_low, config.rise_high),
        overshoot_pct=os_pct, peak_time=float(t[ipk]) if ipk >= 0 else math.nan,
        settling_time=settling_time(t, y, target, y0, config.band),
        steady_state_error=sse, t_start=float(t_start))


def abs_stats(x: np.ndarray) -> tuple[Any, Any]:
    """``(max |x|, RMS x)`` along axis 0 (NaN for no samples): floats for 1-D ``x``, else
    arrays."""
    x = np.asarray(x, dtype=float)
    if x.shape[0] == 0:
        nan = np.full(x.shape[1:], math.nan)
        return (nan, nan) if x.ndim > 1 else (math.nan, math.nan)
    return np.nanmax(np.abs(x), axis=0), np.sqrt(np.nanmean(x * x, axis=0))


def total_variation(x: np.ndarray) -> np.ndarray | float:
    """Sum of ``|x[k+1] - x[k]|`` along axis 0: chattering of an input."""
    x = np.asarray(x, dtype=float)
    if x.shape[0] < 2:
        return np.zeros(x.shape[1:]) if x.ndim > 1 else 0.0
    out: np.ndarray | float = np.nansum(np.abs(np.diff(x, axis=0)), axis=0)
    return out


def surfaces_array(data: np.ndarray) -> np.ndarray:
    """Reshape ``/crane/controller/surfaces`` rows (9 values) to ``(n, 3 surfaces, 3 axes)``."""
    data = np.asarray(data, dtype=float)
    if data.ndim != 2 or data.shape[1] != 9:
        raise ValueError(f'surfaces need 9 values per row (s1, s2, S x 3 axes), got '
                         f'shape {data.shape}')
    return data.reshape(-1, 3, 3)


def manhattan_norms(data: np.ndarray) -> dict[str, np.ndarray]:
    """``{'s1': ||s1(t)||_1, 's2': ..., 'S': ...}`` per sample from surface rows."""
    s = np.abs(surfaces_array(data))
    return {name: s[:, i, :].sum(axis=1) for i, name in enumerate(SURFACES)}


@dataclasses.dataclass(frozen=True)
class CommandTiming:
    """Commands versus states: ``late`` answered after the next state, ``missed`` never."""

    states: int
    commands: int
    answered: int
    late: int
    missed: int
    max_latency_ms: float
    p99_latency_ms: float


def command_timing(state_stamp: np.ndarray, state_log: np.ndarray, cmd_stamp: np.ndarray,
                   cmd_log: np.ndarray) -> CommandTiming:
    """Count late and missed commands.

    A command answers state k if it carries k's stamp. It is late if its log time is after the
    log time of state k+1; state k is missed if no command answers it. The last state is not
    judged (the run ended before its answer could be due).
    """
    ss = np.asarray(state_stamp, dtype=np.int64)
    sl = np.asarray(state_log, dtype=np.int64)
    cs = np.asarray(cmd_stamp, dtype=np.int64)
    cl = np.asarray(cmd_log, dtype=np.int64)
    n = len(ss)
    if n < 2:
        return CommandTiming(n, len(cs), 0, 0, 0, math.nan, math.nan)
    order = np.argsort(ss, kind='stable')
    ss, sl = ss[order], sl[order]
    _, first = np.unique(ss, return_index=True)
    ss, sl = ss[first], sl[first]
    judged_stamp, judged_log, next_log = ss[:-1], sl[:-1], sl[1:]
    # first command for each stamp (in log order)
    corder = np.lexsort((cl, cs))
    cs_s, cl_s = cs[corder], cl[corder]
    ucs, cfirst = np.unique(cs_s, return_index=True)
    ucl = cl_s[cfirst]
    pos = np.searchsorted(ucs, judged_stamp)
    pos_c = np.clip(pos, 0, max(len(ucs) - 1, 0))
    found = (pos < len(ucs)) & (ucs[pos_c] == judged_stamp) if len(ucs) else \
        np.zeros(len(judged_stamp), bool)
    ans_log = np.where(found, ucl[pos_c] if len(ucs) else 0, 0)
    late = found & (ans_log > next_log)
    lat = (ans_log[found] - judged_log[found]) * 1e-6
    return CommandTiming(
        states=n, commands=len(cs), answered=int(found.sum()), late=int(late.sum()),
        missed=int((~found).sum()),
        max_latency_ms=float(lat.max()) if lat.size else math.nan,
        p99_latency_ms=float(np.percentile(lat, 99)) if lat.size else math.nan)


def missing_samples(stamp: np.ndarray, period_ns: int = 1_000_000) -> tuple[int, int]:
    """Samples missing from a stream stamped every ``period_ns``: ``(missing, gaps)``.

    The plant stamps consecutive states exactly one period apart in both time modes, so a jump
    of ``n`` periods between neighbours in stamp order is ``n - 1`` lost states (a lagging
    recorder); duplicates count nothing.

    Parameters
    ----------
    stamp
        Header stamps [ns], any order.
    period_ns
        Nominal spacing [ns].
    """
    st = np.unique(np.asarray(stamp, dtype=np.int64))
    if st.size < 2:
        return 0, 0
    steps = np.rint(np.diff(st) / period_ns).astype(np.int64)
    jumps = steps[steps > 1]
    return int((jumps - 1).sum()), int(jumps.size)


def deviation(stamp_a: np.ndarray, x_a: np.ndarray, stamp_b: np.ndarray,
              x_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Max and RMS of ``|x_a - x_b|`` over equal stamps, per column, and the number joined."""
    _, ia, ib = np.intersect1d(np.asarray(stamp_a), np.asarray(stamp_b), return_indices=True)
    if ia.size == 0:
        w = np.asarray(x_a).shape[1] if np.asarray(x_a).ndim > 1 else 1
        return np.full(w, math.nan), np.full(w, math.nan), 0
    d = np.asarray(x_a, dtype=float)[ia] - np.asarray(x_b, dtype=float)[ib]
    return np.nanmax(np.abs(d), axis=0), np.sqrt(np.nanmean(d * d, axis=0)), int(ia.size)


def targets_from_setpoints(sp_stamp: np.ndarray, sp_position: np.ndarray,
                           n_axes: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Final target and the stamp [ns] of the setpoint that set it, per axis.

    NaN entries (joints a setpoint does not name) keep the previous target; an axis never
    named has target NaN and stamp -1.
    """
    target = np.full(n_axes, math.nan)
    when = np.full(n_axes, -1, dtype=np.int64)
    pos = np.asarray(sp_position, dtype=float).reshape(len(sp_stamp), -1)
    for k in np.argsort(np.asarray(sp_stamp), kind='stable'):
        for j in range(min(n_axes, pos.shape[1])):
            v = pos[k, j]
            if math.isfinite(v) and v != target[j]:
                target[j] = v
                when[j] = int(sp_stamp[k])
    return target, when


@dataclasses.dataclass
class RunMetrics:
    """All metrics of one run (values per axis keyed by joint name)."""

    duration_s: float
    step: dict[str, StepMetrics]
    swing_max: dict[str, float]
    swing_residual: dict[str, float]
    delta_max: float
    delta_rms: float
    input_peak: dict[str, float]
    input_rms: dict[str, float]
    input_tv: dict[str, float]
    surfaces: dict[str, dict[str, float]]
    timing: CommandTiming | None
    faults: list[str]
    counts: dict[str, int]
    band: float = 0.02
    states_missing: int = 0          # joint states lost before the recorder took them

    def rows(self) -> list[tuple[str, str, float | int | str]]:
        """Flat ``(metric, unit, value)`` rows, in table order."""
        out: list[tuple[str, str, Any]] = [('duration', 's', self.duration_s)]
        units = {'trolley_x': 'm', 'bridge_y': 'm', 'drum_psi': 'rad'}
        force = {'trolley_x': 'N', 'bridge_y': 'N', 'drum_psi': 'N m'}
        for j, m in self.step.items():
            out += [(f'{j} target', units[j], m.target),
                    (f'{j} rise time', 's', m.rise_time),
                    (f'{j} overshoot', '%', m.overshoot_pct),
                    (f'{j} settling time ({100 * self.band:g}%)', 's', m.settling_time),
                    (f'{j} steady-state error', units[j], m.steady_state_error)]
        for j, v in self.swing_max.items():
            out.append((f'{j} max |angle|', 'deg', math.degrees(v)))
        for j, v in self.swing_residual.items():
            out.append((f'{j} residual |angle|', 'deg', math.degrees(v)))
        out += [('delta max |.|', 'mm', 1e3 * self.delta_max),
                ('delta RMS', 'mm', 1e3 * self.delta_rms)]
        for j in self.input_peak:
            out += [(f'u {j} peak |.|', force[j], self.input_peak[j]),
                    (f'u {j} RMS', force[j], self.input_rms[j]),
                    (f'u {j} total variation', force[j], self.input_tv[j])]
        for s, d in self.surfaces.items():
            out += [(f'||{s}||_1 max', '-', d['max']), (f'||{s}||_1 mean', '-', d['mean']),
                    (f'||{s}||_1 final', '-', d['final'])]
        if self.timing is not None:
            out += [('states', '-', self.timing.states),
                    ('commands late', '-', self.timing.late),
                    ('commands missed', '-', self.timing.missed),
                    ('command latency p99', 'ms', self.timing.p99_latency_ms)]
        out.append(('states missing (gaps)', '-', self.states_missing))
        out.append(('faults', '-', len(self.faults)))
        return out


def _scenario_targets(run_info: Mapping[str, Any], t0_ns: int
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Targets from the run info's ``scenario.setpoints`` (``{t, <joint>: value}`` entries,
    ``t`` in s from the first state) when no ``/crane/setpoint`` was recorded."""
    target = np.full(3, math.nan)
    when = np.full(3, -1, dtype=np.int64)
    scenario = run_info.get('scenario') if isinstance(run_info, Mapping) else None
    sps = scenario.get('setpoints') if isinstance(scenario, Mapping) else None
    if not isinstance(sps, list):
        return target, when
    rows, stamps = [], []
    for sp in sps:
        if not isinstance(sp, Mapping):
            continue
        try:
            t = float(sp.get('t', 0.0))
            rows.append([float(sp[j]) if j in sp else math.nan for j in names.ACTUATED_JOINTS])
        except (TypeError, ValueError):
            continue
        stamps.append(t0_ns + round(t * 1e9))
    if rows:
        target, when = targets_from_setpoints(np.asarray(stamps), np.asarray(rows))
    return target, when


def _nan_dict(keys: Sequence[str]) -> dict[str, float]:
    return dict.fromkeys(keys, math.nan)


def run_metrics(data: Any, config: MetricsConfig = MetricsConfig()) -> RunMetrics:
    """Compute every metric of a loaded bag (:class:`crane_ros.bag.reader.BagData`).

    Targets per actuated axis: the final ``/crane/setpoint`` value naming it (step start: that
    setpoint's stamp, or the first state if earlier); without recorded setpoints, the run
    info's ``scenario.setpoints``; else the final ``/crane/reference`` position; else none (no
    step metrics).
    """
    js = data.get(names.TOPIC_JOINT_STATES)
    sw = data.get(names.TOPIC_SWING_STATES)
    cmd = data.get(names.TOPIC_EFFORT_COMMAND)
    sp = data.get(names.TOPIC_SETPOINT)
    ref = data.get(names.TOPIC_REFERENCE)
    surf = data.get(names.TOPIC_SURFACES)
    fault = data.get(names.TOPIC_FAULT)
    act = names.ACTUATED_JOINTS
    counts = {t: len(td) for t, td in data.topics.items()}
    duration = 0.0
    step: dict[str, StepMetrics] = {}
    if js is not None:
        t = (js.stamp - data.t0_ns) * 1e-9
        duration = float(t[-1] - t[0]) if len(t) else 0.0
        if sp is not None:
            cols = [sp.names.index(j) if j in sp.names else None for j in act]
            pos = np.column_stack([sp.fields['position'][:, c] if c is not None else
                                   np.full(len(sp), math.nan) for c in cols])
            target, when = targets_from_setpoints(sp.stamp, pos)
        else:
            target, when = _scenario_targets(getattr(data, 'run_info', {}) or {}, data.t0_ns)
        for i, j in enumerate(act):
            if j not in js.names:
                continue
            y = js.column('position', j)
            tgt, t_start = float(target[i]), None
            if math.isfinite(tgt):
                t_start = max(float((when[i] - data.t0_ns) * 1e-9), float(t[0]))
            elif ref is not None and j in ref.names:
                rcol = ref.column('position', j)
                ok = np.isfinite(rcol)
                if ok.any():
                    tgt = float(rcol[ok][-1])
            if not math.isfinite(tgt):
                step[j] = StepMetrics(math.nan, float(y[0]), *([math.nan] * 5))
                continue
            step[j] = step_metrics(t, y, tgt, t_start=t_start, config=config)
    # swing: max, and residual after the slowest axis settled (else the final window)
    swing_max = _nan_dict(names.SWING_JOINTS[:2])
    swing_res = _nan_dict(names.SWING_JOINTS[:2])
    d_max = d_rms = math.nan
    if sw is not None:
        ts = (sw.stamp - data.t0_ns) * 1e-9
        moving = [m for m in step.values() if math.isfinite(m.overshoot_pct)]
        if moving and all(math.isfinite(m.settling_time) for m in moving):
            t_res = max(m.settled_at for m in moving)
        else:
            t_res = float(ts[-1]) - config.final_window
        for j in names.SWING_JOINTS[:2]:
            if j in sw.names:
                th = sw.column('position', j)
                swing_max[j] = float(np.nanmax(np.abs(th)))
                sel = ts >= t_res
                swing_res[j] = float(np.nanmax(np.abs(th[sel]))) if sel.any() else math.nan
        if names.SWING_JOINTS[2] in sw.names:
            d = sw.column('position', names.SWING_JOINTS[2])
            d_max, d_rms = (float(v) for v in abs_stats(d))
    u_src = cmd if cmd is not None else js
    peak, rms, tv = _nan_dict(act), _nan_dict(act), _nan_dict(act)
    if u_src is not None:
        for j in act:
            if j in u_src.names:
                u = u_src.column('effort', j)
                if np.isfinite(u).any():
                    p_, r_ = abs_stats(u)
                    peak[j], rms[j], tv[j] = float(p_), float(r_), float(total_variation(u))
    surfaces: dict[str, dict[str, float]] = {}
    from crane_ros.bag.dataset import controller_name
    lqr = controller_name(getattr(data, 'run_info', None) or {}) == 'lqr'
    if surf is not None and surf.fields['data'].shape[1] == 9:
        t_s = (surf.stamp - data.t0_ns) * 1e-9
        for s, v in manhattan_norms(surf.fields['data']).items():
            surfaces[s] = {'max': float(np.nanmax(v)), 'mean': float(np.nanmean(v)),
                           'final': float(v[-1]),
                           'integral': float(np.trapezoid(v, t_s)) if len(v) > 1 else 0.0}
            if lqr:   # LQR has no sliding surfaces (it publishes zeros): n/a, not 0
                surfaces[s] = dict.fromkeys(surfaces[s], math.nan)
    timing = None
    if js is not None and cmd is not None:
        timing = command_timing(js.stamp, js.log_time, cmd.stamp, cmd.log_time)
    elif js is not None:
        timing = command_timing(js.stamp, js.log_time, np.zeros(0, np.int64),
                                np.zeros(0, np.int64))
    faults = list(fault.fields['text']) if fault is not None else []
    missing = missing_samples(js.stamp)[0] if js is not None else 0
    return RunMetrics(duration, step, swing_max, swing_res, d_max, d_rms, peak, rms, tv,
                      surfaces, timing, faults, counts, config.band, missing)


def metric_table(runs: Mapping[str, RunMetrics]) -> str:
    """Markdown table with one value column per run."""
    labels = list(runs)
    keys: list[tuple[str, str]] = []
    for r in runs.values():
        for k, u, _ in r.rows():
            if (k, u) not in keys:
                keys.append((k, u))
    vals = {lab: {k: v for k, _, v in r.rows()} for lab, r in runs.items()}
    lines = ['| metric | unit | ' + ' | '.join(labels) + ' |',
             '|---|---|' + '---|' * len(labels)]
    for k, u in keys:
        lines.append(f'| {k} | {u} | ' + ' | '.join(_fmt(vals[lab].get(k)) for lab in labels)
                     + ' |')
    return '\n'.join(lines)


def _fmt(v: Any) -> str:
    if v is None:
        return '-'
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, float) and not math.isfinite(v):
        return 'n/a'
    if isinstance(v, float):
        a = abs(v)
        if a != 0 and (a >= 1e5 or a < 1e-3):
            return f'{v:.3e}'
        return f'{v:.4g}'
    return str(v)


def run_deviation(disturbed: Any, nominal: Any) -> dict[str, tuple[float, float]]:
    """Disturbance-induced deviation: ``{state: (max, RMS)}`` of disturbed minus nominal run.

    Both are loaded bags of the same scenario; states are joined on equal stamps of
    ``/crane/joint_states`` (x, y, psi) and ``/crane/swing_states`` (thx, thy, delta).
    """
    out: dict[str, tuple[float, float]] = {}
    for topic, joints in ((names.TOPIC_JOINT_STATES, names.ACTUATED_JOINTS),
                          (names.TOPIC_SWING_STATES, names.SWING_JOINTS)):
        a, b = disturbed.get(topic), nominal.get(topic)
        if a is None or b is None:
            for j in joints:
                out[j] = (math.nan, math.nan)
            continue
        cols = [j for j in joints if j in a.names and j in b.names]
        xa = np.column_stack([a.column('position', j) for j in cols])
        xb = np.column_stack([b.column('position', j) for j in cols])
        mx, rms, _ = deviation(a.stamp, xa, b.stamp, xb)
        for i, j in enumerate(cols):
            out[j] = (float(mx[i]), float(rms[i]))
    return out
