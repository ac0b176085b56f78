"""The pure /diagnostics builders (crane_ros.contract.diagnostics) and the monitor's reading of
them."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st
import pytest

from crane_ros.contract import diagnostics as d


def _health(**kw) -> d.PlantHealth:
    base = dict(mode='realtime', started=True, steps=5000, rate=1000.0, commands=5000,
                late_commands=0, rejected_commands=0, holds=0, holding=False, fault=None,
                recorder_waits=0, late_disturbances=0, period_max_ms=1.2, t0_ns=17)
    base.update(kw)
    return d.PlantHealth(**base)


@pytest.mark.parametrize('kw, level, words', [
    ({}, d.OK, 'running, real-time factor 1.00'),
    ({'mode': 'lockstep', 'rate': 2100.0}, d.OK, 'running, 2100 steps/s'),
    ({'started': False, 'steps': 0, 'waiting_for': '2 of 4 subscriptions'}, d.OK,
     'waiting at the start gate: 2 of 4'),
    ({'holding': True}, d.WARN, 'safe hold'),
    ({'rate': 450.0}, d.WARN, 'behind real time: real-time factor 0.45'),
    ({'mode': 'lockstep', 'rate': 450.0}, d.OK, 'running'),
    ({'late_commands': 51}, d.WARN, 'late commands: 1.0 %'),
    ({'late_commands': 50}, d.OK, 'running'),
    ({'fault': 'cable_too_short: 0.09 m', 'holding': True}, d.ERROR, 'model fault: cable_too'),
])
def test_plant_status_level_and_message(kw, level, words):
    s = d.plant_status(_health(**kw))
    assert s.level == level and words in s.message, s
    assert s.name == d.PLANT_STATUS_NAME and s.name.startswith('crane_plant: ')
    assert s.hardware_id == d.HARDWARE_ID
    assert all(isinstance(k, str) and isinstance(v, str) for k, v in s.values)


@given(steps=st.integers(0, 10**9), commands=st.integers(0, 10**9),
       late=st.integers(0, 10**9), holds=st.integers(0, 1000),
       rate=st.one_of(st.floats(0, 1e6), st.just(math.nan)),
       started=st.booleans(), t0=st.integers(0, 2**62))
def test_parse_plant_reads_back_what_plant_status_wrote(steps, commands, late, holds, rate,
                                                      started, t0):
    s = d.plant_status(_health(steps=steps, commands=commands, late_commands=late,
                               holds=holds, rate=rate, started=started, t0_ns=t0))
    r = d.parse_plant(s.level, s.message, s.as_dict())
    assert (r.steps, r.commands, r.late_commands, r.holds, r.started, r.t0_ns) == (
        steps, commands, late, holds, started, t0)
    assert r.graph_time == pytest.approx(steps * 1e-3, abs=1e-3)
    assert r.level == s.level and r.fault is None
    assert (math.isnan(r.rate) and math.isnan(rate)) or r.rate == pytest.approx(rate, abs=0.1)


@pytest.mark.parametrize('values', [{}, {'steps': 'x', 'graph time [s]': 'nan?'},
                                    {'steps': '-', 'started': 'yes'}])
def test_parse_plant_of_malformed_values_reads_zero(values):
    r = d.parse_plant(1, 'odd', values)
    assert (r.steps, r.graph_time, r.started, r.commands) == (0, 0.0, False, 0)


def test_rate_window_measures_steps_per_second_over_the_window():
    w = d.RateWindow(window=1.0)
    assert math.isnan(w.add(10.0, 0))
    assert w.add(10.5, 500) == pytest.approx(1000.0)
    for i in range(1, 11):
        rate = w.add(10.5 + 0.2 * i, 500 + 40 * i)   # slowed to 200 steps/s
    assert rate == pytest.approx(200.0)


@pytest.mark.parametrize('kw, level', [
    ({'commands': 1000, 'nominal_fallbacks': 0, 'fault': None}, d.OK),
    ({'commands': 1000, 'nominal_fallbacks': 11, 'fault': None}, d.WARN),
    ({'commands': 1000, 'nominal_fallbacks': 11, 'fault': None, 'adaptive': False}, d.OK),
    ({'commands': 10, 'nominal_fallbacks': 0, 'fault': 'diverged'}, d.ERROR),
])
def test_controller_status(kw, level):
    args = dict(rejected_setpoints=2, resyncs=0, adaptive=True, reanchors=4)
    args.update(kw)
    s = d.controller_status(**args)
    assert s.level == level and s.name.startswith('crane_controller: ')
    assert s.as_dict()['rejected setpoints'] == '2' and s.as_dict()['re-anchors'] == '4'


def test_tuner_status():
    assert d.tuner_status(published=5, rejected=0, unmatched=0).level == d.OK
    s = d.tuner_status(published=5, rejected=3, unmatched=0)
    assert s.level == d.WARN and '3 inputs rejected' in s.message


def test_monitor_counts_come_from_the_plant_report_and_never_go_back():
    from crane_ros.launcher.monitor import Monitor
    mon = Monitor.__new__(Monitor)    # the report logic only, no ROS node
    mon.plant, mon.t0_ns, mon.first_state_wall, mon.last_state_wall = None, None, None, None
    assert (mon.started, mon.states, mon.graph_time) == (False, 0, 0.0)

    def report(steps, started=True):
        s = d.plant_status(_health(steps=steps, started=started, late_commands=3))
        mon.on_plant_report(d.parse_plant(s.level, s.message, s.as_dict()))
    report(0, started=False)
    assert not mon.started and mon.last_state_wall is None
    report(1500)
    assert mon.started and mon.states == 1501 and mon.graph_time == pytest.approx(1.5)
    assert mon.late_commands == 3 and mon.t0_ns == 17
    seen = mon.last_state_wall
    report(1000)     # older: ignored
    assert mon.states == 1501 and mon.last_state_wall == seen


@pytest.mark.parametrize('wanted, js_subs, cmd_subs', [
    ({'plant', 'controller'}, 0, 1),                        # controller -> plant only
    ({'plant', 'controller', 'recorder'}, 1, 2),            # + the recorder
])
def test_the_launcher_waits_for_diagnostics_not_for_its_own_1khz_readers(wanted, js_subs,
                                                                        cmd_subs):
    from crane_ros.contract import names
    from crane_ros.launcher import graph
    from crane_ros.launcher.runner import _expectations
    params = {'crane_recorder': {'ros__parameters': {'topics': list(names.ALL_TOPICS)}},
              'crane_plant': {'ros__parameters': {'mode': 'realtime'}}}
    exp, _ = _expectations(wanted, params)
    # plant -> monitor (and the recorder, which records it)
    assert exp[names.TOPIC_DIAGNOSTICS] == (1, 1 + ('recorder' in wanted))
    assert exp[names.TOPIC_JOINT_STATES] == (1, js_subs)     # no monitor reader
    assert exp[names.TOPIC_EFFORT_COMMAND] == (1, cmd_subs)
    # the plant starts at the nodes' subscriptions + the monitor's start gate
    assert graph.JOINT_STATE_SUBSCRIPTIONS['plant'] == 0
