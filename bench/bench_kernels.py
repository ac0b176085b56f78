#!/usr/bin/env python3
"""Compiled step kernels vs the reference path, side by side in one run (Markdown tables).

1. One plant step (1 ms RK4): the NumPy oracle ``model.step_ref``, the scalar Python path
   ``model.step`` (the reference path at run time), the compiled kernel called bare, and
   ``PlantSim.advance`` (watchdog, limits, disturbance, checks) on either path; timed in
   alternating rounds so both see the same machine load.
2. The pure closed loop (``crane_ros.control.simulate``, the paper's 5.1 step) per controller
   (bhsmc, afbhsmc with the fuzzy tuner, lqr) in us per step, alternated: the NumPy oracle
   (``CRANE_JIT=0`` with ``model.step_ref`` behind the plant), the reference path
   (``CRANE_JIT=0``), the per-step kernels alone (plant step, the law's model terms; the loop
   kernel switched off in this process) and the compiled loop
   (``crane_ros/control/loop_kernel.py``, many steps per call).
3. The SIL's own share per step with a user's Python law: ``ClosedLoop.step`` (state join,
   command, plant) with the law replaced by a constant answer (``bench_plugin_share.py``
   measures the share through the real pipeline and runner, against another tree); and a
   user's Python law (a constant command) through the whole pipeline with the payload
   estimate on, its update compiled or in Python (``PayloadEstimator.update_reference``), or
   off.
4. With ``--battery``: the wall time of ``crane-sil evaluate --controller afbhsmc`` on the
   standard battery (51 runs, ``--workers 2``), the per-step kernels alone and the compiled
   loop, each in a child process.
5. Compile cost: the first call in a fresh process with an empty cache, and with a warm cache.
6. The install size of numba + llvmlite.

Usage: ``python bench/bench_kernels.py [--rounds 3] [--seconds 10] [--battery]``
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import importlib.metadata
import os
import subprocess
import sys
import tempfile
import time

from _util import table
import numpy as np

from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.control.closed_loop import ClosedLoop
from crane_ros.control.compiled_loop import CompiledLoop
from crane_ros.control.fuzzy import FuzzyTuner
from crane_ros.control.pipeline import StepOutput
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
from crane_ros.plant import jit, model
from crane_ros.plant.model_kernel import kernel as compiled_kernel
from crane_ros.plant.model_kernel import kernel_params
from crane_ros.plant.simulator import PlantConfig, PlantSim

DT = 1e-3
_CREATE = CompiledLoop.__dict__['create']


def _set_jit(on: bool) -> None:
    os.environ[jit.ENV] = '1' if on else '0'
    jit.reset()


def _per_call_us(fn: Callable[[], object], n: int) -> float:
    for _ in range(min(200, n)):
        fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n * 1e6


def _state() -> tuple[model.CraneParams, np.ndarray, np.ndarray]:
    p = model.CraneParams()
    x = model.rest_state(psi=15.0, p=p)
    x[3:6] = (0.1, -0.05, 0.01)
    x[6:] = (0.5, 0.3, 0.2, 0.1, -0.1, 0.05)
    return p, x, np.array([100.0, -50.0, model.holding_torque(x[:6], p)])


def _advance_fn(on: bool) -> Callable[[], object]:
    _set_jit(on)
    p, x, u = _state()
    sim = PlantSim(p, PlantConfig(initial_state=tuple(x[:6])))
    assert sim.compiled == on

    def step() -> None:
        sim.set_command(sim.stamp_ns, u)
        sim.advance(command_fresh=True)
        if sim.faulted or sim.k > 20000:      # stay near the measured state
            sim.x, sim.k, sim.faulted = x.copy(), 0, None
    return step


def step_costs(rounds: int) -> list[str]:
    p, x, u = _state()
    fe = np.array([1.0, 2.0, 3.0])
    lim = np.array([10e3, 15e3, 30e3])
    kern = compiled_kernel()
    assert kern is not None, 'compiled kernel unavailable'
    kp, out, app = kernel_params(p), np.empty(12), np.empty(3)
    rows: dict[str, tuple[Callable[[], object], int]] = {
        'model.step_ref (NumPy oracle)': (lambda: model.step_ref(x, u, DT, p, f_ext=fe), 500),
        'model.step (scalar Python, reference path)':
            (lambda: model.step(x, u, DT, p, f_ext=fe), 2000),
        'compiled plant_step (bare call)':
            (lambda: kern.plant_step(x, u, fe, lim, kp, DT, 1, out, app), 50000),
        'PlantSim.advance, reference path': (_advance_fn(False), 2000),
        'PlantSim.advance, compiled': (_advance_fn(True), 20000),
    }
    got: dict[str, list[float]] = {name: [] for name in rows}
    for _ in range(rounds):
        for name, (fn, n) in rows.items():
            got[name].append(_per_call_us(fn, n))
    med = {name: float(np.median(v)) for name, v in got.items()}
    base = med['model.step (scalar Python, reference path)']
    adv = med['PlantSim.advance, reference path']
    out_rows = []
    for name, us in med.items():
        ref = adv if name.startswith('PlantSim') else base
        out_rows.append(f'| {name} | {us:.2f} | {ref / us:.1f}x |')
    return out_rows


LOOP_MODES = ('NumPy oracle', 'reference path', 'per-step kernels', 'compiled loop')
_STEP = model.step


def _set_mode(mode: str) -> None:
    """``CRANE_JIT``, the plant's step and the loop kernel for one of :data:`LOOP_MODES`
    (the NumPy oracle: ``model.step_ref`` behind the plant, the Python law)."""
    _set_jit(mode not in ('NumPy oracle', 'reference path'))
    model.step = model.step_ref if mode == 'NumPy oracle' else _STEP
    if mode == 'per-step kernels':
        CompiledLoop.create = classmethod(lambda cls, loop: None)  # type: ignore[assignment]
    else:
        CompiledLoop.create = _CREATE      # type: ignore[method-assign]


def _loop_us(kind: str, mode: str, seconds: float) -> float:
    """us per step of ``seconds`` of the 5.1 step with ``kind`` in ``mode``."""
    _set_mode(mode)
    ctl = make_controller(kind, TUNED_GAINS)
    tuner = FuzzyTuner() if ctl.adaptive else None
    t = time.perf_counter()
    res = simulate(ctl, paper_initial_state().tolist(), seconds, tuner=tuner,
                   setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})])
    assert res.fault is None, res.fault
    return (time.perf_counter() - t) / len(res.t) * 1e6


def pure_loop_rows(rounds: int, seconds: float) -> list[str]:
    """us per step of the pure loop per controller and mode, alternated round by round."""
    kinds = ('bhsmc', 'afbhsmc', 'lqr')
    got: dict[tuple[str, str], list[float]] = {(k, m): [] for k in kinds for m in LOOP_MODES}
    for kind in kinds:
        for mode in LOOP_MODES:
            _loop_us(kind, mode, 0.05)          # compile / load outside the timing
    for _ in range(rounds):
        for kind in kinds:
            for mode in LOOP_MODES:
                got[kind, mode].append(_loop_us(kind, mode, seconds))
    _set_mode('compiled loop')
    rows = []
    for kind in kinds:
        oracle, ref, per, comp = (float(np.median(got[kind, m])) for m in LOOP_MODES)
        rows.append(f'| {kind} | {oracle:.1f} | {ref:.1f} | {per:.1f} | {comp:.1f} | '
                    f'{oracle / comp:.1f}x | {ref / per:.1f}x | {ref / comp:.1f}x |')
    return rows


class _ConstantLaw:
    """A user's law at zero cost: the controller answers every state with one command."""

    def __init__(self, ctl: object, u: tuple[float, float, float]) -> None:
        self._ctl = ctl
        self._out = StepOutput(u=u, demand=u, saturated=(False, False, False),
                               ref_pos=[0.0, 0.0, 15.0], ref_vel=[0.0, 0.0, 0.0],
                               s1=(0.0,) * 3, s2=(0.0,) * 3, S=(0.0,) * 3,
                               applied_setpoints=[])

    def __getattr__(self, name: str) -> object:
        return getattr(self._ctl, name)

    def step(self, t_ns: int, x: object, lambda1: object = None) -> StepOutput:
        return self._out


def _sil_share_us(on: bool, n: int) -> float:
    _set_jit(on)
    p = model.CraneParams()
    x0 = model.rest_state(psi=15.0, p=p)
    ctl = _ConstantLaw(make_controller('bhsmc', TUNED_GAINS),
                       (0.0, 0.0, model.holding_torque(x0[:6], p)))
    sim = PlantSim(p, PlantConfig(mode='lockstep', initial_state=tuple(x0[:6])))
    loop = ClosedLoop(sim, ctl)  # type: ignore[arg-type]
    return _per_call_us(loop.step, n)


_PLUGIN = ('class Hold:\n    def __init__(self, model):\n        pass\n'
           '    def step(self, t, x, ref):\n        return (0.0, 0.0, -15205.05)\n')


def _plugin_us(on: bool, estimator: str, n: int) -> float:
    """us per ``ClosedLoop.step`` of a user's Python law through the pipeline; ``estimator``:
    ``kernel`` (its compiled update), ``python`` (``update_reference``) or ``off``."""
    _set_jit(on)
    path = os.path.join(tempfile.mkdtemp(prefix='crane_plugin_'), 'law.py')
    with open(path, 'w') as f:
        f.write(_PLUGIN)
    ctl = make_controller(f'{path}:Hold', payload_estimation=estimator != 'off')
    if estimator == 'python' and ctl.payload is not None:
        ctl.payload.update = ctl.payload.update_reference  # type: ignore[method-assign]
    p = model.CraneParams()
    x0 = model.rest_state(psi=15.0, p=p)
    sim = PlantSim(p, PlantConfig(mode='lockstep', initial_state=tuple(x0[:6])))
    loop = ClosedLoop(sim, ctl)
    return _per_call_us(loop.step, n)


def share_rows(rounds: int) -> list[str]:
    share: dict[bool, list[float]] = {False: [], True: []}
    modes = ('kernel', 'python', 'off')
    plugin: dict[tuple[bool, str], list[float]] = {(on, m): [] for on in (False, True)
                                                   for m in modes}
    for _ in range(rounds):
        for on in (False, True):
            share[on].append(_sil_share_us(on, 3000 if on else 1000))
            for m in modes:
                if on or m != 'kernel':
                    plugin[on, m].append(_plugin_us(on, m, 2000))
    s = {on: float(np.median(v)) for on, v in share.items()}
    q = {key: float(np.median(v)) for key, v in plugin.items() if v}
    rows = [f'| SIL share per step with a Python law (us: join + command + plant) | '
            f'{s[False]:.1f} | {s[True]:.1f} | {s[False] / s[True]:.1f}x |']
    for m, label in (('kernel', 'compiled update'), ('python', 'Python update'),
                     ('off', 'off')):
        ref = q.get((False, m), q[False, 'python'])
        rows.append(f'| a Python law through the pipeline, payload estimate {label} (us) | '
                    f'{ref:.1f} | {q[True, m]:.1f} | {ref / q[True, m]:.1f}x |')
    return rows


_BATTERY = (
    'import sys, time\n'
    'from crane_ros.control import compiled_loop\n'
    'if sys.argv[1] == "off":\n'
    '    compiled_loop.CompiledLoop.create = classmethod(lambda cls, loop: None)\n'
    'from crane_ros.cli.main import main\n'
    't = time.perf_counter()\n'
    'code = main(["evaluate", "--controller", "afbhsmc", "--workers", "2", "--out", sys.argv[2],'
    ' "--progress", "plain"])\n'
    'print("WALL", time.perf_counter() - t)\n'
    'sys.exit(code)\n')


def battery_rows() -> list[str]:
    """Wall time of the standard battery, per-step kernels alone and the compiled loop."""
    walls = {}
    for mode in ('off', 'on'):
        out = tempfile.mkdtemp(prefix='crane_battery_')
        text = subprocess.run([sys.executable, '-c', _BATTERY, mode, out], check=True,
                              capture_output=True, text=True).stdout
        walls[mode] = float(text.rsplit('WALL', 1)[1])
    return [f'| standard battery, 51 runs, 2 workers (s) | {walls["off"]:.1f} | '
            f'{walls["on"]:.1f} | {walls["off"] / walls["on"]:.1f}x |']


def compile_rows() -> list[str]:
    code = ('import time; t = time.perf_counter(); '
            'from crane_ros.plant.model_kernel import kernel; '
            'assert kernel() is not None; '
            'from crane_ros.control.compiled_loop import loop_kernel; '
            'assert loop_kernel() is not None; '
            'print(time.perf_counter() - t)')
    env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix='crane_numba_'))
    env.pop(jit.ENV, None)
    # numba looks in NUMBA_CACHE_DIR first: an empty one gives a cold compile
    cold = float(subprocess.check_output([sys.executable, '-c', code], env=env, text=True))
    warm = float(subprocess.check_output([sys.executable, '-c', code], env=env, text=True))
    mb = 0.0
    for dist in ('numba', 'llvmlite'):
        files = importlib.metadata.files(dist) or []
        mb += sum((f.size or 0) for f in files if f.size) / 1e6
    return [f'| first call, empty cache (import numba + compile the kernels) | {cold:.2f} s |',
            f'| first call, warm disk cache (import numba + load) | {warm:.2f} s |',
            f'| numba + llvmlite installed size | {mb:.0f} MB |']


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--rounds', type=int, default=3, help='alternating rounds per figure')
    ap.add_argument('--seconds', type=float, default=10.0, help='simulated s per loop run')
    ap.add_argument('--battery', action='store_true',
                    help='also time the standard battery (about 4 minutes)')
    args = ap.parse_args()
    stamp = time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())
    print(f'machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; {stamp}; '
          f'numba {importlib.metadata.version("numba")}\n')
    print(table(['plant step (1 ms RK4)', 'us per step', 'speed-up'],
                step_costs(args.rounds)), '\n')
    print(table(['pure loop, us per step', *LOOP_MODES, 'compiled loop vs NumPy oracle',
                 'per-step kernels vs reference path', 'compiled loop vs reference path'],
                pure_loop_rows(args.rounds, args.seconds)), '\n')
    print(table(['closed loop', 'reference path', 'compiled kernels', 'ratio'],
                share_rows(args.rounds)), '\n')
    if args.battery:
        print(table(['battery wall time', 'per-step kernels', 'compiled loop', 'ratio'],
                    battery_rows()), '\n')
    print(table(['compile cost', 'value'], compile_rows()))


if __name__ == '__main__':
    main()
