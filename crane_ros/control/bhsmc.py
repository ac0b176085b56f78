"""Backstepping hierarchical sliding mode control (BHSMC / AFBHSMC), paper Section 3 (pure).

Derivation (``docs/controller.md`` has the details and the paper's typos):

* Tracking errors ``Z1 = chi - chi_d``, ``Z2 = Z1'`` with ``chi_d = (chi_1d, 0, 0, 0)``, the
  integral ``I = int Z1`` and the backstepping error (19)
  ``xi = Z2 + L2 Z1 + L1 I`` with ``L1 = Upsilon1 Gamma1``, ``L2 = Upsilon1 Gamma2``;
  ``xi = (xi1, xi2)``, first-layer surfaces ``s1 = xi1``, ``s2 = xi2`` (25).
* With ``K = M^-1`` and ``E = [I3; 0]`` the model ``M chi'' + (C + D) chi' + G = E u`` gives
  ``xi' = h + K E u`` where ``h = -K (C chi' + D chi' + G) - chi_d'' + L2 Z2 + L1 Z1``; this is
  (21)-(24) with ``u = u1 + M11 chi_1d'' + C11 chi_1d'`` and ``u2 = -M21 chi_1d'' - C21 chi_1d'``
  substituted (the paper's (23) has ``Upsilon11`` where ``Upsilon12`` belongs).
* Second layer ``S = alpha1 s1 + alpha2 s2`` (34). Inserting u11eq (32), u12eq (33) and the
  switching part (43) into (38), the whole construction collapses algebraically to one 3x3
  solve with ``A = alpha1 K11 + alpha2 K21``::

      u = -A^-1 (alpha1 (h1 + beta1 int xi1) + alpha2 (h2 + beta2 int xi2)
                 + lambda1 S + lambda2 sat(S / phi))

  with ``beta1 = (1 - gamma1)^p Upsilon2 Xi2`` and ``beta2 = (1 - gamma2)^p Upsilon3 Xi3``
  (equal by (39)), so that ``S' = -beta int S - lambda1 S - lambda2 sat(S / phi)``.
* At rest ``xi`` does not vanish (Theorem 1 overstates): it settles at ``L1 I``; the integrals
  are therefore re-initialised so that ``xi = 0`` (and ``int xi = 0``) at the start and at every
  new setpoint (:meth:`Bhsmc.reset`), and they are frozen per axis pair while that actuator
  saturates (anti-windup).
* AFBHSMC (46): ``alpha1 = A2 lambda1``, ``alpha2 = A3 lambda1``, ``lambda2 = A4 lambda1`` with
  ``A2, A3, A4`` fixed so that the nominal ``lambda1`` gives the fixed gains exactly.

The law is evaluated with scalar ``math`` code (M, C chi', G of the consistent model, an
unrolled LDL^T solve, :mod:`crane_ros.control.law_terms`); :func:`reference_law` is a NumPy
reference
used by the tests. The gain sets are in :mod:`crane_ros.control.bhsmc_gains` (re-exported here).
"""

from __future__ import annotations

from collections.abc import Sequence
import logging
import math

import numpy as np

from crane_ros.control.bhsmc_gains import (
    afbhsmc_gains,
    BhsmcGains,
    GAIN_SETS,
    PAPER_GAINS,
    scheduled_gains,
    TUNED_GAINS,
    Vec3,
    Vec6,
)
from crane_ros.control.law_terms import (
    checked_state,
    ControllerFault,
    LawOutput,
    sat,
    solve3,
    terms_and_solves,
)
from crane_ros.parameters.choices import AFBHSMC_VARIANTS
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant import model
from crane_ros.plant.model import CraneParams
from crane_ros.plant.model_kernel import kernel

__all__ = [
    'GAIN_SETS',
    'PAPER_GAINS',
    'TUNED_GAINS',
    'Bhsmc',
    'BhsmcGains',
    'ControllerFault',
    'LawOutput',
    'afbhsmc_gains',
    'checked_state',
    'reference_law',
    'sat',
    'scheduled_gains',
]

_log = logging.getLogger(__name__)


class Bhsmc:
    """Stateful BHSMC law: integrals, anti-windup, limits, fault checks.

    Parameters
    ----------
    gains
        The gain set (nominal; AFBHSMC passes ``lambda1`` per call).
    params
        Crane model parameters (the controller's model of the plant).
    u_max
        Actuator limits ``(trolley [N], bridge [N], drum [N m])``.
    dt
        Control period [s] (integration step of the controller's integrals).
    divergence_factor
        A demand beyond ``divergence_factor * u_max`` on any axis is the ``diverged`` fault.
    max_swing
        A swing angle beyond this [rad] is the ``diverged`` fault.
    """

    def __init__(self, gains: BhsmcGains, params: CraneParams,
                 u_max: Sequence[float] = (10e3, 15e3, 30e3), dt: float = 1e-3,
                 divergence_factor: float = 20.0, max_swing: float = 1.0,
                 observer_time_constant: float = 0.0, variant: str = 'slope'):
        if variant not in AFBHSMC_VARIANTS:
            raise ParameterError(f"parameter 'afbhsmc_variant' must be one of "
                                 f'{AFBHSMC_VARIANTS}, got {variant!r}')
        self.variant = variant
        self.gains = gains
        self.params = params
        self.u_max = tuple(float(v) for v in u_max)
        self.dt = float(dt)
        self.divergence_factor = float(divergence_factor)
        self.max_swing = float(max_swing)
        self._l1 = gains.l1()
        self._l2 = gains.l2()
        self._b1 = gains.beta1()
        self._b2 = gains.beta2()
        self.int_z = [0.0] * 6     # int Z1
        self.int_xi = [0.0] * 6    # int xi
        if not (observer_time_constant >= 0.0 and math.isfinite(observer_time_constant)):
            raise ParameterError("parameter 'observer_time_constant' must be >= 0, got "
                                 f'{observer_time_constant!r}')
        self.observer_time_constant = float(observer_time_constant)
        self.disturbance = [0.0, 0.0, 0.0]   # observer estimate d of M chi'' + n = u + d
        self._prev: tuple[list[float], list[list[float]], list[float], list[float]] | None = None
        self._observations = 0
        kernel()    # compile / load the law's kernel now, not at the first (timed) step

    def reset(self, x: Sequence[float], ref_pos: Sequence[float],
              ref_vel: Sequence[float], swing_ref: Sequence[Sequence[float]] | None = None
              ) -> None:
        """Initialise the integrals so that ``xi = 0`` and ``int xi = 0`` (reaching phase).

        ``swing_ref``: optional reference swing ``((thx, thy), rates, accelerations)``.
        """
        l1, l2 = self._l1, self._l2
        rp, rv = _full_ref(ref_pos, ref_vel, None, swing_ref)[:2]
        for k in range(6):
            z1 = x[k] - rp[k]
            z2 = x[6 + k] - rv[k]
            self.int_z[k] = -(z2 + l2[k] * z1) / l1[k]
            self.int_xi[k] = 0.0

    def restart_observer(self) -> None:
        """Forget the previous state (after a gap); the estimate is kept."""
        self._prev = None

    def _observe(self, s: list[float], m: list[list[float]], n: list[float],
                 dt: float) -> None:
        """Update the disturbance estimate from the last step (trapezoidal model terms).

        The residual ``M chi'' + n - u`` of the drum row, with ``chi''`` from the change of
        the measured velocities over ``dt`` (the time since the previous step) and ``u`` the
        command applied over it, is the
        drum torque the model misses (the holding torque of a payload heavier or lighter
        than modelled, a push); a first-order filter of time constant
        ``observer_time_constant`` smooths it, started as a running mean (the first
        residual is taken as it is: the load is only known once the crane moves). The
        trolley and bridge carry no static load; an observer there fed back the fast
        pendulum of a short cable (plant m_c -30 %: trolley force at its limit 40 ms after
        the start), so they have none.
        """
        prev = self._prev
        if prev is not None:
            sp, mp, np_, up = prev
            acc = [(s[6 + k] - sp[6 + k]) / dt for k in range(6)]
            # start-up: the mean of the residuals so far (the first one counts fully) until
            # the filter weight takes over, so that the first steps do not apply the nominal
            # holding torque to a payload of another mass for several time constants
            self._observations += 1
            w = min(max(dt / self.observer_time_constant, 1.0 / self._observations), 1.0)
            mi, mpi = m[2], mp[2]
            res = 0.5 * (n[2] + np_[2]) - up[2]
            for k in range(6):
                res += 0.5 * (mi[k] + mpi[k]) * acc[k]
            self.disturbance[2] += w * (res - self.disturbance[2])

    def step(self, x: Sequence[float], ref_pos: Sequence[float], ref_vel: Sequence[float],
             ref_acc: Sequence[float], lambda1: Sequence[float] | None = None,
             swing_ref: Sequence[Sequence[float]] | None = None, *,
             elapsed: float | None = None) -> LawOutput:
        """Compute the command for state ``x`` (12,) and advance the integrals by ``dt``.

        ``swing_ref`` (optional): reference swing ``((thx, thy), rates, accelerations)`` of a
        flat reference; ``chi_d`` then has these swing entries (delta_d = 0). ``elapsed``
        (optional): time since the previous step [s] when it is not ``dt`` (states were
        skipped: a controller that fell behind answers the newest one); the integrals and
        the observer then advance over that time.

        Raises
        ------
        ControllerFault
            ``non_finite``, ``singular`` or ``diverged``; the integrals are left unchanged.
        """
        s = checked_state(x, self.max_swing)
        al1, al2, lam1, lam2, l2 = self._scheduled(lambda1)
        l1, iz = self._l1, self.int_z
        rp, rv, ra = _full_ref(ref_pos, ref_vel, ref_acc, swing_ref)
        z1 = [s[k] - rp[k] for k in range(6)]
        z2 = [s[6 + k] - rv[k] for k in range(6)]
        xi = [z2[k] + l2[k] * z1[k] + l1[k] * iz[k] for k in range(6)]
        m, n, solved = terms_and_solves(s, self.params)
        observe = self.observer_time_constant > 0.0
        dt = self.dt if elapsed is None else float(elapsed)
        if observe:
            self._observe(s, m, n, dt)
        ss, u = self._solve_law(solved, (al1, al2, lam1, lam2, l2), z1, z2, xi, ra)
        dh = self.disturbance if observe else (0.0, 0.0, 0.0)
        demand = (-u[0] - dh[0], -u[1] - dh[1], -u[2] - dh[2])
        out_u, satur = self._limit(demand)
        if observe:
            self._prev = (s, m, n, out_u)
        self._integrate(satur, z1, xi, dt)
        return LawOutput(u=(out_u[0], out_u[1], out_u[2]), demand=demand,
                         saturated=(satur[0], satur[1], satur[2]),
                         s1=(xi[0], xi[1], xi[2]), s2=(xi[3], xi[4], xi[5]),
                         S=(ss[0], ss[1], ss[2]))

    def _scheduled(self, lambda1: Sequence[float] | None
                   ) -> tuple[Vec3, Vec3, Vec3, Vec3, Vec6]:
        """``(alpha1, alpha2, lambda1, lambda2, L2)`` for a tuner value (None: nominal)."""
        g = self.gains
        l2 = self._l2
        if lambda1 is None:
            return g.alpha1, g.alpha2, g.lambda1, g.lambda2, l2
        if self.variant == 'paper':
            al1, al2, lam1, lam2 = scheduled_gains(g, lambda1)
            return al1, al2, lam1, lam2, l2
        # 'slope': the tuner's lambda1 / nominal scales the slope L2 of the actuated
        # first-layer surfaces (a stiffer s1 = Z2 + c L2 Z1 + L1 int Z1 while the errors are
        # large); S, its weights and the reaching law stay nominal
        l2s = list(l2)
        for i in range(3):
            l2s[i] *= float(lambda1[i]) / g.lambda1[i]
        return (g.alpha1, g.alpha2, g.lambda1, g.lambda2,
                (l2s[0], l2s[1], l2s[2], l2s[3], l2s[4], l2s[5]))

    def _solve_law(self, solved: list[list[float]],
                   sched: tuple[Vec3, Vec3, Vec3, Vec3, Vec6], z1: list[float],
                   z2: list[float], xi: list[float], ra: list[float]
                   ) -> tuple[list[float], list[float]]:
        """``(S, A^-1 rhs)``: the second-layer surfaces and the law before its sign/observer.

        ``solved``: ``M^-1 n`` and ``M^-1 e0..e2`` (:func:`terms_and_solves`).
        """
        al1, al2, lam1, lam2, l2 = sched
        l1, b1, b2, phi, ix = self._l1, self._b1, self._b2, self.gains.phi, self.int_xi
        kn, ke0, ke1, ke2 = solved
        ss, rhs, amat = [0.0] * 3, [0.0] * 3, []
        scale = 1.0
        for i in range(3):
            j = 3 + i
            si = al1[i] * xi[i] + al2[i] * xi[j]
            ss[i] = si
            h1 = -kn[i] - ra[i] + l2[i] * z2[i] + l1[i] * z1[i]
            h2 = -kn[j] - ra[j] + l2[j] * z2[j] + l1[j] * z1[j]
            rhs[i] = (al1[i] * (h1 + b1[i] * ix[i]) + al2[i] * (h2 + b2[i] * ix[j])
                      + lam1[i] * si + lam2[i] * sat(si / phi[i]))
            amat.append([al1[i] * ke0[i] + al2[i] * ke0[j], al1[i] * ke1[i] + al2[i] * ke1[j],
                         al1[i] * ke2[i] + al2[i] * ke2[j]])
            a1a, a2a = abs(al1[i]), abs(al2[i])
            scale *= (a1a * (abs(ke0[i]) + abs(ke1[i]) + abs(ke2[i]))
                      + a2a * (abs(ke0[j]) + abs(ke1[j]) + abs(ke2[j])))
        return ss, solve3(amat, rhs, scale)

    def _limit(self, demand: Vec3) -> tuple[list[float], list[bool]]:
        """The demand within ``u_max`` and the saturation flags (divergence checks first)."""
        out_u, satur = [], []
        for i in range(3):
            d, lim = demand[i], self.u_max[i]
            if not math.isfinite(d):
                raise ControllerFault('non_finite', f'non-finite demand {demand}')
            if abs(d) > self.divergence_factor * lim:
                raise ControllerFault(
                    'diverged', f'demand {d:.4g} on axis {i} beyond {self.divergence_factor:g}'
                    f' x limit {lim:g}')
            if d > lim:
                out_u.append(lim)
                satur.append(True)
            elif d < -lim:
                out_u.append(-lim)
                satur.append(True)
            else:
                out_u.append(d)
                satur.append(False)
        return out_u, satur

    def _integrate(self, satur: list[bool], z1: list[float], xi: list[float],
                   dt: float) -> None:
        """Advance ``int Z1`` and ``int xi`` by ``dt`` (frozen on a saturated axis pair)."""
        iz, ix = self.int_z, self.int_xi
        for i in range(3):
            if satur[i]:
                continue          # anti-windup: no integration on a saturated axis pair
            for k in (i, 3 + i):
                iz[k] += dt * z1[k]
                ix[k] += dt * xi[k]


def _full_ref(ref_pos: Sequence[float], ref_vel: Sequence[float],
              ref_acc: Sequence[float] | None, swing_ref: Sequence[Sequence[float]] | None
              ) -> tuple[list[float], list[float], list[float]]:
    """``chi_d`` and its derivatives (6 each) from the actuated references and the swing."""
    acc = (0.0, 0.0, 0.0) if ref_acc is None else ref_acc
    if swing_ref is None:
        return ([ref_pos[0], ref_pos[1], ref_pos[2], 0.0, 0.0, 0.0],
                [ref_vel[0], ref_vel[1], ref_vel[2], 0.0, 0.0, 0.0],
                [acc[0], acc[1], acc[2], 0.0, 0.0, 0.0])
    th, thd, thdd = swing_ref
    if len(th) > 2:      # with the axial stretch
        return ([ref_pos[0], ref_pos[1], ref_pos[2], th[0], th[1], th[2]],
                [ref_vel[0], ref_vel[1], ref_vel[2], thd[0], thd[1], thd[2]],
                [acc[0], acc[1], acc[2], thdd[0], thdd[1], thdd[2]])
    return ([ref_pos[0], ref_pos[1], ref_pos[2], th[0], th[1], 0.0],
            [ref_vel[0], ref_vel[1], ref_vel[2], thd[0], thd[1], 0.0],
            [acc[0], acc[1], acc[2], thdd[0], thdd[1], 0.0])


def reference_law(gains: BhsmcGains, params: CraneParams, x: Sequence[float],
                  int_z: Sequence[float], int_xi: Sequence[float], ref_pos: Sequence[float],
                  ref_vel: Sequence[float], ref_acc: Sequence[float]) -> np.ndarray:
    """The unsaturated demand, built term by term as in the paper (NumPy, for tests).

    Uses the model's reference ``mass_matrix``/``coriolis_matrix``/``gravity_vector``,
    ``K = M^-1``, f1, f2 of (22)-(23) (typo fixed), u11eq (32), u12eq (33), the switching part
    (43) with sat, u1 (38), and ``u = u1 + M11 chi_1d'' + C11 chi_1d'``.
    """
    xa = np.asarray(x, float)
    q, qd = xa[:6], xa[6:]
    chi_d = np.r_[np.asarray(ref_pos, float), 0.0, 0.0, 0.0]
    chi_dd = np.r_[np.asarray(ref_vel, float), 0.0, 0.0, 0.0]
    chi_ddd = np.r_[np.asarray(ref_acc, float), 0.0, 0.0, 0.0]
    mm = model.mass_matrix(q.tolist(), params)
    cn = model.coriolis_matrix(q.tolist(), qd.tolist(), params) + model.damping_matrix(params)
    gv = model.gravity_vector(q.tolist(), params)
    kk = np.linalg.inv(mm)
    z1 = q - chi_d
    z2 = qd - chi_dd
    iz = np.asarray(int_z, float)
    l1 = np.asarray(gains.l1())
    l2 = np.asarray(gains.l2())
    xi = z2 + l2 * z1 + l1 * iz
    u2 = -mm[3:, :3] @ chi_ddd[:3] - cn[3:, :3] @ chi_dd[:3]
    w = cn @ z2 + gv
    y = l1 * z1 + l2 * xi - l2 * l2 * z1 - l2 * l1 * iz      # (21), Upsilon index fixed
    f1 = kk[:3, 3:] @ u2 - kk[:3] @ w + y[:3]
    f2 = kk[3:, 3:] @ u2 - kk[3:] @ w + y[3:]
    al1, al2 = np.diag(gains.alpha1), np.diag(gains.alpha2)
    ixi = np.asarray(int_xi, float)
    k11, k21 = kk[:3, :3], kk[3:, :3]
    u11eq = -np.linalg.solve(k11, np.asarray(gains.beta1()) * ixi[:3] + f1)
    u12eq = -np.linalg.solve(k21, np.asarray(gains.beta2()) * ixi[3:] + f2)
    s_ = al1 @ xi[:3] + al2 @ xi[3:]
    sat_s = np.array([sat(v / ph) for v, ph in zip(s_, gains.phi)])
    a = al2 @ k21 + al1 @ k11
    usw = -np.linalg.solve(a, al1 @ k11 @ u12eq + al2 @ k21 @ u11eq
                           + np.asarray(gains.lambda1) * s_ + np.asarray(gains.lambda2) * sat_s)
    u1 = u11eq + u12eq + usw
    out: np.ndarray = u1 + mm[:3, :3] @ chi_ddd[:3] + cn[:3, :3] @ chi_dd[:3]
    return out
