"""Pure closed-loop simulation (no ROS): crane model + controller pipeline at 1 kHz with ZOH.

Used by the tests, the gain design, the benchmarks and the fuzzy study. Each step ``k`` the
controller sees the state at ``t_k = k dt`` (stamp ``k`` ms, like the plant's state message),
its command is held over ``[t_k, t_k+1)`` and the model is advanced with RK4. An optional
disturbance ``f(t) -> (3,)`` is added to the applied input, and an optional ``lambda1(k, x,
ref) -> (3,)`` plays the tuner (its value from step ``k - 1`` applies at step ``k``, as in
lock-step).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
import logging
import math

import numpy as np

from crane_ros import model
from crane_ros.bhsmc import BhsmcGains, ControllerFault, TUNED_GAINS
from crane_ros.controller import Controller, ControllerConfig
from crane_ros.lqr import LqrParams
from crane_ros.model import CraneParams, ModelFault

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
    extra: dict = field(default_factory=dict)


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
             lambda1: Callable[[int, np.ndarray, list], Sequence[float]] | None = None,
             substeps: int = 1) -> SimResult:
    """Run the closed loop from ``x0`` for ``t_end`` seconds.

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
        Optional ``f(t) -> (3,)`` added to the applied input.
    lambda1
        Optional tuner ``f(k, x, ref_pos) -> (a, b, c)``.
    substeps
        RK4 sub-steps per 1 ms step.

    Returns
    -------
    SimResult
        Stops early at the first controller or model fault (``fault`` set, no NaN rows).
    """
    plant = crane or controller.crane
    n = int(round(t_end / DT)) + 1
    x = np.asarray(x0, dtype=float).copy()
    ts = np.arange(n) * DT
    xs = np.empty((n, 12))
    us = np.empty((n, 3))
    ds = np.empty((n, 3))
    rp = np.empty((n, 3))
    rv = np.empty((n, 3))
    sf = np.empty((n, 9))
    for t_sp, targets in setpoints:
        controller.push_setpoint(int(round(t_sp * 1e9)), targets)
    fault = None
    fault_time = None
    lam = None
    k = 0
    for k in range(n):
        t_ns = k * DT_NS
        try:
            out = controller.step(t_ns, x, lam)
        except ControllerFault as exc:
            fault, fault_time = f'crane_controller: {exc.code}: {exc.message}', ts[k]
            break
        xs[k] = x
        us[k] = out.u
        ds[k] = out.demand
        rp[k] = out.ref_pos
        rv[k] = out.ref_vel
        sf[k] = out.s1 + out.s2 + out.S
        if lambda1 is not None:
            lam = lambda1(k, x, out.ref_pos)
        f_ext = None if disturbance is None else disturbance(ts[k])
        x = model.step(x, out.u, DT, plant, substeps=substeps, f_ext=f_ext)
        try:
            model.check_state(x, plant)
        except ModelFault as exc:
            fault, fault_time = f'crane_plant: {exc.code}: {exc.message}', ts[k] + DT
            k += 1
            break
    else:
        k = n
    return SimResult(t=ts[:k], x=xs[:k], u=us[:k], demand=ds[:k], ref_pos=rp[:k],
                     ref_vel=rv[:k], surfaces=sf[:k], fault=fault, fault_time=fault_time,
                     u_max=controller.config.u_max)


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
    start = x[0, :3] if start is None else np.asarray(start, float)
    settle, over = [], []
    for i in range(3):
        step = float(target[i] - start[i])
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
