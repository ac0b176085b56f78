#!/usr/bin/env python3
"""Tuners that change the behaviour, against fixed-gain BHSMC (pure loop).

Paper 5.1 (flat reference, defaults) on the robustness set of ``crane_ros.analysis.acceptance``
(plant m_c, rho each +-30 %, controller nominal); per variant the mean and the worst over the
five plants of settling [s], overshoot [%], max spatial swing [deg], residual swing [deg],
max abs(delta) [cm], psi overshoot [%]. Variants: the shipped fuzzy tuner with the ``slope``
(default) and ``paper`` (eq 46) laws, the fuzzy tuner rescaled to the millimetre errors of a
flat reference, and lambda1 scheduled on the swing magnitude, ``c = 1 + k min(|th| /
0.1 rad, 1)`` on x and y with the ``slope`` law (softer or stiffer first-layer slopes while the
load swings). About 2 min. Usage: ``python scripts/tuner_trial.py [variant ...]``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
import sys
from typing import Any

import numpy as np

from crane_ros.analysis.acceptance import move_figures, plant, ROBUSTNESS_CASES, SCENARIO_51
from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

NOMINAL = TUNED_GAINS.lambda1
KEYS = ('settle', 'overshoot', 'max_swing', 'residual_swing', 'max_delta', 'psi_overshoot')


def swing_schedule(k: float) -> Callable[[int, np.ndarray, Sequence[float]], tuple]:
    """lambda1 on x, y scaled by ``1 + k`` times the swing as a share of 0.1 rad."""
    def schedule(step: int, x: np.ndarray, ref: Sequence[float]) -> tuple:
        c = 1.0 + k * min(math.hypot(x[3], x[4]) / 0.1, 1.0)
        return (NOMINAL[0] * c, NOMINAL[1] * c, NOMINAL[2])
    return schedule


VARIANTS: dict[str, dict[str, Any]] = {
    'bhsmc': {'type': 'bhsmc'},
    'slope, shipped tuner': {'type': 'afbhsmc', 'law': 'slope', 'tuner': FuzzyParams()},
    'paper, shipped tuner': {'type': 'afbhsmc', 'law': 'paper', 'tuner': FuzzyParams()},
    'slope, tuner at mm': {'type': 'afbhsmc', 'law': 'slope', 'tuner': FuzzyParams(
        error_scale=(0.005, 0.005, 0.02), rate_scale=(0.01, 0.01, 0.05))},
    'slope, swing k=+1': {'type': 'afbhsmc', 'law': 'slope', 'lambda1': swing_schedule(1.0)},
    'slope, swing k=-0.25': {'type': 'afbhsmc', 'law': 'slope',
                             'lambda1': swing_schedule(-0.25)},
    'slope, swing k=-0.5': {'type': 'afbhsmc', 'law': 'slope', 'lambda1': swing_schedule(-0.5)},
    'slope, swing k=-0.8': {'type': 'afbhsmc', 'law': 'slope', 'lambda1': swing_schedule(-0.8)},
}


def figures(variant: dict[str, Any]) -> np.ndarray:
    """(cases, KEYS) figures of one variant over the robustness set."""
    rows = []
    for case in ROBUSTNESS_CASES:
        kw = {'afbhsmc_variant': variant['law']} if variant['type'] == 'afbhsmc' else {}
        tuner = FuzzyTuner(variant['tuner']) if 'tuner' in variant else None
        res = simulate(make_controller(variant['type'], **kw), paper_initial_state(), 12.0,
                       SCENARIO_51, crane=plant(case), tuner=tuner,
                       lambda1=variant.get('lambda1'))
        fig = move_figures(res, (10.0, 10.0, 15.0), (0.0, 0.0, 0.0))
        rows.append([fig[k] * (100.0 if k == 'max_delta' else 1.0) for k in KEYS])
    return np.array(rows)


def main(argv: list[str]) -> int:
    print('| variant | ' + ' | '.join(f'{k} mean / worst' for k in KEYS) + ' |')
    print('|---|' + '---|' * len(KEYS))
    for name in argv or list(VARIANTS):
        a = figures(VARIANTS[name])
        cells = [f'{m:.3f} / {w:.3f}' for m, w in zip(a.mean(axis=0), a.max(axis=0))]
        print(f'| {name} | ' + ' | '.join(cells) + ' |', flush=True)
    return 0


if __name__ == '__main__':
    raise SystemExit(main(sys.argv[1:]))
