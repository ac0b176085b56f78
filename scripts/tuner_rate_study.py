"""Effect of the fuzzy tuner's rate on control, in the pure loop (no ROS; docs/fuzzy.md).

For each scenario, AFBHSMC with the tuner answering every N-th state (N = 1: 1 kHz, 10:
100 Hz, 20: 50 Hz) and the lock-step rule of :mod:`crane_ros.tuner_rate` (the lambda1 of the
latest tick at least one tick old applies), against N = 1: settling time, overshoot,
maximum swing, peak input and the largest state difference to the 1 kHz run; plus the loop's
steps/s. ``python scripts/tuner_rate_study.py [--duration S]``.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from study_afbhsmc import _gains, _shipped_fuzzy

from crane_ros import simulate
from crane_ros.disturbance import effort_at, Pulse
from crane_ros.fuzzy import FuzzyTuner
from crane_ros.names import ACTUATED_JOINTS
from crane_ros.paths import scenario_file
from crane_ros.scenario import load_scenario
from crane_ros.tuner_rate import DT_NS, is_tick, lambda1_tick


def run(scenario: str, n: int, duration: float | None) -> tuple[simulate.SimResult, float]:
    sc = load_scenario(scenario_file(scenario))
    gains = _gains(sc.controller.gain_set)
    ctl = simulate.make_controller('afbhsmc', gains=gains, trajectory=sc.controller.trajectory)
    x0 = np.zeros(12)
    x0[:6] = sc.initial_state
    x0[6:] = sc.initial_velocity
    index = {j: i for i, j in enumerate(ACTUATED_JOINTS)}
    setpoints = [(s.t, {index[j]: v for j, v in s.targets}) for s in sc.setpoints]
    pulses = [Pulse(p.joint, p.start, p.width, p.amplitude) for p in sc.disturbance.pulses]
    dist = (lambda t: effort_at(pulses, t)) if pulses else None
    tuner = FuzzyTuner(_shipped_fuzzy(gains, {}))
    ticks: dict[int, tuple[float, float, float]] = {}

    def tuner_fn(k: int, x: np.ndarray, ref_pos: list) -> tuple[float, float, float]:
        if is_tick(k * DT_NS, n):
            _, ref_vel, _ = ctl.reference.sample(k * simulate.DT)
            ticks[k * DT_NS] = tuner.step_from_states(x[:3], x[6:9], ref_pos, ref_vel)
        tick = lambda1_tick((k + 1) * DT_NS, n)    # what applies at step k + 1
        return ticks[tick] if tick is not None else tuple(gains.lambda1)  # type: ignore

    t0 = time.perf_counter()
    res = simulate.simulate(ctl, x0, duration or sc.duration, setpoints=setpoints,
                            disturbance=dist, lambda1=tuner_fn)
    return res, len(res.t) / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--duration', type=float, default=None)
    ap.add_argument('--scenarios', nargs='+', default=['paper_5_1_step', 'paper_5_3_disturbed'])
    ap.add_argument('--rates', nargs='+', type=int, default=[1, 10, 20])
    a = ap.parse_args()
    print('| scenario | tuner | settling x/y/psi [s] | overshoot x/y/psi [%] | max swing [deg] '
          '| peak u [kN, kN, kN m] | max state diff to 1 kHz | steps/s |')
    print('|---|---|---|---|---|---|---|---|')
    for scenario in a.scenarios:
        sc = load_scenario(scenario_file(scenario))
        target = [sc.initial_state[i] for i in range(3)]
        for s in sc.setpoints:
            for j, v in s.targets:
                target[ACTUATED_JOINTS.index(j)] = v
        ref = None
        for n in a.rates:
            res, speed = run(scenario, n, a.duration)
            m = simulate.metrics(res, target, start=sc.initial_state[:3])
            if ref is None:
                ref = res
            k = min(len(ref.t), len(res.t))
            diff = float(np.max(np.abs(res.x[:k, :6] - ref.x[:k, :6])))
            fmt = '/'.join
            print(f'| {scenario} | {1000 // n} Hz (N={n}) | '
                  f'{fmt(f"{v:.2f}" for v in m["settling_time"])} | '
                  f'{fmt(f"{v:.2f}" for v in m["overshoot_pct"])} | '
                  f'{m["max_swing_deg"]:.3f} | '
                  f'{fmt(f"{v / 1e3:.2f}" for v in m["peak_u"])} | {diff:.2e} | '
                  f'{speed:.0f} |' + (f' fault: {res.fault}' if res.fault else ''), flush=True)


if __name__ == '__main__':
    main()
