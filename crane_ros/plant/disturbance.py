"""Square force/torque pulse schedules on the actuated axes (no rclpy).

A schedule is a list of :class:`Pulse`; :func:`edges` turns it into the piecewise-constant
effort that the disturbance node publishes (one message per edge, stamped with the edge
time). Overlapping pulses on one joint add up. :class:`Pulse` is the one rule for a pulse:
the node's parameters and a scenario's ``disturbance.pulses`` build the same type.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import math

import numpy as np

from crane_ros.contract.names import ACTUATED_JOINTS
from crane_ros.parameters.fields import (
    parameter_name,
    ParameterError,
    require_finite,
    require_nonnegative,
)

__all__ = [
    'MAX_DISTURBANCE',
    'DisturbanceConfig',
    'Edge',
    'Pulse',
    'edges',
    'effort_at',
    'explicit_pulses',
    'random_pulses',
    'schedule',
]

_J = len(ACTUATED_JOINTS)

#: Largest pulse amplitude [N or N m] (explicit or random).
MAX_DISTURBANCE = 1.0e6


@dataclass(frozen=True)
class Pulse:
    """One square pulse: ``amplitude`` on ``joint`` during ``[start, start + width)``."""

    joint: str
    start: float
    width: float
    amplitude: float

    def __post_init__(self) -> None:
        if self.joint not in ACTUATED_JOINTS:
            raise ParameterError(f"parameter 'joint' must be one of {list(ACTUATED_JOINTS)}, "
                                 f'got {self.joint!r}')
        require_nonnegative('start', self.start)
        if not (math.isfinite(self.width) and self.width > 0):
            raise ParameterError(f"parameter 'width' must be > 0, got {self.width!r}")
        require_finite('amplitude', self.amplitude)
        if abs(self.amplitude) > MAX_DISTURBANCE:
            raise ParameterError(f"parameter 'amplitude' |{self.amplitude!r}| exceeds "
                                 f'{MAX_DISTURBANCE:g}')

    @property
    def end(self) -> float:
        """Time the pulse ends [s]."""
        return self.start + self.width

    @property
    def index(self) -> int:
        """Index of the joint in :data:`crane_ros.contract.names.ACTUATED_JOINTS`."""
        return ACTUATED_JOINTS.index(self.joint)


@dataclass(frozen=True)
class Edge:
    """From ``t`` on the total disturbance is ``effort`` (trolley N, bridge N, drum N m)."""

    t: float
    effort: tuple[float, float, float]


def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclass(frozen=True)
class DisturbanceConfig:
    """Parameters of ``crane_disturbance`` (see ``config/disturbance.yaml``)."""

    pulse_joint: tuple[str, ...] = field(
        default=(), metadata=_doc('joint of each explicit pulse (trolley_x, bridge_y, drum_psi)'))
    pulse_start: tuple[float, ...] = field(default=(), metadata=_doc('pulse start [s]'))
    pulse_width: tuple[float, ...] = field(default=(), metadata=_doc('pulse width [s]'))
    pulse_amplitude: tuple[float, ...] = field(
        default=(), metadata=_doc('pulse amplitude [N trolley/bridge, N m drum]'))
    random_count: tuple[int, int, int] = field(
        default=(0, 0, 0), metadata=_doc('number of random pulses per joint'))
    random_amplitude_min: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata=_doc('random |amplitude| lower bound per joint'))
    random_amplitude_max: tuple[float, float, float] = field(
        default=(0.0, 0.0, 0.0), metadata=_doc('random |amplitude| upper bound per joint'))
    random_width_min: tuple[float, float, float] = field(
        default=(0.5, 0.5, 0.5), metadata=_doc('random pulse width lower bound [s]'))
    random_width_max: tuple[float, float, float] = field(
        default=(1.0, 1.0, 1.0), metadata=_doc('random pulse width upper bound [s]'))
    random_window_start: float = field(default=0.0, metadata=_doc('random pulses start after [s]'))
    random_window_end: float = field(default=60.0, metadata=_doc('random pulses end before [s]'))
    seed: int = field(default=0, metadata=_doc('seed of the random generator'))
    lead_time: float = field(
        default=0.5, metadata=_doc('edges are published this long before their stamp [s]'))

    def __post_init__(self) -> None:
        n = len(self.pulse_joint)
        for name in ('pulse_start', 'pulse_width', 'pulse_amplitude'):
            if len(getattr(self, name)) != n:
                raise ParameterError(
                    f"parameter '{name}' must have as many entries as 'pulse_joint' ({n}), "
                    f'got {len(getattr(self, name))}')
        _ = self.pulses   # each explicit pulse is a valid Pulse (the one rule)
        for i in range(_J):
            if self.random_count[i] < 0:
                raise ParameterError(f"parameter 'random_count[{i}]' must be >= 0, "
                                     f'got {self.random_count[i]}')
            for lo_name, hi_name, positive in (
                    ('random_amplitude_min', 'random_amplitude_max', False),
                    ('random_width_min', 'random_width_max', True)):
                lo, hi = getattr(self, lo_name)[i], getattr(self, hi_name)[i]
                require_nonnegative(f'{lo_name}[{i}]', lo)
                require_nonnegative(f'{hi_name}[{i}]', hi)
                if positive and lo <= 0:
                    raise ParameterError(f"parameter '{lo_name}[{i}]' must be > 0, got {lo}")
                if lo > hi:
                    raise ParameterError(
                        f"parameter '{lo_name}[{i}]' ({lo}) must not exceed '{hi_name}[{i}]' "
                        f'({hi})')
            if self.random_amplitude_max[i] > MAX_DISTURBANCE:
                raise ParameterError(f"parameter 'random_amplitude_max[{i}]' "
                                     f'{self.random_amplitude_max[i]!r} exceeds '
                                     f'{MAX_DISTURBANCE:g}')
        require_nonnegative('random_window_start', self.random_window_start)
        require_finite('random_window_end', self.random_window_end)
        if any(self.random_count):
            wmax = max(self.random_width_max[i] for i in range(_J) if self.random_count[i])
            if self.random_window_end - self.random_window_start < wmax:
                raise ParameterError(
                    "parameter 'random_window_end' must leave room for the widest random pulse "
                    f'after random_window_start ({self.random_window_start} + {wmax} s), got '
                    f'{self.random_window_end}')
        require_nonnegative('lead_time', self.lead_time)

    @property
    def pulses(self) -> tuple[Pulse, ...]:
        """The explicit pulses (``pulse_*`` parameters, one entry per pulse)."""
        out = []
        for i, values in enumerate(zip(self.pulse_joint, self.pulse_start, self.pulse_width,
                                       self.pulse_amplitude)):
            try:
                out.append(Pulse(values[0], float(values[1]), float(values[2]),
                                 float(values[3])))
            except ParameterError as exc:
                name, reason = parameter_name(exc)
                raise ParameterError(f"parameter 'pulse_{name}[{i}]' {reason}") from None
        return tuple(out)

    @property
    def empty(self) -> bool:
        """True if the configuration produces no pulse at all."""
        return not self.pulse_joint and not any(self.random_count)


def explicit_pulses(cfg: DisturbanceConfig) -> list[Pulse]:
    """Return the explicitly listed pulses of ``cfg``."""
    return list(cfg.pulses)


def random_pulses(cfg: DisturbanceConfig) -> list[Pulse]:
    """Draw the random pulses of ``cfg``; the same seed always gives the same pulses.

    For each joint, ``random_count`` pulses with width uniform in ``[width_min, width_max]``,
    |amplitude| uniform in ``[amplitude_min, amplitude_max]`` with a random sign, and a start
    uniform such that the pulse lies inside ``[window_start, window_end]``.
    """
    rng = np.random.default_rng(cfg.seed)
    out: list[Pulse] = []
    for i, joint in enumerate(ACTUATED_JOINTS):
        for _ in range(cfg.random_count[i]):
            width = float(rng.uniform(cfg.random_width_min[i], cfg.random_width_max[i]))
            amp = float(rng.uniform(cfg.random_amplitude_min[i], cfg.random_amplitude_max[i]))
            sign = 1.0 if rng.random() < 0.5 else -1.0
            start = float(rng.uniform(cfg.random_window_start, cfg.random_window_end - width))
            out.append(Pulse(joint, start, width, sign * amp))
    return out


def schedule(cfg: DisturbanceConfig) -> list[Pulse]:
    """All pulses of ``cfg`` (explicit and random), sorted by start time."""
    return sorted(explicit_pulses(cfg) + random_pulses(cfg), key=lambda p: (p.start, p.index))


def _active(p: Pulse, t: float, ndigits: int) -> bool:
    """Whether ``p`` is on at ``t``: ``[start, end)`` with both bounds rounded to ``ndigits``
    decimals (nanoseconds by default, the stamps' resolution)."""
    return round(p.start, ndigits) <= t < round(p.end, ndigits)


def effort_at(pulses: Sequence[Pulse], t: float, *, ndigits: int = 9) -> np.ndarray:
    """Total disturbance effort (3,) at time ``t`` (a pulse is active on ``[start, end)``,
    bounds on the same nanosecond grid as :func:`edges`, so both agree at every time)."""
    out = np.zeros(_J)
    for p in pulses:
        if _active(p, t, ndigits):
            out[p.index] += p.amplitude
    return out


def edges(pulses: Sequence[Pulse], *, ndigits: int = 9) -> list[Edge]:
    """Piecewise-constant total effort as a list of edges, sorted by time.

    Each distinct start or end time (rounded to ``ndigits`` decimals, i.e. nanoseconds)
    gives one edge carrying the total effort from that time on; consecutive edges with equal
    effort are merged. The last edge returns the effort to zero.
    """
    times = sorted({round(p.start, ndigits) for p in pulses}
                   | {round(p.end, ndigits) for p in pulses})
    out: list[Edge] = []
    prev: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
    for t in times:
        total = [0.0] * _J
        for p in pulses:
            if _active(p, t, ndigits):
                total[p.index] += p.amplitude
        eff = (total[0], total[1], total[2])
        if eff != prev:
            out.append(Edge(t, eff))
            prev = eff
    return out
