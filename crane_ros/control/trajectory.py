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
:class:`ReferenceGenerator` runs one profile per axis. The swing-aware mode ``flat`` is
:class:`crane_ros.control.flat_reference.FlatReferenceGenerator` (re-exported here with its
helpers).
"""

from __future__ import annotations

import bisect
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import heapq
import itertools
import math
from typing import TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crane_ros.control.flat_reference import (
    flat_outputs,
    flat_stretch,
    FlatLimits,
    FlatReferenceGenerator,
)
from crane_ros.control.smooth_move import plan_smooth, SmoothMove
from crane_ros.parameters.choices import TRAJECTORIES

__all__ = [
    'AxisLimits',
    'FlatLimits',
    'FlatReferenceGenerator',
    'Profile',
    'ReferenceGenerator',
    'SetpointQueue',
    'SmoothMove',
    'brake',
    'flat_outputs',
    'flat_stretch',
    'hold',
    'make_profile',
    'plan_smooth',
    'ramp',
    'scurve',
    'step_to',
]


_EPS_T = 1e-12
F = TypeVar('F', float, NDArray[np.float64])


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

    def sample_many(self, times: NDArray[np.float64]) -> NDArray[np.float64]:
        """:meth:`sample` at every time of ``times`` at once: rows ``(position, velocity,
        acceleration)``, shape ``(3, len(times))`` (the same arithmetic, vectorised)."""
        t = np.asarray(times, dtype=np.float64)
        out = np.zeros((3, t.size))
        out[0] = self.target
        if not self._starts:
            return out
        starts = np.array(self._starts)
        states = np.array(self._states)
        i = np.maximum(np.searchsorted(starts, t, side='right') - 1, 0)
        dt = np.where(t <= self.t0, 0.0, t - starts[i])
        p, v, a = states[i].T
        live = t < self.t_end
        out[:, live] = np.array(_advance(p, v, a, np.array(self._jerks)[i], dt))[:, live]
        return out


def _advance(p: F, v: F, a: F, j: F, dt: F) -> tuple[F, F, F]:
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
    """Start a profile of ``mode`` (:data:`crane_ros.parameters.choices.TRAJECTORIES`) from
    ``state``."""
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
        One of :data:`crane_ros.parameters.choices.TRAJECTORIES`.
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

    def reset(self, t: float, positions: Sequence[float], stretch: float = 0.0) -> None:
        """Hold ``positions`` from ``t`` on (the initial target); ``stretch`` is not used."""
        self._profiles = [hold(t, float(p)) for p in positions]

    def restart(self, t: float, positions: Sequence[float], velocities: Sequence[float],
                state: Sequence[float] | None = None) -> None:
        """Re-plan every axis from the measured state towards its current target.

        Bumpless restart after an outage (the crane moved on its own while nothing was
        commanded): each profile starts again at ``t`` from ``(position, velocity, 0)``, the
        velocity clipped to the axis's ``v_max``, with this generator's mode and limits
        (``state``, the full measured state, is not used here).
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

    def rows(self, times: ArrayLike) -> NDArray[np.float64]:
        """:meth:`sample` at every time of ``times`` at once, shape ``(len(times), 18)``:
        position, velocity, acceleration (3 each), then nine zeros (no swing reference), the
        row layout of :meth:`FlatReferenceGenerator.rows`."""
        assert self._profiles is not None, 'reset() first'
        t = np.asarray(times, dtype=np.float64)
        out = np.zeros((t.size, 18))
        for axis, prof in enumerate(self._profiles):
            out[:, axis:9:3] = prof.sample_many(t).T
        return out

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
