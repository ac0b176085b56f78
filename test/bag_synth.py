"""Synthetic crane bags (no ROS): known signals on every contract topic, written by BagWriter.

Used by the bag/analysis tests and ``bench/bench_analysis.py``. Actuated axes follow a
second-order step response (``zeta``, ``wn``) to the setpoint given at ``t_setpoint``; swing
angles are damped oscillations; surfaces are the tracking errors; commands answer each state
``cmd_delay_ns`` after it, except the states listed in ``late`` (answered after the next state)
and ``missed`` (never answered).
"""

from __future__ import annotations

from collections.abc import Iterable
import math
from pathlib import Path

import numpy as np

from crane_ros.bag.recording import contract_qos
from crane_ros.bag.writer import BagWriter
from crane_ros.contract import cdr, names

T0_NS = 1_700_000_000 * 10**9  # wall-clock epoch of the synthetic log times
SETPOINT = (2.0, 1.5, 0.8)


def step2(t: np.ndarray, zeta: float, wn: float) -> np.ndarray:
    """Unit step response of a second-order system (0 for t < 0)."""
    wd = wn * math.sqrt(1 - zeta ** 2)
    tt = np.clip(t, 0, None)
    y = 1 - np.exp(-zeta * wn * tt) * (np.cos(wd * tt)
                                       + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * tt))
    return np.where(t >= 0, y, 0.0)


def signals(seconds: float, rate: float = 1000.0, zeta: float = 0.6, wn: float = 1.5,
            t_setpoint: float = 0.5, disturbance: float = 0.0) -> dict[str, np.ndarray]:
    """The synthetic signals on a time grid (``t`` [s] from the first state)."""
    n = round(seconds * rate)
    t = np.arange(n) / rate
    sp = np.array(SETPOINT)
    pos = step2(t - t_setpoint, zeta, wn)[:, None] * sp
    if disturbance:
        pos[:, 1] += disturbance * np.exp(-np.clip(t - seconds / 2, 0, None)) * (
            t >= seconds / 2)
    vel = np.gradient(pos, t, axis=0) if n > 1 else np.zeros_like(pos)
    ref = (1 - np.exp(-np.clip(t - t_setpoint, 0, None) / 0.5))[:, None] * sp
    thx = 0.05 * np.exp(-0.3 * t) * np.sin(2.0 * t)
    thy = 0.03 * np.exp(-0.3 * t) * np.sin(2.1 * t)
    delta = 0.002 * np.exp(-0.5 * t) * np.sin(7.7 * t)
    swing = np.column_stack([thx, thy, delta])
    u = np.column_stack([1000 * np.sign(np.sin(40 * t)) * np.exp(-t), 800 * np.cos(t),
                         -15000 + 100 * np.sin(3 * t)])
    s1 = pos - ref
    s2 = vel
    surf = np.concatenate([s1, s2, s1 + s2], axis=1)
    return {'t': t, 'pos': pos, 'vel': vel, 'ref': ref, 'swing': swing, 'u': u, 'surf': surf,
            'sp': sp}


def write_synthetic_bag(bag: Path, seconds: float = 5.0, *, rate: float = 1000.0,
                        zeta: float = 0.6, wn: float = 1.5, t_setpoint: float = 0.5,
                        compression: str = 'zstd', late: Iterable[int] = (),
                        missed: Iterable[int] = (), disturbance: float = 0.0,
                        cmd_delay_ns: int = 300_000, run_info: dict | None = None,
                        close: bool = True) -> BagWriter:
    """Write a synthetic run; returns the (closed unless ``close=False``) writer."""
    s = signals(seconds, rate, zeta, wn, t_setpoint, disturbance)
    late, missed = set(late), set(missed)
    w = BagWriter(bag, compression=compression, run_info=run_info or {
        'scenario': {'name': 'synthetic', 'zeta': zeta, 'wn': wn}})
    for topic, msgtype in names.TOPIC_TYPES.items():
        w.add_topic(topic, msgtype, contract_qos(topic))
    period = round(1e9 / rate)
    act, sw = names.ACTUATED_JOINTS, names.SWING_JOINTS
    dims = [('surface', 3, 9), ('axis', 3, 3)]
    sp_k = round(t_setpoint * rate)
    w.write(names.TOPIC_SETPOINT, cdr.joint_state(sp_k * period, act, list(s['sp'])),
            T0_NS)
    if disturbance:
        k_d = len(s['t']) // 2
        w.write(names.TOPIC_DISTURBANCE, cdr.joint_state(k_d * period, act, (), (),
                                                         [0.0, 500.0, 0.0]), T0_NS + 1)
    pending: list[tuple[int, bytes]] = []
    for k in range(len(s['t'])):
        stamp = k * period
        log = T0_NS + 1000 + stamp
        for due, data in [p for p in pending if p[0] <= log]:
            w.write(names.TOPIC_EFFORT_COMMAND, data, due)
        pending = [p for p in pending if p[0] > log]
        w.write(names.TOPIC_CLOCK, cdr.clock(stamp), log)
        w.write(names.TOPIC_JOINT_STATES, cdr.joint_state(
            stamp, act, s['pos'][k], s['vel'][k], s['u'][k]), log + 10)
        w.write(names.TOPIC_SWING_STATES, cdr.joint_state(
            stamp, sw, s['swing'][k], np.zeros(3)), log + 20)
        w.write(names.TOPIC_PAYLOAD, cdr.point_stamped(stamp, (s['pos'][k, 0], s['pos'][k, 1],
                                                               10.0)), log + 30)
        w.write(names.TOPIC_LAMBDA1, cdr.vector3_stamped(stamp, (1.0, 2.0, 3.0)), log + 40)
        w.write(names.TOPIC_REFERENCE, cdr.joint_state(stamp, act, s['ref'][k], np.zeros(3)),
                log + 50)
        w.write(names.TOPIC_SURFACES, cdr.float64_multi_array(s['surf'][k], dims), log + 60)
        if k in missed:
            continue
        cmd = cdr.joint_state(stamp, act, (), (), s['u'][k])
        due = log + cmd_delay_ns + (period + 10_000 if k in late else 0)
        pending.append((due, cmd))
    for due, data in pending:
        w.write(names.TOPIC_EFFORT_COMMAND, data, due)
    w.write(names.TOPIC_FAULT, cdr.string('crane_plant: test: synthetic fault'),
            T0_NS + 2000 + len(s['t']) * period)
    if close:
        w.close()
    return w
