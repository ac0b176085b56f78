"""A control law that costs a set CPU time per step: what a user's law may cost, measured.

``bench/bench_plugin_cost.py`` runs it as a plugin
(``--controller bench/cost_law.py:CostLaw --controller-param cost_us=200``): the built-in
BHSMC's efforts, then a busy wait until ``cost_us`` of CPU time have passed in the step.
"""

from __future__ import annotations

import time

import numpy as np

from crane_ros.control.builtin import BhsmcLaw
from crane_ros.control.interface import CraneModel, Reference, Vec3


class CostLaw(BhsmcLaw):
    """BHSMC whose step takes at least ``cost_us`` microseconds of CPU time.

    Parameters
    ----------
    cost_us
        CPU time a step takes, the law's own included [us].
    """

    def __init__(self, model: CraneModel, cost_us: float = 0.0) -> None:
        super().__init__(model)
        self.cost_ns = int(cost_us * 1000.0)

    def step(self, t: float, x: np.ndarray, ref: Reference) -> Vec3:
        start = time.thread_time_ns()
        u = super().step(t, x, ref)
        while time.thread_time_ns() - start < self.cost_ns:
            pass
        return u
