"""A run's targets from its bag (``/crane/target``, ``/crane/setpoint`` or the run info), the
changes of one axis's target, and when the reference reached it."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math
from typing import Any

import numpy as np

from crane_ros.contract import names

__all__ = ['axis_changes', 'ramp_end', 'target_changes', 'targets_from_setpoints']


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


def axis_changes(stamps: np.ndarray, targets: np.ndarray, axis: int) -> list[tuple[int, float]]:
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


def ramp_end(t: np.ndarray, ref: np.ndarray | None, t_change: float, t_next: float,
              target: float, span: float) -> float:
    """Time from the change until the reference first equals the target [s] (NaN: never)."""
    if ref is None:
        return math.nan
    sel = (t >= t_change) & (t < t_next)
    tol = max(1e-9, 1e-6 * abs(span))
    hit = np.flatnonzero(np.abs(ref[sel] - target) <= tol)
    return float(t[sel][hit[0]] - t_change) if hit.size else math.nan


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
