"""Cost of one fuzzy-tuner step (all three outputs a, b, c): p50/p99, as a Markdown table.

Usage: ``python bench/bench_fuzzy.py [--n 20000]``. Compares the shipped scalar ``math``
implementation (:meth:`crane_ros.control.fuzzy.FuzzyTuner.step`) with a straightforward NumPy
version of eq (47) and with the vectorised :meth:`FuzzySystem.evaluate_array` per call.
Target: <= 30 us p50 (docs/performance.md, Targets).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner, RULES


def numpy_step(p: FuzzyParams, table: np.ndarray, e: np.ndarray, de: np.ndarray
               ) -> np.ndarray:
    """Straightforward NumPy eq (47) for the three axes (the 94 us reference)."""
    c = np.asarray(p.input_centres)
    k = 0.5 / p.input_sigma ** 2
    out = np.empty(3)
    for ax in range(3):
        mu = np.exp(-k * (e[ax] / p.error_scale[ax] - c) ** 2)
        nu = np.exp(-k * (de[ax] / p.rate_scale[ax] - c) ** 2)
        w = np.outer(nu, mu)
        out[ax] = p.lambda1[ax] * (w * table).sum() / w.sum()
    return out


def _time(fn, inputs, n: int) -> np.ndarray:
    times = np.empty(n)
    clock = time.perf_counter_ns
    for i in range(n):
        e, de = inputs[i % len(inputs)]
        t0 = clock()
        fn(e, de)
        times[i] = clock() - t0
    return times * 1e-3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--n', type=int, default=20000, help='calls per variant')
    args = ap.parse_args()
    p = FuzzyParams()
    tuner = FuzzyTuner(p)
    rng = np.random.default_rng(0)
    inputs = [(tuple(rng.normal(size=3)), tuple(rng.normal(size=3))) for _ in range(256)]
    arr_inputs = [(np.asarray(e), np.asarray(d)) for e, d in inputs]
    value = {'Z': p.output_centres[0], 'S': p.output_centres[1], 'B': p.output_centres[2]}
    table = np.array([[value[n] for n in row] for row in RULES])
    systems = tuner.systems

    def vectorised(e, de):
        return [s.evaluate_array(e[i], de[i]) for i, s in enumerate(systems)]

    rows = [
        ('FuzzyTuner.step (math, shipped)', _time(tuner.step, inputs, args.n)),
        ('NumPy eq (47), per axis', _time(lambda e, d: numpy_step(p, table, e, d),
                                          arr_inputs, max(args.n // 4, 100))),
        ('FuzzySystem.evaluate_array x3', _time(vectorised, arr_inputs,
                                                max(args.n // 4, 100))),
    ]
    print('| variant (3 outputs a, b, c) | p50 [us] | p99 [us] | calls |')
    print('|---|---|---|---|')
    for name, t in rows:
        print(f'| {name} | {np.percentile(t, 50):.1f} | {np.percentile(t, 99):.1f} | {len(t)} |')


if __name__ == '__main__':
    main()
