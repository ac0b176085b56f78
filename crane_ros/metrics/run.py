"""All metrics of one run from its loaded bag (:func:`run_metrics`), their table, and the
deviation a disturbance causes between two runs."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import math
from typing import Any

import numpy as np

from crane_ros.contract import names
from crane_ros.contract.faults import is_refusal
from crane_ros.metrics.signals import (
    abs_stats,
    deviation,
    manhattan_norms,
    spatial_swing,
    total_variation,
)
from crane_ros.metrics.step import MetricsConfig, steady_state_error, step_metrics, StepMetrics
from crane_ros.metrics.targets import axis_changes, ramp_end, target_changes
from crane_ros.metrics.timing import command_timing, CommandTiming, missing_samples

__all__ = ['RunMetrics', 'bag_command_timing', 'metric_table', 'run_deviation', 'run_metrics']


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
    refusals: list[str] = dataclasses.field(default_factory=list)   # refused setpoints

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
            out.append((f'{j} max abs angle', 'deg', math.degrees(v)))
        for j, v in self.swing_residual.items():
            out.append((f'{j} residual abs angle (from 1 s after settling)', 'deg',
                        math.degrees(v)))
        out += [('delta max abs', 'mm', 1e3 * self.delta_max),
                ('delta RMS', 'mm', 1e3 * self.delta_rms)]
        for j in self.input_peak:
            out += [(f'u {j} peak abs', force[j], self.input_peak[j]),
                    (f'u {j} RMS', force[j], self.input_rms[j]),
                    (f'u {j} total variation', force[j], self.input_tv[j])]
        for s, d in self.surfaces.items():
            # '<surface> 1-norm <stat>': no '|' in a name (the table would escape it)
            out += [(f'{s} 1-norm max', '-', d['max']), (f'{s} 1-norm mean', '-', d['mean']),
                    (f'{s} 1-norm final', '-', d['final'])]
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
        out.append(('setpoints refused', '-', len(self.refusals)))
        return out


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
    surf = data.get(names.TOPIC_SURFACES)
    fault = data.get(names.TOPIC_FAULT)
    counts = {t: len(td) for t, td in data.topics.items()}
    duration = 0.0
    step: dict[str, StepMetrics] = {}
    steps: dict[str, list[StepMetrics]] = {}
    source = ''
    if js is not None:
        duration, source = _step_figures(data, js, config, step, steps)
    swing_max, swing_res, d_max, d_rms = _swing_figures(sw, step, data.t0_ns, config)
    peak, rms, tv = _input_figures(cmd if cmd is not None else js)
    surfaces = _surface_figures(surf, data.t0_ns)
    timing = bag_command_timing(data)
    texts = [str(t) for t in fault.fields['text']] if fault is not None else []
    faults = [t for t in texts if not is_refusal(t)]
    missing = missing_samples(js.stamp)[0] if js is not None else 0
    return RunMetrics(duration, step, swing_max, swing_res, d_max, d_rms, peak, rms, tv,
                      surfaces, timing, faults, counts, config.band, missing, steps=steps,
                      lockstep=_is_lockstep(data), target_source=source,
                      refusals=[t for t in texts if is_refusal(t)])


def bag_command_timing(data: Any) -> CommandTiming | None:
    """Late and missed commands of a loaded bag by :func:`command_timing` (None: no states).

    The one count of late and missed commands every report gives (``crane-sil analyze``,
    ``result.yaml``), from the bag's receive times.
    """
    js = data.get(names.TOPIC_JOINT_STATES)
    cmd = data.get(names.TOPIC_EFFORT_COMMAND)
    if js is None:
        return None
    if cmd is None:
        return command_timing(js.stamp, js.log_time, np.zeros(0, np.int64),
                              np.zeros(0, np.int64))
    return command_timing(js.stamp, js.log_time, cmd.stamp, cmd.log_time)


def _step_figures(data: Any, js: Any, config: MetricsConfig, step: dict[str, StepMetrics],
                  steps: dict[str, list[StepMetrics]]) -> tuple[float, str]:
    """Fill ``step`` / ``steps`` per actuated axis; return the duration and target source."""
    ref = data.get(names.TOPIC_REFERENCE)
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
    for i, j in enumerate(names.ACTUATED_JOINTS):
        if j not in js.names:
            continue
        y = js.column('position', j)
        rcol = None
        if ref is not None and ref_at is not None and j in ref.names:
            idx, ok = ref_at
            full = ref.column('position', j)
            rcol = np.where(ok, full[np.clip(idx, 0, len(full) - 1)], math.nan)
        changes = axis_changes(sp_stamps, sp_targets, i)
        if not changes:
            tgt = _final_reference(ref, j)
            if not math.isfinite(tgt):
                step[j] = StepMetrics(math.nan, float(y[0]), *([math.nan] * 5))
                continue
            step[j] = step_metrics(t, y, tgt, config=config)
            steps[j] = [step[j]]
            continue
        steps[j] = _axis_steps(t, y, rcol, changes, data.t0_ns, config)
        # the final target's steady-state error over the run's last window
        last = steps[j][-1]
        step[j] = dataclasses.replace(last, steady_state_error=steady_state_error(
            t, y, last.target, config.final_window))
    return duration, source


def _final_reference(ref: Any, joint: str) -> float:
    """The last finite ``/crane/reference`` position of ``joint`` (NaN: none)."""
    if ref is not None and joint in ref.names:
        r_all = ref.column('position', joint)
        fin = np.isfinite(r_all)
        if fin.any():
            return float(r_all[fin][-1])
    return math.nan


def _axis_steps(t: np.ndarray, y: np.ndarray, rcol: np.ndarray | None,
                changes: list[tuple[int, float]], t0_ns: int,
                config: MetricsConfig) -> list[StepMetrics]:
    """One :class:`StepMetrics` per target change of an axis (each ends at the next)."""
    axis_steps = []
    for k, (stamp, tgt) in enumerate(changes):
        t_k = max(float((stamp - t0_ns) * 1e-9), float(t[0]))
        t_next = (float((changes[k + 1][0] - t0_ns) * 1e-9)
                  if k + 1 < len(changes) else math.inf)
        sel = t < t_next
        m = step_metrics(t[sel], y[sel], tgt, t_start=t_k, config=config)
        span = tgt - m.initial if math.isfinite(m.initial) else math.nan
        m = dataclasses.replace(m, ramp_end=ramp_end(t, rcol, t_k, t_next, tgt, span))
        axis_steps.append(m)
    return axis_steps


def _swing_figures(sw: Any, step: Mapping[str, StepMetrics], t0_ns: int, config: MetricsConfig
                   ) -> tuple[dict[str, float], dict[str, float], float, float]:
    """Swing max, and residual from ``residual_delay`` after the slowest axis settled (else
    the final window); delta max and RMS."""
    swing_keys = (*names.SWING_JOINTS[:2], 'swing (spatial)')
    swing_max = _nan_dict(swing_keys)
    swing_res = _nan_dict(swing_keys)
    d_max = d_rms = math.nan
    if sw is None:
        return swing_max, swing_res, d_max, d_rms
    ts = (sw.stamp - t0_ns) * 1e-9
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
    return swing_max, swing_res, d_max, d_rms


def _input_figures(u_src: Any) -> tuple[dict[str, float], dict[str, float], dict[str, float]]:
    """Peak, RMS and total variation of each actuated axis's effort (NaN: none)."""
    act = names.ACTUATED_JOINTS
    peak, rms, tv = _nan_dict(act), _nan_dict(act), _nan_dict(act)
    if u_src is not None:
        for j in act:
            if j in u_src.names:
                u = u_src.column('effort', j)
                if np.isfinite(u).any():
                    p_, r_ = abs_stats(u)
                    peak[j], rms[j], tv[j] = float(p_), float(r_), float(total_variation(u))
    return peak, rms, tv


def _surface_figures(surf: Any, t0_ns: int) -> dict[str, dict[str, float]]:
    """Max, mean, final and integral of the Manhattan norm of each sliding surface (n/a for
    a law without surfaces: the LQR, most users' laws, which publish zeros)."""
    surfaces: dict[str, dict[str, float]] = {}
    if surf is not None and surf.fields['data'].shape[1] == 9:
        none = not np.any(surf.fields['data'])
        t_s = (surf.stamp - t0_ns) * 1e-9
        for s, v in manhattan_norms(surf.fields['data']).items():
            surfaces[s] = {'max': float(np.nanmax(v)), 'mean': float(np.nanmean(v)),
                           'final': float(v[-1]),
                           'integral': float(np.trapezoid(v, t_s)) if len(v) > 1 else 0.0}
            if none:      # no sliding surfaces (all zeros): n/a, not 0
                surfaces[s] = dict.fromkeys(surfaces[s], math.nan)
    return surfaces


def metric_table(runs: Mapping[str, RunMetrics]) -> str:
    """Markdown table with one value column per run."""
    labels = list(runs)
    keys: list[tuple[str, str]] = []
    for r in runs.values():
        for k, u, _ in r.rows():
            if (k, u) not in keys:
                keys.append((k, u))
    vals = {lab: {k: v for k, _, v in r.rows()} for lab, r in runs.items()}
    lines = ['| metric | unit | ' + ' | '.join(map(_cell, labels)) + ' |',
             '|---|---|' + '---|' * len(labels)]
    for k, u in keys:
        lines.append(f'| {_cell(k)} | {_cell(u)} | '
                     + ' | '.join(_fmt(vals[lab].get(k)) for lab in labels) + ' |')
    return '\n'.join(lines)


def _cell(text: str) -> str:
    # a '|' inside a cell (a run label) would end it
    return str(text).replace('|', '\\|')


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
