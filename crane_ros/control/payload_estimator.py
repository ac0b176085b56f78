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

The stretch row gives the cable's stiffness the same way once the stretch has moved
(:attr:`PayloadEstimator.stiffness`; the cable floor uses it, the law's model does not).
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math

from crane_ros.control.law_terms import terms_and_solves
from crane_ros.parameters.fields import ParameterError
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
        self._prev: tuple[list[list[float]], list[float], list[float]] | None = None
        self._sdd = 0.0        # stiffness regression: sum delta^2, sum delta z, max |delta|
        self._sdz = 0.0
        self._excited = 0.0

    #: Axial stretch [m] the stiffness estimate needs to have seen before it counts.
    stiffness_excitation = 1e-3
    #: Pairs the stiffness estimate needs before it counts (the mass estimate settles first).
    stiffness_samples = 20

    @property
    def stiffness(self) -> float | None:
        """The cable's axial stiffness [N/m] from the stretch's dynamics, once the stretch
        has moved by :attr:`stiffness_excitation` and :attr:`stiffness_samples` pairs were
        taken (None before; a start at rest gives none until the drum moves).

        The stretch row of the model, with the estimated mass: ``rho delta = -(m_c (M_delta
        chi'' + n_delta) + m_c g + eta_r delta')`` (unit-payload terms), a least-squares
        ratio over every step so far.
        """
        if (self._excited < self.stiffness_excitation or self._sdd <= 0.0
                or self.samples < self.stiffness_samples):
            return None
        rho = self._sdz / self._sdd
        if not math.isfinite(rho):
            return None
        return min(max(rho, 0.2 * self.nominal.rho), 5.0 * self.nominal.rho)

    def restart(self) -> None:
        """Forget the previous state (after a gap in the states); the estimate is kept."""
        self._prev = None

    def update(self, x: Sequence[float], u_psi: float, dt: float) -> float:
        """Take the state ``x`` (12,) and the drum torque ``u_psi`` [N m] applied since the
        previous state, ``dt`` [s] ago; returns the estimate [kg].

        The first state (or the first after :meth:`restart`) only starts the pair.
        """
        s = [float(v) for v in x]
        rows, ns = self._rows(s)
        prev, self._prev = self._prev, (rows, s, ns)
        if prev is None or not (dt > 0.0 and math.isfinite(u_psi)):
            return self.mass
        mp, sp, npv = prev
        p = self.nominal
        acc = [(s[6 + k] - sp[6 + k]) / dt for k in range(6)]
        drum = p.J * acc[2] + p.eta_m * 0.5 * (s[8] + sp[8])   # the drum's own terms
        phi = 0.5 * (ns[0] + npv[0]) - drum
        for k in range(6):
            phi += 0.5 * (rows[0][k] + mp[0][k]) * acc[k]
        y = u_psi - drum
        self._stretch(rows[1], mp[1], ns[1], npv[1], acc, s, sp)
        self.samples += 1
        w = min(max(dt / self.time_constant, 1.0 / self.samples), 1.0)
        self._sxx += w * (phi * phi - self._sxx)
        self._sxy += w * (phi * y - self._sxy)
        m = self._sxy / self._sxx if self._sxx > 0.0 else math.nan
        if math.isfinite(m):
            self.mass = min(max(m, self.bounds[0]), self.bounds[1])
        return self.mass

    def _stretch(self, row: list[float], row_prev: list[float], n5: float, n5_prev: float,
                 acc: list[float], s: list[float], sp: list[float]) -> None:
        """One pair of the stiffness regression (the stretch row at the mass estimate)."""
        p = self.nominal
        delta = 0.5 * (s[5] + sp[5])
        rate = 0.5 * (s[11] + sp[11])
        inertial = 0.5 * (n5 + n5_prev)
        for k in range(6):
            inertial += 0.5 * (row[k] + row_prev[k]) * acc[k]
        z = -(self.mass * (inertial + p.g) + p.eta_r * rate)
        self._sdd += delta * delta
        self._sdz += delta * z
        self._excited = max(self._excited, abs(s[5]))

    def _rows(self, s: list[float]) -> tuple[list[list[float]], list[float]]:
        """The drum and stretch rows of ``M`` and ``n`` of the unit-payload model at ``s``
        (the law's compiled model terms when available), ``n``'s stretch entry without its
        damping and spring."""
        m, n, _ = terms_and_solves(s, self._unit)
        u = self._unit
        n5 = n[5] - u.eta_r * s[11] - u.rho * (s[5] + u.dd)
        return [m[2], m[5]], [n[2], n5]

    def params(self) -> CraneParams:
        """The nominal model with the estimated payload (its static stretch ``m_c g /
        rho``: the cable's rest stretch follows the load's weight)."""
        return dataclasses.replace(self.nominal, m_c=self.mass, static_stretch=None)
