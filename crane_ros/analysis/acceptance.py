"""Acceptance figures of the controller targets and the robustness set (pure, no rclpy).

Used by ``scripts/design_gains.py`` (cost and evaluation), the acceptance tests and
``docs/controller.md``. The robustness set is the plant family of
``config/sweeps/robustness.yaml``: payload mass and cable stiffness each +-30 % in the
*plant*, the controller keeping its nominal model.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
import math

import numpy as np

from crane_ros.control.simulate import SimResult
from crane_ros.plant.model import CraneParams

__all__ = [
    'ROBUSTNESS_CASES',
    'SCENARIO_51',
    'SCENARIO_52',
    'move_figures',
    'plant',
    'segment_figures',
]

ROBUSTNESS_CASES: dict[str, dict[str, float]] = {
    'nominal': {},
    'm_c -30 %': {'m_c': 3500.0},
    'm_c +30 %': {'m_c': 6500.0},
    'rho -30 %': {'rho': 2.1e5},
    'rho +30 %': {'rho': 3.9e5},
}
"""Plant changes of the robustness set (the controller keeps the nominal model)."""

SCENARIO_51: list[tuple[float, dict[int, float]]] = [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})]
"""Paper 5.1: (10 m, 10 m, 15 rad) from chi0 = (0, 0, 0, 0, 0, 0.01)."""

SCENARIO_52: list[tuple[float, dict[int, float]]] = [
    (0.0, {0: 10.0, 1: 5.0, 2: 15.0}), (20.0, {0: 20.0, 1: 10.0}),
    (40.0, {1: 15.0, 2: 10.0}), (60.0, {0: 10.0, 2: 15.0})]
"""Paper 5.2/5.3 set-point changes of ``config/scenarios/paper_5_2_trapezoid.yaml``."""


def plant(case: str | Mapping[str, float]) -> CraneParams:
    """The plant parameters of a robustness case (name or changes)."""
    changes = ROBUSTNESS_CASES[case] if isinstance(case, str) else case
    return replace(CraneParams(), **changes)


def move_figures(res: SimResult, target: Sequence[float], start: Sequence[float],
                 t0: float = 0.0, t1: float | None = None, band: float = 0.02
                 ) -> dict[str, float]:
    """Figures of one set-point change over ``[t0, t1)`` (``t1`` None: to the end).

    Returns
    -------
    dict
        ``settle`` (x, y: last entry into ``band`` of the step, from ``t0``; inf if never;
        0 for axes without a step), ``overshoot`` (x, y, % of the step), ``psi_overshoot``
        [%], ``max_swing`` (spatial ``hypot(thx, thy)``, deg), ``residual_swing`` (max spatial
        swing from 1 s after settling to ``t1``, deg; nan if no time is left), ``max_delta``
        [m], ``peak_u`` (3, N and N m) and ``fault`` (1.0 if the run ended in a fault before
        ``t1``, else 0.0).
    """
    t = res.t
    end = t[-1] + 1e-9 if t1 is None else t1
    sel = (t >= t0 - 1e-9) & (t < end - 1e-9)
    tt, x, u = t[sel] - t0, res.x[sel], res.u[sel]
    out: dict[str, float] = {'fault': 1.0 if res.fault and (t1 is None or res.fault_time is None
                                                          or res.fault_time < t1) else 0.0}
    settle, over = [], []
    for i in range(3):
        step = float(target[i] - start[i])
        if abs(step) < 1e-9 or len(tt) == 0:
            settle.append(0.0)
            over.append(0.0)
            continue
        err = np.abs(x[:, i] - target[i])
        outside = np.nonzero(err > band * abs(step))[0]
        settle.append(0.0 if outside.size == 0 else
                      math.inf if outside[-1] == len(tt) - 1 else float(tt[outside[-1] + 1]))
        over.append(max(0.0, float(np.max((x[:, i] - target[i]) * np.sign(step))))
                    / abs(step) * 100.0)
    swing = np.degrees(np.hypot(x[:, 3], x[:, 4])) if len(tt) else np.zeros(1)
    ts = max(settle[0], settle[1])
    late = tt >= ts + 1.0
    out.update({
        'settle': ts,
        'overshoot': max(over[0], over[1]),
        'psi_overshoot': over[2],
        'max_swing': float(np.max(swing)),
        'residual_swing': float(np.max(swing[late])) if np.any(late) else math.nan,
        'max_delta': float(np.max(np.abs(x[:, 5]))) if len(tt) else 0.0,
        'peak_u0': float(np.max(np.abs(u[:, 0]))) if len(tt) else 0.0,
        'peak_u1': float(np.max(np.abs(u[:, 1]))) if len(tt) else 0.0,
        'peak_u2': float(np.max(np.abs(u[:, 2]))) if len(tt) else 0.0,
    })
    if res.fault and out['fault']:
        out['settle'] = math.inf
    return out


def segment_figures(res: SimResult, setpoints: Sequence[tuple[float, Mapping[int, float]]],
                    t_end: float, start: Sequence[float]) -> list[dict[str, float]]:
    """:func:`move_figures` per set-point change (each up to the next change)."""
    out = []
    pos = [float(v) for v in start]
    for j, (t0, targets) in enumerate(setpoints):
        t1 = setpoints[j + 1][0] if j + 1 < len(setpoints) else t_end
        target = list(pos)
        for axis, value in targets.items():
            target[axis] = float(value)
        out.append(move_figures(res, target, pos, t0, t1))
        pos = target
    return out
