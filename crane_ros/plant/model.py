"""Physically consistent 6-DOF overhead crane model (pure Python, no rclpy).

Generalised coordinates ``q = chi = (x, y, psi, thx, thy, delta)``: trolley x [m], bridge y [m],
drum angle psi [rad] (positive pays cable out), swing angles thx, thy [rad], axial payload
oscillation delta [m]. The state is ``x = concat(q, qd)`` with shape (12,); the input is
``u = (u_t [N], u_b [N], u_d [N m])``.

The model follows ``docs/contract.md`` section 2: kinematics (2)-(4) of the paper,

    x_c = x + l sin(thx) + r cos(thx)
    y_c = y + l sin(thy) cos(thx)
    z_c = l cos(thy) cos(thx) - r sin(thx) cos(thy)        (Z down)
    l   = delta + dd + r (thx + psi)

kinetic energy (6), dissipation (7) and the corrected potential
``E = -m_c g z_c + 1/2 rho (delta + dd)^2``, giving

    M(q) qdd + C(q, qd) qd + D qd + G(q) = (u + f_ext, 0, 0, 0).

Since the payload is a point mass, ``M = diag(m_t, m_t + m_b, J, 0, 0, 0) + m_c Jc^T Jc`` and
the Christoffel-form Coriolis matrix is ``C = m_c Jc^T dJc/dt`` (``Jc = d p_c / d q``), so
``dM/dt - 2 C`` is skew-symmetric. These closed forms are the NumPy *reference path*
(:func:`mass_matrix`, :func:`coriolis_matrix`, :func:`gravity_vector`, :func:`accelerations_ref`);
the *fast path* (:func:`accelerations`, :func:`step`) uses scalar code generated with sympy from
the Lagrangian by ``scripts/derive_model.py`` (``crane_ros/plant/_model_generated.py``),
including an
unrolled LDL^T solve of the 6x6 system.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cached_property
import logging
import math
from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

from crane_ros.parameters.fields import ParameterError, require_nonnegative, require_positive

__all__ = [
    'N_DOF',
    'N_INPUT',
    'N_STATE',
    'CraneParams',
    'FloatArray',
    'ModelFault',
    'Vector',
    'accelerations',
    'accelerations_ref',
    'cable_length',
    'check_state',
    'coriolis_matrix',
    'damping_matrix',
    'dynamics',
    'energy',
    'gravity_vector',
    'holding_torque',
    'kinetic_energy',
    'linearize',
    'mass_matrix',
    'payload_jacobian',
    'payload_position',
    'potential_energy',
    'rest_state',
    'step',
    'step_ref',
]

_log = logging.getLogger(__name__)

N_DOF = 6
N_STATE = 12
N_INPUT = 3

FloatArray: TypeAlias = NDArray[np.float64]
"""What the functions here return: a float64 array (state, coordinates, matrices)."""
Vector: TypeAlias = Sequence[float] | NDArray[np.float64]
"""What the functions here take: a float64 array or any sequence of floats (tuple, list)."""


@dataclass(frozen=True)
class CraneParams:
    """Physical parameters of the crane (paper Section 5 defaults) and model validity limits."""

    m_b: float = field(default=2316.0, metadata={'doc': 'kg, bridge mass'})
    m_c: float = field(default=5000.0, metadata={'doc': 'kg, payload (cargo) mass'})
    m_t: float = field(default=372.0, metadata={'doc': 'kg, trolley mass'})
    J: float = field(default=180.0, metadata={'doc': 'kg m^2, hoisting drum inertia'})
    r: float = field(default=0.31, metadata={'doc': 'm, hoisting drum radius'})
    rho: float = field(default=3e5, metadata={'doc': 'N/m, axial cable stiffness'})
    eta_b: float = field(default=350.0, metadata={'doc': 'N s/m, bridge damping'})
    eta_t: float = field(default=310.0, metadata={'doc': 'N s/m, trolley damping'})
    eta_r: float = field(default=260.0, metadata={'doc': 'N s/m, axial cable damping'})
    eta_m: float = field(default=170.0, metadata={'doc': 'N m s/rad, drum damping'})
    g: float = field(default=9.81, metadata={'doc': 'm/s^2, gravitational acceleration'})
    static_stretch: float | None = field(default=None, metadata={
        'doc': "m, static cable stretch Delta_delta; '' / auto = m_c g / rho (delta = 0 at rest)"})
    min_cable_length: float = field(default=0.1, metadata={
        'doc': 'm, shortest valid cable length (below: model fault cable_too_short)'})
    max_cable_length: float = field(default=30.0, metadata={
        'doc': 'm, longest valid cable length (above: model fault cable_too_long)'})

    def __post_init__(self) -> None:
        for name in ('m_b', 'm_c', 'm_t', 'J', 'r', 'rho', 'g'):
            require_positive(name, getattr(self, name))
        for name in ('eta_b', 'eta_t', 'eta_r', 'eta_m'):
            require_nonnegative(name, getattr(self, name))
        if self.static_stretch is not None:
            require_nonnegative('static_stretch', self.static_stretch)
        require_positive('min_cable_length', self.min_cable_length)
        require_positive('max_cable_length', self.max_cable_length)
        if self.max_cable_length <= self.min_cable_length:
            raise ParameterError(
                f"parameter 'max_cable_length' must be > min_cable_length "
                f'({self.min_cable_length!r}), got {self.max_cable_length!r}')

    # Derived constants: computed on first use, then read as plain instance attributes (the
    # instance is frozen, so they cannot go stale; they are not dataclass fields).
    @cached_property
    def dd(self) -> float:
        """Resolved static stretch Delta_delta [m] (m_c g / rho if static_stretch is None)."""
        if self.static_stretch is None:
            return self.m_c * self.g / self.rho
        return float(self.static_stretch)

    @cached_property
    def _k(self) -> tuple[float, ...]:
        """Parameter tuple of the generated code (layout: ``_model_generated.PARAM_NAMES``)."""
        return (self.m_t, self.m_b, self.m_c, self.J, self.r, self.rho, self.dd, self.g,
                self.eta_t, self.eta_b, self.eta_m, self.eta_r)


_DEFAULT = CraneParams()


class ModelFault(Exception):
    """The model state is outside its validity domain.

    Attributes
    ----------
    code
        ``'slack_rope'``, ``'cable_too_short'``, ``'cable_too_long'`` or ``'non_finite'``.
    """

    CODES = ('slack_rope', 'cable_too_short', 'cable_too_long', 'non_finite')

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f'{code}: {message}')
        self.code = code
        self.message = message


# ---------------------------------------------------------------------------------------------
# Reference path (NumPy, closed forms, independent of the generated code)
# ---------------------------------------------------------------------------------------------

def cable_length(q: Vector, p: CraneParams = _DEFAULT) -> float:
    """Cable length ``l = delta + dd + r (thx + psi)`` [m]."""
    return float(q[5] + p.dd + p.r * (q[3] + q[2]))


def payload_position(q: Vector, p: CraneParams = _DEFAULT) -> FloatArray:
    """Payload position ``(x_c, y_c, z_c)`` [m] by eqs (2)-(4) (Z down)."""
    lc = cable_length(q, p)
    sx, cx, sy, cy = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    return np.array([q[0] + lc * sx + p.r * cx,
                     q[1] + lc * sy * cx,
                     lc * cy * cx - p.r * sx * cy])


def payload_jacobian(q: Vector, p: CraneParams = _DEFAULT) -> FloatArray:
    """Jacobian ``d p_c / d q`` (3x6) of the payload position."""
    lc = cable_length(q, p)
    r = p.r
    sx, cx, sy, cy = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    return np.array([
        [1.0, 0.0, r * sx, lc * cx, 0.0, sx],
        [0.0, 1.0, r * sy * cx, r * sy * cx - lc * sy * sx, lc * cy * cx, sy * cx],
        [0.0, 0.0, r * cx * cy, -lc * sx * cy, r * sx * sy - lc * cx * sy, cx * cy],
    ])


def _payload_jacobian_dot(q: Vector, qd: Vector,
                          p: CraneParams) -> FloatArray:
    """Time derivative of :func:`payload_jacobian` along ``qd``."""
    lc = cable_length(q, p)
    r = p.r
    ld = qd[5] + r * (qd[3] + qd[2])
    sx, cx, sy, cy = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    a, b = qd[3], qd[4]
    sxd, cxd, syd, cyd = cx * a, -sx * a, cy * b, -sy * b
    return np.array([
        [0.0, 0.0, r * sxd, ld * cx + lc * cxd, 0.0, sxd],
        [0.0, 0.0, r * (syd * cx + sy * cxd),
         r * (syd * cx + sy * cxd) - ld * sy * sx - lc * (syd * sx + sy * sxd),
         ld * cy * cx + lc * (cyd * cx + cy * cxd), syd * cx + sy * cxd],
        [0.0, 0.0, r * (cxd * cy + cx * cyd), -ld * sx * cy - lc * (sxd * cy + sx * cyd),
         r * (sxd * sy + sx * syd) - ld * cx * sy - lc * (cxd * sy + cx * syd),
         cxd * cy + cx * cyd],
    ])


def mass_matrix(q: Vector, p: CraneParams = _DEFAULT) -> FloatArray:
    """Mass matrix ``M(q)`` (6x6, symmetric positive definite)."""
    jc = payload_jacobian(q, p)
    m: FloatArray = p.m_c * (jc.T @ jc)
    m[0, 0] += p.m_t
    m[1, 1] += p.m_t + p.m_b
    m[2, 2] += p.J
    return m


def coriolis_matrix(q: Vector, qd: Vector,
                    p: CraneParams = _DEFAULT) -> FloatArray:
    """Christoffel-form Coriolis matrix ``C(q, qd) = m_c Jc^T dJc/dt`` (6x6).

    ``dM/dt - 2 C`` is skew-symmetric, and ``C qd`` is the Coriolis/centrifugal force.
    """
    c: FloatArray = p.m_c * (payload_jacobian(q, p).T @ _payload_jacobian_dot(q, qd, p))
    return c


def gravity_vector(q: Vector, p: CraneParams = _DEFAULT) -> FloatArray:
    """Generalised gravity + elastic force ``G = dE/dq`` (6,)."""
    g: FloatArray = -p.m_c * p.g * payload_jacobian(q, p)[2]
    g[5] += p.rho * (q[5] + p.dd)
    return g


def damping_matrix(p: CraneParams = _DEFAULT) -> FloatArray:
    """Loss matrix ``D = diag(eta_t, eta_b, eta_m, 0, 0, eta_r)``."""
    return np.diag([p.eta_t, p.eta_b, p.eta_m, 0.0, 0.0, p.eta_r])


def _generalised_force(u: Vector, f_ext: Vector | None) -> FloatArray:
    tau = np.zeros(N_DOF)
    tau[:3] = u
    if f_ext is not None:
        tau[:3] += np.asarray(f_ext, dtype=float)
    return tau


def accelerations_ref(q: Vector, qd: Vector, u: Vector,
                      p: CraneParams = _DEFAULT,
                      f_ext: Vector | None = None) -> FloatArray:
    """Reference forward dynamics ``qdd`` (NumPy, ``np.linalg.solve``)."""
    qa = np.asarray(q, dtype=np.float64)
    va = np.asarray(qd, dtype=np.float64)
    rhs = (_generalised_force(u, f_ext) - coriolis_matrix(qa, va, p) @ va
           - damping_matrix(p) @ va - gravity_vector(qa, p))
    # numpy's stub types solve() of float64 operands as floating[Any]; the result is float64.
    return np.linalg.solve(mass_matrix(qa, p), rhs)  # type: ignore[return-value]


def step_ref(x: Vector, u: Vector, dt: float, p: CraneParams = _DEFAULT,
             substeps: int = 1, f_ext: Vector | None = None) -> FloatArray:
    """Reference RK4 step (NumPy); same contract as :func:`step`."""
    s = np.asarray(x, dtype=np.float64)
    h = dt / substeps

    def f(z: FloatArray) -> FloatArray:
        return np.concatenate([z[6:], accelerations_ref(z[:6], z[6:], u, p, f_ext)])

    for _ in range(substeps):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    return s


# ---------------------------------------------------------------------------------------------
# Fast path (generated scalar code)
# ---------------------------------------------------------------------------------------------

_AccelFn: TypeAlias = Callable[..., tuple[float, float, float, float, float, float]]
"""``accel(q0..q5, v0..v5, f0, f1, f2, k) -> qdd``: the generated scalar signature."""

_gen_accel: _AccelFn | None
try:
    from crane_ros.plant._model_generated import accel as _gen_accel
except ImportError:  # pragma: no cover - only while the generated module is absent
    _gen_accel = None
    _log.warning('crane_ros.plant._model_generated missing: using the slow reference path; '
                 'run scripts/derive_model.py')

_K_TO_PARAMS: dict[tuple[float, ...], CraneParams] = {}


def _accel_ref_scalar(q0: float, q1: float, q2: float, q3: float, q4: float, q5: float,
                      v0: float, v1: float, v2: float, v3: float, v4: float, v5: float,
                      f0: float, f1: float, f2: float, k: tuple[float, ...]
                      ) -> tuple[float, float, float, float, float, float]:
    """Reference path with the generated signature (only if _model_generated is missing)."""
    p = _K_TO_PARAMS[k]
    a = accelerations_ref((q0, q1, q2, q3, q4, q5), (v0, v1, v2, v3, v4, v5),
                          (f0, f1, f2), p).tolist()
    return a[0], a[1], a[2], a[3], a[4], a[5]


def _accel_fn(p: CraneParams) -> _AccelFn:
    if _gen_accel is not None:
        return _gen_accel
    _K_TO_PARAMS[p._k] = p
    return _accel_ref_scalar


_NAN6 = (math.nan,) * N_DOF
# Raised by the scalar code on a degenerate or non-finite state (e.g. math.sin(inf),
# 1 / 0 at zero cable length); the fast path then returns NaN, which check_state reports.
_SCALAR_ERRORS = (ZeroDivisionError, OverflowError, ValueError)


def accelerations(q: Vector, qd: Vector, u: Vector,
                  p: CraneParams = _DEFAULT,
                  f_ext: Vector | None = None) -> FloatArray:
    """Forward dynamics ``qdd`` (6,) for input ``u`` plus disturbance ``f_ext`` (fast path).

    Parameters
    ----------
    q, qd
        Coordinates and velocities (6,) each.
    u
        Actuator input ``(u_t, u_b, u_d)``.
    p
        Crane parameters.
    f_ext
        Optional disturbance on the three actuated axes, added to ``u``.
    """
    f0, f1, f2 = float(u[0]), float(u[1]), float(u[2])
    if f_ext is not None:
        f0 += float(f_ext[0])
        f1 += float(f_ext[1])
        f2 += float(f_ext[2])
    qq = [float(v) for v in q]
    vv = [float(v) for v in qd]
    try:
        return np.array(_accel_fn(p)(*qq, *vv, f0, f1, f2, p._k))
    except _SCALAR_ERRORS:
        return np.array(_NAN6)


def dynamics(t: float, x: Vector, u: Vector,
             p: CraneParams = _DEFAULT) -> FloatArray:
    """State derivative ``xdot = (qd, qdd)`` (12,), python-control update-function style."""
    s = np.asarray(x, dtype=np.float64)
    return np.concatenate([s[6:], accelerations(s[:6], s[6:], u, p)])


def step(x: Vector, u: Vector, dt: float, p: CraneParams = _DEFAULT,
         substeps: int = 1, f_ext: Vector | None = None) -> FloatArray:
    """Advance the state by ``dt`` with classical RK4 and a zero-order hold on the input.

    This is the plant's integrator (scalar fast path). ``substeps`` RK4 steps of ``dt /
    substeps`` are taken. No validity check is made: call :func:`check_state` on the result.
    A degenerate or non-finite state (e.g. ``inf`` or zero cable length) gives an all-NaN
    result rather than an exception, which :func:`check_state` reports as ``non_finite``.

    Returns
    -------
    numpy.ndarray
        The next state (12,).
    """
    acc = _accel_fn(p)
    k = p._k
    f0, f1, f2 = float(u[0]), float(u[1]), float(u[2])
    if f_ext is not None:
        f0 += float(f_ext[0])
        f1 += float(f_ext[1])
        f2 += float(f_ext[2])
    s = x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]
    if len(s) != N_STATE:
        raise ValueError(f'state must have {N_STATE} entries, got {len(s)}')
    try:
        return np.array(_rk4(acc, k, s, f0, f1, f2, dt, substeps))
    except _SCALAR_ERRORS:
        return np.full(N_STATE, math.nan)


def _rk4(acc: _AccelFn, k: tuple[float, ...], s: list[float], f0: float, f1: float, f2: float,
         dt: float, substeps: int) -> tuple[float, ...]:
    q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5 = s
    h = dt / substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        a0, a1, a2, a3, a4, a5 = acc(q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5,
                                     f0, f1, f2, k)
        # stage 2
        w0, w1, w2 = v0 + h2 * a0, v1 + h2 * a1, v2 + h2 * a2
        w3, w4, w5 = v3 + h2 * a3, v4 + h2 * a4, v5 + h2 * a5
        b0, b1, b2, b3, b4, b5 = acc(q0 + h2 * v0, q1 + h2 * v1, q2 + h2 * v2, q3 + h2 * v3,
                                     q4 + h2 * v4, q5 + h2 * v5, w0, w1, w2, w3, w4, w5,
                                     f0, f1, f2, k)
        # stage 3
        y0, y1, y2 = v0 + h2 * b0, v1 + h2 * b1, v2 + h2 * b2
        y3, y4, y5 = v3 + h2 * b3, v4 + h2 * b4, v5 + h2 * b5
        c0, c1, c2, c3, c4, c5 = acc(q0 + h2 * w0, q1 + h2 * w1, q2 + h2 * w2, q3 + h2 * w3,
                                     q4 + h2 * w4, q5 + h2 * w5, y0, y1, y2, y3, y4, y5,
                                     f0, f1, f2, k)
        # stage 4
        z0, z1, z2 = v0 + h * c0, v1 + h * c1, v2 + h * c2
        z3, z4, z5 = v3 + h * c3, v4 + h * c4, v5 + h * c5
        d0, d1, d2, d3, d4, d5 = acc(q0 + h * y0, q1 + h * y1, q2 + h * y2, q3 + h * y3,
                                     q4 + h * y4, q5 + h * y5, z0, z1, z2, z3, z4, z5,
                                     f0, f1, f2, k)
        q0 += h6 * (v0 + 2.0 * (w0 + y0) + z0)
        q1 += h6 * (v1 + 2.0 * (w1 + y1) + z1)
        q2 += h6 * (v2 + 2.0 * (w2 + y2) + z2)
        q3 += h6 * (v3 + 2.0 * (w3 + y3) + z3)
        q4 += h6 * (v4 + 2.0 * (w4 + y4) + z4)
        q5 += h6 * (v5 + 2.0 * (w5 + y5) + z5)
        v0 += h6 * (a0 + 2.0 * (b0 + c0) + d0)
        v1 += h6 * (a1 + 2.0 * (b1 + c1) + d1)
        v2 += h6 * (a2 + 2.0 * (b2 + c2) + d2)
        v3 += h6 * (a3 + 2.0 * (b3 + c3) + d3)
        v4 += h6 * (a4 + 2.0 * (b4 + c4) + d4)
        v5 += h6 * (a5 + 2.0 * (b5 + c5) + d5)
    return q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5


# ---------------------------------------------------------------------------------------------
# Energy, equilibria, validity, linearisation
# ---------------------------------------------------------------------------------------------

def kinetic_energy(x: Vector, p: CraneParams = _DEFAULT) -> float:
    """Kinetic energy ``T = 1/2 qd^T M qd`` [J]."""
    s = np.asarray(x, dtype=np.float64)
    qd = s[6:]
    return float(0.5 * qd @ mass_matrix(s[:6], p) @ qd)


def potential_energy(q: Vector, p: CraneParams = _DEFAULT) -> float:
    """Potential energy ``E = -m_c g z_c + 1/2 rho (delta + dd)^2`` [J]."""
    zc = payload_position(q, p)[2]
    return float(-p.m_c * p.g * zc + 0.5 * p.rho * (q[5] + p.dd) ** 2)


def energy(x: Vector, p: CraneParams = _DEFAULT) -> float:
    """Total mechanical energy ``T + E`` [J]."""
    s = np.asarray(x, dtype=np.float64)
    return kinetic_energy(s, p) + potential_energy(s[:6], p)


def holding_torque(q: Vector, p: CraneParams = _DEFAULT) -> float:
    """Drum torque [N m] that balances gravity on the drum at ``q`` (``G_3(q)``).

    ``-m_c g r cos(thx) cos(thy)``; ``-m_c g r`` (about -15.2 kN m) at ``thx = thy = 0``.
    """
    return -p.m_c * p.g * p.r * math.cos(q[3]) * math.cos(q[4])


def rest_state(x: float = 0.0, y: float = 0.0, psi: float = 0.0,
               p: CraneParams = _DEFAULT) -> FloatArray:
    """State (12,) at rest with hanging load, ``thx = thy = delta = 0`` and zero velocity.

    With the automatic static stretch this is an equilibrium under the input
    ``(0, 0, holding_torque(q, p))``.
    """
    s = np.zeros(N_STATE)
    s[0], s[1], s[2] = x, y, psi
    return s


def check_state(x: Vector, p: CraneParams = _DEFAULT) -> None:
    """Raise :class:`ModelFault` if the state lies outside the model's validity domain."""
    s = np.asarray(x, dtype=np.float64)
    if s.shape != (N_STATE,):
        raise ModelFault('non_finite', f'state must have shape ({N_STATE},), got {s.shape}')
    if not np.all(np.isfinite(s)):
        raise ModelFault('non_finite', f'non-finite state {s.tolist()}')
    stretch = s[5] + p.dd
    if stretch < 0.0:
        raise ModelFault('slack_rope', f'slack rope: delta + dd = {stretch:.6g} m < 0')
    lc = cable_length(s[:6], p)
    if lc < p.min_cable_length:
        raise ModelFault('cable_too_short',
                         f'cable length {lc:.6g} m < min_cable_length {p.min_cable_length} m')
    if lc > p.max_cable_length:
        raise ModelFault('cable_too_long',
                         f'cable length {lc:.6g} m > max_cable_length {p.max_cable_length} m')


def linearize(x0: Vector, u0: Vector, p: CraneParams = _DEFAULT,
              eps: float = 1e-6) -> tuple[FloatArray, FloatArray]:
    """Numerical linearisation ``xdot ~ A (x - x0) + B (u - u0)`` by central differences.

    Returns
    -------
    A : numpy.ndarray
        (12, 12) state matrix.
    B : numpy.ndarray
        (12, 3) input matrix.
    """
    xa = np.asarray(x0, dtype=np.float64)
    ua = np.asarray(u0, dtype=np.float64)
    a = np.zeros((N_STATE, N_STATE))
    b = np.zeros((N_STATE, N_INPUT))
    for i in range(N_STATE):
        hx = eps * max(1.0, abs(xa[i]))
        e = np.zeros(N_STATE)
        e[i] = hx
        a[:, i] = (dynamics(0.0, xa + e, ua, p) - dynamics(0.0, xa - e, ua, p)) / (2 * hx)
    for j in range(N_INPUT):
        hu = eps * max(1.0, abs(ua[j]))
        e = np.zeros(N_INPUT)
        e[j] = hu
        b[:, j] = (dynamics(0.0, xa, ua + e, p) - dynamics(0.0, xa, ua - e, p)) / (2 * hu)
    return a, b
