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

The state (sums, samples, the estimate, the previous pair's state and rows) is one float64
array, :attr:`PayloadEstimator.state` (layout: the ``E_*`` offsets below), so that the
compiled update (:func:`crane_ros.control.estimator_kernel.estimator_update`, run per step
by :meth:`PayloadEstimator.update` and inside the compiled closed loop) and the Python
reference update (:meth:`PayloadEstimator.update_reference`, used with ``CRANE_JIT=0`` and
the oracle the kernel is tested against) continue each other's state.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math
from types import ModuleType

import numpy as np

from crane_ros.control.law_terms import terms_and_solves
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant import jit
from crane_ros.plant.model import CraneParams
from crane_ros.plant.model_kernel import kernel_params

__all__ = ['C_ETA_M', 'C_ETA_R', 'C_G', 'C_HI', 'C_J', 'C_LO', 'C_TAU', 'E_EXCITED', 'E_MASS',
           'E_PREV_N', 'E_PREV_ROWS', 'E_PREV_S', 'E_PREV_VALID', 'E_SAMPLES', 'E_SDD',
           'E_SDZ', 'E_SXX', 'E_SXY', 'KERNEL_MODULE', 'N_CONST', 'N_EST', 'PayloadEstimator',
           'estimator_kernel']

# ``state``: the sums, samples, the estimate, then the previous pair's state and rows
E_SXX, E_SXY, E_SAMPLES, E_MASS, E_SDD, E_SDZ, E_EXCITED, E_PREV_VALID = range(8)
E_PREV_S, E_PREV_ROWS, E_PREV_N = 8, 20, 32     # 12 state, drum + stretch rows, 2 n entries
N_EST = 34
# ``constants``: the nominal model's drum and stretch terms, forgetting and bounds
C_J, C_ETA_M, C_ETA_R, C_G, C_TAU, C_LO, C_HI = range(7)
N_CONST = 7

KERNEL_MODULE = 'crane_ros.control.estimator_kernel'


def _probe(mod: ModuleType) -> None:
    """Compile the update (or load it from the disk cache) with one call at rest."""
    crane = CraneParams()
    unit = kernel_params(dataclasses.replace(crane, m_c=1.0, static_stretch=crane.dd))
    constants = np.array([crane.J, crane.eta_m, crane.eta_r, crane.g, 0.5,
                          0.5 * crane.m_c, 2.0 * crane.m_c], dtype=np.float64)
    state = np.zeros(N_EST)
    state[E_MASS] = crane.m_c
    x = np.zeros(12)
    x[2] = 10.0
    mod.estimator_update(x, math.nan, 1e-3, unit, constants, state, np.empty(66))


def estimator_kernel() -> ModuleType | None:
    """The compiled estimator update's module, or None (compiled kernels off or unavailable)."""
    return jit.load(KERNEL_MODULE, _probe)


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
        #: the unit-payload model in the kernels' parameter layout
        self.unit_params = kernel_params(self._unit)
        #: the constants of the update in the ``C_*`` layout
        self.constants = np.array([crane.J, crane.eta_m, crane.eta_r, crane.g,
                                   self.time_constant, *self.bounds], dtype=np.float64)
        #: the estimator's state in the ``E_*`` layout (the kernel updates it in place)
        self.state = np.zeros(N_EST)
        self.state[E_MASS] = crane.m_c
        self._terms = np.empty(66)
        # compiled (or loaded from numba's disk cache) now, not in the first step: a cold
        # cache takes seconds, which the plant's command watchdog would see as a lost command
        estimator_kernel()

    #: Axial stretch [m] the stiffness estimate needs to have seen before it counts.
    stiffness_excitation = 1e-3
    #: Pairs the stiffness estimate needs before it counts (the mass estimate settles first).
    stiffness_samples = 20

    @property
    def mass(self) -> float:
        """The estimate [kg] (the nominal mass before the first pair)."""
        return float(self.state[E_MASS])

    @property
    def samples(self) -> int:
        """The pairs taken so far."""
        return int(self.state[E_SAMPLES])

    @property
    def stiffness(self) -> float | None:
        """The cable's axial stiffness [N/m] from the stretch's dynamics, once the stretch
        has moved by :attr:`stiffness_excitation` and :attr:`stiffness_samples` pairs were
        taken (None before; a start at rest gives none until the drum moves).

        The stretch row of the model, with the estimated mass: ``rho delta = -(m_c (M_delta
        chi'' + n_delta) + m_c g + eta_r delta')`` (unit-payload terms), a least-squares
        ratio over every step so far.
        """
        st = self.state
        sdd = float(st[E_SDD])
        if (st[E_EXCITED] < self.stiffness_excitation or sdd <= 0.0
                or self.samples < self.stiffness_samples):
            return None
        rho = float(st[E_SDZ]) / sdd
        if not math.isfinite(rho):
            return None
        return min(max(rho, 0.2 * self.nominal.rho), 5.0 * self.nominal.rho)

    def restart(self) -> None:
        """Forget the previous state (after a gap in the states); the estimate is kept."""
        self.state[E_PREV_VALID] = 0.0

    def update(self, x: Sequence[float], u_psi: float, dt: float) -> float:
        """Take the state ``x`` (12,) and the drum torque ``u_psi`` [N m] applied since the
        previous state, ``dt`` [s] ago; returns the estimate [kg].

        The first state (or the first after :meth:`restart`) only starts the pair. The
        compiled update when it is available, else :meth:`update_reference` (the same to
        rounding).

        Raises
        ------
        ControllerFault
            ``singular`` if the unit-payload mass matrix is not positive definite.
        """
        kern = estimator_kernel()
        if kern is None or not kern.estimator_update(
                np.asarray(x, dtype=np.float64), float(u_psi), float(dt), self.unit_params,
                self.constants, self.state, self._terms):
            return self.update_reference(x, u_psi, dt)     # (a singular model raises there)
        return float(self.state[E_MASS])

    def update_reference(self, x: Sequence[float], u_psi: float, dt: float) -> float:
        """:meth:`update` in Python: the reference the compiled update is tested against."""
        st = self.state
        s = [float(v) for v in x]
        rows, ns = self._rows(s)
        valid = st[E_PREV_VALID] != 0.0
        sp = st[E_PREV_S:E_PREV_S + 12].tolist()
        mp = [st[E_PREV_ROWS:E_PREV_ROWS + 6].tolist(),
              st[E_PREV_ROWS + 6:E_PREV_ROWS + 12].tolist()]
        npv = st[E_PREV_N:E_PREV_N + 2].tolist()
        st[E_PREV_VALID] = 1.0
        st[E_PREV_S:E_PREV_S + 12] = s
        st[E_PREV_ROWS:E_PREV_ROWS + 6], st[E_PREV_ROWS + 6:E_PREV_ROWS + 12] = rows
        st[E_PREV_N:E_PREV_N + 2] = ns
        if not valid or not (dt > 0.0 and math.isfinite(u_psi)):
            return self.mass
        p = self.nominal
        acc = [(s[6 + k] - sp[6 + k]) / dt for k in range(6)]
        drum = p.J * acc[2] + p.eta_m * 0.5 * (s[8] + sp[8])   # the drum's own terms
        phi = 0.5 * (ns[0] + npv[0]) - drum
        for k in range(6):
            phi += 0.5 * (rows[0][k] + mp[0][k]) * acc[k]
        y = u_psi - drum
        self._stretch(rows[1], mp[1], ns[1], npv[1], acc, s, sp)
        samples = float(st[E_SAMPLES]) + 1.0
        st[E_SAMPLES] = samples
        w = min(max(dt / self.time_constant, 1.0 / samples), 1.0)
        sxx, sxy = float(st[E_SXX]), float(st[E_SXY])
        sxx += w * (phi * phi - sxx)
        sxy += w * (phi * y - sxy)
        st[E_SXX], st[E_SXY] = sxx, sxy
        m = sxy / sxx if sxx > 0.0 else math.nan
        if math.isfinite(m):
            st[E_MASS] = min(max(m, self.bounds[0]), self.bounds[1])
        return self.mass

    def _stretch(self, row: list[float], row_prev: list[float], n5: float, n5_prev: float,
                 acc: list[float], s: list[float], sp: list[float]) -> None:
        """One pair of the stiffness regression (the stretch row at the mass estimate)."""
        p, st = self.nominal, self.state
        delta = 0.5 * (s[5] + sp[5])
        rate = 0.5 * (s[11] + sp[11])
        inertial = 0.5 * (n5 + n5_prev)
        for k in range(6):
            inertial += 0.5 * (row[k] + row_prev[k]) * acc[k]
        z = -(self.mass * (inertial + p.g) + p.eta_r * rate)
        st[E_SDD] = float(st[E_SDD]) + delta * delta
        st[E_SDZ] = float(st[E_SDZ]) + delta * z
        st[E_EXCITED] = max(float(st[E_EXCITED]), abs(s[5]))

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
