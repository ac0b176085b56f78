"""The scorecard's figures of one case and controller, and the case function that runs it.

:func:`score_case` runs one case document (simulate or graph engine, the sweep's
:func:`crane_ros.sweep.engine.run_sim_case` / :func:`~crane_ros.sweep.engine.run_graph_case`)
and :func:`scorecard_figures` computes every figure from the run's (loaded or simulated) bag
with :mod:`crane_ros.metrics` (one definition of each figure) and
:mod:`crane_ros.evaluate.yardstick`. Definitions: ``docs/scorecard.md``.
"""

from __future__ import annotations

import math
from pathlib import Path
import time
import traceback
from typing import Any

import numpy as np

from crane_ros import metrics
from crane_ros.contract import names
from crane_ros.evaluate.yardstick import limits_of, move_yardstick, overshoot_floor
from crane_ros.runconfig.scenario import parse_scenario, Scenario
from crane_ros.sweep.engine import (
    CaseResult,
    fault_code,
    run_graph_case,
    run_sim_case,
    trim_bag,
    worker_name,
)

__all__ = ['SCORE_COLUMNS', 'score_case', 'scorecard_figures']

#: The figures of one case and controller (units in the name), in CSV order.
SCORE_COLUMNS: tuple[str, ...] = (
    'settling_s', 'yardstick_s', 'yardstick_ratio', 'moves', 'moves_scored',
    'overshoot_pct', 'overshoot_excess_pct',
    'swing_max_deg', 'swing_residual_deg', 'delta_max_mm',
    'u_peak_x', 'u_peak_y', 'u_peak_psi', 'u_peak_pct', 'saturation_s', 'energy_kj',
    'final_error_x_m', 'final_error_y_m', 'final_error_psi_rad', 'final_error_mm',
    'cpu_p50_us', 'cpu_p99_us', 'cpu_steps',
    'graph_time_s', 'faults', 'fault_time_s',
)


def _moves(data: Any, sc: Scenario, swing_bound_deg: float, out: dict[str, float]) -> None:
    """Settling, yardstick and overshoot of the scored moves (the worst ratio's move)."""
    lim = limits_of(sc, math.radians(swing_bound_deg))
    found = metrics.move_metrics(data)
    out['moves'] = float(len(found))
    worst: tuple[float, float, float] | None = None       # (ratio, settling, yardstick)
    over, excess, scored = [], [], 0
    for m in found:
        if not m.axes:
            continue
        acc = _acceleration(data, m.t_start)
        ys = move_yardstick(m.start, m.velocity, m.target, m.axes, lim, acceleration=acc)
        if m.t_end - m.t_start < ys:     # interrupted before even the optimum settles
            continue
        scored += 1
        st = m.settling_time if math.isfinite(m.settling_time) else math.inf
        ratio = st / ys if ys > 0 else math.nan
        if worst is None or ratio > worst[0] or math.isnan(worst[0]):
            worst = (ratio, st, ys)
        floor = overshoot_floor(m.start, m.velocity, m.target, m.axes, lim, acc)
        over.append(m.overshoot_pct)
        excess.append(max(0.0, m.overshoot_pct - floor))
    out['moves_scored'] = float(scored)
    if worst is not None:
        out['yardstick_ratio'], out['settling_s'], out['yardstick_s'] = worst
    if over:
        out['overshoot_pct'], out['overshoot_excess_pct'] = max(over), max(excess)


def _acceleration(data: Any, t: float, window: float = 0.05) -> tuple[float, ...]:
    """The actuated axes' accelerations at ``t`` [s from the first state]: the joint rates'
    mean slope over the ``window`` before it (0 where that is under 1e-3 or unknown)."""
    js = data.get(names.TOPIC_JOINT_STATES)
    ts = (np.asarray(js.stamp) - int(data.t0_ns)) * 1e-9
    if t - window < ts[0]:
        return (0.0, 0.0, 0.0)
    out = []
    for j in names.ACTUATED_JOINTS:
        qd = np.asarray(js.column('velocity', j), float)
        a = float(np.interp(t, ts, qd) - np.interp(t - window, ts, qd)) / window
        out.append(a if math.isfinite(a) and abs(a) >= 1e-3 else 0.0)
    return tuple(out)


def _effort(data: Any, sc: Scenario, out: dict[str, float]) -> None:
    """Peak effort, time in saturation, energy: each command with the state it answers
    (held over the step after it; without commands, the joint states' applied effort)."""
    js = data.get(names.TOPIC_JOINT_STATES)
    cmd = data.get(names.TOPIC_EFFORT_COMMAND)
    cols = names.ACTUATED_JOINTS
    qd_all = np.column_stack([js.column('velocity', j) for j in cols])
    if cmd is not None and len(cmd) and all(j in cmd.names for j in cols):
        _, ic, ij = np.intersect1d(np.asarray(cmd.stamp), np.asarray(js.stamp),
                                   return_indices=True)
        u = np.column_stack([cmd.column('effort', j) for j in cols])[ic]
        qd, stamp = qd_all[ij], np.asarray(js.stamp)[ij]
    else:
        u = np.column_stack([js.column('effort', j) for j in cols])
        qd, stamp = qd_all, np.asarray(js.stamp)
    t = (stamp - int(data.t0_ns)) * 1e-9
    limit = np.minimum(np.asarray(sc.config.plant.effort_limit, float),
                       np.asarray(sc.controller.u_max, float))
    peak, _ = metrics.abs_stats(u)
    for a, v in zip(('x', 'y', 'psi'), peak):
        out[f'u_peak_{a}'] = float(v)
    out['u_peak_pct'] = float(np.nanmax(100.0 * np.asarray(peak) / limit))
    out['saturation_s'] = metrics.saturation_time(t, u, limit)
    out['energy_kj'] = 1e-3 * metrics.actuator_energy(t, u, qd)


def scorecard_figures(data: Any, sc: Scenario, swing_bound_deg: float = 6.0,
                      law_cpu_ns: np.ndarray | None = None) -> dict[str, float]:
    """Every figure of :data:`SCORE_COLUMNS` from a run's bag (cut to ``sc.duration``).

    ``swing_bound_deg``: the swing bound of the yardstick; ``law_cpu_ns``: the thread CPU
    time of each law call (simulate engine; None: the CPU figures are NaN).
    """
    out = dict.fromkeys(SCORE_COLUMNS, math.nan)
    data = trim_bag(data, sc.duration)
    out['fault_time_s'] = metrics.fault_time(data)
    fault = data.get(names.TOPIC_FAULT)
    out['faults'] = float(len(fault)) if fault is not None else 0.0
    if law_cpu_ns is not None and len(law_cpu_ns):
        p50, p99 = np.percentile(np.asarray(law_cpu_ns, float), [50, 99])
        out['cpu_p50_us'], out['cpu_p99_us'] = 1e-3 * p50, 1e-3 * p99
        out['cpu_steps'] = float(len(law_cpu_ns))
    js = data.get(names.TOPIC_JOINT_STATES)
    if js is None or len(js) < 2:
        return out
    rm = metrics.run_metrics(data)
    out['graph_time_s'] = rm.duration_s
    out['swing_max_deg'] = math.degrees(rm.swing_max.get('swing (spatial)', math.nan))
    out['swing_residual_deg'] = math.degrees(rm.swing_residual.get('swing (spatial)',
                                                                   math.nan))
    out['delta_max_mm'] = 1e3 * rm.delta_max
    err = []
    for a, j in zip(('x', 'y', 'psi'), names.ACTUATED_JOINTS):
        m = rm.step.get(j)
        e = -m.steady_state_error if m is not None else math.nan
        out[f'final_error_{a}{"_rad" if a == "psi" else "_m"}'] = e
        err.append(abs(e) * (sc.config.plant_model.r if a == 'psi' else 1.0))
    fin = [e for e in err if math.isfinite(e)]
    out['final_error_mm'] = 1e3 * max(fin) if fin else math.nan
    _effort(data, sc, out)
    _moves(data, sc, swing_bound_deg, out)
    return {k: float(v) for k, v in out.items()}


def score_case(doc: dict[str, Any], engine: str = 'simulate', out_dir: str | None = None,
               timeout: float | None = None, swing_bound_deg: float = 6.0) -> CaseResult:
    """Run one case document and compute its scorecard figures; never raises for a bad run.

    The arguments are those of :func:`crane_ros.sweep.engine.run_case`, plus the case's
    swing bound (the yardstick's). ``status``: ``ok``, the fault code (figures up to the
    fault), or ``error`` (the evaluation itself failed: the exception in ``fault``).
    """
    t0 = time.perf_counter()
    worker = worker_name()
    try:
        sc = parse_scenario(dict(doc), None)
        bag, cpu = '', None
        if engine == 'simulate':
            res, data = run_sim_case(sc)
            fault = res.fault or ''
            cpu = res.extra.get('law_cpu_ns')
        elif engine == 'graph':
            if out_dir is None:
                raise ValueError('the graph engine needs out_dir')
            fault, data, bag = run_graph_case(sc, Path(out_dir), timeout=timeout)
        else:
            raise ValueError(f'unknown engine {engine!r}')
        figures = scorecard_figures(data, sc, swing_bound_deg, cpu)
    except Exception as exc:  # a case that raises is a row, not a lost evaluation
        tb = traceback.format_exception_only(type(exc), exc)[-1].strip()
        return CaseResult('error', dict.fromkeys(SCORE_COLUMNS, math.nan), tb, worker,
                          time.perf_counter() - t0)
    return CaseResult(fault_code(fault) if fault else 'ok', figures, fault, worker,
                      time.perf_counter() - t0, bag)
