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
unrolled LDL^T solve); :func:`reference_law` is a NumPy reference used by the tests.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import logging
import math

import numpy as np

from crane_ros import model
from crane_ros.choices import AFBHSMC_VARIANTS
from crane_ros.model import CraneParams
from crane_ros.params import ParameterError, require_positive, require_range, require_vector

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

Vec3 = tuple[float, float, float]

# AFBHSMC_VARIANTS (crane_ros.choices): what the tuner's lambda1 changes: ``paper`` eq (46)
# (alpha1, alpha2, lambda2 scale with lambda1: S = 0 unchanged), ``slope`` the slope of the
# actuated first-layer surfaces.
Vec6 = tuple[float, float, float, float, float, float]


def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclass(frozen=True)
class BhsmcGains:
    """Every gain matrix of the paper's Section 5 (diagonals as tuples) plus ``phi``.

    Defaults are the paper's printed values. Only the products ``Upsilon1 Gamma1``,
    ``Upsilon1 Gamma2``, ``beta1``, ``beta2``, the ratio ``alpha2 / alpha1`` and ``lambda1``,
    ``lambda2 / |alpha|``, ``phi / |alpha|`` enter the closed loop; ``Upsilon``, ``Xi`` and
    ``gamma`` only appear in the Lyapunov function (35) and condition (39), which is checked.
    """

    upsilon1: Vec6 = field(default=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                           metadata=_doc('Upsilon1 diagonal (x y psi thx thy delta) [-]'))
    Gamma1: Vec6 = field(default=(250.0, 1.0, 2.0, 5000.0, 0.5, 1.0),
                         metadata=_doc('Gamma1 diagonal: integral gain of Z1 [1/s^2]'))
    Gamma2: Vec6 = field(default=(150.0, 15.0, 70.0, 80.0, 20.0, 10.0),
                         metadata=_doc('Gamma2 diagonal: proportional gain of Z1 [1/s]'))
    upsilon: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Upsilon diagonal [-]'))
    upsilon2: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Upsilon2 diagonal [-]'))
    upsilon3: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Upsilon3 diagonal [-]'))
    xi: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Xi diagonal [1/s^2]'))
    xi2: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Xi2 diagonal [1/s^2]'))
    xi3: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Xi3 diagonal [1/s^2]'))
    gamma: float = field(default=0.9, metadata=_doc('gamma in [0, 1] [-]'))
    gamma1: float = field(default=0.9, metadata=_doc('gamma1 in [0, 1] [-]'))
    gamma2: float = field(default=0.9, metadata=_doc('gamma2 in [0, 1] [-]'))
    p: float = field(default=3.0, metadata=_doc('exponent p > 0 [-]'))
    alpha1: Vec3 = field(default=(1000.0, 1000.0, 10.0),
                         metadata=_doc('alpha1 diagonal: weight of s1 in S [-]'))
    alpha2: Vec3 = field(default=(-50.0, -50.0, 30.0),
                         metadata=_doc('alpha2 diagonal: weight of s2 in S [-]'))
    lambda1: Vec3 = field(default=(0.05, 0.06, 0.01),
                          metadata=_doc('lambda1 diagonal: linear reaching gain [1/s]'))
    lambda2: Vec3 = field(default=(0.5, 1.0, 1.0),
                          metadata=_doc('lambda2 diagonal: switching gain [units of S/s]'))
    phi: Vec3 = field(default=(1.0, 1.0, 1.0),
                      metadata=_doc('boundary-layer width of sat(S / phi) [units of S]'))

    def __post_init__(self) -> None:
        for name in ('upsilon1', 'Gamma1', 'Gamma2'):
            require_vector(name, getattr(self, name), 6, positive=True)
        for name in ('upsilon', 'upsilon2', 'upsilon3', 'xi', 'xi2', 'xi3', 'lambda1',
                     'lambda2', 'phi'):
            require_vector(name, getattr(self, name), 3, positive=True)
        for name in ('alpha1', 'alpha2'):
            require_vector(name, getattr(self, name), 3)
        for i, a in enumerate(self.alpha1):
            if a == 0.0:
                raise ParameterError(f"parameter 'alpha1[{i}]' must be non-zero")
        for name in ('gamma', 'gamma1', 'gamma2'):
            require_range(name, getattr(self, name), 0.0, 1.0)
        require_positive('p', self.p)
        b, b1, b2 = self.beta(), self.beta1(), self.beta2()
        for i in range(3):
            if not (math.isclose(b1[i], b[i], rel_tol=1e-9, abs_tol=1e-15)
                    and math.isclose(b2[i], b[i], rel_tol=1e-9, abs_tol=1e-15)):
                raise ParameterError(
                    "parameters 'xi2', 'xi3', 'upsilon2', 'upsilon3', 'gamma*' violate (39): "
                    f'(1-gamma1)^p Upsilon2 Xi2 = {b1[i]!r}, (1-gamma2)^p Upsilon3 Xi3 = '
                    f'{b2[i]!r}, (1-gamma)^p Xi = {b[i]!r} (axis {i})')

    def beta(self) -> Vec3:
        """``(1 - gamma)^p Xi`` of (39)."""
        c = (1.0 - self.gamma) ** self.p
        return (c * self.xi[0], c * self.xi[1], c * self.xi[2])

    def beta1(self) -> Vec3:
        """``(1 - gamma1)^p Upsilon2 Xi2``: gain of ``int xi1`` in u11eq (32)."""
        c = (1.0 - self.gamma1) ** self.p
        u, x = self.upsilon2, self.xi2
        return (c * u[0] * x[0], c * u[1] * x[1], c * u[2] * x[2])

    def beta2(self) -> Vec3:
        """``(1 - gamma2)^p Upsilon3 Xi3``: gain of ``int xi2`` in u12eq (33)."""
        c = (1.0 - self.gamma2) ** self.p
        u, x = self.upsilon3, self.xi3
        return (c * u[0] * x[0], c * u[1] * x[1], c * u[2] * x[2])

    def l1(self) -> Vec6:
        """``Upsilon1 Gamma1`` (gain of ``int Z1`` in xi)."""
        return tuple(u * g for u, g in zip(self.upsilon1, self.Gamma1))  # type: ignore

    def l2(self) -> Vec6:
        """``Upsilon1 Gamma2`` (gain of ``Z1`` in xi)."""
        return tuple(u * g for u, g in zip(self.upsilon1, self.Gamma2))  # type: ignore


PAPER_GAINS = BhsmcGains()
"""The gains printed in the paper's Section 5 (they diverge on the consistent model)."""

# Designed by scripts/design_gains.py (docs/controller.md): swing pairs and x/y reaching
# dynamics by Nelder-Mead on the closed loop linearised at rest over the cable-length range
# and the robustness set (plant payload mass, cable stiffness +-30 %); exact placement of the
# hoist pair's zero dynamics; reaching S' = -beta int S - (lambda1 + lambda2/phi) S.
TUNED_GAINS = BhsmcGains(
    upsilon1=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
    Gamma1=(0.8952, 0.8952, 5.5893, 28.7538, 28.7538, 193.1622),
    Gamma2=(2.7732, 2.7732, 5.5845, 5.6537, 5.6537, 49.4307),
    upsilon=(1.0, 1.0, 1.0), upsilon2=(1.0, 1.0, 1.0), upsilon3=(1.0, 1.0, 1.0),
    xi=(9260.54, 9260.54, 100.0), xi2=(9260.54, 9260.54, 100.0), xi3=(9260.54, 9260.54, 100.0),
    gamma=0.0, gamma1=0.0, gamma2=0.0, p=1.0,
    alpha1=(1.0, 1.0, 1.0), alpha2=(-0.4792, -0.4792, -1.0),
    lambda1=(182.4634, 182.4634, 10.0), lambda2=(1.0, 1.0, 1.0), phi=(0.1, 0.1, 0.1),
)
"""The default gain set, from ``scripts/design_gains.py`` (``docs/controller.md``)."""

GAIN_SETS: dict[str, BhsmcGains] = {'tuned': TUNED_GAINS, 'paper': PAPER_GAINS}


class ControllerFault(Exception):
    """The control law cannot produce a valid command.

    Attributes
    ----------
    code
        ``'non_finite'`` (NaN/inf in state or command), ``'singular'`` (``A`` not invertible),
        ``'diverged'`` (demand or swing beyond the divergence bounds).
    """

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f'{code}: {message}')
        self.code = code
        self.message = message


def checked_state(x: Sequence[float], max_swing: float) -> list[float]:
    """The state as floats, or :class:`ControllerFault` (shared by every control law).

    Raises
    ------
    ControllerFault
        ``non_finite`` for NaN/inf entries, ``diverged`` for a swing beyond ``max_swing``.
    """
    s = [float(v) for v in x]
    for v in s:
        if not math.isfinite(v):
            raise ControllerFault('non_finite', f'non-finite state {s}')
    if abs(s[3]) > max_swing or abs(s[4]) > max_swing:
        raise ControllerFault('diverged', f'swing ({s[3]:.3g}, {s[4]:.3g}) rad beyond '
                              f'max_swing {max_swing} rad')
    return s


@dataclass
class LawOutput:
    """One evaluation of a control law."""

    u: tuple[float, float, float]          # command after the actuator limits
    demand: tuple[float, float, float]     # command before the limits
    saturated: tuple[bool, bool, bool]
    s1: tuple[float, float, float]
    s2: tuple[float, float, float]
    S: tuple[float, float, float]


def sat(v: float) -> float:
    """``sat(v) = v`` for ``|v| <= 1`` else ``sign(v)`` (45)."""
    return v if -1.0 <= v <= 1.0 else (1.0 if v > 0 else -1.0)


def afbhsmc_gains(gains: BhsmcGains, lambda1: Sequence[float]) -> BhsmcGains:
    """Gains of (46) for a fuzzy ``lambda1``: alpha1, alpha2, lambda2 scale with lambda1.

    ``A2 = alpha1 / lambda1_nom`` etc.; computed as ``nominal * (lambda1 / lambda1_nom)`` so
    the nominal ``lambda1`` reproduces the fixed gains bit for bit.
    """
    ratio = [float(v) / n for v, n in zip(lambda1, gains.lambda1)]
    return replace(gains,
                   lambda1=tuple(float(v) for v in lambda1),  # type: ignore[arg-type]
                   alpha1=tuple(a * c for a, c in zip(gains.alpha1, ratio)),  # type: ignore
                   alpha2=tuple(a * c for a, c in zip(gains.alpha2, ratio)),  # type: ignore
                   lambda2=tuple(a * c for a, c in zip(gains.lambda2, ratio)))  # type: ignore


def scheduled_gains(gains: BhsmcGains, lambda1: Sequence[float]
                    ) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """``(alpha1, alpha2, lambda1, lambda2)`` of (46) without building a dataclass."""
    a1, a2, l2 = [], [], []
    for i in range(3):
        c = float(lambda1[i]) / gains.lambda1[i]
        a1.append(gains.alpha1[i] * c)
        a2.append(gains.alpha2[i] * c)
        l2.append(gains.lambda2[i] * c)
    return ((a1[0], a1[1], a1[2]), (a2[0], a2[1], a2[2]),
            (float(lambda1[0]), float(lambda1[1]), float(lambda1[2])), (l2[0], l2[1], l2[2]))


# ---------------------------------------------------------------------------------------------
# Model terms in scalar code
# ---------------------------------------------------------------------------------------------

def _model_terms(s: Sequence[float], p: CraneParams
                 ) -> tuple[list[list[float]], list[float]]:
    """Return ``(M (6x6 lists), n = C qd + D qd + G (6))`` of the consistent model."""
    _q0, _q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5 = s
    r = p.r
    mc = p.m_c
    lc = q5 + p.dd + r * (q3 + q2)
    ld = v5 + r * (v3 + v2)
    sx, cx = math.sin(q3), math.cos(q3)
    sy, cy = math.sin(q4), math.cos(q4)
    # payload Jacobian rows (d p_c / d q), see model.payload_jacobian
    j0 = (1.0, 0.0, r * sx, lc * cx, 0.0, sx)
    rsc = r * sy * cx
    j1 = (0.0, 1.0, rsc, rsc - lc * sy * sx, lc * cy * cx, sy * cx)
    j2 = (0.0, 0.0, r * cx * cy, -lc * sx * cy, r * sx * sy - lc * cx * sy, cx * cy)
    # payload acceleration part Jcdot qd (velocity-product terms)
    a, b = v3, v4
    sxd, cxd, syd, cyd = cx * a, -sx * a, cy * b, -sy * b
    d0 = r * sxd * v2 + (ld * cx + lc * cxd) * v3 + sxd * v5
    t1 = r * (syd * cx + sy * cxd)
    d1 = (t1 * v2 + (t1 - ld * sy * sx - lc * (syd * sx + sy * sxd)) * v3
          + (ld * cy * cx + lc * (cyd * cx + cy * cxd)) * v4 + (syd * cx + sy * cxd) * v5)
    d2 = (r * (cxd * cy + cx * cyd) * v2 + (-ld * sx * cy - lc * (sxd * cy + sx * cyd)) * v3
          + (r * (sxd * sy + sx * syd) - ld * cx * sy - lc * (cxd * sy + cx * syd)) * v4
          + (cxd * cy + cx * cyd) * v5)
    mg = mc * p.g
    dmp = (p.eta_t * v0, p.eta_b * v1, p.eta_m * v2, 0.0, 0.0, p.eta_r * v5)
    n = [mc * (j0[k] * d0 + j1[k] * d1 + j2[k] * d2) + dmp[k] - mg * j2[k] for k in range(6)]
    n[5] += p.rho * (q5 + p.dd)
    m = [[mc * (j0[i] * j0[k] + j1[i] * j1[k] + j2[i] * j2[k]) for k in range(6)]
         for i in range(6)]
    m[0][0] += p.m_t
    m[1][1] += p.m_t + p.m_b
    m[2][2] += p.J
    return m, n


def _solve_spd(m: list[list[float]], rhs: list[list[float]]) -> list[list[float]]:
    """Solve ``m X = rhs`` (m 6x6 symmetric positive definite, rhs as columns) by LDL^T."""
    nd = 6
    lo = [[0.0] * nd for _ in range(nd)]
    d = [0.0] * nd
    for j in range(nd):
        lj = lo[j]
        acc = m[j][j]
        for k in range(j):
            acc -= lj[k] * lj[k] * d[k]
        if not acc > 0.0:
            raise ControllerFault('singular', f'mass matrix not positive definite (pivot {acc})')
        d[j] = acc
        for i in range(j + 1, nd):
            li = lo[i]
            acc = m[i][j]
            for k in range(j):
                acc -= li[k] * lj[k] * d[k]
            li[j] = acc / d[j]
    out = []
    for b in rhs:
        y = list(b)
        for i in range(nd):
            li = lo[i]
            acc = y[i]
            for k in range(i):
                acc -= li[k] * y[k]
            y[i] = acc
        for i in range(nd):
            y[i] /= d[i]
        for i in range(nd - 1, -1, -1):
            acc = y[i]
            for k in range(i + 1, nd):
                acc -= lo[k][i] * y[k]
            y[i] = acc
        out.append(y)
    return out


def _solve3(a: list[list[float]], b: list[float], scale: float) -> list[float]:
    """Solve a 3x3 system by Cramer's rule; raise ``singular`` if ``|det| <= 1e-9 scale``.

    ``scale`` is the product of the row magnitudes before cancellation (``|alpha1| |K11| +
    |alpha2| |K21|`` per row), so a row that cancels to nearly zero counts as singular.
    """
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not (math.isfinite(det) and abs(det) > 1e-9 * scale and scale > 0.0):
        raise ControllerFault('singular',
                              f'A = alpha1 K11 + alpha2 K21 is singular (det {det:.3g}, '
                              f'row-norm product {scale:.3g})')
    b0, b1, b2 = b
    x0 = (b0 * c00 + b1 * (a02 * a21 - a01 * a22) + b2 * (a01 * a12 - a02 * a11)) / det
    x1 = (b0 * c01 + b1 * (a00 * a22 - a02 * a20) + b2 * (a02 * a10 - a00 * a12)) / det
    x2 = (b0 * c02 + b1 * (a01 * a20 - a00 * a21) + b2 * (a00 * a11 - a01 * a10)) / det
    return [x0, x1, x2]


# ---------------------------------------------------------------------------------------------
# The controller
# ---------------------------------------------------------------------------------------------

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

    def _observe(self, s: list[float], m: list[list[float]], n: list[float]) -> None:
        """Update the disturbance estimate from the last step (trapezoidal model terms).

        The residual ``M chi'' + n - u`` of the drum row, with ``chi''`` from the change of
        the measured velocities over ``dt`` and ``u`` the command applied over it, is the
        drum torque the model misses (the holding torque of a payload heavier or lighter
        than modelled, a push); a first-order filter of time constant
        ``observer_time_constant`` smooths it. The trolley and bridge carry no static load;
        an observer there fed back the fast pendulum of a short cable (plant m_c -30 %:
        trolley force at its limit 40 ms after the start), so they have none.
        """
        prev = self._prev
        if prev is not None:
            sp, mp, np_, up = prev
            dt = self.dt
            acc = [(s[6 + k] - sp[6 + k]) / dt for k in range(6)]
            w = min(dt / self.observer_time_constant, 1.0)
            mi, mpi = m[2], mp[2]
            res = 0.5 * (n[2] + np_[2]) - up[2]
            for k in range(6):
                res += 0.5 * (mi[k] + mpi[k]) * acc[k]
            self.disturbance[2] += w * (res - self.disturbance[2])

    def step(self, x: Sequence[float], ref_pos: Sequence[float], ref_vel: Sequence[float],
             ref_acc: Sequence[float], lambda1: Sequence[float] | None = None,
             swing_ref: Sequence[Sequence[float]] | None = None) -> LawOutput:
        """Compute the command for state ``x`` (12,) and advance the integrals by ``dt``.

        ``swing_ref`` (optional): reference swing ``((thx, thy), rates, accelerations)`` of a
        flat reference; ``chi_d`` then has these swing entries (delta_d = 0).

        Raises
        ------
        ControllerFault
            ``non_finite``, ``singular`` or ``diverged``; the integrals are left unchanged.
        """
        g = self.gains
        s = checked_state(x, self.max_swing)
        l1, l2, b1, b2, phi = self._l1, self._l2, self._b1, self._b2, g.phi
        if lambda1 is None:
            al1, al2, lam1, lam2 = g.alpha1, g.alpha2, g.lambda1, g.lambda2
        elif self.variant == 'paper':
            al1, al2, lam1, lam2 = scheduled_gains(g, lambda1)
        else:
            # 'slope': the tuner's lambda1 / nominal scales the slope L2 of the actuated
            # first-layer surfaces (a stiffer s1 = Z2 + c L2 Z1 + L1 int Z1 while the errors are
            # large); S, its weights and the reaching law stay nominal
            al1, al2, lam1, lam2 = g.alpha1, g.alpha2, g.lambda1, g.lambda2
            l2s = list(l2)
            for i in range(3):
                l2s[i] *= float(lambda1[i]) / g.lambda1[i]
            l2 = (l2s[0], l2s[1], l2s[2], l2s[3], l2s[4], l2s[5])
        iz, ix = self.int_z, self.int_xi
        rp, rv, ra = _full_ref(ref_pos, ref_vel, ref_acc, swing_ref)
        z1 = [s[k] - rp[k] for k in range(6)]
        z2 = [s[6 + k] - rv[k] for k in range(6)]
        xi = [z2[k] + l2[k] * z1[k] + l1[k] * iz[k] for k in range(6)]
        m, n = _model_terms(s, self.params)
        observe = self.observer_time_constant > 0.0
        if observe:
            self._observe(s, m, n)
        kn, ke0, ke1, ke2 = _solve_spd(m, [n, [1.0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0],
                                           [0, 0, 1.0, 0, 0, 0]])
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
        u = _solve3(amat, rhs, scale)
        dh = self.disturbance if observe else (0.0, 0.0, 0.0)
        demand = (-u[0] - dh[0], -u[1] - dh[1], -u[2] - dh[2])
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
        if observe:
            self._prev = (s, m, n, out_u)
        dt = self.dt
        for i in range(3):
            if satur[i]:
                continue          # anti-windup: no integration on a saturated axis pair
            for k in (i, 3 + i):
                iz[k] += dt * z1[k]
                ix[k] += dt * xi[k]
        return LawOutput(u=(out_u[0], out_u[1], out_u[2]), demand=demand,
                         saturated=(satur[0], satur[1], satur[2]),
                         s1=(xi[0], xi[1], xi[2]), s2=(xi[3], xi[4], xi[5]),
                         S=(ss[0], ss[1], ss[2]))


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
