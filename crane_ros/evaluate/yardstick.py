"""The time-optimal yardstick of a move: how soon any controller could settle it (pure).

The yardstick of a move is the 2 % settling time of the minimum-time move of the actuated axes
from their state when the target was accepted (position and velocity) to the target at rest,
under three limits (``docs/scorecard.md`` has the formulas):

* the reference limits of the case (``crane_controller.v_max``, ``a_max``) per axis;
* the actuator limits: the tighter of ``crane_plant.effort_limit`` and
  ``crane_controller.u_max``, over the mass each actuator moves (the plant's own masses):
  trolley ``u_x / (m_t + m_c)``, bridge ``u_y / (m_b + m_t + m_c)``, drum
  ``(u_psi - m_c g r) / (J + m_c r^2)`` (the holding torque comes off);
* the swing bound ``theta_max``: a payload hanging at the angle theta accelerates
  horizontally at ``g tan theta``, so the horizontal acceleration (x and y together,
  Euclidean) is at most ``g tan theta_max``. The two horizontal axes share it: the yardstick
  takes the split ``(cos phi, sin phi)`` that is fastest.

Each axis is a double integrator with ``|v| <= v_max`` and ``|a| <= a``: its minimum-time
profile is bang-coast-bang (brake first if it moves away from the target or cannot stop
before it). The move's yardstick is the latest instant at which one of its moving axes enters
its band (``band`` times that axis's move size) for good; the swing dynamics, the cable's
stretch and the damping are left out, so it is a bound no controller on these limits beats
by much, not a plan any of them follows.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math
from typing import Any

__all__ = [
    'YardstickLimits',
    'axis_profile',
    'band_entry',
    'limits_of',
    'move_yardstick',
    'overshoot_floor',
]

Phase = tuple[float, float]          # (duration [s], acceleration)
_EPS = 1e-12


@dataclasses.dataclass(frozen=True)
class YardstickLimits:
    """Per-axis velocity and acceleration bounds (x, y, psi), the horizontal bound, and the
    jerk bounds that take an acceleration at acceptance to the first bang (inf: at once)."""

    v: tuple[float, float, float]
    a: tuple[float, float, float]
    horizontal: float                # g tan(theta_max) [m/s^2]
    j: tuple[float, float, float] = (math.inf, math.inf, math.inf)


def limits_of(sc: Any, swing_bound_rad: float) -> YardstickLimits:
    """The limits of a scenario's case (:class:`crane_ros.runconfig.scenario.Scenario`), with the
    plant's true masses and the swing bound ``swing_bound_rad``."""
    cfg = sc.config
    ctl, p = cfg.controller, cfg.plant_model
    u = [min(a, b) for a, b in zip(cfg.plant.effort_limit, ctl.u_max)]
    effort = (u[0] / (p.m_t + p.m_c), u[1] / (p.m_b + p.m_t + p.m_c),
              max(0.0, (u[2] - p.m_c * p.g * p.r) / (p.J + p.m_c * p.r * p.r)))
    a = tuple(min(float(x), float(y)) for x, y in zip(ctl.a_max, effort))
    v = tuple(float(x) for x in ctl.v_max)
    j = tuple(float(x) for x in ctl.j_max)
    return YardstickLimits(v, a, p.g * math.tan(swing_bound_rad), j)  # type: ignore[arg-type]


def axis_profile(d: float, v0: float, v_max: float, a_max: float) -> list[Phase] | None:
    """Minimum-time profile from position 0 at speed ``v0`` to ``d`` at rest.

    Phases of constant acceleration, or None when the axis cannot get there (``a_max`` 0
    with somewhere to go).
    """
    if abs(d) < _EPS and abs(v0) < _EPS:
        return []
    if a_max <= 0 or v_max <= 0:
        return None
    if d < 0:
        prof = axis_profile(-d, -v0, v_max, a_max)
        return None if prof is None else [(t, -acc) for t, acc in prof]
    if v0 > v_max:                                   # faster than allowed: slow down first
        x = (v0 * v0 - v_max * v_max) / (2 * a_max)
        rest = axis_profile(d - x, v_max, v_max, a_max)
        return None if rest is None else [((v0 - v_max) / a_max, -a_max), *rest]
    stop = v0 * abs(v0) / (2 * a_max)
    if v0 < -_EPS or stop > d + 1e-9:               # moving away, or past it: brake first
        rest = axis_profile(d - stop, 0.0, v_max, a_max)
        acc = -a_max if v0 > 0 else a_max
        return None if rest is None else [(abs(v0) / a_max, acc), *rest]
    v0 = max(v0, 0.0)
    vp = math.sqrt(a_max * d + 0.5 * v0 * v0)
    if vp <= v_max:
        return [((vp - v0) / a_max, a_max), (vp / a_max, -a_max)]
    cruise = (d - (v_max * v_max - v0 * v0) / (2 * a_max) - v_max * v_max / (2 * a_max)) / v_max
    return [((v_max - v0) / a_max, a_max), (cruise, 0.0), (v_max / a_max, -a_max)]


def band_entry(phases: Sequence[Phase], d: float, v0: float, band: float) -> float:
    """When the profile enters ``[d - band, d + band]`` for good [s from its start]."""
    starts, x, v, t = [], 0.0, v0, 0.0
    for dur, acc in phases:
        starts.append((t, x, v))
        x, v, t = x + v * dur + 0.5 * acc * dur * dur, v + acc * dur, t + dur
    for (t_s, x_s, v_s), (dur, acc) in zip(reversed(starts), reversed(list(phases))):
        roots = []
        for level in (d - band, d + band):        # x_s + v_s tau + acc tau^2 / 2 = level
            roots += _roots(0.5 * acc, v_s, x_s - level)
        for r in sorted((r for r in roots if -1e-12 <= r <= dur + 1e-12), reverse=True):
            before = max(r - 1e-9 * max(1.0, dur), 0.0)
            if abs(x_s + v_s * before + 0.5 * acc * before * before - d) > band:
                return t_s + r
        if abs(x_s - d) > band:                      # outside over the whole phase
            return t_s + dur
    return 0.0


def _roots(a: float, b: float, c: float) -> list[float]:
    if abs(a) < _EPS:
        return [-c / b] if abs(b) > _EPS else []
    disc = b * b - 4 * a * c
    if disc < 0:
        return []
    s = math.sqrt(disc)
    return [(-b - s) / (2 * a), (-b + s) / (2 * a)]


def _ramp(v0: float, a0: float, a1: float, jerk: float) -> tuple[float, float, float]:
    """Duration, end position and end rate of the ramp of the acceleration from ``a0`` to
    ``a1`` at ``jerk`` (from position 0 at rate ``v0``)."""
    dur = abs(a1 - a0) / jerk
    return (dur, v0 * dur + 0.5 * a0 * dur * dur + (a1 - a0) * dur * dur / 6.0,
            v0 + 0.5 * (a0 + a1) * dur)


def _axis_time(d: float, v0: float, v_max: float, a_max: float, band: float,
               a0: float = 0.0, jerk: float = math.inf) -> float:
    if a0 == 0.0 or not math.isfinite(jerk) or jerk <= 0:
        prof = axis_profile(d, v0, v_max, a_max)
        return math.inf if prof is None else band_entry(prof, d, v0, band)
    best = math.inf
    for a1 in (a_max, -a_max):      # first bang either way: the faster one
        dur, x_r, v_r = _ramp(v0, a0, a1, jerk)
        prof = axis_profile(d - x_r, v_r, v_max, a_max)
        if prof is not None:
            # the ramp as two constant-acceleration halves with its end position and rate
            h = 0.5 * dur
            a_p = (x_r - 2.0 * v0 * h) / (h * h) - 0.5 * (a0 + a1) if h > 0 else 0.0
            ramp = [(h, a_p), (h, a0 + a1 - a_p)]
            best = min(best, band_entry([*ramp, *prof], d, v0, band))
    return best


def move_yardstick(start: Sequence[float], velocity: Sequence[float],
                   target: Sequence[float], axes: Sequence[int], limits: YardstickLimits,
                   band: float = 0.02, acceleration: Sequence[float] | None = None) -> float:
    """Yardstick [s] of the move of ``axes`` from ``start`` (at ``velocity`` and
    ``acceleration``, None: 0) to ``target``.

    Each axis's band is ``band * |target - start|``; x and y share the horizontal bound by
    the fastest split (ternary search over its angle; the slower axis's time falls as its
    share grows, so the maximum of the two is unimodal in the angle).
    """
    def one(i: int, a_share: float) -> float:
        d = float(target[i]) - float(start[i])
        a0 = float(acceleration[i]) if acceleration is not None else 0.0
        return _axis_time(d, float(velocity[i]), limits.v[i], min(limits.a[i], a_share),
                          band * abs(d), a0, limits.j[i])

    times = [one(2, math.inf)] if 2 in axes else []
    horizontal = [i for i in (0, 1) if i in axes]
    if len(horizontal) == 1:
        times.append(one(horizontal[0], limits.horizontal))
    elif horizontal:
        def worst(phi: float) -> float:
            return max(one(0, limits.horizontal * math.cos(phi)),
                       one(1, limits.horizontal * math.sin(phi)))
        lo, hi = 0.0, 0.5 * math.pi
        for _ in range(80):
            m1, m2 = lo + (hi - lo) / 3, hi - (hi - lo) / 3
            if worst(m1) <= worst(m2):
                hi = m2
            else:
                lo = m1
        times.append(worst(0.5 * (lo + hi)))
    return max(times) if times else math.nan


def overshoot_floor(start: Sequence[float], velocity: Sequence[float],
                    target: Sequence[float], axes: Sequence[int],
                    limits: YardstickLimits, acceleration: Sequence[float] | None = None
                    ) -> float:
    """The overshoot no controller avoids [% of the axis's move size], largest over ``axes``:
    the distance past the target that braking at the axis's full bound (the whole horizontal
    bound for x or y) still travels, its acceleration at acceptance (None: 0) taken to the
    braking one at the axis's jerk bound first."""
    worst = 0.0
    for i in axes:
        d = float(target[i]) - float(start[i])
        sign = 1.0 if d >= 0 else -1.0
        v = float(velocity[i]) * sign
        a0 = float(acceleration[i]) * sign if acceleration is not None else 0.0
        a = limits.a[i] if i == 2 else min(limits.a[i], limits.horizontal)
        if abs(d) < _EPS or v <= 0 or a <= 0:
            continue
        worst = max(worst, 100.0 * max(0.0, _stop(v, a0, a, limits.j[i]) - abs(d)) / abs(d))
    return worst


def _stop(v: float, a0: float, a: float, jerk: float) -> float:
    """Distance to rest from rate ``v`` > 0 at acceleration ``a0``, braking at ``-a`` reached
    at ``jerk`` (inf, or ``a0`` 0: at once, as the yardstick takes it)."""
    if a0 == 0.0 or not math.isfinite(jerk) or jerk <= 0 or a0 <= -a:
        return v * v / (2 * a)
    _, x_r, v_r = _ramp(v, a0, -a, jerk)
    if v_r > 0:
        return x_r + v_r * v_r / (2 * a)
    # at rest during the ramp: v + a0 t - jerk t^2 / 2 = 0
    t = (a0 + math.sqrt(a0 * a0 + 2 * jerk * v)) / jerk
    return v * t + 0.5 * a0 * t * t - jerk * t ** 3 / 6.0
