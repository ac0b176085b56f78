#!/usr/bin/env python3
"""Controller step cost: p50/p99 per call of the control laws and the full pipeline.

Prints a Markdown table. Each case replays the states of a pure closed-loop 5.1 run (tuned
BHSMC, 4 s), so the timings include realistic branches (saturation, moving reference).
``reference_law`` is the straightforward NumPy construction of the paper's terms (the
baseline the fast scalar law is measured against).
"""

from __future__ import annotations

import argparse
import platform
import time

import numpy as np

from crane_ros.control.bhsmc import Bhsmc, reference_law, TUNED_GAINS
from crane_ros.control.lqr import Lqr, LqrParams
from crane_ros.control.pipeline import Controller, ControllerConfig
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
from crane_ros.plant.model import CraneParams


def _timeit(fn, n: int) -> tuple[float, float]:
    ts = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn(i)
        ts[i] = clock() - t0
    return float(np.percentile(ts, 50) / 1e3), float(np.percentile(ts, 99) / 1e3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('-n', type=int, default=4000, help='calls per case')
    args = parser.parse_args(argv)
    crane = CraneParams()
    run = simulate(make_controller('bhsmc'), paper_initial_state(), 4.0,
                   setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})])
    xs, rp, rv = run.x, run.ref_pos, run.ref_vel
    ra = np.gradient(rv, run.t, axis=0)
    m = len(xs)
    n = args.n
    rows = []

    law = Bhsmc(TUNED_GAINS, crane)
    law.reset(xs[0], rp[0], rv[0])
    xl = [x.tolist() for x in xs]
    rpl, rvl, ral = rp.tolist(), rv.tolist(), ra.tolist()
    rows.append(('Bhsmc.step (scalar math, LDL^T)', *_timeit(
        lambda i: law.step(xl[i % m], rpl[i % m], rvl[i % m], ral[i % m]), n)))
    lam = list(TUNED_GAINS.lambda1)
    rows.append(('Bhsmc.step with lambda1 (afbhsmc)', *_timeit(
        lambda i: law.step(xl[i % m], rpl[i % m], rvl[i % m], ral[i % m], lam), n)))
    iz, ix = [0.0] * 6, [0.0] * 6
    rows.append(('reference_law (NumPy, term by term)', *_timeit(
        lambda i: reference_law(TUNED_GAINS, crane, xs[i % m], iz, ix, rp[i % m], rv[i % m],
                                ra[i % m]), n // 4)))
    lqr = Lqr(LqrParams(), crane)
    rows.append(('Lqr.step (scheduled gain)', *_timeit(
        lambda i: lqr.step(xl[i % m], rpl[i % m], rvl[i % m], ral[i % m]), n)))
    for ctype in ('bhsmc', 'afbhsmc', 'lqr'):
        ctl = Controller(ControllerConfig(controller_type=ctype), TUNED_GAINS, crane)
        ctl.push_setpoint(0, {0: 10.0, 1: 10.0, 2: 15.0})
        lam1 = lam if ctype == 'afbhsmc' else None
        rows.append((f'Controller.step ({ctype}: reference + law)', *_timeit(
            lambda i, c=ctl, la=lam1: c.step(i * 1_000_000, xl[i % m], la), n)))

    print(f'Controller step cost ({platform.python_implementation()} '
          f'{platform.python_version()}, {platform.machine()}, n={n}; target p50 <= 150 us)\n')
    print('| case | p50 [us] | p99 [us] |')
    print('|---|---:|---:|')
    for name, p50, p99 in rows:
        print(f'| {name} | {p50:.1f} | {p99:.1f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
