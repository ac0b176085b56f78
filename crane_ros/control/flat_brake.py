"""Braking and settling shapes of the flat reference (pure): the closed-form pieces
:class:`crane_ros.control.flat_reference.FlatReferenceGenerator` plans with besides its smooth
moves.

A restart brakes the payload plan from the measured load (:func:`measured_load`), a crowded
move group from its own plan, both with a degree-7 polynomial (:func:`brake_coefficients`)
whose duration keeps the swing and the efforts within bounds (:func:`brake_duration`,
:func:`drum_brake_duration`); the start from a stretched cable settles with
:func:`settle_shape`.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from typing import TYPE_CHECKING, TypeVar

import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    from crane_ros.control.flat_reference import FlatLimits

__all__ = [
    'brake_coefficients',
    'brake_duration',
    'brake_excess',
    'brake_shape',
    'drum_brake_duration',
    'measured_load',
    'settle_shape',
    'stop_shape',
]

F = TypeVar('F', float, NDArray[np.float64])
Shape = tuple[F, F, F, F, F]
"""A shape's value and its time derivatives up to the snap, at one ``u`` or at an array."""


def stop_shape(u: F, dur: float) -> Shape[F]:
    """Braking: ``s = 1 - 3 w^5 + 2 w^6``, ``w = 1 - u`` (dist = v0 dur / 3): rate 3/dur -> 0
    with every derivative up to the snap 0 at the end, acceleration 0 at the start."""
    w = 1.0 - u
    return (1.0 - 3.0 * w ** 5 + 2.0 * w ** 6, (15.0 - 12.0 * w) * w ** 4 / dur,
            (-60.0 + 60.0 * w) * w ** 3 / dur ** 2, (180.0 - 240.0 * w) * w * w / dur ** 3,
            (-360.0 + 720.0 * w) * w / dur ** 4)


def settle_shape(u: F, dur: float) -> Shape[F]:
    """From rest with a given acceleration to rest: ``s'' = 14 q(u) / dur^2``,
    ``q = (1 - u)^3 (1 + 3u - 24u^2) = 1 - 30u^2 + 80u^3 - 75u^4 + 24u^5`` (``q(0) = 1``,
    ``q'(0) = 0``, ``q = q' = q'' = 0`` at the end, ``int q = 0``), ``s(1) = 1``."""
    sig = u * u * (0.5 + u * u * (-2.5 + u * (4.0 + u * (-2.5 + u * 4.0 / 7.0))))
    sig1 = u * (1.0 + u * u * (-10.0 + u * (20.0 + u * (-15.0 + 4.0 * u))))
    q = 1.0 + u * u * (-30.0 + u * (80.0 + u * (-75.0 + 24.0 * u)))
    q1 = u * (-60.0 + u * (240.0 + u * (-300.0 + 120.0 * u)))
    q2 = -60.0 + u * (480.0 + u * (-900.0 + 480.0 * u))
    return (14.0 * sig, 14.0 * sig1 / dur, 14.0 * q / dur ** 2, 14.0 * q1 / dur ** 3,
            14.0 * q2 / dur ** 4)


def brake_shape(coef: Sequence[float], u: F, dur: float) -> Shape[F]:
    """``P(u) = sum coef[k] u^(k+1)`` and its time derivatives up to the snap."""
    out = [u * 0.0 for _ in range(5)]
    for k, c in enumerate(coef):
        n = k + 1                     # power of u
        fall = 1.0                    # n (n-1) ... (n-d+1)
        for d in range(5):
            if n - d < 0:
                break
            out[d] += c * fall * u ** (n - d) / dur ** d
            fall *= n - d
    return out[0], out[1], out[2], out[3], out[4]


def brake_coefficients(jet: Sequence[float], dur: float) -> list[float]:
    """Coefficients of ``P(u)`` (degree 7, ``P(0) = 0``) that start with the measured
    velocity, acceleration and jerk ``jet`` and end at rest (rate to snap 0) after ``dur``."""
    v0, a0, j0 = jet
    c1, c2, c3 = v0 * dur, 0.5 * a0 * dur * dur, j0 * dur ** 3 / 6.0
    # P'(1) = P''(1) = P'''(1) = P''''(1) = 0 for c4..c7
    mat = np.array([[4.0, 5.0, 6.0, 7.0], [12.0, 20.0, 30.0, 42.0],
                    [24.0, 60.0, 120.0, 210.0], [24.0, 120.0, 360.0, 840.0]])
    rhs = -np.array([c1 + 2.0 * c2 + 3.0 * c3, 2.0 * c2 + 6.0 * c3, 6.0 * c3, 0.0])
    c47 = np.linalg.solve(mat, rhs)
    return [c1, c2, c3] + [float(c) for c in c47]


def measured_load(x: Sequence[float], f: FlatLimits) -> list[list[float]]:
    """Payload plan variables (value, rate, acceleration, jerk) of x and y from a state.

    ``p_x = x_c - r`` (the trolley position the load hangs under at rest), ``p_y = y_c``;
    the acceleration is the one the swing implies (cable along ``g e_z - a_c``, ``a_z`` 0),
    the jerk its rate of change; the speed is clipped to ``v_max``.
    """
    q0, q1, q2, thx, thy, dl, v0, v1, v2, wx, wy, dld = x[:12]
    r = f.r
    ln = dl + f.dd + r * (thx + q2)
    lnd = dld + r * (wx + v2)
    sx, cx, sy, cy = math.sin(thx), math.cos(thx), math.sin(thy), math.cos(thy)
    px = q0 + ln * sx + r * cx - r
    py = q1 + ln * sy * cx
    vx = v0 + lnd * sx + (ln * cx - r * sx) * wx
    vy = v1 + lnd * sy * cx + ln * (cy * cx * wy - sy * sx * wx)
    ay = -f.g * math.tan(thy)
    h = math.hypot(ay, f.g)
    ax = -math.tan(thx) * h
    jy = -f.g * wy / (cy * cy)
    jx = -(wx / (cx * cx) * h + math.tan(thx) * ay * jy / h)
    vx = max(-f.v_max[0], min(f.v_max[0], vx))       # a bad reading: within the limits
    vy = max(-f.v_max[1], min(f.v_max[1], vy))
    return [[px, vx, ax, jx], [py, vy, ay, jy]]


def brake_excess(coefs: Sequence[Sequence[float]], dur: float, a_lim: float, f: FlatLimits,
                  cable: float) -> float:
    """Largest ratio of a braking plan's spatial acceleration to ``a_lim`` and of the
    trolley/bridge efforts ``(m_c + m_act) p'' + m_act l p''''/g`` to ``effort_share u_max``
    (<= 1: within the bounds)."""
    masses = (f.m_t, f.m_t + f.m_b)
    worst = 0.0
    for k in range(41):
        shapes = [brake_shape(c, k / 40.0, dur) for c in coefs]
        worst = max(worst, math.hypot(shapes[0][2], shapes[1][2]) / a_lim)
        for i, sh in enumerate(shapes):
            force = (f.m_c + masses[i]) * abs(sh[2]) + masses[i] * cable * abs(sh[4]) / f.g
            worst = max(worst, force / (f.effort_share * f.u_max[i]))
    return worst


def brake_duration(load: Sequence[Sequence[float]], f: FlatLimits, cable: float) -> float:
    """Shortest braking time (10 % steps, at most 4x the first) within the swing bound
    (spatial acceleration ``g tan(swing_limit)``, or the measured one if larger) and the
    efforts; where none is, the one that exceeds them least (0: at rest). Bounded: the
    measured jerk, kept at the start, grows a long brake's excursion."""
    speed = math.hypot(load[0][1], load[1][1])
    acc0 = math.hypot(load[0][2], load[1][2])
    if speed < 1e-9 and acc0 < 1e-9:
        return 0.0
    a_lim = max(f.g * math.tan(f.swing_limit), 1.02 * acc0)
    dur = max(4.0 * f.tau_min, 1.5 * speed / a_lim)
    best, best_excess = dur, math.inf
    for _ in range(15):
        coefs = [brake_coefficients(load[i][1:], dur) for i in range(2)]
        excess = brake_excess(coefs, dur, a_lim, f, cable)
        if excess <= 1.0:
            return dur
        if excess < best_excess:
            best, best_excess = dur, excess
        dur *= 1.1
    return best


def drum_brake_duration(jet: Sequence[float], f: FlatLimits) -> float:
    """Shortest brake of the drum plan from ``jet`` (rate, acceleration, jerk) to rest
    whose acceleration stays within ``a_max`` (or the present one if larger), in 10 % steps
    from ``3 |rate| / a_max`` (at least 4 ``tau_min``); 0 at rest."""
    v0, a0, _ = jet
    if abs(v0) < 1e-9 and abs(a0) < 1e-9:
        return 0.0
    a_lim = max(f.a_max[2], 1.02 * abs(a0))
    dur = max(3.0 * abs(v0) / f.a_max[2], 4.0 * f.tau_min)
    for _ in range(30):
        coef = brake_coefficients(jet, dur)
        if max(abs(brake_shape(coef, k / 40.0, dur)[2]) for k in range(41)) <= a_lim:
            break
        dur *= 1.1
    return dur
