"""Online payload-mass estimate from the drum's torque balance (pure, no rclpy).

The drum row of the model ``M(q) chi'' + n(q, chi') = E u`` is linear in the payload mass:
``M = m_c A(q) + diag(m_t, m_t + m_b, J, 0, 0, 0)`` and ``n = m_c b(q, chi') + D chi' +
rho (delta + dd) e_5``, so with the drum's own terms taken off

    y = u_psi - J psi'' - eta_m psi' = m_c (A_psi(q) chi'' + b_psi(q, chi')) = m_c phi

where ``phi`` is about ``-g r cos(thx) cos(thy)`` (the holding torque per kilogram) plus
the inertial terms. Each step gives one pair ``(phi, y)`` from the change of the measured
velocities over the step (``chi''``), the terms averaged over the step's two ends
(trapezoidal, as the law's observer does) and the command applied over it; the estimate is
the weighted least-squares ratio ``sum w phi y / sum w phi^2`` with exponential forgetting
of time constant ``time_constant``, started as a running mean (the first pair counts fully)
and clamped to ``mass_range`` times the nominal mass.

Convergence: at rest ``phi`` is ``-g r`` (3.04 N m/kg) whatever the state, so the regression
never loses excitation; a plant at rest under the nominal holding torque with another
payload accelerates the drum at once, and the first pair already gives the mass to the
modelling error of the finite difference. Over the estimate's first ``time_constant`` it
is the mean of the pairs; after it, an input disturbance ``d`` on the drum biases it by
about ``d / (g r)`` (1 kN m: 330 kg) for as long as it lasts, filtered by
``time_constant`` (``test/test_payload_estimator.py`` pins both).
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math

from crane_ros.control.law_terms import terms_and_solves
from crane_ros.params import ParameterError
from crane_ros.plant.model import CraneParams

__all__ = ['PayloadEstimator']


class PayloadEstimator:
    """Least-squares payload mass from the drum's torque balance, with forgetting.

    Parameters
    ----------
    crane
        The controller's nominal model (its ``m_c`` is the prior and the range's reference).
    time_constant
        Forgetting time constant of the least-squares sums [s] (> 0).
    mass_range
        ``(low, high)`` bounds of the estimate as shares of the nominal ``m_c`` [-].
    """

    def __init__(self, crane: CraneParams, time_constant: float = 0.5,
                 mass_range: Sequence[float] = (0.5, 2.0)) -> None:
        if not (math.isfinite(time_constant) and time_constant > 0.0):
            raise ParameterError("parameter 'payload_estimator_time_constant' must be > 0, "
                                 f'got {time_constant!r}')
        lo, hi = (float(v) for v in mass_range)
        if not 0.0 < lo < 1.0 < hi:
            raise ParameterError("parameter 'payload_mass_range' must be [low, high] with "
                                 f'0 < low < 1 < high, got {[lo, hi]}')
        self.nominal = crane
        self.time_constant = float(time_constant)
        self.bounds = (lo * crane.m_c, hi * crane.m_c)
        # unit payload, the nominal static stretch: A and b of the drum row
        self._unit = dataclasses.replace(crane, m_c=1.0, static_stretch=crane.dd)
        self.mass = crane.m_c
        self.samples = 0
        self._sxx = 0.0
        self._sxy = 0.0
        self._prev: tuple[list[float], list[float], float] | None = None

    def restart(self) -> None:
        """Forget the previous state (after a gap in the states); the estimate is kept."""
        self._prev = None

    def update(self, x: Sequence[float], u_psi: float, dt: float) -> float:
        """Take the state ``x`` (12,) and the drum torque ``u_psi`` [N m] applied since the
        previous state, ``dt`` [s] ago; returns the estimate [kg].

        The first state (or the first after :meth:`restart`) only starts the pair.
        """
        s = [float(v) for v in x]
        m_row, n2 = self._row(s)
        prev, self._prev = self._prev, (m_row, s, n2)
        if prev is None or not (dt > 0.0 and math.isfinite(u_psi)):
            return self.mass
        mp, sp, npv = prev
        p = self.nominal
        acc = [(s[6 + k] - sp[6 + k]) / dt for k in range(6)]
        drum = p.J * acc[2] + p.eta_m * 0.5 * (s[8] + sp[8])   # the drum's own terms
        phi = 0.5 * (n2 + npv) - drum
        for k in range(6):
            phi += 0.5 * (m_row[k] + mp[k]) * acc[k]
        y = u_psi - drum
        self.samples += 1
        w = min(max(dt / self.time_constant, 1.0 / self.samples), 1.0)
        self._sxx += w * (phi * phi - self._sxx)
        self._sxy += w * (phi * y - self._sxy)
        m = self._sxy / self._sxx if self._sxx > 0.0 else math.nan
        if math.isfinite(m):
            self.mass = min(max(m, self.bounds[0]), self.bounds[1])
        return self.mass

    def _row(self, s: list[float]) -> tuple[list[float], float]:
        """The drum row of ``M`` and ``n`` of the unit-payload model at ``s`` (the law's
        compiled model terms when available)."""
        m, n, _ = terms_and_solves(s, self._unit)
        return m[2], n[2]

    def params(self) -> CraneParams:
        """The nominal model with the estimated payload (its static stretch ``m_c g /
        rho``: the cable's rest stretch follows the load's weight)."""
        return dataclasses.replace(self.nominal, m_c=self.mass, static_stretch=None)
