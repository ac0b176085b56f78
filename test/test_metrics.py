"""Metrics on synthetic signals with known answers."""

from __future__ import annotations

import math
import re

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from scipy.optimize import brentq

from crane_ros import metrics as M
from crane_ros.bag.arrays import BagData, TopicData
from crane_ros.contract import names
from crane_ros.parameters.fields import ParameterError


def second_order(t, zeta, wn):
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2), 0 < zeta < 1."""
    wd = wn * math.sqrt(1 - zeta ** 2)
    return 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t)
                                         + zeta / math.sqrt(1 - zeta ** 2) * np.sin(wd * t))


def exact_settling(zeta, wn, band=0.02, t_end=60.0):
    """Last instant |y - 1| = band, found on the closed form (fine bracket + brentq)."""
    t = np.linspace(0, t_end, 2_000_001)
    e = np.abs(second_order(t, zeta, wn) - 1) - band
    i = np.flatnonzero(e > 0)[-1]
    return brentq(lambda s: abs(second_order(s, zeta, wn) - 1) - band, t[i], t[i + 1])


def exact_crossing(level, zeta, wn):
    t = np.linspace(0, 20, 200_001)
    i = np.flatnonzero(second_order(t, zeta, wn) >= level)[0]
    return brentq(lambda s: second_order(s, zeta, wn) - level, t[i - 1], t[i])


CASES = [  # zeta, wn [rad/s], amplitude, offset
    (0.3, 2.0, 1.0, 0.0),
    (0.5, 1.0, 5.0, 2.0),
    (0.7, 3.0, -2.0, 1.0),
    (0.15, 1.5, 0.5, -3.0),
]


@pytest.mark.parametrize('zeta,wn,amp,y0', CASES)
def test_second_order_step(zeta, wn, amp, y0):
    t = np.arange(0, 40, 1e-3)
    y = y0 + amp * second_order(t, zeta, wn)
    m = M.step_metrics(t, y, y0 + amp)
    os_exact = 100 * math.exp(-math.pi * zeta / math.sqrt(1 - zeta ** 2))
    assert m.overshoot_pct == pytest.approx(os_exact, rel=1e-4, abs=1e-4)
    assert m.peak_time == pytest.approx(math.pi / (wn * math.sqrt(1 - zeta ** 2)), abs=1e-3)
    ts = exact_settling(zeta, wn)
    assert m.settling_time == pytest.approx(ts, abs=1e-3)
    # the classical envelope bound holds
    assert m.settling_time <= -math.log(0.02 * math.sqrt(1 - zeta ** 2)) / (zeta * wn) + 1e-3
    tr = exact_crossing(0.9, zeta, wn) - exact_crossing(0.1, zeta, wn)
    assert m.rise_time == pytest.approx(tr, abs=1e-4)
    assert m.steady_state_error == pytest.approx(0.0, abs=1e-3 * abs(amp))


def test_first_order_settling_is_ln50_tau():
    tau = 0.8
    t = np.arange(0, 20, 1e-3)
    y = 1 - np.exp(-t / tau)
    m = M.step_metrics(t, y, 1.0)
    assert m.settling_time == pytest.approx(tau * math.log(50), abs=1e-4)
    assert m.overshoot_pct == 0.0
    assert m.rise_time == pytest.approx(tau * math.log(9), abs=1e-4)
    band5 = M.step_metrics(t, y, 1.0, config=M.MetricsConfig(band=0.05))
    assert band5.settling_time == pytest.approx(tau * math.log(20), abs=1e-4)


def test_step_start_and_steady_state_error():
    t = np.arange(0, 30, 1e-3)
    y = np.where(t < 5, 1.0, 1.0 + 2 * (1 - np.exp(-(t - 5) / 0.5)) * 0.99)
    m = M.step_metrics(t, y, 3.0, t_start=5.0)
    assert m.initial == 1.0 and m.t_start == 5.0
    assert m.steady_state_error == pytest.approx(0.02, abs=1e-6)
    assert m.settled_at == pytest.approx(5.0 + m.settling_time)


def test_unsettled_and_no_step():
    t = np.arange(0, 5, 1e-3)
    m = M.step_metrics(t, np.sin(3 * t), 1.0)
    assert math.isnan(m.settling_time)
    flat = M.step_metrics(t, np.full_like(t, 2.0), 2.0)
    assert math.isnan(flat.overshoot_pct) and flat.steady_state_error == 0.0


@settings(max_examples=40, deadline=None)
@given(zeta=st.floats(0.1, 0.9), amp=st.floats(-10, 10).filter(lambda a: abs(a) > 1e-2),
       y0=st.floats(-10, 10))
def test_metrics_invariant_under_affine_maps(zeta, amp, y0):
    t = np.arange(0, 30, 2e-3)
    base = M.step_metrics(t, second_order(t, zeta, 2.0), 1.0)
    m = M.step_metrics(t, y0 + amp * second_order(t, zeta, 2.0), y0 + amp)
    assert m.overshoot_pct == pytest.approx(base.overshoot_pct, rel=1e-6, abs=1e-6)
    assert m.settling_time == pytest.approx(base.settling_time, abs=1e-6)
    assert m.rise_time == pytest.approx(base.rise_time, abs=1e-6)
    assert m.overshoot_pct >= 0


@pytest.mark.parametrize('kw', [{'band': 0.0}, {'rise_low': 0.9, 'rise_high': 0.1},
                                {'final_window': -1.0}])
def test_config_validation(kw):
    with pytest.raises(ParameterError):
        M.MetricsConfig(**kw)


def test_abs_stats_tv_manhattan():
    x = np.array([[1.0, -2.0], [-3.0, 2.0], [1.0, 2.0]])
    mx, rms = M.abs_stats(x)
    assert list(mx) == [3.0, 2.0]
    assert rms == pytest.approx([math.sqrt(11 / 3), 2.0])
    assert list(M.total_variation(x)) == [8.0, 4.0]
    rows = np.arange(18, dtype=float).reshape(2, 9) - 4
    norms = M.manhattan_norms(rows)
    assert norms['s1'][0] == 4 + 3 + 2 and norms['s2'][0] == 1 + 0 + 1 and norms['S'][0] == 9
    with pytest.raises(ValueError):
        M.manhattan_norms(np.zeros((2, 6)))


def test_command_timing():
    ss = np.arange(10) * 1_000_000
    sl = 10**18 + np.arange(10) * 1_000_000
    # commands: state 3 missing, state 5 answered after state 6 arrived, state 9 (last) unjudged
    cs = np.array([0, 1, 2, 4, 5, 6, 7, 8]) * 1_000_000
    cl = sl[[0, 1, 2, 4, 5, 6, 7, 8]] + 200_000
    cl[4] = sl[6] + 1
    tm = M.command_timing(ss, sl, cs, cl)
    assert (tm.states, tm.answered, tm.late, tm.missed) == (10, 8, 1, 1)
    assert tm.max_latency_ms == pytest.approx(1.0 + 1e-6)
    none = M.command_timing(ss, sl, np.zeros(0, np.int64), np.zeros(0, np.int64))
    assert none.missed == 9 and none.late == 0


def test_deviation_and_targets():
    sa = np.arange(5)
    xa = np.array([[0.0], [1.0], [2.0], [3.0], [4.0]])
    mx, rms, n = M.deviation(sa, xa, sa[1:], xa[1:] + np.array([[0.0], [1.0], [0.0], [-2.0]]))
    assert n == 4 and mx[0] == 2.0 and rms[0] == pytest.approx(math.sqrt(5 / 4))
    pos = np.array([[1.0, np.nan, np.nan], [np.nan, 2.0, np.nan], [3.0, np.nan, np.nan]])
    target, when = M.targets_from_setpoints(np.array([10, 20, 30]), pos)
    assert target[:2].tolist() == [3.0, 2.0] and math.isnan(target[2])
    assert when.tolist() == [30, 20, -1]


def _js(topic, jn, stamps, pos, vel=None, eff=None):
    n = len(stamps)
    nan = np.full((n, len(jn)), np.nan)
    return TopicData(topic, 'sensor_msgs/msg/JointState', stamps + 5000, stamps, tuple(jn),
                     {'position': pos if pos is not None else nan,
                      'velocity': vel if vel is not None else nan,
                      'effort': eff if eff is not None else nan})


def synthetic_bag(zeta=0.5, wn=2.0, steps=(1.0, 2.0, 0.5), dt=1e-3, T=20.0, t_sp=1.0):
    t = np.arange(0, T, dt)
    stamps = (t * 1e9).astype(np.int64)
    resp = np.where(t[:, None] >= t_sp,
                    np.array(steps) * second_order(np.clip(t - t_sp, 0, None), zeta, wn)[:, None],
                    0.0)
    u = np.column_stack([np.sin(t), 2 * np.ones_like(t), -np.ones_like(t)])
    swing = np.column_stack([0.1 * np.exp(-t) * np.sin(5 * t), 0.02 * np.exp(-t),
                             0.001 * np.sin(t)])
    sp_stamp = np.array([int(t_sp * 1e9)])
    topics = {
        names.TOPIC_JOINT_STATES: _js(names.TOPIC_JOINT_STATES, names.ACTUATED_JOINTS,
                                      stamps, resp, eff=u),
        names.TOPIC_SWING_STATES: _js(names.TOPIC_SWING_STATES, names.SWING_JOINTS, stamps,
                                      swing),
        names.TOPIC_EFFORT_COMMAND: _js(names.TOPIC_EFFORT_COMMAND, names.ACTUATED_JOINTS,
                                        stamps, None, eff=u),
        names.TOPIC_SETPOINT: _js(names.TOPIC_SETPOINT, names.ACTUATED_JOINTS, sp_stamp,
                                  np.array([steps])),
        names.TOPIC_SURFACES: TopicData(names.TOPIC_SURFACES, 'std_msgs/msg/Float64MultiArray',
                                        stamps, stamps, ('surface', 'axis'),
                                        {'data': np.ones((len(t), 9))}),
        names.TOPIC_FAULT: TopicData(names.TOPIC_FAULT, 'std_msgs/msg/String',
                                     np.array([5]), np.array([5]), (),
                                     {'text': ['crane_plant: x: y']}),
    }
    return BagData(None, topics, 0, {}), t


def test_run_metrics_on_synthetic_bag():
    data, t = synthetic_bag()
    rm = M.run_metrics(data)
    ts = exact_settling(0.5, 2.0)
    for j, s in zip(names.ACTUATED_JOINTS, (1.0, 2.0, 0.5)):
        assert rm.step[j].target == s
        assert rm.step[j].t_start == pytest.approx(1.0)
        assert rm.step[j].settling_time == pytest.approx(ts, abs=2e-3)
        assert rm.step[j].overshoot_pct == pytest.approx(
            100 * math.exp(-math.pi * 0.5 / math.sqrt(0.75)), rel=1e-3)
    assert rm.swing_max['swing_x'] == pytest.approx(np.max(np.abs(
        0.1 * np.exp(-t) * np.sin(5 * t))), rel=1e-9)
    # the residual window starts residual_delay (1 s) after the slowest axis settled
    sel = t >= 1.0 + ts + M.MetricsConfig().residual_delay - 1e-3
    want = np.max(0.02 * np.exp(-t[sel]))
    assert rm.swing_residual['swing_y'] == pytest.approx(want, rel=1e-2)
    assert rm.delta_max == pytest.approx(0.001, rel=1e-3)
    assert rm.input_peak['bridge_y'] == 2.0 and rm.input_tv['bridge_y'] == 0.0
    assert rm.input_rms['drum_psi'] == 1.0
    assert rm.surfaces['S'] == pytest.approx(
        {'max': 3.0, 'mean': 3.0, 'final': 3.0, 'integral': 3.0 * t[-1]})
    assert rm.timing.late == 0 and rm.timing.missed == 0
    assert rm.faults == ['crane_plant: x: y']
    assert rm.states_missing == 0
    table = M.metric_table({'run': rm})
    assert '| trolley_x settling (2%) from the change | s |' in table
    assert '| trolley_x settling (2%) from the ramp end | s |' in table
    assert 'commands late' in table and 'recorder receive lag' not in table
    assert table.count('\n') == len(rm.rows()) + 1
    # no label carries a '|' (the terminal shows the table unrendered); one in a run's label
    # is escaped: every row keeps the header's cells
    assert all('|' not in k for k, _, _ in rm.rows())
    assert '| u bridge_y peak abs | N |' in table and '| S 1-norm max | - |' in table
    odd = M.metric_table({'a|b': rm})
    cells = [len(re.split(r'(?<!\\)\|', ln)) for ln in odd.splitlines()]
    assert set(cells) == {5}, odd
    assert r'a\|b' in odd.splitlines()[0]
    assert {k for k, _, _ in rm.rows() if '1-norm' in k} == {
        f'{s} 1-norm {q}' for s in rm.surfaces for q in ('max', 'mean', 'final')}


def test_run_deviation():
    a, _ = synthetic_bag()
    b, _ = synthetic_bag(steps=(1.0, 2.5, 0.5))
    dev = M.run_deviation(a, b)
    assert dev['trolley_x'] == (0.0, 0.0)
    assert dev['bridge_y'][0] == pytest.approx(0.5 * (1 + math.exp(
        -math.pi * 0.5 / math.sqrt(0.75))), rel=1e-3)


def test_targets_from_scenario_when_no_setpoint_recorded():
    data, _t = synthetic_bag(t_sp=1.0)
    del data.topics[names.TOPIC_SETPOINT]
    data.run_info = {'scenario': {'setpoints': [
        {'t': 0.0, 'trolley_x': 5.0}, {'t': 1.0, 'trolley_x': 1.0, 'bridge_y': 2.0},
        {'t': 1.0, 'drum_psi': 'bad'}]}}
    rm = M.run_metrics(data)
    assert rm.step['trolley_x'].target == 1.0 and rm.step['trolley_x'].t_start == 1.0
    assert rm.step['bridge_y'].settling_time == pytest.approx(exact_settling(0.5, 2.0), abs=2e-3)
    assert math.isnan(rm.step['drum_psi'].target)


def test_table_takes_the_union_of_rows():
    data, _ = synthetic_bag()
    full = M.run_metrics(data)
    empty = M.run_metrics(BagData(None, {}, 0, {}))
    table = M.metric_table({'empty': empty, 'full': full})
    line = next(ln for ln in table.splitlines() if ln.startswith('| trolley_x overshoot'))
    assert line.split('|')[3].strip() == '-' and line.split('|')[4].strip() != '-'


@pytest.mark.parametrize('stamps_ms, want', [
    ([], (0, 0)), ([3], (0, 0)), ([0, 1, 2], (0, 0)), ([0, 2], (1, 1)),
    ([0, 1, 5, 6, 9], (5, 2)), ([2, 0, 1, 1], (0, 0)),      # order and duplicates ignored
])
def test_missing_samples(stamps_ms, want):
    assert M.missing_samples(np.array(stamps_ms, dtype=np.int64) * 1_000_000) == want


@settings(max_examples=100, deadline=None)
@given(st.sets(st.integers(min_value=1, max_value=498), max_size=200))
def test_missing_samples_counts_every_dropped_inner_state(dropped):
    grid = np.arange(500, dtype=np.int64) * 1_000_000 + 123
    kept = np.array([s for k, s in enumerate(grid) if k not in dropped], dtype=np.int64)
    missing, gaps = M.missing_samples(kept)
    assert missing == len(dropped)
    runs = sum(1 for k in dropped if k - 1 not in dropped)
    assert gaps == runs


def test_run_metrics_reports_missing_states():
    data, _ = synthetic_bag()
    js = data.topics[names.TOPIC_JOINT_STATES]
    keep = np.ones(len(js.stamp), dtype=bool)
    keep[100:130] = False
    keep[400] = False
    data.topics[names.TOPIC_JOINT_STATES] = TopicData(
        js.topic, js.msgtype, js.log_time[keep], js.stamp[keep], js.names,
        {k: v[keep] for k, v in js.fields.items()})
    rm = M.run_metrics(data)
    assert rm.states_missing == 31
    assert ('states missing (gaps)', '-', 31) in rm.rows()


def _with_reference(data, t, changes):
    """Add /crane/reference: a linear ramp of 2 s to each (t_change, targets) (x, y, psi)."""
    stamps = (t * 1e9).astype(np.int64)
    ref = np.zeros((len(t), 3))
    prev = np.zeros(3)
    for k, (tc, tgt) in enumerate(changes):
        t_end = changes[k + 1][0] if k + 1 < len(changes) else np.inf
        sel = (t >= tc) & (t < t_end)
        frac = np.clip((t[sel] - tc) / 2.0, 0.0, 1.0)[:, None]
        ref[sel] = prev + frac * (np.array(tgt) - prev)
        prev = np.array(tgt, dtype=float)
    data.topics[names.TOPIC_REFERENCE] = _js(names.TOPIC_REFERENCE, names.ACTUATED_JOINTS,
                                             stamps, ref)


def test_steps_per_setpoint_change_from_the_target_topic():
    # two changes on every axis: targets (1, 2, 0.5) at 1 s, then (3, 2, 1.5) at 11 s (y
    # unchanged: one step only); the response follows the target exactly once the ramp ends
    t = np.arange(0, 20, 1e-3)
    stamps = (t * 1e9).astype(np.int64)
    first, second = np.array([1.0, 2.0, 0.5]), np.array([3.0, 2.0, 1.5])
    y = np.where(t[:, None] < 1.0, 0.0,
                 np.where(t[:, None] < 11.0,
                          first * np.clip((t[:, None] - 1.0) / 3.0, 0, 1),
                          first + (second - first) * np.clip((t[:, None] - 11.0) / 3.0, 0, 1)))
    topics = {
        names.TOPIC_JOINT_STATES: _js(names.TOPIC_JOINT_STATES, names.ACTUATED_JOINTS,
                                      stamps, y),
        # the controller's answers: hold at 0 (stamp of the first state), then the two
        names.TOPIC_TARGET: _js(names.TOPIC_TARGET, names.ACTUATED_JOINTS,
                                np.array([0, 1_000_000_000, 11_000_000_000]),
                                np.array([[0.0, 0.0, 0.0], first, second])),
        # a setpoint the controller did not accept must not count: only /crane/target does
        names.TOPIC_SETPOINT: _js(names.TOPIC_SETPOINT, names.ACTUATED_JOINTS,
                                  np.array([5_000_000_000]), np.array([[99.0, 99.0, 99.0]])),
    }
    data = BagData(None, topics, 0, {})
    _with_reference(data, t, [(1.0, first), (11.0, second)])
    rm = M.run_metrics(data)
    assert rm.target_source == names.TOPIC_TARGET
    x_steps = [m for m in rm.steps['trolley_x'] if math.isfinite(m.overshoot_pct)]
    assert [m.target for m in x_steps] == [1.0, 3.0]
    assert [m.t_start for m in x_steps] == pytest.approx([1.0, 11.0])
    for m in x_steps:
        assert m.ramp_end == pytest.approx(2.0, abs=2e-3)          # the reference ramp
        assert m.rise_time == pytest.approx(0.8 * 3.0, abs=2e-3)    # 10 % -> 90 % of 3 s
        # enters the 2 % band at 0.98 * 3 s after the change
        assert m.settling_time == pytest.approx(0.98 * 3.0, abs=2e-3)
        assert m.settling_after_ramp == pytest.approx(0.98 * 3.0 - 2.0, abs=3e-3)
    assert len([m for m in rm.steps['bridge_y'] if math.isfinite(m.overshoot_pct)]) == 1
    assert rm.step['trolley_x'].target == 3.0
    rows = {k: v for k, _, v in rm.rows()}
    assert rows['trolley_x #2 change at'] == pytest.approx(11.0)
    assert rows['trolley_x #1 settling (2%) from the change'] == pytest.approx(2.94, abs=2e-3)
    assert rows['trolley_x #2 settling (2%) from the ramp end'] == pytest.approx(0.94, abs=3e-3)
    assert 'bridge_y settling (2%) from the change' in rows      # one change: no number


def test_targets_from_the_setpoint_topic_merge_partial_setpoints():
    data, _ = synthetic_bag()
    sp = data.topics[names.TOPIC_SETPOINT]
    data.topics[names.TOPIC_SETPOINT] = _js(
        names.TOPIC_SETPOINT, names.ACTUATED_JOINTS, np.array([0, 1_000_000_000]),
        np.array([[0.0, np.nan, np.nan], sp.fields['position'][0]]))
    stamps, _targets, source = M.target_changes(data)
    assert source == names.TOPIC_SETPOINT and list(stamps) == [0, 1_000_000_000]
    rm = M.run_metrics(data)
    assert rm.step['bridge_y'].target == 2.0 and rm.step['bridge_y'].t_start == 1.0


@pytest.mark.parametrize('thx, thy', [(0.0, 0.0), (0.1, 0.0), (0.0, -0.2), (0.1, 0.1),
                                      (0.3, -0.2)])
def test_spatial_swing_is_the_cable_angle_from_the_vertical(thx, thy):
    from crane_ros.plant.model import CraneParams, payload_position
    p = CraneParams()
    q = [0.0, 0.0, 10.0, thx, thy, 0.0]
    # cable direction from the trolley end: the payload position for two cable lengths
    a = payload_position(q, p)
    b = payload_position([0.0, 0.0, 20.0, thx, thy, 0.0], p)
    d = (b - a) / np.linalg.norm(b - a)
    want = math.acos(abs(d[2]))
    assert M.spatial_swing(np.array([thx]), np.array([thy]))[0] == pytest.approx(want, abs=1e-9)
    assert M.spatial_swing(np.array([thx]), np.array([thy]))[0] == pytest.approx(
        math.hypot(thx, thy), rel=0.02)


def test_spatial_swing_row_beside_the_axes():
    data, t = synthetic_bag()
    rm = M.run_metrics(data)
    thx = 0.1 * np.exp(-t) * np.sin(5 * t)
    thy = 0.02 * np.exp(-t)
    assert rm.swing_max['swing (spatial)'] == pytest.approx(
        np.max(M.spatial_swing(thx, thy)), rel=1e-9)
    assert rm.swing_max['swing (spatial)'] >= rm.swing_max['swing_x']
    keys = [k for k, _, _ in rm.rows()]
    assert keys.index('swing (spatial) max abs angle') == keys.index('swing_y max abs angle') + 1


@pytest.mark.parametrize('run_info, lockstep', [
    ({'mode': 'lockstep'}, True), ({'scenario': {'mode': 'lockstep'}}, True),
    ({'mode': 'realtime'}, False), ({}, False)])
def test_lockstep_reports_no_late_commands(run_info, lockstep):
    data, _ = synthetic_bag()
    data.run_info = run_info
    rm = M.run_metrics(data)
    keys = [k for k, _, _ in rm.rows()]
    assert rm.lockstep is lockstep
    assert ('commands late' in keys) is not lockstep
    assert ('command latency p99' in keys) is not lockstep
    assert ('recorder receive lag p99 (command after state)' in keys) is lockstep
    assert 'states recorded' in keys
