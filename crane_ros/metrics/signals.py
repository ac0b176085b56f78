"""Signal measures: peak and RMS, total variation (chattering), Manhattan norms of the sliding
surfaces, the spatial swing angle, and the deviation between two runs joined on stamps."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = [
    'SURFACES',
    'abs_stats',
    'actuator_energy',
    'deviation',
    'manhattan_norms',
    'saturation_time',
    'spatial_swing',
    'surfaces_array',
    'total_variation',
]

#: The sliding surfaces of ``/crane/controller/surfaces``, in row order.
SURFACES = ('s1', 's2', 'S')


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


def spatial_swing(thx: np.ndarray, thy: np.ndarray) -> np.ndarray:
    """Angle of the cable from the vertical [rad]: ``arccos(cos thx cos thy)``.

    The cable direction of the model is ``(sin thx, sin thy cos thx, cos thy cos thx)``
    (:mod:`crane_ros.plant.model`); to second order this is ``hypot(thx, thy)`` (0.25 % apart at
    10 deg on both axes).
    """
    c = np.cos(np.asarray(thx, dtype=float)) * np.cos(np.asarray(thy, dtype=float))
    out: np.ndarray = np.arccos(np.clip(c, -1.0, 1.0))
    return out


def _hold_dt(t: np.ndarray) -> np.ndarray:
    """How long each sample holds: the time to the next one (the last holds the median step)."""
    t = np.asarray(t, dtype=float)
    if t.size < 2:
        return np.zeros(t.size)
    dt = np.diff(t)
    return np.append(dt, float(np.median(dt)))


def saturation_time(t: np.ndarray, u: np.ndarray, limit: np.ndarray,
                    rtol: float = 1e-6) -> float:
    """Time [s] during which at least one axis's applied effort sits at its limit.

    ``u`` (n, k) is the applied effort, ``limit`` (k,) the saturation limit (the tighter of
    the plant's ``effort_limit`` and the controller's ``u_max``); a sample counts when
    ``|u_i| >= (1 - rtol) limit_i`` on any axis and holds until the next sample (zero-order
    hold, as the plant applies it).
    """
    u = np.abs(np.asarray(u, dtype=float))
    if u.shape[0] == 0:
        return 0.0
    lim = np.asarray(limit, dtype=float).reshape(1, -1)
    at = np.any(u >= (1.0 - rtol) * lim, axis=1)
    return float(np.sum(_hold_dt(t)[at]))


def actuator_energy(t: np.ndarray, u: np.ndarray, qd: np.ndarray) -> float:
    """Energy the actuators deliver [J]: ``sum_i integral max(0, u_i qd_i) dt``.

    Positive (motoring) mechanical power only: braking, and gravity lowering the load, give
    nothing back (no regeneration). ``u`` (n, k) applied efforts [N, N m], ``qd`` (n, k)
    the rates of the actuated joints [m/s, rad/s]; zero-order hold over each sample.
    """
    p = np.asarray(u, dtype=float) * np.asarray(qd, dtype=float)
    if p.shape[0] == 0:
        return 0.0
    power = np.nansum(np.maximum(p, 0.0), axis=1)
    return float(np.sum(power * _hold_dt(t)))


def deviation(stamp_a: np.ndarray, x_a: np.ndarray, stamp_b: np.ndarray,
              x_b: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Max and RMS of ``|x_a - x_b|`` over equal stamps, per column, and the number joined."""
    _, ia, ib = np.intersect1d(np.asarray(stamp_a), np.asarray(stamp_b), return_indices=True)
    if ia.size == 0:
        w = np.asarray(x_a).shape[1] if np.asarray(x_a).ndim > 1 else 1
        return np.full(w, math.nan), np.full(w, math.nan), 0
    d = np.asarray(x_a, dtype=float)[ia] - np.asarray(x_b, dtype=float)[ib]
    return np.nanmax(np.abs(d), axis=0), np.sqrt(np.nanmean(d * d, axis=0)), int(ia.size)
