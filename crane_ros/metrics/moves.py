"""Moves of a run: the targets accepted at one stamp, and each move's settling and overshoot
measured from the time its target was accepted, against that move's size; the fault's time.

A *move* is one accepted target change: every axis whose target changed at the same stamp
(``/crane/target``, else ``/crane/setpoint``: :func:`crane_ros.metrics.target_changes`). Its
size per axis is ``|target - position at acceptance|``, so a new target given in the middle
of a move is measured against the distance that was left, not against the first move. A move
lasts until the next move (of any axis) or the end of the run.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np

from crane_ros.contract import names
from crane_ros.metrics.step import MetricsConfig, overshoot, settling_time
from crane_ros.metrics.targets import target_changes

__all__ = ['MoveMetrics', 'fault_time', 'move_metrics', 'moves']


@dataclasses.dataclass(frozen=True)
class MoveMetrics:
    """One move (times in s from the first state; per-axis tuples in x, y, psi order).

    ``axes`` are the axes that move: their target changed at this stamp and lies at least
    ``min_step`` from where they were;
    ``settling_time`` (from ``t_start``) is when the last of them entered its band of
    ``band * size`` for good, NaN if one never did before ``t_end``; ``overshoot_pct`` the
    largest overshoot of a moving axis beyond its target in % of its size.
    """

    t_start: float
    t_end: float
    axes: tuple[int, ...]
    start: tuple[float, float, float]
    velocity: tuple[float, float, float]
    target: tuple[float, float, float]
    settling_time: float
    overshoot_pct: float
    axis_settling: tuple[float, float, float]
    axis_overshoot: tuple[float, float, float]

    @property
    def size(self) -> tuple[float, float, float]:
        """``|target - start|`` per axis."""
        return tuple(abs(a - b) for a, b in zip(self.target, self.start))  # type: ignore


def moves(stamps: np.ndarray, targets: np.ndarray
          ) -> list[tuple[int, np.ndarray, np.ndarray]]:
    """``(stamp, full target (3,), changed (3,) bool)`` per stamp at which some axis's
    target changed.

    Rows at one stamp merge (the later wins); a NaN entry keeps the axis's previous target
    (NaN until an axis is first named); ``changed`` marks the axes whose target this move
    changed (the others only keep theirs).
    """
    out: list[tuple[int, np.ndarray, np.ndarray]] = []
    cur = np.full(3, math.nan)
    before = cur.copy()                 # the targets before the move at out[-1]'s stamp
    for k in range(len(stamps)):
        row = np.asarray(targets[k], dtype=float)
        new = cur.copy()
        fin = np.isfinite(row)
        new[fin] = row[fin]
        if np.array_equal(new, cur, equal_nan=True):
            continue
        if out and out[-1][0] == int(stamps[k]):
            out[-1] = (int(stamps[k]), new, ~_same(new, before))
        else:
            before = cur
            out.append((int(stamps[k]), new, ~_same(new, cur)))
        cur = new
    return out


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    out: np.ndarray = (a == b) | (np.isnan(a) & np.isnan(b))
    return out


def move_metrics(data: Any, config: MetricsConfig = MetricsConfig()) -> list[MoveMetrics]:
    """Every move of a loaded (or simulated) bag, with its settling time and overshoot."""
    js = data.get(names.TOPIC_JOINT_STATES)
    if js is None or len(js) < 2:
        return []
    t = (np.asarray(js.stamp) - int(data.t0_ns)) * 1e-9
    cols = [j for j in names.ACTUATED_JOINTS if j in js.names]
    if len(cols) != 3:
        return []
    q = np.column_stack([js.column('position', j) for j in cols])
    qd = np.column_stack([js.column('velocity', j) for j in cols])
    stamps, targets, _ = target_changes(data)
    found = moves(stamps, targets)
    out = []
    for m, (stamp, target, changed) in enumerate(found):
        t_k = max(float((stamp - int(data.t0_ns)) * 1e-9), float(t[0]))
        t_end = (float((found[m + 1][0] - int(data.t0_ns)) * 1e-9) if m + 1 < len(found)
                 else math.inf)
        out.append(_one_move(t, q, qd, t_k, t_end, target, changed, config))
    return out


def _one_move(t: np.ndarray, q: np.ndarray, qd: np.ndarray, t_k: float, t_end: float,
              target: np.ndarray, changed: np.ndarray, config: MetricsConfig) -> MoveMetrics:
    """A move's figures: the axes whose target it changed and that have a way to go."""
    sel = (t >= t_k) & (t < t_end)
    i0 = int(np.flatnonzero(t >= t_k)[0]) if np.any(t >= t_k) else len(t) - 1
    start = q[i0]
    axes, settle, over = [], [math.nan] * 3, [math.nan] * 3
    for i in range(3):
        if not changed[i] or not math.isfinite(target[i]) \
                or abs(target[i] - start[i]) < config.min_step:
            continue
        axes.append(i)
        ts, ys = t[sel] - t_k, q[sel, i]
        settle[i] = settling_time(ts, ys, float(target[i]), float(start[i]), config.band)
        over[i] = overshoot(ys, float(target[i]), float(start[i]))[0]
    st = [settle[i] for i in axes]
    return MoveMetrics(
        t_start=t_k, t_end=t_end, axes=tuple(axes),
        start=(float(start[0]), float(start[1]), float(start[2])),
        velocity=(float(qd[i0, 0]), float(qd[i0, 1]), float(qd[i0, 2])),
        target=(float(target[0]), float(target[1]), float(target[2])),
        settling_time=(max(st) if st and all(math.isfinite(v) for v in st) else math.nan),
        overshoot_pct=max((over[i] for i in axes), default=math.nan),
        axis_settling=(settle[0], settle[1], settle[2]),
        axis_overshoot=(over[0], over[1], over[2]))


def fault_time(data: Any) -> float:
    """Time of the run's first fault [s from the first state] (NaN: no fault).

    ``/crane/fault`` has no header: a bag stamps it with the latest joint state's stamp (the
    simulation with the step it happened in).
    """
    fault = data.get(names.TOPIC_FAULT)
    if fault is None or len(fault) == 0:
        return math.nan
    return float((int(np.min(fault.stamp)) - int(data.t0_ns)) * 1e-9)
