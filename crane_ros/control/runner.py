"""Call any control law the same way: hooks, output checks, saturation, faults, CPU time.

:class:`LawRunner` is the one place the SIL calls a law (built-in or a user's): the
controller pipeline (:mod:`crane_ros.control.pipeline`) holds one, in the node, the pure closed
loop, the sweep and the scorecard alike.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
import math
import time
from typing import cast

import numpy as np

from crane_ros.control.interface import (
    Adaptive,
    ControlLaw,
    ControllerFault,
    CraneModel,
    ModelAware,
    Reference,
    ReportsDiagnostics,
    Resettable,
    Restartable,
    SlidingSurfaces,
    TargetAware,
    Vec3,
)
from crane_ros.control.law_terms import LawOutput

__all__ = ['CPU_WINDOW', 'LawRunner']

#: Steps whose CPU time the percentiles cover (the latest ones) [steps].
CPU_WINDOW = 10_000
_ZERO: Vec3 = (0.0, 0.0, 0.0)
_PLAIN = (list, tuple)
_INF = math.inf     # -inf < v < inf: False for NaN and either infinity


class LawRunner:
    """A law with its optional hooks resolved once, called through one checked path.

    Parameters
    ----------
    law
        The constructed law.
    name
        Its name in faults and reports (the registered name or the class name).
    u_max
        Effort limits the output is saturated to (trolley [N], bridge [N], drum [N m]).
    """

    def __init__(self, law: ControlLaw, name: str, u_max: Sequence[float]) -> None:
        self.law = law
        self.name = name
        self.u_max = (float(u_max[0]), float(u_max[1]), float(u_max[2]))
        # the hooks the law has, found once (called through self.law, so a hook replaced on
        # the instance later is the one called)
        self._reset = isinstance(law, Resettable)
        self._restart = isinstance(law, Restartable)
        self._target = isinstance(law, TargetAware)
        self._diag = isinstance(law, ReportsDiagnostics)
        self._lambda1 = isinstance(law, Adaptive)
        self._model = isinstance(law, ModelAware)
        self._surfaces = isinstance(law, SlidingSurfaces)
        self.cpu_ns: deque[int] = deque(maxlen=CPU_WINDOW)
        self.steps = 0
        self.saturated_steps = [0, 0, 0]

    @property
    def adaptive(self) -> bool:
        """Whether the law takes the fuzzy tuner's ``lambda1``."""
        return self._lambda1

    @property
    def has_surfaces(self) -> bool:
        """Whether the law reports sliding surfaces."""
        return self._surfaces

    def reset(self, x: np.ndarray, ref: Reference) -> None:
        """Start, or a setpoint applied: the law's ``reset`` hook."""
        if self._reset:
            law = cast(Resettable, self.law)
            self._hook('reset', lambda: law.reset(x, ref))

    def restart(self, x: np.ndarray, ref: Reference) -> None:
        """After a gap: the law's ``restart`` hook, else its ``reset``."""
        if self._restart:
            law = cast(Restartable, self.law)
            self._hook('restart', lambda: law.restart(x, ref))
        else:
            self.reset(x, ref)

    def on_target(self, target: Vec3) -> None:
        """A setpoint was accepted: the law's ``on_target`` hook."""
        if self._target:
            law = cast(TargetAware, self.law)
            self._hook('on_target', lambda: law.on_target(target))

    def set_lambda1(self, lambda1: Sequence[float] | None) -> None:
        """The tuner's ``lambda1`` for the next step (adaptive laws only)."""
        if self._lambda1:
            cast(Adaptive, self.law).set_lambda1(lambda1)

    def set_model(self, model: CraneModel) -> None:
        """The payload estimate changed the model: the law's ``set_model`` hook."""
        if self._model:
            law = cast(ModelAware, self.law)
            self._hook('set_model', lambda: law.set_model(model))

    def keep_all_cpu_times(self) -> None:
        """Keep the CPU time of every step from now on, not only the latest
        :data:`CPU_WINDOW` (a study of bounded length: the sweep, the scorecard)."""
        self.cpu_ns = deque(self.cpu_ns)

    def diagnostics(self) -> dict[str, float]:
        """The law's own figures (``diagnostics`` hook) and its CPU time per step."""
        out: dict[str, float] = {}
        p50, p99 = self.cpu_percentiles()
        if self.steps:
            out['law cpu p50 [us]'] = p50
            out['law cpu p99 [us]'] = p99
        if self._diag:
            try:
                figures: Mapping[str, float] = cast(ReportsDiagnostics, self.law).diagnostics()
                out.update({str(k): float(v) for k, v in figures.items()})
            except Exception as exc:    # a report must not end the run: say it instead
                out[f'diagnostics() raised {type(exc).__name__}'] = math.nan
        return out

    def cpu_percentiles(self) -> tuple[float, float]:
        """``(p50, p99)`` of the law's CPU time per step over the latest steps [us]."""
        if not self.cpu_ns:
            return (math.nan, math.nan)
        p50, p99 = np.percentile(np.fromiter(self.cpu_ns, dtype=float), (50.0, 99.0))
        return (float(p50) * 1e-3, float(p99) * 1e-3)

    def step(self, t: float, x: np.ndarray, ref: Reference) -> LawOutput:
        """The law's efforts for ``x`` at ``t``, checked and saturated.

        Raises
        ------
        ControllerFault
            The law's own, or ``law_error`` (it raised), ``bad_output`` (not three
            numbers), ``non_finite`` (NaN or inf), each naming the law and ``t``.
        """
        clock = time.thread_time_ns
        start = clock()
        try:
            raw = self.law.step(t, x, ref)
        except ControllerFault:
            raise
        except Exception as exc:
            raise ControllerFault('law_error', f'{self.name}.step raised '
                                  f'{type(exc).__name__}: {exc} at t = {t:.3f} s') from exc
        self.cpu_ns.append(clock() - start)
        self.steps += 1
        d0 = d1 = d2 = _INF
        if type(raw) in _PLAIN and len(raw) == 3:
            # the usual answer, three numbers in a list or tuple: no generic iteration
            try:
                r0, r1, r2 = raw
                d0, d1, d2 = float(r0), float(r1), float(r2)
            except Exception:
                d0 = _INF
        if not (-_INF < d0 < _INF and -_INF < d1 < _INF and -_INF < d2 < _INF):
            d0, d1, d2 = self._checked(raw, t)    # raises, or an unusual container
        l0, l1, l2 = self.u_max
        c0 = min(max(d0, -l0), l0)
        c1 = min(max(d1, -l1), l1)
        c2 = min(max(d2, -l2), l2)
        sat = (c0 != d0, c1 != d1, c2 != d2)
        if sat[0] or sat[1] or sat[2]:
            counts = self.saturated_steps
            for i in range(3):
                counts[i] += sat[i]
        s1, s2, s = self.law.surfaces() if self._surfaces else (  # type: ignore[attr-defined]
            _ZERO, _ZERO, _ZERO)
        return LawOutput((c0, c1, c2), (d0, d1, d2), sat, s1, s2, s)

    def _checked(self, raw: object, t: float) -> Vec3:
        try:
            values = [float(v) for v in raw]  # type: ignore[attr-defined]
        except Exception:
            raise ControllerFault('bad_output', f'{self.name}.step returned {raw!r} at '
                                  f't = {t:.3f} s: expected three numbers') from None
        if len(values) != 3:
            raise ControllerFault('bad_output', f'{self.name}.step returned {len(values)} '
                                  f'values at t = {t:.3f} s: expected three')
        if not all(math.isfinite(v) for v in values):
            raise ControllerFault('non_finite', f'{self.name}.step returned {values} at '
                                  f't = {t:.3f} s')
        return (values[0], values[1], values[2])

    def _hook(self, hook: str, call: Callable[[], None]) -> None:
        try:
            call()
        except ControllerFault:
            raise
        except Exception as exc:
            raise ControllerFault('law_error', f'{self.name}.{hook} raised '
                                  f'{type(exc).__name__}: {exc}') from exc
