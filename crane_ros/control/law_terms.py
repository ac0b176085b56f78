"""Scalar model terms, solves and fault checks shared by the control laws (pure, no rclpy).

``M`` and ``n = C chi' + D chi' + G`` of the consistent model in scalar ``math`` code
(:func:`model_terms`), an unrolled LDL^T solve (:func:`solve_spd`), Cramer's rule for the
3x3 ``A`` of the BHSMC (:func:`solve3`), the state check (its fault type is
:class:`crane_ros.control.ControllerFault`).

:func:`terms_and_solves` gives the terms and the solves the BHSMC needs in one call of the
compiled kernel (``law_terms`` of ``crane_ros/plant/_model_kernel_generated.py``, generated
from the model's derivation); with compiled kernels off or unavailable it runs
:func:`model_terms` and :func:`solve_spd`, the reference it is tested against.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from crane_ros.control.interface import ControllerFault
from crane_ros.plant.model import CraneParams
from crane_ros.plant.model_kernel import kernel, kernel_params

__all__ = ['ControllerFault', 'LawOutput', 'checked_state', 'model_terms', 'sat', 'solve3',
           'solve_spd', 'terms_and_solves']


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


def model_terms(s: Sequence[float], p: CraneParams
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


def solve_spd(m: list[list[float]], rhs: list[list[float]]) -> list[list[float]]:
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


def solve3(a: list[list[float]], b: list[float], scale: float) -> list[float]:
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


_UNIT = ([1.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],
         [0.0, 0.0, 1.0, 0.0, 0.0, 0.0])


_PARAMS: dict[int, tuple[CraneParams, np.ndarray]] = {}


def _params(p: CraneParams) -> np.ndarray:
    """The kernel's parameter array of ``p``, kept per instance (hashing p costs more)."""
    entry = _PARAMS.get(id(p))
    if entry is None or entry[0] is not p:
        if len(_PARAMS) > 64:
            _PARAMS.clear()
        entry = _PARAMS[id(p)] = (p, kernel_params(p))
    return entry[1]


def terms_and_solves(s: Sequence[float], p: CraneParams
                     ) -> tuple[list[list[float]], list[float], list[list[float]]]:
    """``(M, n, [M^-1 n, M^-1 e0, M^-1 e1, M^-1 e2])`` for the state ``s`` (12,).

    The compiled kernel when it is available, else :func:`model_terms` and
    :func:`solve_spd` (which agree with it to rounding).

    Raises
    ------
    ControllerFault
        ``singular`` if ``M`` is not positive definite.
    """
    kern = kernel()
    if kern is None:
        m, n = model_terms(s, p)
        return m, n, solve_spd(m, [n, *_UNIT])
    out = np.empty(66)
    if kern.law_terms(np.array(s, dtype=np.float64), _params(p), out):
        m, n = model_terms(s, p)
        solve_spd(m, [n, *_UNIT])       # raises with the pivot
        raise ControllerFault('singular', 'mass matrix not positive definite')
    v = out.tolist()
    return ([v[0:6], v[6:12], v[12:18], v[18:24], v[24:30], v[30:36]], v[36:42],
            [v[42:48], v[48:54], v[54:60], v[60:66]])
