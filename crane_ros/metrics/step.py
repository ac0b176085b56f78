"""Step-response metrics of one axis: rise time, overshoot, settling time, steady-state error.

Times are relative to the step instant; :class:`MetricsConfig` holds the definitions (band,
rise levels, final window) every metric of :mod:`crane_ros.metrics` uses.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from crane_ros.parameters.fields import ParameterError, require_positive, require_range

__all__ = [
    'MetricsConfig',
    'StepMetrics',
    'overshoot',
    'rise_time',
    'settling_time',
    'steady_state_error',
    'step_metrics',
]


@dataclasses.dataclass(frozen=True)
class MetricsConfig:
    """Definitions used by the metrics.

    Attributes
    ----------
    band
        Settling band as a fraction of the step size (0.02 = 2 %).
    rise_low, rise_high
        Rise time from ``rise_low`` to ``rise_high`` of the step.
    final_window
        Steady-state error: mean error over the last ``final_window`` seconds [s].
    min_step
        Steps smaller than this [m or rad] get no step metrics (NaN).
    residual_delay
        Residual swing: the largest swing from this long after the slowest axis settled on
        [s] (the controller targets' definition: a swing-planned move reaches the band while
        the load still decelerates, for a moment, at its planned swing angle).
    """

    band: float = 0.02
    rise_low: float = 0.1
    rise_high: float = 0.9
    final_window: float = 1.0
    min_step: float = 1e-6
    residual_delay: float = 1.0

    def __post_init__(self) -> None:
        require_range('band', self.band, 1e-6, 0.5)
        require_range('rise_low', self.rise_low, 0.0, 1.0)
        require_range('rise_high', self.rise_high, 0.0, 1.0)
        if self.rise_low >= self.rise_high:
            raise ParameterError("parameter 'rise_low' must be < 'rise_high'")
        require_positive('final_window', self.final_window)
        require_positive('min_step', self.min_step)
        require_range('residual_delay', self.residual_delay, 0.0, 60.0)


@dataclasses.dataclass(frozen=True)
class StepMetrics:
    """Step-response metrics of one axis (times relative to the step start) [s], [%]."""

    target: float
    initial: float
    rise_time: float
    overshoot_pct: float
    peak_time: float
    settling_time: float
    steady_state_error: float
    t_start: float = math.nan
    ramp_end: float = math.nan    # the reference reached the target, from the change [s]

    @property
    def settled_at(self) -> float:
        """Absolute settling instant (``t_start + settling_time``) [s]."""
        return self.t_start + self.settling_time

    @property
    def settling_after_ramp(self) -> float:
        """Settling time measured from the end of the reference ramp [s] (negative: settled
        into the band before the reference arrived)."""
        return self.settling_time - self.ramp_end


def _first_crossing(t: np.ndarray, e: np.ndarray, level: float) -> float:
    """First time the normalised response ``e`` reaches ``level`` (linear interpolation)."""
    idx = np.flatnonzero(e >= level)
    if idx.size == 0:
        return math.nan
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    e0, e1 = e[i - 1], e[i]
    frac = (level - e0) / (e1 - e0) if e1 != e0 else 0.0
    return float(t[i - 1] + frac * (t[i] - t[i - 1]))


def rise_time(t: np.ndarray, y: np.ndarray, target: float, initial: float,
              low: float = 0.1, high: float = 0.9) -> float:
    """Time from ``low`` to ``high`` of the way from ``initial`` to ``target`` [s] (NaN if
    never reached)."""
    span = target - initial
    if span == 0:
        return math.nan
    e = (np.asarray(y, dtype=float) - initial) / span
    return _first_crossing(t, e, high) - _first_crossing(t, e, low)


def overshoot(y: np.ndarray, target: float, initial: float) -> tuple[float, int]:
    """Overshoot beyond the target in % of the step, and the index of the peak."""
    span = target - initial
    if span == 0 or len(y) == 0:
        return math.nan, -1
    e = (np.asarray(y, dtype=float) - initial) / span
    i = int(np.argmax(e))
    return max(0.0, float(e[i] - 1.0) * 100.0), i


def settling_time(t: np.ndarray, y: np.ndarray, target: float, initial: float,
                  band: float = 0.02) -> float:
    """Time after which ``y`` stays within ``band * |target - initial|`` of the target [s].

    The instant is interpolated between the last sample outside and the first inside the
    band. Returns NaN if the last sample is outside the band, and ``t[0]`` if all are inside.
    """
    span = abs(target - initial)
    if span == 0 or len(y) == 0:
        return math.nan
    err = np.abs(np.asarray(y, dtype=float) - target)
    tol = band * span
    outside = np.flatnonzero(err > tol)
    if outside.size == 0:
        return float(t[0])
    i = int(outside[-1])
    if i == len(err) - 1:
        return math.nan
    e0, e1 = err[i], err[i + 1]
    frac = (e0 - tol) / (e0 - e1) if e0 != e1 else 1.0
    return float(t[i] + frac * (t[i + 1] - t[i]))


def steady_state_error(t: np.ndarray, y: np.ndarray, target: float,
                       window: float = 1.0) -> float:
    """Mean of ``target - y`` over the last ``window`` seconds."""
    if len(y) == 0:
        return math.nan
    t = np.asarray(t, dtype=float)
    sel = t >= t[-1] - window
    return float(np.mean(target - np.asarray(y, dtype=float)[sel]))


def step_metrics(t: np.ndarray, y: np.ndarray, target: float, *, t_start: float | None = None,
                 initial: float | None = None,
                 config: MetricsConfig = MetricsConfig()) -> StepMetrics:
    """All step metrics of a response ``y(t)`` to a step to ``target`` at ``t_start``.

    Parameters
    ----------
    t, y
        Samples (time ascending) [s], [m or rad].
    target
        Final setpoint.
    t_start
        Step instant (default ``t[0]``); samples before it are ignored and times are relative
        to it.
    initial
        Value before the step (default: ``y`` at ``t_start``).
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if len(t) == 0:
        return StepMetrics(target, math.nan, *([math.nan] * 5))
    if t_start is None:
        t_start = float(t[0])
    sel = t >= t_start
    t, y = t[sel] - t_start, y[sel]
    if len(t) == 0:
        return StepMetrics(target, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                           t_start=t_start)
    y0 = float(y[0]) if initial is None else float(initial)
    sse = steady_state_error(t, y, target, config.final_window)
    if abs(target - y0) < config.min_step:
        return StepMetrics(target, y0, math.nan, math.nan, math.nan, math.nan, sse, t_start)
    os_pct, ipk = overshoot(y, target, y0)
    return StepMetrics(
        target=target, initial=y0,
        rise_time=rise_time(t, y, target, y0, config.rise_low, config.rise_high),
        overshoot_pct=os_pct, peak_time=float(t[ipk]) if ipk >= 0 else math.nan,
        settling_time=settling_time(t, y, target, y0, config.band),
        steady_state_error=sse, t_start=float(t_start))
