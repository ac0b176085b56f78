"""Smooth rest-to-rest moves for the swing-aware reference (pure, no rclpy).

:class:`SmoothMove` is a unit move whose acceleration is a trapezoid with quintic-smoothstep
ramps (position to snap continuous, which a flat reference needs); :func:`plan_smooth` sizes
the shortest one within a velocity and an acceleration limit. Used by
:mod:`crane_ros.control.flat_reference`.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

__all__ = ['SmoothMove', 'plan_smooth']

_EPS_T = 1e-12
F = TypeVar('F', float, NDArray[np.float64])


def _s5(u: F) -> tuple[F, F, F, F, F]:
    """Quintic smoothstep ``S5 = 10u^3 - 15u^4 + 6u^5``: (I2, I1, S5, S5', S5'') at ``u``
    (a number or an array of them).

    ``I1``, ``I2`` are its first and second integrals from 0 (``I1(1) = 1/2``,
    ``I2(1) = 1/7``... see :class:`SmoothMove`).
    """
    u2 = u * u
    u3 = u2 * u
    i2 = u3 * u2 * (0.5 - 0.5 * u + u2 / 7.0)
    i1 = u3 * u * (2.5 - 3.0 * u + u2)
    s = u3 * (10.0 - 15.0 * u + 6.0 * u2)
    s1 = 30.0 * u2 * (1.0 - u) ** 2
    s2 = 60.0 * u * (1.0 - 3.0 * u + 2.0 * u2)
    return i2, i1, s, s1, s2


S5_PEAK_ACC = 10.0 / math.sqrt(3.0)      # max |S5''|
S5_AT_PEAK_ACC = 0.0760                  # S5 where |S5''| peaks (u = 0.211), rounded up
S5_PEAK_RATE = 1.875                     # max S5'


class SmoothMove:
    """Rest-to-rest motion of unit length whose acceleration is a trapezoid with smooth ramps.

    The path parameter ``s`` goes from 0 to 1; its acceleration ramps from 0 to ``+a`` with
    a quintic smoothstep of duration ``taus[0]``, holds for ``t1``, ramps back to 0 in
    ``taus[1]``, cruises for ``tc``, ramps to ``-a`` in ``taus[2]``, holds for ``t2`` and ramps
    to rest in ``taus[3]``. Position to snap (4th derivative) are continuous, which a flat
    reference needs (the trolley acceleration contains the payload's snap). Closed-form
    evaluation; :func:`plan_smooth` normalises the end point to 1.

    Parameters
    ----------
    t0
        Start time [s].
    a
        Peak acceleration [1/s^2].
    taus
        The four ramp times [s].
    t1, t2, tc
        Acceleration hold, deceleration hold and cruise times [s] (>= 0).
    """

    __slots__ = ('_segs', 'end', 't0', 't_end')

    def __init__(self, t0: float, a: float, taus: Sequence[float], t1: float, t2: float,
                 tc: float):
        self.t0 = float(t0)
        segs: list[tuple[float, float, float, float, float, float]] = []
        # (start, duration, s0, v0, a0, delta_a): a(t) = a0 + delta_a S5(u) (ramp) or a0
        plan = [(taus[0], 0.0, a), (t1, a, 0.0), (taus[1], a, -a), (tc, 0.0, 0.0),
                (taus[2], 0.0, -a), (t2, -a, 0.0), (taus[3], -a, a)]
        t, p, v = self.t0, 0.0, 0.0
        i2, i1 = 1.0 / 7.0, 0.5
        for dur, a0, da in plan:
            if dur <= _EPS_T:
                continue
            segs.append((t, dur, p, v, a0, da))
            p += v * dur + 0.5 * a0 * dur * dur + da * dur * dur * i2
            v += a0 * dur + da * dur * i1
            t += dur
        self._segs = segs
        self.t_end = t
        self.end = p

    def normalise(self) -> SmoothMove:
        """Scale the move so that it ends exactly at 1; returns ``self``."""
        if self.end != 0.0:
            k = 1.0 / self.end
            self._segs = [(t, d, p * k, v * k, a0 * k, da * k)
                          for t, d, p, v, a0, da in self._segs]
            self.end = 1.0
        return self

    def sample(self, t: float) -> tuple[float, float, float, float, float]:
        """``(s, s', s'', s''', s'''')`` at ``t`` (0 before the start, (end, 0, ...) after)."""
        if t <= self.t0 or not self._segs:
            return 0.0, 0.0, 0.0, 0.0, 0.0
        if t >= self.t_end:
            return self.end, 0.0, 0.0, 0.0, 0.0
        k = len(self._segs) - 1
        while self._segs[k][0] > t:
            k -= 1
        start, dur, s0, v0, a0, da = self._segs[k]
        tt = t - start
        i2, i1, sv, s1, s2 = _s5(min(tt / dur, 1.0))
        return (s0 + v0 * tt + 0.5 * a0 * tt * tt + da * dur * dur * i2,
                v0 + a0 * tt + da * dur * i1, a0 + da * sv, da * s1 / dur,
                da * s2 / (dur * dur))

    def sample_many(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`sample` at every time of ``times`` at once: rows ``(s, s', s'', s''',
        s'''')``, shape ``(5, len(times))`` (the same arithmetic, vectorised)."""
        t = np.asarray(times, dtype=np.float64)
        out = np.zeros((5, t.size))
        if not self._segs:
            return out
        seg = np.array(self._segs)
        k = np.maximum(np.searchsorted(seg[:, 0], t, side='right') - 1, 0)
        start, dur, s0, v0, a0, da = (seg[k, c] for c in range(6))
        tt = t - start
        u = np.minimum(tt / dur, 1.0)
        i2, i1, sv, s1, s2 = _s5(u)
        out[0] = s0 + v0 * tt + 0.5 * a0 * tt * tt + da * dur * dur * i2
        out[1] = v0 + a0 * tt + da * dur * i1
        out[2] = a0 + da * sv
        out[3] = da * s1 / dur
        out[4] = da * s2 / (dur * dur)
        out[:, t <= self.t0] = 0.0
        after = t >= self.t_end
        out[:, after] = 0.0
        out[0, after] = self.end
        return out

    def ramp_windows(self) -> list[tuple[float, float]]:
        """``(start, end)`` of the acceleration ramps [s]."""
        return [(t, t + d) for t, d, _, _, _, da in self._segs if da != 0.0]


def plan_smooth(t0: float, dist: float, a_max: float, v_max: float,
                taus: float | Sequence[float]) -> SmoothMove:
    """The shortest :class:`SmoothMove` with the given ramp times covering ``dist`` >= 0
    within velocity ``v_max`` and acceleration ``a_max`` (path units: metres, radians).

    The returned move is normalised (``s`` from 0 to 1): its accelerations are the path's
    divided by ``dist``.
    """
    tau = (float(taus),) * 4 if isinstance(taus, (int, float)) else tuple(float(v) for v in taus)
    if dist <= 0.0:
        return SmoothMove(t0, 0.0, (0.0,) * 4, 0.0, 0.0, 0.0)
    a = a_max
    ramps_a, ramps_d = 0.5 * (tau[0] + tau[1]), 0.5 * (tau[2] + tau[3])
    if v_max / a < max(ramps_a, ramps_d):    # the speed limit is reached within the ramps
        a = v_max / max(ramps_a, ramps_d)

    def move(t1: float, acc: float, tc: float = 0.0) -> SmoothMove:
        # equal speed gain and loss: a (ramps_a + t1) = a (ramps_d + t2)
        return SmoothMove(t0, acc, tau, t1, t1 + ramps_a - ramps_d, tc)

    t1_min = max(ramps_d - ramps_a, 0.0)
    t1_max = max(v_max / a - ramps_a, t1_min)
    full = move(t1_max, a)
    if full.end <= dist:
        out = move(t1_max, a, (dist - full.end) / (a * (ramps_a + t1_max)))
    else:
        low = move(t1_min, a)
        if low.end >= dist:
            out = move(t1_min, a * dist / low.end)
        else:
            lo, hi = t1_min, t1_max
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                if move(mid, a).end < dist:
                    lo = mid
                else:
                    hi = mid
            out = move(hi, a)
    return out.normalise()
