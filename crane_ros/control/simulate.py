"""Pure closed-loop simulation (no ROS): crane model + controller pipeline at 1 kHz with ZOH.

Used by the tests, the gain design, the benchmarks and the fuzzy study. It drives
:class:`crane_ros.control.closed_loop.ClosedLoop`, the step kernel the nodes run: each step
``k`` the
controller sees the state at ``t_k = k dt`` (stamp ``k`` ms, like the plant's state message),
the plant (:class:`crane_ros.plant.simulator.PlantSim`) holds its command over ``[t_k, t_k+1)`` and
advances the model with RK4. An optional disturbance ``f(t) -> (3,)`` (or stamped edges, as
``crane_disturbance`` publishes them) is added to the applied input, and the fuzzy tuner (or
any ``lambda1(k, x, ref) -> (3,)``) plays ``crane_fuzzy_tuner``: its value from step ``k - 1``
applies at step ``k``, as in lock-step.

With a built-in law (and the fuzzy tuner, not a ``lambda1`` callable) the steps between
events run in the compiled loop (:mod:`crane_ros.control.compiled_loop`), with the same
results as the Python objects (within 1e-9 over 15 s; ``test/test_loop_kernel.py``).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
import logging
import math
from typing import Any

import numpy as np

from crane_ros.control.bhsmc import BhsmcGains, TUNED_GAINS
from crane_ros.control.closed_loop import ClosedLoop, TunerKernel
from crane_ros.control.compiled_loop import CompiledLoop, SegmentRows
from crane_ros.control.fuzzy import FuzzyTuner
from crane_ros.control.lqr import LqrParams
from crane_ros.control.pipeline import Controller, ControllerConfig
from crane_ros.plant.model import CraneParams
from crane_ros.plant.simulator import PlantConfig, PlantSim

__all__ = ['SimResult', 'make_controller', 'metrics', 'paper_initial_state', 'simulate']

_log = logging.getLogger(__name__)

DT = 1e-3
DT_NS = 1_000_000


def paper_initial_state() -> np.ndarray:
    """chi0 of the paper's 5.1 scenario, ``(0, 0, 0, 0, 0, 0.01)`` at rest."""
    x = np.zeros(12)
    x[5] = 0.01
    return x


@dataclass
class SimResult:
    """Sampled run: row ``k`` is the state at ``t[k]`` and the command answering it."""

    t: np.ndarray
    x: np.ndarray          # (N, 12)
    u: np.ndarray          # (N, 3) applied (after limits)
    demand: np.ndarray     # (N, 3) before limits
    ref_pos: np.ndarray    # (N, 3)
    ref_vel: np.ndarray    # (N, 3)
    surfaces: np.ndarray   # (N, 9): s1, s2, S
    fault: str | None = None
    fault_time: float | None = None
    u_max: tuple[float, float, float] = (10e3, 15e3, 30e3)
    extra: dict[str, Any] = field(default_factory=dict)


def make_controller(controller_type: str = 'bhsmc', gains: BhsmcGains = TUNED_GAINS,
                    crane: CraneParams | None = None, lqr: LqrParams | None = None,
                    **config: object) -> Controller:
    """Build a :class:`Controller` with ``ControllerConfig(**config)``."""
    cfg = ControllerConfig(controller_type=controller_type, **config)  # type: ignore[arg-type]
    return Controller(cfg, gains, crane or CraneParams(), lqr=lqr, dt=DT)


def simulate(controller: Controller, x0: Sequence[float], t_end: float,
             setpoints: Sequence[tuple[float, Mapping[int, float]]] = (),
             crane: CraneParams | None = None,
             disturbance: Callable[[float], Sequence[float]] | None = None,
             lambda1: Callable[[int, np.ndarray, list[float]], Sequence[float] | None]
             | None = None,
             substeps: int = 1, *, tuner: FuzzyTuner | None = None,
             disturbance_edges: Sequence[tuple[int, Sequence[float]]] = (),
             plant: PlantConfig | None = None) -> SimResult:
    """Run the closed loop (:class:`~crane_ros.control.closed_loop.ClosedLoop`) from ``x0``.

    Parameters
    ----------
    controller
        A fresh :class:`Controller`.
    x0
        Initial state (12,).
    t_end
        Duration [s].
    setpoints
        ``(time [s], {axis: target})`` pairs, queued before the run (they apply from their
        time on, like stamped setpoints).
    crane
        Plant parameters (default: the controller's model parameters, i.e. a perfect model).
    disturbance
        Optional ``f(t) -> (3,)`` added to the applied input over each step.
    lambda1
        Optional tuner ``f(k, x, ref_pos) -> (a, b, c)`` (None: no value for step k).
    substeps
        RK4 sub-steps per 1 ms step.
    tuner
        The fuzzy tuner, run as ``crane_fuzzy_tuner`` runs it (instead of ``lambda1``).
    disturbance_edges
        ``(stamp [ns], effort (3,))`` edges, as ``crane_disturbance`` publishes them.
    plant
        Plant configuration (default: ``effort_limit = u_max`` of the controller).

    Returns
    -------
    SimResult
        Stops early at the first controller or model fault (``fault`` set, no NaN rows).
    """
    model_params = crane or controller.crane
    x0a = np.asarray(x0, dtype=float)
    cfg = plant or PlantConfig(effort_limit=controller.config.u_max)
    cfg = dataclasses.replace(cfg, mode='lockstep', substeps=substeps,
                              initial_state=tuple(x0a[:6].tolist()),
                              initial_velocity=tuple(x0a[6:].tolist()))
    sim = PlantSim(model_params, cfg)
    for stamp, effort in disturbance_edges:
        sim.add_disturbance(int(stamp), np.asarray(effort, dtype=float))
    for t_sp, targets in setpoints:
        controller.push_setpoint(round(t_sp * 1e9), targets)
    stage = TunerKernel(tuner) if tuner is not None else lambda1
    loop = ClosedLoop(sim, controller, stage)
    n = round(t_end / DT) + 1
    ts = np.arange(n) * DT
    xs, us, ds = np.empty((n, 12)), np.empty((n, 3)), np.empty((n, 3))
    rp, rv, sf = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 9))
    rows = SegmentRows(xs, us, ds, rp, rv, sf)
    fault, fault_time, k = _run(loop, ts, rows, disturbance)
    return SimResult(t=ts[:k], x=xs[:k], u=us[:k], demand=ds[:k], ref_pos=rp[:k],
                     ref_vel=rv[:k], surfaces=sf[:k], fault=fault, fault_time=fault_time,
                     u_max=controller.config.u_max)


def _run(loop: ClosedLoop, ts: np.ndarray, rows: SegmentRows,
         disturbance: Callable[[float], Sequence[float]] | None
         ) -> tuple[str | None, float | None, int]:
    """Fill ``rows`` step by step: ``(fault, fault time, rows filled)``.

    The segments between events run in the compiled loop when it takes this loop
    (:class:`~crane_ros.control.compiled_loop.CompiledLoop`); the events, and every step
    without it, run through :meth:`ClosedLoop.step`.
    """
    n, sim = len(ts), loop.plant
    fast = CompiledLoop.create(loop)
    i = 0
    while i < n:
        if fast is not None and fast.ready():
            end = min(n, fast.next_event())
            if end > i:
                i += fast.run(i, end, rows, disturbance)
                if i == end:     # up to the next event (or the end): it runs in Python
                    continue
        if disturbance is not None:
            sim.add_disturbance(sim.stamp_ns, np.asarray(disturbance(ts[i]), dtype=float))
        step = loop.step()
        out = step.out
        if out is None:
            return step.fault, float(ts[i]), i
        rows.xs[i], rows.us[i], rows.ds[i] = step.x, out.u, out.demand
        rows.rp[i], rows.rv[i], rows.sf[i] = out.ref_pos, out.ref_vel, out.s1 + out.s2 + out.S
        if step.fault is not None:
            return step.fault, float(ts[i]) + DT, i + 1
        i += 1
    return None, None, n


def metrics(res: SimResult, target: Sequence[float], start: Sequence[float] | None = None,
            band: float = 0.02, t0: float = 0.0) -> dict[str, object]:
    """Step-response figures of a run towards ``target`` (x, y, psi) from time ``t0``.

    Returns settling time per axis (last entry into the ``band`` of the step size, measured
    from ``t0``; 0 for an axis without a step, inf if it never settles), overshoot per axis
    [% of the step], maximum swing [deg], maximum ``|delta|``
    [m], peak ``|u|`` per axis, final swing [deg] and final ``|delta|`` [m].
    """
    sel = res.t >= t0 - 1e-12
    t = res.t[sel] - t0
    x = res.x[sel]
    u = res.u[sel]
    start_pos = x[0, :3] if start is None else np.asarray(start, float)
    settle, over = [], []
    for i in range(3):
        step = float(target[i] - start_pos[i])
        if abs(step) < 1e-9:          # this axis does not move: nothing to settle
            settle.append(0.0)
            over.append(0.0)
            continue
        err = np.abs(x[:, i] - target[i])
        tol = band * abs(step)
        outside = np.nonzero(err > tol)[0]
        settle.append(0.0 if outside.size == 0 else
                      (math.inf if outside[-1] == len(t) - 1 else float(t[outside[-1] + 1])))
        over.append(float(max(0.0, np.max((x[:, i] - target[i]) * np.sign(step)))
                          / abs(step) * 100.0))
    swing = np.degrees(np.hypot(x[:, 3], x[:, 4]))
    return {
        'settling_time': settle,
        'overshoot_pct': over,
        'max_swing_deg': float(np.max(np.degrees(np.abs(x[:, 3:5])))),
        'max_abs_delta': float(np.max(np.abs(x[:, 5]))),
        'peak_u': np.max(np.abs(u), axis=0).tolist(),
        'final_swing_deg': float(swing[-1]),
        'final_abs_delta': float(abs(x[-1, 5])),
        'final_error': (x[-1, :3] - np.asarray(target, float)).tolist(),
    }
