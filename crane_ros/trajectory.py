"""Reference trajectories for the actuated joints (pure, no rclpy).

A setpoint starts a per-axis profile from the *current reference* (position, velocity,
acceleration), so the reference stays continuous when a new target arrives mid-motion:

``scurve``
    Jerk-limited (7-segment S-curve) rest-to-rest motion with per-axis velocity, acceleration
    and jerk limits. A profile that starts in motion towards a target beyond its stopping
    point changes its speed (jerk-limited), cruises and decelerates; a target behind the
    stopping point is reached by braking to rest and moving back. Within the limits and
    continuous in position, velocity and acceleration (not strictly time-optimal).
``trapezoid``
    The paper's Section 5.2 reference: a position ramp at ``ramp_speed`` between levels
    (trapezoidal position signal; velocity steps, acceleration not limited).
``step``
    The position jumps to the target (paper Section 5.1 as printed).

Every profile is a list of constant-jerk segments, evaluated in closed form; after its end the
profile holds the target exactly (no round-off drift).

:class:`SetpointQueue` keeps setpoints that apply from a future stamp, and
:class:`ReferenceGenerator` runs one profile per axis.
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import heapq
import itertools
import math

from crane_ros.choices import TRAJECTORIES

__all__ = [
    'AxisLimits',
    'Profile',
    'ReferenceGenerator',
    'SetpointQueue',
    'brake',
    'hold',
    'make_profile',
    'ramp',
    'scurve',
    'step_to',
]


_EPS_T = 1e-12


class Profile:
    """A 1-D motion made of constant-jerk segments, starting at ``t0``.

    Parameters
    ----------
    t0
        Start time [s].
    p0, v0, a0
        Position, velocity and acceleration at ``t0``.
    segments
        ``(duration, jerk)`` pairs; zero-length segments are dropped.
    target
        Position held after the last segment (``None``: the integrated end point). Snapping to
        the target removes round-off; it must agree with the integrated end point.
    """

    __slots__ = ('_jerks', '_starts', '_states', 't0', 't_end', 'target')

    def __init__(self, t0: float, p0: float, v0: float, a0: float,
                 segments: Sequence[tuple[float, float]], target: float | None = None):
        self.t0 = float(t0)
        starts: list[float] = []
        states: list[tuple[float, float, float]] = []
        jerks: list[float] = []
        t, p, v, a = self.t0, float(p0), float(v0), float(a0)
        for dur, jerk in segments:
            if dur <= _EPS_T:
                continue
            starts.append(t)
            states.append((p, v, a))
            jerks.append(float(jerk))
            p, v, a = _advance(p, v, a, jerk, dur)
            t += dur
        self._starts = starts
        self._states = states
        self._jerks = jerks
        self.t_end = t
        self.target = p if target is None else float(target)

    @property
    def duration(self) -> float:
        """Length of the moving part [s]."""
        return self.t_end - self.t0

    def sample(self, t: float) -> tuple[float, float, float]:
        """Return ``(position, velocity, acceleration)`` at time ``t``."""
        if t >= self.t_end or not self._starts:
            return self.target, 0.0, 0.0
        if t <= self.t0:
            p, v, a = self._states[0]
            return p, v, a
        i = bisect.bisect_right(self._starts, t) - 1
        p, v, a = self._states[i]
        return _advance(p, v, a, self._jerks[i], t - self._starts[i])


def _advance(p: float, v: float, a: float, j: float, dt: float) -> tuple[float, float, float]:
    return (p + dt * (v + dt * (0.5 * a + dt * j / 6.0)), v + dt * (a + 0.5 * dt * j),
            a + dt * j)


def hold(t0: float, position: float) -> Profile:
    """A profile that stays at ``position``."""
    return Profile(t0, position, 0.0, 0.0, (), target=position)


def step_to(t0: float, target: float) -> Profile:
    """The step reference: the position is ``target`` from ``t0`` on."""
    return hold(t0, target)


def ramp(t0: float, p0: float, target: float, v_max: float) -> Profile:
    """Position ramp at speed ``v_max`` from ``p0`` to ``target`` (trapezoid mode)."""
    dist = target - p0
    if dist == 0.0:
        return hold(t0, target)
    speed = math.copysign(v_max, dist)
    prof = Profile(t0, p0, speed, 0.0, [(abs(dist) / v_max, 0.0)], target=target)
    return prof


def _rest_to_rest(dist: float, v_max: float, a_max: float, j_max: float
                  ) -> list[tuple[float, float]]:
    """Segments of the time-optimal jerk-limited rest-to-rest motion over ``dist``."""
    if dist == 0.0:
        return []
    d = abs(dist)
    sgn = 1.0 if dist > 0 else -1.0

    def accel_phase(vp: float) -> tuple[float, float]:
        # (jerk time, constant-acceleration time) to reach vp from rest
        if vp * j_max >= a_max * a_max:
            return a_max / j_max, vp / a_max - a_max / j_max
        return math.sqrt(vp / j_max), 0.0

    tj, tc = accel_phase(v_max)
    d_acc = v_max * (2.0 * tj + tc)   # accel + decel distance at the full speed
    if d >= d_acc:
        vp, tv = v_max, (d - d_acc) / v_max
    else:
        tv = 0.0
        a2j = a_max * a_max / j_max
        vp = 0.5 * a_max * (-a_max / j_max + math.sqrt(a2j / j_max + 4.0 * d / a_max))
        if vp < a2j:
            vp = (0.5 * d * math.sqrt(j_max)) ** (2.0 / 3.0)
        tj, tc = accel_phase(vp)
    j = sgn * j_max
    return [(tj, j), (tc, 0.0), (tj, -j), (tv, 0.0), (tj, -j), (tc, 0.0), (tj, j)]


def brake(v0: float, a0: float, a_max: float, j_max: float) -> list[tuple[float, float]]:
    """Segments that bring ``(v0, a0)`` to rest (v = a = 0) within the jerk/accel limits.

    ``|a0|`` may exceed ``a_max`` slightly (it is not increased further).
    """
    if v0 == 0.0 and a0 == 0.0:
        return []
    v_r = v0 + a0 * abs(a0) / (2.0 * j_max)   # velocity if the acceleration is ramped out now
    if abs(v_r) <= 1e-12 * max(1.0, abs(v0)):
        return [(abs(a0) / j_max, -math.copysign(j_max, a0))] if a0 != 0.0 else []
    d = -1.0 if v_r > 0 else 1.0              # direction of the braking acceleration
    peak_sq = 0.5 * (a0 * a0 - 2.0 * j_max * d * v0)
    peak = math.sqrt(max(peak_sq, 0.0))
    th = 0.0
    if peak > a_max:
        peak = max(a_max, abs(a0) if a0 * d > 0 else 0.0)
        # hold the peak for the velocity change that the ramps do not provide
        dv_ramps = d * (2.0 * peak * peak - a0 * a0) / (2.0 * j_max)
        th = max((-v0 - dv_ramps) / (d * peak), 0.0)
    ap = d * peak
    return [(abs(ap - a0) / j_max, d * j_max), (th, 0.0), (peak / j_max, -d * j_max)]


def scurve(t0: float, p0: float, target: float, v_max: float, a_max: float, j_max: float,
           v0: float = 0.0, a0: float = 0.0) -> Profile:
    """Jerk-limited profile from ``(p0, v0, a0)`` to rest at ``target``.

    Parameters
    ----------
    t0
        Start time [s].
    p0, v0, a0
        Current reference position, velocity, acceleration.
    target
        Final position.
    v_max, a_max, j_max
        Velocity, acceleration and jerk limits (> 0).
    """
    segs = brake(v0, a0, a_max, j_max)
    p_stop = Profile(t0, p0, v0, a0, segs).target
    ahead = target - p_stop
    if segs and ahead != 0.0 and (ahead > 0) == (p_stop > p0):
        # the target lies beyond the stopping point, in the direction of travel: change the
        # speed to v1 (bisection), cruise, decelerate -- no stop on the way
        return Profile(t0, p0, v0, a0, _continue(p0, v0, a0, target, v_max, a_max, j_max),
                       target=target)
    segs = segs + _rest_to_rest(ahead, v_max, a_max, j_max)
    return Profile(t0, p0, v0, a0, segs, target=target)


def _continue(p0: float, v0: float, a0: float, target: float, v_max: float, a_max: float,
              j_max: float) -> list[tuple[float, float]]:
    """Segments from a moving state to rest at a target ahead (beyond the stopping point)."""
    sgn = 1.0 if target > p0 else -1.0

    def plan(v1: float) -> tuple[list[tuple[float, float]], float]:
        segs = brake(v0 - sgn * v1, a0, a_max, j_max) + brake(sgn * v1, 0.0, a_max, j_max)
        return segs, Profile(0.0, 0.0, v0, a0, segs).target

    dist = target - p0
    _segs, d_max = plan(v_max)
    if abs(d_max) <= abs(dist):
        cruise = (abs(dist) - abs(d_max)) / v_max
        first = brake(v0 - sgn * v_max, a0, a_max, j_max)
        return [*first, (cruise, 0.0), *brake(sgn * v_max, 0.0, a_max, j_max)]
    lo, hi = 0.0, v_max
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if abs(plan(mid)[1]) < abs(dist):
            lo = mid
        else:
            hi = mid
    return plan(0.5 * (lo + hi))[0]


@dataclass(frozen=True)
class AxisLimits:
    """Velocity, acceleration and jerk limit of one axis (units of that axis per s^n).

    ``ramp_speed`` is the speed of the trapezoid mode's ramps (``None``: ``v_max``).
    """

    v_max: float
    a_max: float
    j_max: float
    ramp_speed: float | None = None


def make_profile(mode: str, t0: float, state: tuple[float, float, float], target: float,
                 limits: AxisLimits) -> Profile:
    """Start a profile of ``mode`` (:data:`crane_ros.choices.TRAJECTORIES`) from ``state``."""
    p0, v0, a0 = state
    if mode == 'scurve':
        return scurve(t0, p0, target, limits.v_max, limits.a_max, limits.j_max, v0, a0)
    if mode == 'trapezoid':
        return ramp(t0, p0, target, limits.ramp_speed or limits.v_max)
    if mode == 'step':
        return step_to(t0, target)
    raise ValueError(f'unknown trajectory mode {mode!r} (expected one of {TRAJECTORIES})')


class ReferenceGenerator:
    """Per-axis reference profiles for the three actuated joints.

    Parameters
    ----------
    mode
        One of :data:`crane_ros.choices.TRAJECTORIES`.
    limits
        One :class:`AxisLimits` per axis.
    """

    def __init__(self, mode: str, limits: Sequence[AxisLimits]):
        if mode not in TRAJECTORIES or mode == 'flat':
            raise ValueError(f'unknown trajectory mode {mode!r} (expected one of '
                             f'{TRAJECTORIES[1:]}; flat: FlatReferenceGenerator)')
        self.mode = mode
        self.limits = tuple(limits)
        self._profiles: list[Profile] | None = None

    @property
    def initialised(self) -> bool:
        """Whether :meth:`reset` has set a starting position."""
        return self._profiles is not None

    def reset(self, t: float, positions: Sequence[float]) -> None:
        """Hold ``positions`` from ``t`` on (the initial target)."""
        self._profiles = [hold(t, float(p)) for p in positions]

    def restart(self, t: float, positions: Sequence[float], velocities: Sequence[float]
                ) -> None:
        """Re-plan every axis from the measured state towards its current target.

        Bumpless restart after an outage (the crane moved on its own while nothing was
        commanded): each profile starts again at ``t`` from ``(position, velocity, 0)``, the
        velocity clipped to the axis's ``v_max``, with this generator's mode and limits.
        """
        assert self._profiles is not None, 'reset() first'
        for axis, (p, v) in enumerate(zip(positions, velocities)):
            lim = self.limits[axis]
            v0 = max(-lim.v_max, min(lim.v_max, float(v)))
            self._profiles[axis] = make_profile(self.mode, t, (float(p), v0, 0.0),
                                                self._profiles[axis].target, lim)

    @property
    def targets(self) -> tuple[float, ...]:
        """Current final targets of the axes."""
        assert self._profiles is not None, 'reset() first'
        return tuple(p.target for p in self._profiles)

    def set_targets(self, t: float, targets: Mapping[int, float]) -> None:
        """Start profiles at ``t`` towards ``targets`` (axis index -> position)."""
        assert self._profiles is not None, 'reset() first'
        for axis, target in targets.items():
            state = self._profiles[axis].sample(t)
            self._profiles[axis] = make_profile(self.mode, t, state, float(target),
                                                self.limits[axis])

    def sample(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Return ``(position, velocity, acceleration)`` lists (3 each) at ``t``."""
        assert self._profiles is not None, 'reset() first'
        pos, vel, acc = [], [], []
        for prof in self._profiles:
            p, v, a = prof.sample(t)
            pos.append(p)
            vel.append(v)
            acc.append(a)
        return pos, vel, acc

    def moving(self, t: float) -> bool:
        """Whether any axis is still inside its profile at ``t``."""
        assert self._profiles is not None, 'reset() first'
        return any(t < p.t_end for p in self._profiles)


class SetpointQueue:
    """Setpoints that apply from their stamp on (stamp 0 or past: on arrival).

    Entries with the same stamp apply in arrival order; :meth:`due` pops every entry whose
    stamp is ``<= now_ns``.
    """

    def __init__(self, max_len: int = 64):
        self.max_len = max_len
        self._heap: list[tuple[int, int, dict[int, float]]] = []
        self._count = itertools.count()

    def __len__(self) -> int:
        return len(self._heap)

    def push(self, stamp_ns: int, targets: Mapping[int, float]) -> bool:
        """Queue a setpoint; returns False (and drops it) when the queue is full."""
        if len(self._heap) >= self.max_len:
            return False
        heapq.heappush(self._heap, (int(stamp_ns), next(self._count), dict(targets)))
        return True

    def due(self, now_ns: int) -> list[tuple[int, dict[int, float]]]:
        """Pop and return ``(stamp_ns, targets)`` of every setpoint due at ``now_ns``."""
        out = []
        while self._heap and self._heap[0][0] <= now_ns:
            stamp, _, targets = heapq.heappop(self._heap)
            out.append((stamp, targets))
        return out

    def clear(self) -> None:
        """Drop every queued setpoint."""
        self._heap.clear()


# ---------------------------------------------------------------------------------------------
# Swing-aware reference: payload motion planned within the limits, trolley/bridge references
# by differential flatness of the pendulum (trajectory mode 'flat')
# ---------------------------------------------------------------------------------------------

def _s5(u: float) -> tuple[float, float, float, float, float]:
    """Quintic smoothstep ``S5 = 10u^3 - 15u^4 + 6u^5``: (I2, I1, S5, S5', S5'') at ``u``.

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


_S5_PEAK_ACC = 10.0 / math.sqrt(3.0)      # max |S5''|
_S5_AT_PEAK_ACC = 0.0760                  # S5 where |S5''| peaks (u = 0.211), rounded up
_S5_PEAK_RATE = 1.875                     # max S5'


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


@dataclass(frozen=True)
class FlatLimits:
    """What the swing-aware (``flat``) reference is computed from.

    Attributes
    ----------
    swing_limit
        Planned bound of the spatial swing ``hypot(thx, thy)`` [rad].
    effort_share
        Share of ``u_max`` the reference may use (the rest is left to the feedback) [-].
    u_max
        Actuator limits trolley [N], bridge [N], drum [N m].
    v_max, a_max
        Per-axis velocity / acceleration limits (the drum's ``a_max`` is used as is; the
        payload's acceleration comes from ``swing_limit``).
    m_t, m_b, m_c, r, dd, g, rho, eta_t, eta_b
        The controller's model of the crane (see :class:`crane_ros.model.CraneParams`).
    tau_min
        Shortest acceleration ramp [s].
    """

    swing_limit: float
    effort_share: float
    u_max: tuple[float, float, float]
    v_max: tuple[float, float, float]
    a_max: tuple[float, float, float]
    m_t: float
    m_b: float
    m_c: float
    r: float
    dd: float
    g: float
    rho: float
    eta_t: float
    eta_b: float
    tau_min: float = 0.25


def _jmul(a: tuple[float, float, float], b: tuple[float, float, float]
          ) -> tuple[float, float, float]:
    return (a[0] * b[0], a[1] * b[0] + a[0] * b[1], a[2] * b[0] + 2.0 * a[1] * b[1] + a[0] * b[2])


def _jatan2(y: tuple[float, float, float], x: tuple[float, float, float]
            ) -> tuple[float, float, float]:
    q = y[0] * y[0] + x[0] * x[0]
    num = x[0] * y[1] - y[0] * x[1]
    dq = 2.0 * (y[0] * y[1] + x[0] * x[1])
    dnum = x[0] * y[2] - y[0] * x[2]
    return math.atan2(y[0], x[0]), num / q, (dnum * q - num * dq) / (q * q)


def _jsqrt(q: tuple[float, float, float]) -> tuple[float, float, float]:
    v = math.sqrt(q[0])
    d1 = q[1] / (2.0 * v)
    return v, d1, (q[2] - 2.0 * d1 * d1) / (2.0 * v)


def _jsincos(th: tuple[float, float, float]
             ) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    s, c = math.sin(th[0]), math.cos(th[0])
    w1, w2 = th[1], th[2]
    return ((s, c * w1, c * w2 - s * w1 * w1), (c, -s * w1, -s * w2 - c * w1 * w1))


def flat_outputs(px: Sequence[float], py: Sequence[float], psi: Sequence[float],
                 r: float, dd: float, g: float
                 ) -> tuple[tuple[float, float, float], tuple[float, float, float],
                            tuple[float, float, float], tuple[float, float, float],
                            tuple[float, float, float]]:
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
    ``crane_ros.model`` (``sin thx``, ``sin thy cos thx``, ``cos thy cos thx``), Z down, is
    parallel to ``g e_z - a_c``: ``thy = atan2(-a_y, g - a_z)``,
    ``thx = atan2(-a_x, hypot(a_y, g - a_z))`` (a load accelerating in +x trails: thx < 0).
    ``a_z`` is taken as the cable's ``r psi''``. The model's cable length is
    ``l = delta + dd + r (thx + psi_drum)``: the drum reference ``psi_drum = psi - thx`` keeps
    ``l = dd + r psi`` (delta = 0) while the load swings (a trailing load, thx < 0, would
    otherwise shorten a 12 cm start-up cable by 3 cm). With the payload position of the
    model, the trolley is at ``x = p_x + r - l sin thx - r cos thx`` and the bridge at
    ``y = p_y - l sin thy cos thx``.
    """
    ax = (-px[2], -px[3], -px[4])
    ay = (-py[2], -py[3], -py[4])
    az = (g - r * psi[2], -r * psi[3], -r * psi[4])
    thy = _jatan2(ay, az)
    h = _jsqrt((ay[0] * ay[0] + az[0] * az[0], 2.0 * (ay[0] * ay[1] + az[0] * az[1]),
                2.0 * (ay[1] * ay[1] + ay[0] * ay[2] + az[1] * az[1] + az[0] * az[2])))
    thx = _jatan2(ax, h)
    sx, cx = _jsincos(thx)
    sy, _cy = _jsincos(thy)
    ln = (dd + r * psi[0], r * psi[1], r * psi[2])
    lsx = _jmul(ln, sx)
    x = (px[0] + r - lsx[0] - r * cx[0], px[1] - lsx[1] - r * cx[1],
         px[2] - lsx[2] - r * cx[2])
    lsy = _jmul(_jmul(ln, sy), cx)
    y = (py[0] - lsy[0], py[1] - lsy[1], py[2] - lsy[2])
    drum = (psi[0] - thx[0], psi[1] - thx[1], psi[2] - thx[2])
    return x, y, drum, thx, thy


def flat_stretch(px: Sequence[float], py: Sequence[float], psi: Sequence[float],
                 r: float, g: float, m_c: float, rho: float) -> tuple[float, float, float]:
    """Axial stretch reference ``delta = m_c (|g e_z - a_c| - g) / rho`` (value, rate,
    acceleration): the cable tension that accelerates the load, quasi-static spring."""
    fx = (-px[2], -px[3], -px[4])
    fy = (-py[2], -py[3], -py[4])
    fz = (g - r * psi[2], -r * psi[3], -r * psi[4])
    q = (fx[0] * fx[0] + fy[0] * fy[0] + fz[0] * fz[0],
         2.0 * (fx[0] * fx[1] + fy[0] * fy[1] + fz[0] * fz[1]),
         2.0 * (fx[1] * fx[1] + fx[0] * fx[2] + fy[1] * fy[1] + fy[0] * fy[2]
                + fz[1] * fz[1] + fz[0] * fz[2]))
    n = _jsqrt(q)
    k = m_c / rho
    return k * (n[0] - g), k * n[1], k * n[2]


class _Component:
    """One planned move: ``dist`` per axis times a normalised :class:`SmoothMove`."""

    __slots__ = ('dist', 'move', 'stop')

    def __init__(self, move: SmoothMove | None, dist: Sequence[float],
                 stop: tuple[float, float, float] | None = None):
        self.move = move
        self.dist = tuple(float(d) for d in dist)
        self.stop = stop    # (t0, v0, duration) of a braking component (restart)

    @property
    def t_end(self) -> float:
        if self.stop is not None:
            return self.stop[0] + self.stop[2]
        assert self.move is not None
        return self.move.t_end

    def sample(self, t: float) -> tuple[float, float, float, float, float]:
        if self.stop is not None:
            t0, _, dur = self.stop
            u = min(max((t - t0) / dur, 0.0), 1.0)
            # s = 1 - 3 w^5 + 2 w^6, w = 1 - u (dist = v0 dur / 3): rate 3/dur -> 0 with every
            # derivative up to the snap 0 at the end, acceleration 0 at the start
            w = 1.0 - u
            return (1.0 - 3.0 * w ** 5 + 2.0 * w ** 6, (15.0 - 12.0 * w) * w ** 4 / dur,
                    (-60.0 + 60.0 * w) * w ** 3 / dur ** 2,
                    (180.0 - 240.0 * w) * w * w / dur ** 3,
                    (-360.0 + 720.0 * w) * w / dur ** 4)
        assert self.move is not None
        return self.move.sample(t)


class FlatReferenceGenerator:
    """Swing-aware references (trajectory mode ``flat``), same interface as
    :class:`ReferenceGenerator` plus :meth:`swing`.

    A setpoint plans the *payload*: the moving horizontal axes together on a straight line
    (so the spatial swing, not each axis's, is bounded), peak acceleration
    ``(g - r a_psi) tan(swing_limit)``, ramp time from the effort share (trolley/bridge force
    ``~ m_act l p''''/g + (m_c + m_act) p''`` within ``effort_share u_max``), the speed within
    ``v_max`` per axis; the drum with its own ``a_max``, ``v_max`` and ramps of one axial
    period. The trolley and bridge references follow from the payload plan and the drum plan
    by :func:`flat_outputs` (time-varying cable length), and the swing references
    (:meth:`swing`) go to the control law. A setpoint that arrives during a move adds a new
    move from the previous end point (superposition: continuous in every derivative; while
    two moves overlap their accelerations add).
    """

    mode = 'flat'

    def __init__(self, limits: FlatLimits):
        self.flat = limits
        self._base: list[float] | None = None
        self._comps: list[list[_Component]] = [[], [], []]   # per group: xy -> [0], psi -> [2]
        self._cache_t: float | None = None
        self._cache: tuple[list[float], list[float], list[float], list[float], list[float],
                           list[float]] | None = None

    @property
    def initialised(self) -> bool:
        """Whether :meth:`reset` has set a starting position."""
        return self._base is not None

    def reset(self, t: float, positions: Sequence[float]) -> None:
        """Hold ``positions`` from ``t`` on."""
        self._base = [float(p) for p in positions]
        self._comps = [[], [], []]
        self._cache_t = None

    @property
    def targets(self) -> tuple[float, ...]:
        """Current final targets of the axes."""
        assert self._base is not None, 'reset() first'
        out = list(self._base)
        for comps in self._comps:
            for c in comps:
                for i in range(3):
                    out[i] += c.dist[i]
        return tuple(out)

    def _fold(self, t: float) -> None:
        assert self._base is not None
        for comps in self._comps:
            for c in [c for c in comps if c.t_end <= t]:
                for i in range(3):
                    self._base[i] += c.dist[i]
                comps.remove(c)

    def _cable(self, t0: float, t1: float) -> float:
        """Longest planned cable [m] over ``[t0, t1]`` (drum plan, delta = 0)."""
        f = self.flat
        n = max(2, int((t1 - t0) / 0.1) + 1)
        psi = max(self._raw(t0 + (t1 - t0) * k / (n - 1))[2][0] for k in range(n))
        return f.dd + f.r * psi

    def _a_path(self, t0: float, t1: float) -> float:
        """Payload acceleration [m/s^2] that keeps the swing within ``swing_limit`` while the
        drum plan accelerates the load downwards by at most ``r psi''`` over ``[t0, t1]``."""
        f = self.flat
        n = max(2, int((t1 - t0) / 0.05) + 1)
        a_z = max(0.0, max(f.r * self._raw(t0 + (t1 - t0) * k / (n - 1))[2][2]
                           for k in range(n)))
        return (f.g - min(a_z, 0.5 * f.g)) * math.tan(f.swing_limit)

    def _plan_xy(self, t: float, dx: float, dy: float) -> _Component | None:
        f = self.flat
        dist = math.hypot(dx, dy)
        if dist <= 1e-12:
            return None
        # the load hangs at atan(a / (g - a_z)): a_z = r psi'' of the drum plan (already
        # planned) over the move's horizon, pass 1 with the drum's a_max
        a_path = self._a_path(t, t + 30.0)
        shares = (abs(dx) / dist, abs(dy) / dist)
        v_path = min(f.v_max[i] / shares[i] for i in range(2) if shares[i] > 1e-12)
        coef = 0.0    # squared ramp time per metre of cable (effort)
        lin = 0.0     # ramp time per metre of cable (trolley / bridge speed)
        for i, (m_act, eta) in enumerate(((f.m_t, f.eta_t), (f.m_t + f.m_b, f.eta_b))):
            if shares[i] <= 1e-12:
                continue
            budget = f.effort_share * f.u_max[i] - eta * f.v_max[i]
            a_i = a_path * shares[i]
            if (f.m_c + m_act) * a_i > 0.9 * budget:      # the effort, not the swing, binds
                a_path *= 0.9 * budget / ((f.m_c + m_act) * a_i)
                a_i = a_path * shares[i]
            room = budget - (f.m_c + m_act) * a_i * _S5_AT_PEAK_ACC
            coef = max(coef, m_act * _S5_PEAK_ACC * a_i / (f.g * room))
            # the trolley leads the load by l sin(thx): at the start and the end of a move
            # (load nearly at rest) it moves at about l thx' <= 0.8 v_max
            lin = max(lin, _S5_PEAK_RATE * a_i / (f.g * 0.8 * f.v_max[i]))

        def tau(length: float) -> float:
            return max(f.tau_min, math.sqrt(coef * length), lin * length)

        # pass 1: every ramp for the longest cable; pass 2: each ramp for the longest cable
        # around its own window (the windows move by less than the padding)
        horizon = self.moving_until(t) + 30.0
        move = plan_smooth(t, dist, a_path, v_path, tau(self._cable(t, horizon)))
        a_path = min(a_path, self._a_path(t, move.t_end + 0.5))
        move = plan_smooth(t, dist, a_path, v_path, tau(self._cable(t, horizon)))
        taus = [tau(self._cable(max(t, t0 - 0.5), t1 + 0.5)) for t0, t1 in move.ramp_windows()]
        if len(taus) == 4:
            move = plan_smooth(t, dist, a_path, v_path, taus)
        return _Component(move, (dx, dy, 0.0))

    def moving_until(self, t: float) -> float:
        """End of the last planned move (``t`` if none)."""
        return max([t] + [c.t_end for comps in self._comps for c in comps])

    def _plan_psi(self, t: float, dpsi: float) -> _Component | None:
        f = self.flat
        if abs(dpsi) <= 1e-12:
            return None
        tau = max(f.tau_min, 2.0 * math.pi * math.sqrt(f.m_c / f.rho))
        return _Component(plan_smooth(t, abs(dpsi), f.a_max[2], f.v_max[2], tau),
                          (0.0, 0.0, dpsi))

    def set_targets(self, t: float, targets: Mapping[int, float]) -> None:
        """Plan moves from ``t`` to ``targets`` (axis index -> position)."""
        assert self._base is not None, 'reset() first'
        self._fold(t)
        ends = self.targets
        d = [float(targets[i]) - ends[i] if i in targets else 0.0 for i in range(3)]
        comp = self._plan_psi(t, d[2])
        if comp is not None:
            self._comps[2].append(comp)
        comp = self._plan_xy(t, d[0], d[1])
        if comp is not None:
            self._comps[0].append(comp)
        self._cache_t = None

    def restart(self, t: float, positions: Sequence[float], velocities: Sequence[float]
                ) -> None:
        """Re-plan from the measured state (see :meth:`ReferenceGenerator.restart`): a smooth
        stop from the measured velocity (clipped to ``v_max``) plus a move to the target."""
        assert self._base is not None, 'reset() first'
        targets = self.targets
        self._base = [float(p) for p in positions]
        self._comps = [[], [], []]
        f = self.flat
        for i in range(3):
            v = max(-f.v_max[i], min(f.v_max[i], float(velocities[i])))
            if abs(v) > 1e-9:
                a_stop = f.a_max[2] if i == 2 else f.g * math.tan(f.swing_limit)
                dur = 3.0 * abs(v) / a_stop      # peak deceleration 2.1 |v| / dur
                dist = [0.0, 0.0, 0.0]
                dist[i] = v * dur / 3.0
                self._comps[0 if i < 2 else 2].append(_Component(None, dist, (t, v, dur)))
        self._cache_t = None
        self.set_targets(t, dict(enumerate(targets)))

    def _raw(self, t: float) -> list[list[float]]:
        """Payload/drum plans per axis: 5 derivatives each."""
        assert self._base is not None
        out = [[self._base[i], 0.0, 0.0, 0.0, 0.0] for i in range(3)]
        for comps in self._comps:
            for c in comps:
                s = c.sample(t)
                for i in range(3):
                    di = c.dist[i]
                    if di != 0.0:
                        row = out[i]
                        for k in range(5):
                            row[k] += di * s[k]
        return out

    def _eval(self, t: float) -> tuple[list[float], list[float], list[float], list[float],
                                       list[float], list[float]]:
        if self._cache_t == t and self._cache is not None:
            return self._cache
        px, py, psi = self._raw(t)
        f = self.flat
        x, y, drum, thx, thy = flat_outputs(px, py, psi, f.r, f.dd, f.g)
        dl = flat_stretch(px, py, psi, f.r, f.g, f.m_c, f.rho)
        # the drum also takes up the stretch, so that the cable stays dd + r psi_plan
        drum = (drum[0] - dl[0] / f.r, drum[1] - dl[1] / f.r, drum[2] - dl[2] / f.r)
        res = ([x[0], y[0], drum[0]], [x[1], y[1], drum[1]], [x[2], y[2], drum[2]],
               [thx[0], thy[0], dl[0]], [thx[1], thy[1], dl[1]], [thx[2], thy[2], dl[2]])
        self._cache_t, self._cache = t, res
        return res

    def sample(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Return ``(position, velocity, acceleration)`` lists (3 each) at ``t``."""
        assert self._base is not None, 'reset() first'
        pos, vel, acc, _, _, _ = self._eval(t)
        return list(pos), list(vel), list(acc)

    def swing(self, t: float) -> tuple[list[float], list[float], list[float]]:
        """Reference ``(thx, thy, delta)``: values, rates, accelerations at ``t``."""
        assert self._base is not None, 'reset() first'
        _, _, _, th, thd, thdd = self._eval(t)
        return list(th), list(thd), list(thdd)

    def payload(self, t: float) -> list[list[float]]:
        """The payload and drum plans (5 derivatives per axis) at ``t`` (for analysis)."""
        return self._raw(t)

    def moving(self, t: float) -> bool:
        """Whether any planned move is still running at ``t``."""
        return any(t < c.t_end for comps in self._comps for c in comps)
