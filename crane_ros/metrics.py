"""Performance metrics of crane runs, computed on arrays (pure: no rclpy, no file access).

Step-response metrics per actuated axis and per setpoint change (rise time, overshoot, settling
time from the change and from the end of the reference ramp, steady-state error against the
final target), swing (per axis and as the spatial cable angle) and axial-oscillation measures,
input effort and chattering (total variation), Manhattan norms of the sliding surfaces, the
deviation a disturbance causes between two runs, and late / missed command counts from the
log times (real time; in lock-step only the recorder's receive lag, named so).
:func:`run_metrics` gathers them all from a :class:`crane_ros.bag.arrays.BagData`; the targets
come from the bag (``/crane/target``, else ``/crane/setpoint``).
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
    'spatial_swing',
    'steady_state_error',
    'step_metrics',
    'surfaces_array',
    'target_changes',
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
    residual_delay
        Residual swing: the largest swing from this long after the slowest axis settled on
        [s] (issue 13's definition: a swing-planned move reaches the band while the load
        still decelerates, for a moment, at its planned swing angle).
    """

    band: float = 0.02
    rise_low: float = 0.1
    rise_high: float = 0.9
    final_window: float = 1.0
    min_step: float = 1e-6
    residual_delay: float = 1.0

    def __post_init__(self) -> None:
        require_range('band', self.band, 1e-6, 0.5)
        require_range('rise_low', self.rise_low, 0.0, 1.0)
        require_range('rise_high', self.rise_high, 0.0, 1.0)
        if self.rise_low >= self.rise_high:
            raise ParameterError("parameter 'rise_low' must be < 'rise_high'")
        require_positive('final_window', self.final_window)
        require_positive('min_step', self.min_step)
        require_range('residual_delay', self.residual_delay, 0.0, 60.0)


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
    ramp_end: float = math.nan    # the reference reached the target, from the change [s]

    @property
    def settled_at(self) -> float:
        """Absolute settling instant (``t_start + settling_time``) [s]."""
        return self.t_start + self.settling_time

    @property
    def settling_after_ramp(self) -> float:
        """Settling time measured from the end of the reference ramp [s] (negative: settled
        into the band before the reference arrived)."""
        return self.settling_time - self.ramp_end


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


def spatial_swing(thx: np.ndarray, thy: np.ndarray) -> np.ndarray:
    """Angle of the cable from the vertical [rad]: ``arccos(cos thx cos thy)``.

    The cable direction of the model is ``(sin thx, sin thy cos thx, cos thy cos thx)``
    (:mod:`crane_ros.model`); to second order this is ``hypot(thx, thy)`` (0.25 % apart at
    10 deg on both axes).
    """
    c = np.cos(np.asarray(thx, dtype=float)) * np.cos(np.asarray(thy, dtype=float))
    out: np.ndarray = np.arccos(np.clip(c, -1.0, 1.0))
    return out


def _columns(td: Any, joints: Sequence[str]) -> np.ndarray:
    cols = [td.names.index(j) if j in td.names else None for j in joints]
    pos = td.fields['position']
    return np.column_stack([pos[:, c] if c is not None else np.full(len(td), math.nan)
                            for c in cols])


def target_changes(data: Any) -> tuple[np.ndarray, np.ndarray, str]:
    """The run's targets over time, from the bag.

    Source, in this order: ``/crane/target`` (what the controller accepted: full x, y, psi),
    ``/crane/setpoint`` (what it was asked; a joint a setpoint does not name is NaN), the run
    info's ``scenario.setpoints`` (bags recorded before the t = 0 setpoint went over the topic).

    Returns
    -------
    tuple
        ``(stamps [ns] (k,), targets (k, 3), source)``; a stamp before the first state (0 =
        apply on arrival before the start) is the first state's stamp; sorted by stamp.
    """
    act = names.ACTUATED_JOINTS
    t0 = int(data.t0_ns)
    for topic in (names.TOPIC_TARGET, names.TOPIC_SETPOINT):
        td = data.get(topic)
        if td is not None and len(td):
            stamps = np.maximum(np.asarray(td.stamp, dtype=np.int64), t0)
            order = np.argsort(stamps, kind='stable')
            return stamps[order], _columns(td, act)[order], topic
    stamps_l, rows = _scenario_rows(getattr(data, 'run_info', {}) or {}, t0)
    if rows:
        stamps = np.maximum(np.asarray(stamps_l, dtype=np.int64), t0)
        order = np.argsort(stamps, kind='stable')
        return stamps[order], np.asarray(rows, dtype=float)[order], 'run_info'
    return np.zeros(0, dtype=np.int64), np.zeros((0, 3)), ''


def _axis_changes(stamps: np.ndarray, targets: np.ndarray, axis: int) -> list[tuple[int, float]]:
    """``(stamp, target)`` each time the target of ``axis`` changes (NaN: unchanged)."""
    out: list[tuple[int, float]] = []
    cur = math.nan
    for k in range(len(stamps)):
        v = float(targets[k, axis])
        if math.isfinite(v) and v != cur:
            if out and out[-1][0] == int(stamps[k]):
                out[-1] = (int(stamps[k]), v)      # same instant: the later one applies
            else:
                out.append((int(stamps[k]), v))
            cur = v
    return out


def _ramp_end(t: np.ndarray, ref: np.ndarray | None, t_change: float, t_next: float,
              target: float, span: float) -> float:
    """Time from the change until the reference first equals the target [s] (NaN: never)."""
    if ref is None:
        return math.nan
    sel = (t >= t_change) & (t < t_next)
    tol = max(1e-9, 1e-6 * abs(span))
    hit = np.flatnonzero(np.abs(ref[sel] - target) <= tol)
    return float(t[sel][hit[0]] - t_change) if hit.size else math.nan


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
    steps: dict[str, list[StepMetrics]] = dataclasses.field(default_factory=dict)
    lockstep: bool = False           # no late commands by construction: receive lag only
    target_source: str = ''          # topic the targets came from (see target_changes)

    def rows(self) -> list[tuple[str, str, float | int | str]]:
        """Flat ``(metric, unit, value)`` rows, in table order."""
        out: list[tuple[str, str, Any]] = [('duration', 's', self.duration_s)]
        units = {'trolley_x': 'm', 'bridge_y': 'm', 'drum_psi': 'rad'}
        force = {'trolley_x': 'N', 'bridge_y': 'N', 'drum_psi': 'N m'}
        band = f'{100 * self.band:g}%'
        for j, m in self.step.items():
            out.append((f'{j} target', units[j], m.target))
            changes = [s for s in self.steps.get(j, []) if math.isfinite(s.overshoot_pct)]
            if not changes:
                changes = [m]
            for k, c in enumerate(changes):
                p = j if len(changes) == 1 else f'{j} #{k + 1}'
                if len(changes) > 1:
                    out += [(f'{p} change at', 's', c.t_start), (f'{p} target', units[j],
                                                                 c.target)]
                out += [(f'{p} rise time 10-90%', 's', c.rise_time),
                        (f'{p} overshoot', '%', c.overshoot_pct),
                        (f'{p} reference ramp (change to ramp end)', 's', c.ramp_end),
                        (f'{p} settling ({band}) from the change', 's', c.settling_time),
                        (f'{p} settling ({band}) from the ramp end', 's',
                         c.settling_after_ramp)]
            out.append((f'{j} steady-state error', units[j], m.steady_state_error))
        for j, v in self.swing_max.items():
            out.append((f'{j} max |angle|', 'deg', math.degrees(v)))
        for j, v in self.swing_residual.items():
            out.append((f'{j} residual |angle| (from 1 s after settling)', 'deg',
                        math.degrees(v)))
        out += [('delta max |.|', 'mm', 1e3 * self.delta_max),
                ('delta RMS', 'mm', 1e3 * self.delta_rms)]
        for j in self.input_peak:
            out += [(f'u {j} peak |.|', force[j], self.input_peak[j]),
                    (f'u {j} RMS', force[j], self.input_rms[j]),
                    (f'u {j} total variation', force[j], self.input_tv[j])]
        for s, d in self.surfaces.items():
            out += [(f'||{s}||_1 max', '-', d['max']), (f'||{s}||_1 mean', '-', d['mean']),
                    (f'||{s}||_1 final', '-', d['final'])]
        if self.timing is not None and self.lockstep:
            # the plant waits for every command: nothing is late; the log times only show
            # how far behind the recorder received the command after its state
            out += [('states recorded', '-', self.timing.states),
                    ('commands missed', '-', self.timing.missed),
                    ('recorder receive lag p99 (command after state)', 'ms',
                     self.timing.p99_latency_ms)]
        elif self.timing is not None:
            out += [('states recorded', '-', self.timing.states),
                    ('commands late', '-', self.timing.late),
                    ('commands missed', '-', self.timing.missed),
                    ('command latency p99', 'ms', self.timing.p99_latency_ms)]
        out.append(('states missing (gaps)', '-', self.states_missing))
        out.append(('faults', '-', len(self.faults)))
        return out


def _scenario_rows(run_info: Mapping[str, Any], t0_ns: int
                   ) -> tuple[list[int], list[list[float]]]:
    """Stamps and target rows of the run info's ``scenario.setpoints`` (``{t, <joint>: value}``
    entries, ``t`` in s from the first state): old bags without the t = 0 setpoint on the
    topic."""
    scenario = run_info.get('scenario') if isinstance(run_info, Mapping) else None
    sps = scenario.get('setpoints') if isinstance(scenario, Mapping) else None
    rows: list[list[float]] = []
    stamps: list[int] = []
    if not isinstance(sps, list):
        return stamps, rows
    for sp in sps:
        if not isinstance(sp, Mapping):
            continue
        try:
            t = float(sp.get('t', 0.0))
            rows.append([float(sp[j]) if j in sp else math.nan for j in names.ACTUATED_JOINTS])
        except (TypeError, ValueError):
            continue
        stamps.append(t0_ns + round(t * 1e9))
    return stamps, rows


def _is_lockstep(data: Any) -> bool:
    info = getattr(data, 'run_info', {}) or {}
    scenario = info.get('scenario') if isinstance(info, Mapping) else None
    mode = info.get('mode') if isinstance(info, Mapping) else None
    if mode is None and isinstance(scenario, Mapping):
        mode = scenario.get('mode')
    if mode is not None:
        return bool(mode == 'lockstep')
    clock = data.get(names.TOPIC_CLOCK)
    return clock is not None and len(clock) > 0


def _nan_dict(keys: Sequence[str]) -> dict[str, float]:
    return dict.fromkeys(keys, math.nan)


def run_metrics(data: Any, config: MetricsConfig = MetricsConfig()) -> RunMetrics:
    """Compute every metric of a loaded bag (:class:`crane_ros.bag.arrays.BagData`).

    Targets per actuated axis from :func:`target_changes` (``/crane/target``, else
    ``/crane/setpoint``, else the run info of an old bag); each change of an axis's target is
    one step (``steps``; it ends at the next change of that axis), ``step`` is the last one.
    Without any, the final ``/crane/reference`` position is the target; else none (no step
    metrics).
    """
    js = data.get(names.TOPIC_JOINT_STATES)
    sw = data.get(names.TOPIC_SWING_STATES)
    cmd = data.get(names.TOPIC_EFFORT_COMMAND)
    ref = data.get(names.TOPIC_REFERENCE)
    surf = data.get(names.TOPIC_SURFACES)
    fault = data.get(names.TOPIC_FAULT)
    act = names.ACTUATED_JOINTS
    counts = {t: len(td) for t, td in data.topics.items()}
    duration = 0.0
    step: dict[str, StepMetrics] = {}
    steps: dict[str, list[StepMetrics]] = {}
    source = ''
    if js is not None:
        t = (js.stamp - data.t0_ns) * 1e-9
        duration = float(t[-1] - t[0]) if len(t) else 0.0
        sp_stamps, sp_targets, source = target_changes(data)
        ref_at = None
        if ref is not None:
            # the reference sampled at the state stamps (it answers each state)
            idx = np.searchsorted(ref.stamp, js.stamp)
            ok = (idx < len(ref.stamp)) & (ref.stamp[np.clip(idx, 0, len(ref.stamp) - 1)]
                                           == js.stamp)
            ref_at = (idx, ok)
        for i, j in enumerate(act):
            if j not in js.names:
                continue
            y = js.column('position', j)
            rcol = None
            if ref is not None and ref_at is not None and j in ref.names:
                idx, ok = ref_at
                full = ref.column('position', j)
                rcol = np.where(ok, full[np.clip(idx, 0, len(full) - 1)], math.nan)
            changes = _axis_changes(sp_stamps, sp_targets, i)
            if not changes:
                tgt = math.nan
                if ref is not None and j in ref.names:
                    r_all = ref.column('position', j)
                    fin = np.isfinite(r_all)
                    if fin.any():
                        tgt = float(r_all[fin][-1])
                if not math.isfinite(tgt):
                    step[j] = StepMetrics(math.nan, float(y[0]), *([math.nan] * 5))
                    continue
                step[j] = step_metrics(t, y, tgt, config=config)
                steps[j] = [step[j]]
                continue
            axis_steps = []
            for k, (stamp, tgt) in enumerate(changes):
                t_k = max(float((stamp - data.t0_ns) * 1e-9), float(t[0]))
                t_next = (float((changes[k + 1][0] - data.t0_ns) * 1e-9)
                          if k + 1 < len(changes) else math.inf)
                sel = t < t_next
                m = step_metrics(t[sel], y[sel], tgt, t_start=t_k, config=config)
                span = tgt - m.initial if math.isfinite(m.initial) else math.nan
                m = dataclasses.replace(m, ramp_end=_ramp_end(t, rcol, t_k, t_next, tgt, span))
                axis_steps.append(m)
            steps[j] = axis_steps
            # the final target's steady-state error over the run's last window
            last = axis_steps[-1]
            step[j] = dataclasses.replace(last, steady_state_error=steady_state_error(
                t, y, last.target, config.final_window))
    # swing: max, and residual from residual_delay after the slowest axis settled (else the
    # final window)
    swing_keys = (*names.SWING_JOINTS[:2], 'swing (spatial)')
    swing_max = _nan_dict(swing_keys)
    swing_res = _nan_dict(swing_keys)
    d_max = d_rms = math.nan
    if sw is not None:
        ts = (sw.stamp - data.t0_ns) * 1e-9
        moving = [m for m in step.values() if math.isfinite(m.overshoot_pct)]
        if moving and all(math.isfinite(m.settling_time) for m in moving):
            t_res = max(m.settled_at for m in moving) + config.residual_delay
        else:
            t_res = float(ts[-1]) - config.final_window
        for j in names.SWING_JOINTS[:2]:
            if j in sw.names:
                th = sw.column('position', j)
                swing_max[j] = float(np.nanmax(np.abs(th)))
                sel = ts >= t_res
                swing_res[j] = float(np.nanmax(np.abs(th[sel]))) if sel.any() else math.nan
        if all(j in sw.names for j in names.SWING_JOINTS[:2]):
            sp_ang = spatial_swing(sw.column('position', names.SWING_JOINTS[0]),
                                   sw.column('position', names.SWING_JOINTS[1]))
            swing_max['swing (spatial)'] = float(np.nanmax(sp_ang))
            sel = ts >= t_res
            swing_res['swing (spatial)'] = float(np.nanmax(sp_ang[sel])) if sel.any() \
                else math.nan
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
                      surfaces, timing, faults, counts, config.band, missing, steps=steps,
                      lockstep=_is_lockstep(data), target_source=source)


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
