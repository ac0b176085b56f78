"""The runs of bench_graph.py: a ``crane-sil run``, the pure loop, before/after sets."""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

from echo_graph import DEFAULT_LAYOUT, run_echo
from graph_measure import (
    bag_stats,
    bare_wake,
    busy_core,
    launcher_children,
    machine_load,
    plant_counters,
    ProcSampler,
)
from graph_tables import BEFORE_LAYOUT, compare_table, SIL_LAYOUT
from sil_floor import MIN_SECONDS as FLOOR_MIN_SECONDS
from sil_floor import run_floor

__all__ = ['compare_runs', 'pure_loop', 'run_graph', 'target_runs']

SCHED_ENV = 'CRANE_SCHED_PRIORITY'   # = crane_ros.nodes.sched.SCHED_PRIORITY_ENV


def run_graph(mode: str, seconds: float, tmp: Path, scenario: str = 'paper_5_1_step',
              layout: str | None = None, extra: Sequence[str] = (),
              priority: int = 0, env_extra: dict[str, str] | None = None,
              cpu_tail_s: float = 0.0) -> dict[str, Any]:
    """One ``crane-sil run`` (recording on, no analysis) with /proc sampling; bag statistics.

    ``env_extra`` is added to the launcher's environment (e.g. ``PYTHONPATH`` of another code
    version, ``CRANE_LOCAL_DELIVERY=0``). The CPU window ends ``cpu_tail_s`` before the last
    recorded state (a process that stops first, e.g. a controller of its own, then still has
    a figure).
    """
    tmp.mkdir(parents=True, exist_ok=True)
    out_dir = tmp / f'graph_{mode}'
    argv = [str(Path(sys.executable).parent / 'crane-sil'), 'run', scenario, '--mode', mode,
            '--duration', str(seconds), '--no-analysis', '--out', str(out_dir),
            '--progress', 'plain', *extra]
    if layout:
        argv += ['--layout', layout]
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    if priority:
        env[SCHED_ENV] = str(priority)
    env.update(env_extra or {})
    log = open(tmp / f'graph_{mode}.log', 'wb')  # noqa: SIM115  (closed after the run)
    t_start = time.time()
    proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    sampler = ProcSampler(lambda: [proc.pid, *launcher_children(proc.pid)]).start()
    try:
        code = proc.wait(timeout=seconds * 20 + 180)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    finally:
        sampler.stop()
        log.close()
    runs = sorted(out_dir.glob('*/'))
    if not runs or not (runs[-1] / 'bag' / 'metadata.yaml').is_file():
        raise RuntimeError(f'crane-sil run failed ({code}): '
                           + (tmp / f'graph_{mode}.log').read_text(errors='replace')[-2000:])
    stats = bag_stats(runs[-1] / 'bag')
    stats['exit_code'] = code
    t0, t1 = stats['window']
    stats['procs'] = sampler.window(t0, t1 - cpu_tail_s)
    stats['plant'] = plant_counters(runs[-1])
    stats['run_dir'] = str(runs[-1])
    stats['total_wall_s'] = time.time() - t_start
    return stats


def pure_loop(seconds: float) -> dict[str, Any]:
    """The plant + AFBHSMC controller + fuzzy tuner loop without ROS (steps/s): the step kernel
    (:class:`crane_ros.control.closed_loop.ClosedLoop`) that the nodes run, through
    ``simulate``."""
    from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner
    from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

    sp = [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})]
    out = {}
    for name, kw in (('plant + afbhsmc + tuner', {'tuner': FuzzyTuner(FuzzyParams())}),
                     ('plant + afbhsmc', {})):
        ctl = make_controller('afbhsmc')
        t0 = time.perf_counter()
        res = simulate(ctl, paper_initial_state(), seconds, setpoints=sp, **kw)
        dt = time.perf_counter() - t0
        out[name] = len(res.t) / dt
    return out


def compare_runs(args: argparse.Namespace, tmp: Path) -> tuple[dict[str, Any], str]:
    """Before/after in one run: lock-step (pure loop, before, after, echo graph in turn, per
    repeat) and real time (before, after). ``args.base`` is a checkout of the old code (run
    with ``PYTHONPATH``); without it "before" is this code with local delivery off."""
    before_env = ({'PYTHONPATH': str(args.base)} if args.base else
                  {'CRANE_LOCAL_DELIVERY': '0'})
    after = args.after_layout or None
    reps = []
    for i in range(max(args.repeat, 1)):
        pure = pure_loop(min(args.lockstep_seconds, 5.0))['plant + afbhsmc + tuner']
        b = run_graph('lockstep', args.lockstep_seconds, tmp / f'b{i}', args.scenario,
                      layout=BEFORE_LAYOUT, env_extra=before_env)
        a = run_graph('lockstep', args.lockstep_seconds, tmp / f'a{i}', args.scenario,
                      layout=after)
        e = run_echo(args.lockstep_seconds, tmp / f'e{i}', DEFAULT_LAYOUT)
        reps.append({'pure': pure, 'before': b, 'after': a, 'echo': e})
    rt = {}
    if not args.skip_realtime:
        rt['before'] = run_graph('realtime', args.realtime_seconds, tmp / 'rtb', args.scenario,
                                 layout=BEFORE_LAYOUT, env_extra=before_env)
        rt['after'] = run_graph('realtime', args.realtime_seconds, tmp / 'rta', args.scenario,
                                layout=after)
    return {'lockstep': reps, 'realtime': rt}, compare_table(reps, rt, args)


def _pure_rate(seconds: float) -> dict[str, float]:
    return {'rate': pure_loop(seconds)['plant + afbhsmc + tuner']}


def _condition(args: argparse.Namespace, tmp: Path) -> dict[str, Any]:
    """One column of the target table: pure loop, echo, lock-step, real time, SIL."""
    res: dict[str, Any] = {'load': machine_load()}
    res['pure'] = _pure_rate(min(args.lockstep_seconds, 5.0))
    res['full'] = run_graph('lockstep', args.lockstep_seconds, tmp / 'ls', args.scenario)
    res['ratio'] = {'pct': 100.0 * res['full']['rate_hz'] / res['pure']['rate']}
    res['echo'] = run_echo(min(args.lockstep_seconds, 10.0), tmp / 'echo', DEFAULT_LAYOUT)
    res['wake'] = bare_wake(5.0)    # the machine's timer tail, just before the real-time run
    res['rt'] = run_graph('realtime', args.realtime_seconds, tmp / 'rt', args.scenario)
    res['sil'] = run_graph('realtime', args.realtime_seconds, tmp / 'sil', args.scenario,
                           layout=SIL_LAYOUT)
    # the SIL case's floor: the same DDS round trip with echo nodes, no maths
    if args.realtime_seconds >= FLOOR_MIN_SECONDS:
        res['floor'] = run_floor(min(args.realtime_seconds, 10.0), tmp=tmp / 'floor')
    return res


def target_runs(args: argparse.Namespace, tmp: Path) -> dict[str, dict[str, Any]]:
    """The target table's two columns in one invocation: quiet, then one busy core beside."""
    out = {'quiet': _condition(args, tmp / 'quiet')}
    with busy_core(1):
        out['busy'] = _condition(args, tmp / 'busy')
    return out
