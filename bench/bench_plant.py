#!/usr/bin/env python3
"""Plant benchmark: step cost (model fast path vs NumPy reference vs full PlantSim step) and
the publish rate ``crane_plant`` achieves in real-time mode (received by a subscriber in
another process). Prints Markdown tables.

Usage: ``python bench/bench_plant.py [--seconds 10]``
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

from _util import isolated_env, pct_row, table, time_calls
import numpy as np

from crane_ros.plant import model
from crane_ros.plant.simulator import PlantConfig, PlantSim


def component_costs() -> str:
    p = model.CraneParams()
    x = model.rest_state(psi=10.0, p=p)
    x[3] = 0.05
    u = np.array([500.0, -300.0, model.holding_torque(x[:6], p)])
    sim = PlantSim(p, PlantConfig(initial_state=tuple(x[:6])))
    sim.set_command(0, u)
    rows = [
        pct_row('model.step (fast path, RK4 1 ms)', time_calls(lambda: model.step(x, u, 1e-3, p))),
        pct_row('model.step_ref (NumPy reference)',
                time_calls(lambda: model.step_ref(x, u, 1e-3, p), n=1000)),
        pct_row('PlantSim.advance (step + checks)', time_calls(sim.advance)),
    ]
    return table(['plant step', 'p50 us', 'p99 us', 'max us'], rows)


def realtime_rate(seconds: float) -> str:
    env = isolated_env()
    probe = r"""
import sys, time, numpy as np, rclpy
from rclpy.experimental import EventsExecutor
from sensor_msgs.msg import JointState
rclpy.init(); n = rclpy.create_node('bench_probe'); arr = []; st = []
def cb(m):
    arr.append(time.perf_counter()); st.append(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec)
n.create_subscription(JointState, '/crane/joint_states', cb, 100)
ex = EventsExecutor(); ex.add_node(n)
end = None
while rclpy.ok():
    ex.spin_once(timeout_sec=0.1)
    if arr and end is None: end = time.perf_counter() + float(sys.argv[1]) + 1.0
    if end and time.perf_counter() > end: break
a = np.array(arr); a = a[a > a[0] + 1.0]; s = np.array(st[-len(a):])
d = np.diff(a) * 1e3
print(f'{len(a) / (a[-1] - a[0]):.1f} {np.percentile(d, 50):.3f} {np.percentile(d, 99):.3f} '
      f'{d.max():.3f} {int(((np.diff(s) // 1_000_000) - 1).sum())}')
"""
    pr = subprocess.Popen([sys.executable, '-c', probe, str(seconds)], env=env,
                          stdout=subprocess.PIPE, text=True)
    plant = subprocess.Popen([sys.executable, '-m', 'crane_ros.nodes.plant_node', '--ros-args',
                              '-p', 'min_subscribers:=1', '-p',
                              'initial_state:=[0.0,0.0,10.0,0.0,0.0,0.0]'],
                             env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    out, _ = pr.communicate(timeout=seconds + 60)
    plant.send_signal(2)
    plant.wait(timeout=10)
    rate, p50, p99, mx, gaps = out.split()
    return table(['real-time plant (no controller)', 'rate Hz', 'period p50 ms', 'p99 ms',
                  'max ms', 'stamp gaps'],
                 [f'| crane_plant -> subscriber, {seconds:.0f} s | {rate} | {p50} | {p99} | '
                  f'{mx} | {gaps} |'])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--seconds', type=float, default=10.0)
    args = ap.parse_args()
    print(f'machine: {os.cpu_count()} cores; {time.strftime("%Y-%m-%d %H:%M")}\n')
    print(component_costs(), '\n')
    print(realtime_rate(args.seconds))


if __name__ == '__main__':
    main()
