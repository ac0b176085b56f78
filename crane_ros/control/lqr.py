"""LQR baseline (pure): LQR with integral action, gain-scheduled on the drum angle psi.

The model is linearised (:func:`crane_ros.plant.model.linearize`) about the rest state with the
holding torque at a grid of cable lengths (the linearisation depends on psi only, not on x or
y); the 15-state design adds the integrals of the actuated position errors. At run time the
gain is interpolated linearly in psi between the grid points. The command is

    u = u_ff - K [chi - chi_ref; chi' - chi_ref'; int (chi_1 - chi_1d)]

with the feed-forward ``u_ff = (m_x a_x, m_y a_y, J_psi a_psi + holding_torque)`` (rigid-body
inertia times the reference acceleration, drum gravity), the same actuator limits and the same
anti-windup (no integration while an axis saturates) as the BHSMC. This is the baseline a
practitioner would pick; it uses the same model knowledge as the BHSMC.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field
import logging
import math

import numpy as np
import scipy.linalg

from crane_ros.control.bhsmc import checked_state, ControllerFault, LawOutput
from crane_ros.parameters.fields import ParameterError, require_vector
from crane_ros.plant import model
from crane_ros.plant.model import CraneParams

__all__ = ['Lqr', 'LqrParams', 'design_gain']

_log = logging.getLogger(__name__)


def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclass(frozen=True)
class LqrParams:
    """Weights of the LQR baseline (Bryson-style diagonals)."""

    lqr_q: tuple[float, ...] = field(
        default=(100.0, 100.0, 10.0, 400.0, 400.0, 1e4,
                 4.0, 4.0, 1.0, 100.0, 100.0, 100.0,
                 10.0, 10.0, 1.0),
        metadata=_doc('state weight diagonal: x y psi thx thy delta, their rates, '
                      'int e_x int e_y int e_psi [1/unit^2]'))
    lqr_r: tuple[float, float, float] = field(
        default=(1e-8, 1e-8, 1e-8), metadata=_doc('input weight diagonal [1/N^2, 1/(N m)^2]'))
    lqr_schedule_points: int = field(
        default=12, metadata=_doc('cable lengths of the gain schedule (geometric) [-]'))

    def __post_init__(self) -> None:
        require_vector('lqr_q', self.lqr_q, 15, nonnegative=True)
        require_vector('lqr_r', self.lqr_r, 3, positive=True)
        if not 2 <= self.lqr_schedule_points <= 200:
            raise ParameterError("parameter 'lqr_schedule_points' must be in [2, 200], got "
                                 f'{self.lqr_schedule_points}')


def design_gain(psi: float, weights: LqrParams, crane: CraneParams) -> np.ndarray:
    """LQR gain (3x15) at the rest state with drum angle ``psi``."""
    x0 = model.rest_state(0.0, 0.0, psi, crane)
    u0 = [0.0, 0.0, model.holding_torque(x0[:6].tolist(), crane)]
    a, b = model.linearize(x0.tolist(), u0, crane)
    aa = np.zeros((15, 15))
    aa[:12, :12] = a
    aa[12:, :3] = np.eye(3)
    bb = np.zeros((15, 3))
    bb[:12] = b
    q = np.diag(weights.lqr_q)
    r = np.diag(weights.lqr_r)
    p = scipy.linalg.solve_continuous_are(aa, bb, q, r)
    return np.linalg.solve(r, bb.T @ p)


class Lqr:
    """Gain-scheduled LQR with integral action; same interface as :class:`bhsmc.Bhsmc`."""

    def __init__(self, weights: LqrParams, crane: CraneParams,
                 u_max: Sequence[float] = (10e3, 15e3, 30e3), dt: float = 1e-3,
                 divergence_factor: float = 20.0, max_swing: float = 1.0):
        self.weights = weights
        self.crane = crane
        self.u_max = tuple(float(v) for v in u_max)
        self.dt = dt
        self.divergence_factor = divergence_factor
        self.max_swing = max_swing
        lo = crane.min_cable_length
        hi = crane.max_cable_length
        lengths = np.geomspace(lo, hi, weights.lqr_schedule_points)
        self.psi_grid = [float((ln - crane.dd) / crane.r) for ln in lengths]
        self.gains = [design_gain(psi, weights, crane) for psi in self.psi_grid]
        self._rows: list[list[list[float]]] = [k.tolist() for k in self.gains]
        self.m_x = crane.m_t + crane.m_c
        self.m_y = crane.m_t + crane.m_b + crane.m_c
        self.j_psi = crane.J + crane.m_c * crane.r ** 2
        self.integral = [0.0, 0.0, 0.0]

    def set_payload(self, crane: CraneParams) -> None:
        """Holding torque and feedforward masses of ``crane``'s payload (gains kept)."""
        self.crane = crane
        self.m_x = crane.m_t + crane.m_c
        self.m_y = crane.m_t + crane.m_b + crane.m_c
        self.j_psi = crane.J + crane.m_c * crane.r ** 2

    def reset(self, x: Sequence[float], ref_pos: Sequence[float],
              ref_vel: Sequence[float], swing_ref: Sequence[Sequence[float]] | None = None
              ) -> None:
        """Zero the integrals (at the start and at every new setpoint)."""
        self.integral = [0.0, 0.0, 0.0]

    def gain_at(self, psi: float) -> list[list[float]]:
        """Gain (3 rows of 15) interpolated linearly in ``psi``."""
        grid = self.psi_grid
        if psi <= grid[0]:
            return self._rows[0]
        if psi >= grid[-1]:
            return self._rows[-1]
        i = bisect.bisect_right(grid, psi) - 1
        w = (psi - grid[i]) / (grid[i + 1] - grid[i])
        k0, k1 = self._rows[i], self._rows[i + 1]
        return [[a + w * (b - a) for a, b in zip(r0, r1)] for r0, r1 in zip(k0, k1)]

    def step(self, x: Sequence[float], ref_pos: Sequence[float], ref_vel: Sequence[float],
             ref_acc: Sequence[float], lambda1: Sequence[float] | None = None,
             swing_ref: Sequence[Sequence[float]] | None = None, *,
             elapsed: float | None = None) -> LawOutput:
        """Command for state ``x``; advances the integrals over ``elapsed`` (default ``dt``;
        see :meth:`bhsmc.Bhsmc.step`).

        ``swing_ref``: reference swing of a flat reference (the swing error is then taken
        against it).
        """
        s = checked_state(x, self.max_swing)
        th, thd = ((0.0, 0.0), (0.0, 0.0)) if swing_ref is None else swing_ref[:2]
        e = [s[0] - ref_pos[0], s[1] - ref_pos[1], s[2] - ref_pos[2], s[3] - th[0],
             s[4] - th[1], s[5], s[6] - ref_vel[0], s[7] - ref_vel[1], s[8] - ref_vel[2],
             s[9] - thd[0], s[10] - thd[1], s[11],
             self.integral[0], self.integral[1], self.integral[2]]
        k = self.gain_at(s[2])
        hold = -self.crane.m_c * self.crane.g * self.crane.r * math.cos(s[3]) * math.cos(s[4])
        ff = (self.m_x * ref_acc[0], self.m_y * ref_acc[1], self.j_psi * ref_acc[2] + hold)
        demand = tuple(ff[i] - sum(a * b for a, b in zip(k[i], e)) for i in range(3))
        out, satur = [], []
        for i in range(3):
            d, lim = demand[i], self.u_max[i]
            if not math.isfinite(d):
                raise ControllerFault('non_finite', f'non-finite demand {demand}')
            if abs(d) > self.divergence_factor * lim:
                raise ControllerFault('diverged', f'demand {d:.4g} on axis {i} beyond '
                                      f'{self.divergence_factor:g} x limit {lim:g}')
            c = min(max(d, -lim), lim)
            out.append(c)
            satur.append(c != d)
        dt = self.dt if elapsed is None else float(elapsed)
        for i in range(3):
            if not satur[i]:
                self.integral[i] += dt * e[i]
        zero = (0.0, 0.0, 0.0)
        return LawOutput(u=(out[0], out[1], out[2]), demand=demand,  # type: ignore[arg-type]
                         saturated=(satur[0], satur[1], satur[2]), s1=zero, s2=zero, S=zero)
