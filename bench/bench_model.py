#!/usr/bin/env python3
"""Benchmark of the crane model: cost per call (p50/p99, microseconds) as a Markdown table.

Compares the generated scalar fast path with the NumPy reference path (closed-form M, C, G and
``np.linalg.solve``). Target: one 1 ms RK4 ``step`` <= 100 us p50.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
import time

import numpy as np

from crane_ros.plant import model


def measure(fn: Callable[[], object], n: int, warmup: int = 200) -> tuple[float, float]:
    """Return (p50, p99) of ``n`` timed calls of ``fn`` in microseconds."""
    for _ in range(warmup):
        fn()
    clock = time.perf_counter_ns
    samples = np.empty(n)
    for i in range(n):
        t0 = clock()
        fn()
        samples[i] = clock() - t0
    return float(np.percentile(samples, 50)) / 1e3, float(np.percentile(samples, 99)) / 1e3


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the table."""
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('-n', type=int, default=5000, help='timed calls per row')
    args = ap.parse_args(argv)
    p = model.CraneParams()
    x = model.rest_state(psi=15.0, p=p)
    x[3:6] = (0.1, -0.05, 0.01)
    x[6:] = (0.5, 0.3, 0.2, 0.1, -0.1, 0.05)
    q, qd = x[:6], x[6:]
    u = (100.0, -50.0, model.holding_torque(q, p))
    rows = [
        ('mass_matrix (NumPy)', lambda: model.mass_matrix(q, p)),
        ('mass_matrix + coriolis_matrix + gravity_vector (NumPy)',
         lambda: (model.mass_matrix(q, p), model.coriolis_matrix(q, qd, p),
                  model.gravity_vector(q, p))),
        ('accelerations (fast, generated)', lambda: model.accelerations(q, qd, u, p)),
        ('accelerations_ref (NumPy reference)', lambda: model.accelerations_ref(q, qd, u, p)),
        ('step 1 ms RK4 (fast)', lambda: model.step(x, u, 1e-3, p)),
        ('step 1 ms RK4, f_ext (fast)', lambda: model.step(x, u, 1e-3, p, f_ext=(1., 2., 3.))),
        ('step 1 ms, 2 substeps (fast)', lambda: model.step(x, u, 1e-3, p, substeps=2)),
        ('step_ref 1 ms RK4 (NumPy reference)', lambda: model.step_ref(x, u, 1e-3, p)),
        ('check_state', lambda: model.check_state(x, p)),
    ]
    print('| function | p50 [us] | p99 [us] |')
    print('|---|---:|---:|')
    for name, fn in rows:
        n = args.n if 'ref' not in name else max(500, args.n // 5)
        p50, p99 = measure(fn, n)
        print(f'| {name} | {p50:.1f} | {p99:.1f} |')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
