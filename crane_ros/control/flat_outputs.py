"""The flatness maps of the swing-aware reference (pure, no rclpy): trolley, bridge, drum,
swing and stretch references from the payload and cable plans.

:func:`flat_outputs` and :func:`flat_stretch` map the plans at one time;
:func:`flat_output_rows` and :func:`flat_stretch_rows` at many times at once (NumPy arrays,
the same arithmetic: one generic body each, with the elementary functions of :mod:`math` or
of NumPy). Used by :class:`crane_ros.control.flat_reference.FlatReferenceGenerator`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
import math
from typing import Generic, TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ['flat_output_rows', 'flat_outputs', 'flat_stretch', 'flat_stretch_rows']

F = TypeVar('F', float, NDArray[np.float64])
Jet = tuple[F, F, F]
"""Value, first and second derivative."""


@dataclass(frozen=True)
class _Elementary(Generic[F]):
    """The elementary functions the maps need, for numbers or for arrays."""

    atan2: Callable[[F, F], F]
    sqrt: Callable[[F], F]
    sin: Callable[[F], F]
    cos: Callable[[F], F]


_MATH = _Elementary[float](math.atan2, math.sqrt, math.sin, math.cos)
_NUMPY = _Elementary[NDArray[np.float64]](np.arctan2, np.sqrt, np.sin, np.cos)


def _jmul(a: Jet[F], b: Jet[F]) -> Jet[F]:
    return (a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2.0 * a[1] * b[1] + a[0] * b[2])


def _jatan2(y: Jet[F], x: Jet[F], op: _Elementary[F]) -> Jet[F]:
    q = y[0] * y[0] + x[0] * x[0]
    num = x[0] * y[1] - y[0] * x[1]
    dq = 2.0 * (y[0] * y[1] + x[0] * x[1])
    dnum = x[0] * y[2] - y[0] * x[2]
    return op.atan2(y[0], x[0]), num / q, (dnum * q - num * dq) / (q * q)


def _jsqrt(q: Jet[F], op: _Elementary[F]) -> Jet[F]:
    v = op.sqrt(q[0])
    d1 = q[1] / (2.0 * v)
    return v, d1, (q[2] - 2.0 * d1 * d1) / (2.0 * v)


def _jsincos(th: Jet[F], op: _Elementary[F]) -> tuple[Jet[F], Jet[F]]:
    s, c = op.sin(th[0]), op.cos(th[0])
    w1, w2 = th[1], th[2]
    return ((s, c * w1, c * w2 - s * w1 * w1), (c, -s * w1, -s * w2 - c * w1 * w1))


def flat_outputs(px: Sequence[float], py: Sequence[float], psi: Sequence[float],
                 r: float, dd: float, g: float
                 ) -> tuple[Jet[float], Jet[float], Jet[float], Jet[float], Jet[float]]:
    """Trolley, bridge, drum and swing references (value, rate, acceleration) from the plans.

    Parameters
    ----------
    px, py
        Payload plan per axis: ``(p, p', p'', p''', p'''')``, where ``p`` is the trolley
        (bridge) position the payload hangs under at rest.
    psi
        Cable plan as a drum angle ``(psi, psi', psi'', psi''', psi'''')``: the cable length
        is ``dd + r psi`` whatever the swing.
    r, dd, g
        Drum radius, static stretch, gravity of the controller's model.

    Returns
    -------
    x, y, drum, thx, thy
        Jets ``(value, first, second derivative)``.

    Notes
    -----
    The payload (point mass) is pulled only along the cable, so the cable direction of
    ``crane_ros.plant.model`` (``sin thx``, ``sin thy cos thx``, ``cos thy cos thx``), Z down, is
    parallel to ``g e_z - a_c``: ``thy = atan2(-a_y, g - a_z)``,
    ``thx = atan2(-a_x, hypot(a_y, g - a_z))`` (a load accelerating in +x trails: thx < 0).
    ``a_z`` is taken as the cable's ``r psi''``. The model's cable length is
    ``l = delta + dd + r (thx + psi_drum)``: the drum reference ``psi_drum = psi - thx`` keeps
    ``l = dd + r psi`` (delta = 0) while the load swings (a trailing load, thx < 0, would
    otherwise shorten a 12 cm start-up cable by 3 cm). With the payload position of the
    model, the trolley is at ``x = p_x + r - l sin thx - r cos thx`` and the bridge at
    ``y = p_y - l sin thy cos thx``.
    """
    return _flat_jets(px, py, psi, r, dd, g, _MATH)


def flat_output_rows(px: NDArray[np.float64], py: NDArray[np.float64],
                     psi: NDArray[np.float64], r: float, dd: float, g: float
                     ) -> tuple[Jet[NDArray[np.float64]], ...]:
    """:func:`flat_outputs` at many times: plans of shape ``(5, n)``, jets of ``(n,)`` rows."""
    return _flat_jets(tuple(px), tuple(py), tuple(psi), r, dd, g, _NUMPY)


def _flat_jets(px: Sequence[F], py: Sequence[F], psi: Sequence[F], r: float, dd: float,
               g: float, op: _Elementary[F]) -> tuple[Jet[F], Jet[F], Jet[F], Jet[F], Jet[F]]:
    ax = (-px[2], -px[3], -px[4])
    ay = (-py[2], -py[3], -py[4])
    az = (g - r * psi[2], -r * psi[3], -r * psi[4])
    thy = _jatan2(ay, az, op)
    h = _jsqrt((ay[0] * ay[0] + az[0] * az[0], 2.0 * (ay[0] * ay[1] + az[0] * az[1]),
                2.0 * (ay[1] * ay[1] + ay[0] * ay[2] + az[1] * az[1] + az[0] * az[2])), op)
    thx = _jatan2(ax, h, op)
    sx, cx = _jsincos(thx, op)
    sy, _cy = _jsincos(thy, op)
    ln = (dd + r * psi[0], r * psi[1], r * psi[2])
    lsx = _jmul(ln, sx)
    x = (px[0] + r - lsx[0] - r * cx[0], px[1] - lsx[1] - r * cx[1],
         px[2] - lsx[2] - r * cx[2])
    lsy = _jmul(_jmul(ln, sy), cx)
    y = (py[0] - lsy[0], py[1] - lsy[1], py[2] - lsy[2])
    drum = (psi[0] - thx[0], psi[1] - thx[1], psi[2] - thx[2])
    return x, y, drum, thx, thy


def flat_stretch(px: Sequence[float], py: Sequence[float], psi: Sequence[float],
                 r: float, g: float, m_c: float, rho: float) -> Jet[float]:
    """Axial stretch reference ``delta = m_c (|g e_z - a_c| - g) / rho`` (value, rate,
    acceleration): the cable tension that accelerates the load, quasi-static spring."""
    return _stretch_jet(px, py, psi, r, g, m_c, rho, _MATH)


def flat_stretch_rows(px: NDArray[np.float64], py: NDArray[np.float64],
                      psi: NDArray[np.float64], r: float, g: float, m_c: float, rho: float
                      ) -> Jet[NDArray[np.float64]]:
    """:func:`flat_stretch` at many times: plans of shape ``(5, n)``."""
    return _stretch_jet(tuple(px), tuple(py), tuple(psi), r, g, m_c, rho, _NUMPY)


def _stretch_jet(px: Sequence[F], py: Sequence[F], psi: Sequence[F], r: float, g: float,
                 m_c: float, rho: float, op: _Elementary[F]) -> Jet[F]:
    fx = (-px[2], -px[3], -px[4])
    fy = (-py[2], -py[3], -py[4])
    fz = (g - r * psi[2], -r * psi[3], -r * psi[4])
    q = (fx[0] * fx[0] + fy[0] * fy[0] + fz[0] * fz[0],
         2.0 * (fx[0] * fx[1] + fy[0] * fy[1] + fz[0] * fz[1]),
         2.0 * (fx[1] * fx[1] + fx[0] * fx[2] + fy[1] * fy[1] + fy[0] * fy[2]
                + fz[1] * fz[1] + fz[0] * fz[2]))
    n = _jsqrt(q, op)
    k = m_c / rho
    return k * (n[0] - g), k * n[1], k * n[2]
