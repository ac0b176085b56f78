"""Re-planning the swing-aware reference from a moving state (pure, no rclpy).

A target that arrives while :class:`crane_ros.control.flat_reference.FlatReferenceGenerator`
moves is planned from where its plan *is*: each axis of the group (the payload's x and y,
or the drum) starts from the plan's present rate, acceleration, jerk and snap
(:class:`PolyMove`, position to snap continuous at the switch, so the trolley, bridge and
drum references keep their position, velocity and acceleration) and goes to its target at
rest in near-minimum time (:func:`plan_axis`): it blends the acceleration to a level, holds
it until a cruise speed, cruises and decelerates, within an acceleration and a speed bound.
The payload's x and y share the swing bound: per axis ``A cos phi`` and ``A sin phi``, so
the spatial acceleration stays within ``A`` (the load's swing within the bound), with the
split ``phi`` that brings both to rest soonest (:func:`plan_pair`), as the evaluation's
time-optimal yardstick splits it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import math
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from crane_ros.control.smooth_move import S5_AT_PEAK_ACC, S5_PEAK_ACC, S5_PEAK_RATE

if TYPE_CHECKING:
    from crane_ros.control.flat_reference import FlatLimits

__all__ = ['PolyMove', 'blend_coefficients', 'effort_cap', 'plan_axis', 'plan_pair', 'ramp_time']

Segment = tuple[float, list[float]]          # (duration [s], acceleration polynomial)
_SPLIT_STEPS = 11


def blend_coefficients(a0: float, j0: float, s0: float, a1: float, dur: float) -> list[float]:
    """Acceleration ``a(s) = sum c_k s^k`` (quintic, ``s`` from 0 to ``dur``) from
    acceleration, jerk and snap ``(a0, j0, s0)`` to ``(a1, 0, 0)``."""
    if dur <= 0.0:
        return [a1]
    d = a1 - a0 - j0 * dur - 0.5 * s0 * dur * dur      # what the cubic part must add
    d1 = -j0 - s0 * dur
    d2 = -s0
    return [a0, j0, 0.5 * s0,
            (10.0 * d - 4.0 * d1 * dur + 0.5 * d2 * dur * dur) / dur ** 3,
            (-15.0 * d + 7.0 * d1 * dur - d2 * dur * dur) / dur ** 4,
            (6.0 * d - 3.0 * d1 * dur + 0.5 * d2 * dur * dur) / dur ** 5]


def _advance(p: float, v: float, dur: float, coef: Sequence[float]) -> tuple[float, float]:
    """Position and rate after ``dur`` of the acceleration polynomial ``coef``."""
    dp, dv, power = v * dur, 0.0, dur
    for k, c in enumerate(coef):
        dv += c * power / (k + 1)
        power *= dur
        dp += c * power / ((k + 1) * (k + 2))
    return p + dp, v + dv


class PolyMove:
    """One axis's motion from ``t0``: displacement from the start (0 at ``t0``) with a
    piecewise-polynomial acceleration, position to snap continuous.

    The interface of :class:`crane_ros.control.smooth_move.SmoothMove` (``sample``, ``t0``,
    ``t_end``, ``end``), in absolute units: ``end`` is the displacement at rest.

    Parameters
    ----------
    t0
        Start time [s].
    v0
        Rate at ``t0``.
    segments
        ``(duration, acceleration coefficients in the segment's own time)``; empty ones are
        dropped.
    """

    __slots__ = ('_segs', 'end', 't0', 't_end')

    def __init__(self, t0: float, v0: float, segments: Sequence[Segment]):
        self.t0 = float(t0)
        segs: list[tuple[float, float, float, float, list[float]]] = []
        t, p, v = self.t0, 0.0, float(v0)
        for dur, coef in segments:
            if dur <= 1e-12:
                continue
            segs.append((t, dur, p, v, list(coef)))
            p, v = _advance(p, v, dur, coef)
            t += dur
        self._segs = segs
        self.t_end = t
        self.end = p

    def sample(self, t: float) -> tuple[float, float, float, float, float]:
        """``(s, s', s'', s''', s'''')`` at ``t`` (the start's jet before ``t0``, ``(end, 0,
        0, 0, 0)`` after the end)."""
        if not self._segs:
            return self.end, 0.0, 0.0, 0.0, 0.0
        if t >= self.t_end:
            return self.end, 0.0, 0.0, 0.0, 0.0
        k = len(self._segs) - 1
        while k > 0 and self._segs[k][0] > t:
            k -= 1
        start, _, p0, v0, coef = self._segs[k]
        s = max(t - start, 0.0)
        pos, vel, acc, jerk, snap = p0 + v0 * s, v0, 0.0, 0.0, 0.0
        for n, c in enumerate(coef):
            acc += c * s ** n
            if n >= 1:
                jerk += n * c * s ** (n - 1)
            if n >= 2:
                snap += n * (n - 1) * c * s ** (n - 2)
            vel += c * s ** (n + 1) / (n + 1)
            pos += c * s ** (n + 2) / ((n + 1) * (n + 2))
        return pos, vel, acc, jerk, snap

    def sample_many(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`sample` at every time of ``times`` at once: rows ``(s, s', s'', s''',
        s'''')``, shape ``(5, len(times))`` (the same arithmetic, vectorised)."""
        t = np.asarray(times, dtype=np.float64)
        out = np.zeros((5, t.size))
        out[0] = self.end
        if not self._segs:
            return out
        starts, p0, v0 = np.array([(seg[0], seg[2], seg[3]) for seg in self._segs]).T
        width = max(len(seg[4]) for seg in self._segs)
        coefs = np.zeros((len(self._segs), width))     # zero-padded: adds nothing
        for i, seg in enumerate(self._segs):
            coefs[i, :len(seg[4])] = seg[4]
        k = np.maximum(np.searchsorted(starts, t, side='right') - 1, 0)
        s = np.maximum(t - starts[k], 0.0)
        pos, vel = p0[k] + v0[k] * s, v0[k]
        acc, jerk, snap = np.zeros(t.size), np.zeros(t.size), np.zeros(t.size)
        for n in range(width):
            c = coefs[k, n]
            acc += c * s ** n
            if n >= 1:
                jerk += n * c * s ** (n - 1)
            if n >= 2:
                snap += n * (n - 1) * c * s ** (n - 2)
            vel += c * s ** (n + 1) / (n + 1)
            pos += c * s ** (n + 2) / ((n + 1) * (n + 2))
        live = t < self.t_end
        for row, val in enumerate((pos, vel, acc, jerk, snap)):
            out[row, live] = val[live]
        return out

    def peak_acceleration(self) -> float:
        """Largest ``|s''|`` over the move (sampled, 40 points a segment)."""
        worst = 0.0
        for start, dur, _, _, _ in self._segs:
            for k in range(41):
                worst = max(worst, abs(self.sample(start + dur * k / 40.0)[2]))
        return worst


def _profile(jet: Sequence[float], vc: float, a_lim: float, tau: float, tau0: float,
             levels: Mapping[float, float]) -> list[Segment]:
    """Acceleration segments from ``jet = (v0, a0, j0, s0)`` to the speed ``vc`` (first
    level at most ``levels[+-1]``), then from ``vc`` to rest (no cruise)."""
    v0, a0, j0, s0 = jet
    # blend (a0 -> a1, tau0), hold a1, ramp a1 -> 0 (tau): the rate changes by
    # c + a1 (tau0 + tau) / 2 + a1 t1
    a1 = _first_level(jet, vc, levels, tau, tau0)
    c = tau0 * (0.5 * a0 + j0 * tau0 / 10.0 + s0 * tau0 * tau0 / 120.0)
    t1 = max(0.0, (vc - v0 - c) / a1 - 0.5 * (tau0 + tau)) if a1 != 0.0 else 0.0
    # from vc to rest: ramp 0 -> -ad, hold t2, ramp -ad -> 0 (the rate changes by -ad (tau + t2))
    if abs(vc) >= a_lim * tau:
        ad, t2 = math.copysign(a_lim, vc), abs(vc) / a_lim - tau
    else:
        ad, t2 = vc / tau, 0.0
    return [(tau0, blend_coefficients(a0, j0, s0, a1, tau0)), (t1, [a1]),
            (tau, blend_coefficients(a1, 0.0, 0.0, 0.0, tau)),
            (tau, blend_coefficients(0.0, 0.0, 0.0, -ad, tau)), (t2, [-ad]),
            (tau, blend_coefficients(-ad, 0.0, 0.0, 0.0, tau))]


def _first_level(jet: Sequence[float], vc: float, levels: Mapping[float, float], tau: float,
                 tau0: float) -> float:
    """The acceleration level ``a1`` of :func:`_profile`'s first phase (at most
    ``levels[+1]`` up, ``levels[-1]`` down)."""
    v0, a0, j0, s0 = jet
    c = tau0 * (0.5 * a0 + j0 * tau0 / 10.0 + s0 * tau0 * tau0 / 120.0)
    half = 0.5 * (tau0 + tau)
    rem = vc - v0 - c
    cap = levels[1.0 if rem >= 0.0 else -1.0]
    return rem / half if abs(rem) <= cap * half else math.copysign(cap, rem)


def _root(fun: Callable[[float], float], lo: float, hi: float, f_lo: float, f_hi: float,
          tol: float) -> float:
    """A root of the non-decreasing ``fun`` in ``[lo, hi]`` (``f_lo < 0 < f_hi``):
    regula falsi with the Illinois step, bisection where it stalls."""
    side = 0
    for k in range(60):
        x = (lo * f_hi - hi * f_lo) / (f_hi - f_lo) if k % 4 != 3 else 0.5 * (lo + hi)
        fx = fun(x)
        if abs(fx) <= tol or hi - lo <= 1e-12:
            return x
        if fx < 0.0:
            lo, f_lo = x, fx
            if side == -1:
                f_hi *= 0.5
            side = -1
        else:
            hi, f_hi = x, fx
            if side == 1:
                f_lo *= 0.5
            side = 1
    return 0.5 * (lo + hi)


def _peak(seg: Segment) -> float:
    """Largest ``|acceleration|`` of a segment (sampled at 16 points)."""
    dur, coef = seg
    worst = 0.0
    for k in range(17):
        x = dur * k / 16.0
        worst = max(worst, abs(sum(c * x ** n for n, c in enumerate(coef))))
    return worst


def _displacement(v0: float, segs: Sequence[Segment]) -> float:
    p, v = 0.0, v0
    for dur, coef in segs:
        if dur > 0.0:
            p, v = _advance(p, v, dur, coef)
    return p


def plan_axis(t0: float, jet: Sequence[float], dist: float, a_lim: float, v_lim: float,
              tau: float, tol: float = 1e-10) -> PolyMove:
    """Near-minimum-time motion of one axis from ``jet = (v0, a0, j0, s0)`` at ``t0`` over
    ``dist`` to rest, within ``|s''| <= a_lim`` (the blend from the present acceleration
    aside) and ``|s'| <= v_lim``, ramps of ``tau`` (the first one longer in proportion to
    the square root of the acceleration change, which keeps the peak snap of a ramp; its level
    lower where the present jerk would carry the acceleration past the bound).

    The cruise speed ``vc`` is found by a bracketing root search (the displacement without a
    cruise grows with it) to ``tol`` times the distance (at least 1 m); a target beyond the
    reach at ``+-v_lim`` cruises at that speed.
    """
    v0 = max(-v_lim, min(v_lim, float(jet[0])))
    j = (v0, float(jet[1]), float(jet[2]), float(jet[3]))
    a_lim = max(a_lim, 1e-9)
    bound = max(a_lim, abs(j[1])) * (1.0 + 1e-3)

    # the first level towards +-a_lim lowered by what the present jerk and snap carry the
    # blend past the bound (its ramp is never shortened: that raised the snap, and with it
    # the trolley's and the bridge's reference accelerations, l snap / g, to 30 m/s^2)
    levels = {1.0: a_lim, -1.0: a_lim}
    if j[2] != 0.0 or j[3] != 0.0:
        for sign in levels:
            a1 = sign * a_lim
            dur = tau * math.sqrt(max(1.0, abs(a1 - j[1]) / a_lim))
            over = _peak((dur, blend_coefficients(j[1], j[2], j[3], a1, dur))) - bound
            levels[sign] = max(a_lim - max(over, 0.0), 0.5 * a_lim)

    def segments(vc: float) -> list[Segment]:
        tau0 = tau
        for _ in range(2):      # the first ramp for the acceleration change it makes
            a1 = _first_level(j, vc, levels, tau, tau0)
            tau0 = tau * math.sqrt(max(1.0, abs(a1 - j[1]) / a_lim))
        return _profile(j, vc, a_lim, tau, tau0, levels)

    def miss(vc: float) -> float:
        return _displacement(v0, segments(vc)) - dist

    f_hi, f_lo = miss(v_lim), miss(-v_lim)
    if f_hi <= 0.0:
        segs = segments(v_lim)
        out = [*segs[:3], (-f_hi / v_lim, [0.0]), *segs[3:]]
    elif f_lo >= 0.0:
        segs = segments(-v_lim)
        out = [*segs[:3], (f_lo / v_lim, [0.0]), *segs[3:]]
    else:
        out = segments(_root(miss, -v_lim, v_lim, f_lo, f_hi, tol * max(1.0, abs(dist))))
    return PolyMove(t0, v0, out)


def plan_pair(t0: float, jets: Sequence[Sequence[float]], dists: Sequence[float],
              a_lim: float, v_lims: Sequence[float], tau_of: Callable[[int, float], float],
              a_caps: Sequence[float] = (math.inf, math.inf)) -> list[PolyMove | None]:
    """x and y from their jets ``(v0, a0, j0, s0)`` over ``dists``, sharing the spatial
    acceleration bound ``a_lim`` as ``(a_lim cos phi, a_lim sin phi)`` with the ``phi`` that
    ends both soonest (golden-section search: the slower axis's time falls as its share grows).

    ``tau_of(axis, a_axis)`` gives an axis's ramp time for its acceleration bound, ``a_caps``
    caps each axis's share (the efforts). Where one axis's blend from its present
    acceleration overlaps the other's first ramp and the sum exceeds the bound (or the
    present spatial acceleration, if larger), the bound shrinks until it does not. An axis at
    rest at its target gets None.
    """
    idle = [abs(dists[i]) < 1e-9 and all(abs(v) < 1e-9 for v in jets[i]) for i in range(2)]
    bound = max(a_lim, math.hypot(jets[0][1], jets[1][1])) * (1.0 + 1e-3)
    scale = 1.0
    for _ in range(4):     # the one axis's blend from its present acceleration and the
        #                    other's ramp overlap: smaller shares until the sum is within
        moves = _split(t0, jets, dists, a_lim * scale, v_lims, tau_of, a_caps, idle)
        peak = _spatial_peak(moves)
        if peak <= bound:
            break
        scale *= 0.99 * bound / peak
    return moves


def _spatial_peak(moves: Sequence[PolyMove | None]) -> float:
    """Largest ``hypot(x'', y'')`` of two moves (sampled, 240 points)."""
    live = [m for m in moves if m is not None]
    if not live:
        return 0.0
    t0, t1 = min(m.t0 for m in live), max(m.t_end for m in live)
    worst = 0.0
    for k in range(241):
        t = t0 + (t1 - t0) * k / 240.0
        worst = max(worst, math.hypot(*(m.sample(t)[2] if m is not None else 0.0
                                        for m in moves)))
    return worst


def _split(t0: float, jets: Sequence[Sequence[float]], dists: Sequence[float], a_lim: float,
           v_lims: Sequence[float], tau_of: Callable[[int, float], float],
           a_caps: Sequence[float], idle: Sequence[bool]) -> list[PolyMove | None]:
    """:func:`plan_pair`'s plans for one spatial bound ``a_lim``."""

    def plan(i: int, share: float, tol: float = 1e-10) -> PolyMove:
        a_i = min(a_lim * share, a_caps[i])
        return plan_axis(t0, jets[i], dists[i], a_i, v_lims[i], tau_of(i, a_i), tol)

    if idle[0] or idle[1]:
        return [None if idle[i] else plan(i, 1.0) for i in range(2)]

    def worst(phi: float) -> float:       # the search needs the end times only roughly
        return max(plan(0, math.cos(phi), 1e-5).t_end, plan(1, math.sin(phi), 1e-5).t_end)

    lo, hi = 0.02, 0.5 * math.pi - 0.02
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    m1, m2 = hi - g * (hi - lo), lo + g * (hi - lo)
    w1, w2 = worst(m1), worst(m2)
    for _ in range(_SPLIT_STEPS):          # golden section: one new split per step
        if w1 <= w2:
            hi, m2, w2 = m2, m1, w1
            m1 = hi - g * (hi - lo)
            w1 = worst(m1)
        else:
            lo, m1, w1 = m1, m2, w2
            m2 = lo + g * (hi - lo)
            w2 = worst(m2)
    phi = 0.5 * (lo + hi)
    return [plan(0, math.cos(phi)), plan(1, math.sin(phi))]


def effort_cap(f: FlatLimits, axis: int) -> float:
    """Largest payload acceleration of the trolley (0) or the bridge (1) within 90 % of its
    effort budget ``effort_share u_max - eta v_max`` (load and actuator accelerated)."""
    m_act, eta = ((f.m_t, f.eta_t), (f.m_t + f.m_b, f.eta_b))[axis]
    budget = f.effort_share * f.u_max[axis] - eta * f.v_max[axis]
    return max(0.0, 0.9 * budget / (f.m_c + m_act))


def ramp_time(f: FlatLimits, axis: int, a_axis: float, cable: float) -> float:
    """Ramp time [s] of an axis's acceleration ``a_axis`` on a cable of ``cable`` [m], by
    the rules of the straight-line plan (``FlatReferenceGenerator._plan_xy``): the snap term
    ``m_act l p''''/g`` of the effort within what the acceleration leaves, the trolley's
    lead speed within ``0.8 v_max``, the swing onset's vertical throw (trolley)."""
    m_act, eta = ((f.m_t, f.eta_t), (f.m_t + f.m_b, f.eta_b))[axis]
    budget = f.effort_share * f.u_max[axis] - eta * f.v_max[axis]
    room = max(budget - (f.m_c + m_act) * a_axis * S5_AT_PEAK_ACC, 1e-9)
    coef = m_act * S5_PEAK_ACC * a_axis / (f.g * room)
    lin = S5_PEAK_RATE * a_axis / (f.g * 0.8 * f.v_max[axis])
    throw = (math.sqrt(f.r * a_axis * S5_PEAK_ACC / (f.throw_share * f.g * f.g))
             if axis == 0 else 0.0)
    length = max(cable, 0.0)
    return max(f.tau_min, throw, math.sqrt(coef * length), lin * length)
