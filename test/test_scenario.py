"""Scenario schema: shipped files load, bad files are refused with file, key and reason."""

from __future__ import annotations

import copy
from itertools import pairwise
import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml

from crane_ros.runconfig import paths
from crane_ros.runconfig.scenario import (
    load_scenario,
    MAX_DURATION,
    parse_scenario,
    Scenario,
    scenario_to_dict,
    ScenarioError,
)

SHIPPED = ('paper_5_1_step', 'paper_5_2_trapezoid', 'paper_5_3_disturbed', 'operator_cycle')

BASE = {
    'name': 'base', 'duration': 20.0, 'mode': 'lockstep', 'seed': 1,
    'controller': {'type': 'bhsmc', 'gain_set': 'tuned', 'trajectory': 'scurve'},
    'initial_state': [0, 0, 0, 0, 0, 0.01],
    'setpoints': [{'t': 0.0, 'trolley_x': 10.0, 'bridge_y': 10.0, 'drum_psi': 15.0},
                  {'t': 10.0, 'trolley': 5.0}],
    'disturbance': {'pulses': [{'joint': 'bridge_y', 'start': 5.0, 'width': 1.0,
                                'amplitude': 500.0}]},
    'parameters': {'crane_controller': {'v_max': [1.0, 1.0, 2.0]}},
}


def _edit(path: str, value, base=BASE):
    """Return a copy of ``base`` with the dotted ``path`` set to ``value`` (DELETE removes)."""
    data = copy.deepcopy(base)
    keys = path.replace('[', '.').replace(']', '').split('.')
    node = data
    for k in keys[:-1]:
        node = node[int(k)] if isinstance(node, list) else node.setdefault(k, {})
    last = keys[-1]
    if isinstance(node, list):
        node[int(last)] = value
    elif value is DELETE:
        del node[last]
    else:
        node[last] = value
    return data


DELETE = object()

# (dotted key to change, new value, key named in the error, fragment of the reason)
BAD = [
    ('foo', 1, 'foo', 'unknown key'),
    ('name', DELETE, 'name', 'missing'),
    ('duration', DELETE, 'duration', 'missing'),
    ('name', 'a/b', 'name', 'file-name'),
    ('name', 3, 'name', 'string'),
    ('mode', 'fast', 'mode', 'one of'),
    ('duration', 0, 'duration', '(0,'),
    ('duration', -5.0, 'duration', '(0,'),
    ('duration', MAX_DURATION * 2, 'duration', '(0,'),
    ('duration', '20 s', 'duration', 'number'),
    ('duration', float('nan'), 'duration', 'finite'),
    ('duration', float('inf'), 'duration', 'finite'),
    ('duration', True, 'duration', 'number'),
    ('seed', -1, 'seed', '2**32'),
    ('seed', 1.5, 'seed', 'integer'),
    ('seed', 2 ** 40, 'seed', '2**32'),
    ('controller.type', 'pid', 'controller.type', 'no controller registered as'),
    ('controller.gain_set', 'fast', 'controller.gain_set', 'one of'),
    ('controller.trajectory', 'sine', 'controller.trajectory', 'one of'),
    ('controller.kp', 1.0, 'controller.kp', 'unknown key'),
    ('controller', [1], 'controller', 'mapping'),
    ('initial_state', [0, 0, 0], 'initial_state', '6 entries'),
    ('initial_state', 'zero', 'initial_state', 'list'),
    ('initial_state', [0, 0, 0, 0, 0, 'a'], 'initial_state[5]', 'number'),
    ('initial_state', [0, 0, 0, 2.0, 0, 0], 'initial_state[3]', 'pi/2'),
    ('initial_state', [0, 0, 0, 0, -1.6, 0], 'initial_state[4]', 'pi/2'),
    ('initial_state', [0, 0, 0, 0, 0, -0.5], 'initial_state[5]', 'slack'),
    ('initial_state', [0, 0, 0, 0, 0, 5.0], 'initial_state[5]', 'impossible'),
    ('initial_state', [0, 0, -1.0, 0, 0, 0], 'initial_state[2]', 'min_cable_length 0.1 m'),
    ('initial_state', [0, 0, 200.0, 0, 0, 0], 'initial_state[2]', 'max_cable_length 30'),
    ('initial_state', [5000.0, 0, 0, 0, 0, 0], 'initial_state[0]', 'workspace [-1, 30] m'),
    ('initial_velocity', [0, 0, 0, 0, float('nan'), 0], 'initial_velocity[4]', 'finite'),
    ('setpoints', {'t': 0}, 'setpoints', 'list'),
    ('setpoints[1]', 5.0, 'setpoints[1]', 'mapping'),
    ('setpoints[1]', {'trolley_x': 1.0}, 'setpoints[1].t', 'missing'),
    ('setpoints[1]', {'t': 1.0}, 'setpoints[1]', 'names no joint'),
    ('setpoints[1]', {'t': 1.0, 'swing_x': 0.1}, 'setpoints[1].swing_x', 'unknown key'),
    ('setpoints[1]', {'t': 1.0, 'x': 1.0, 'trolley_x': 2.0}, 'setpoints[1].trolley_x', 'twice'),
    ('setpoints[1]', {'t': 30.0, 'x': 1.0}, 'setpoints[1].t', 'after the end'),
    ('setpoints[1]', {'t': -1.0, 'x': 1.0}, 'setpoints[1].t', '>= 0'),
    ('setpoints[1]', {'t': 1.0, 'x': float('nan')}, 'setpoints[1].x', 'finite'),
    ('setpoints[1]', {'t': 1.0, 'x': 1e9}, 'setpoints[1].trolley_x',
     'target 1000000000.0 for trolley_x outside the workspace [-1, 30] m'),
    ('setpoints[1]', {'t': 1.0, 'y': -2}, 'setpoints[1].bridge_y', 'workspace [-1, 60] m'),
    ('setpoints[1]', {'t': 1.0, 'drum': -2.0}, 'setpoints[1].drum_psi', 'rest cable length'),
    ('setpoints[1]', {'t': 1.0, 'drum': 5000.0}, 'setpoints[1].drum_psi', 'allowed [0.3, 29.8] m'),
    ('setpoints[1]', {'t': 1.0, 'bridge': 'far'}, 'setpoints[1].bridge', 'number'),
    ('setpoints[0]', {'t': 15.0, 'x': 1.0}, 'setpoints[1].t', 'time order'),
    ('setpoint_lead', 0.0, 'setpoint_lead', '> 0'),
    ('disturbance', 3, 'disturbance', 'mapping'),
    ('disturbance.wind', 1, 'disturbance.wind', 'unknown key'),
    ('disturbance.pulses', 'x', 'disturbance.pulses', 'list'),
    ('disturbance.pulses[0]', {'joint': 'bridge_y', 'start': 1.0, 'width': 1.0},
     'disturbance.pulses[0].amplitude', 'missing'),
    ('disturbance.pulses[0].joint', 'swing_x', 'disturbance.pulses[0].joint', 'unknown joint'),
    ('disturbance.pulses[0].width', 0.0, 'disturbance.pulses[0].width', '> 0'),
    ('disturbance.pulses[0].width', -1.0, 'disturbance.pulses[0].width', '> 0'),
    ('disturbance.pulses[0].start', -1.0, 'disturbance.pulses[0].start', '>= 0'),
    ('disturbance.pulses[0].start', 25.0, 'disturbance.pulses[0].start', 'end of the run'),
    ('disturbance.pulses[0].amplitude', 1e9, 'disturbance.pulses[0].amplitude', 'exceeds'),
    ('disturbance.pulses[0].amplitude', 'big', 'disturbance.pulses[0].amplitude', 'number'),
    ('disturbance.lead_time', -0.1, 'disturbance.lead_time', '>= 0'),
    ('disturbance.random', {'count': [1, 1]}, 'disturbance.random.count', '3 entries'),
    ('disturbance.random', {'count': [1, -1, 0], 'window_end': 5.0},
     'disturbance.random.count[1]', '>= 0'),
    ('disturbance.random', {'count': [1, 1, 1.5]}, 'disturbance.random.count[2]', 'integer'),
    ('disturbance.random', {'count': [1, 0, 0], 'window_start': 5.0, 'window_end': 2.0},
     'disturbance.random.window_end', 'room for the widest random pulse'),
    ('disturbance.random', {'count': [1, 0, 0], 'window_end': 5.0,
                            'amplitude_min': [5, 0, 0], 'amplitude_max': [1, 0, 0]},
     'disturbance.random.amplitude_min[0]', "must not exceed 'random_amplitude_max[0]'"),
    ('disturbance.random', {'amplitude_min': [-5, 0, 0]},
     'disturbance.random.amplitude_min[0]', '>= 0'),
    ('disturbance.random', {'width_min': [0, 1, 1]}, 'disturbance.random.width_min[0]', '> 0'),
    ('disturbance.random', {'width_min': [2, 1, 1], 'width_max': [1, 1, 1]},
     'disturbance.random.width_min[0]', 'must not exceed'),
    ('disturbance.random', {'gust': 1}, 'disturbance.random.gust', 'unknown key'),
    ('parameters', [1], 'parameters', 'mapping'),
    ('parameters.crane_camera', {'a': 1}, 'parameters.crane_camera', 'unknown node'),
    ('parameters.crane_plant', 5, 'parameters.crane_plant', 'mapping'),
    ('parameters.crane_plant.mode', 'realtime', 'parameters.crane_plant.mode', "'mode'"),
    ('parameters.crane_controller.controller_type', 'lqr',
     'parameters.crane_controller.controller_type', 'controller.type'),
    ('parameters./**.use_sim_time', True, 'parameters./**.use_sim_time', 'mode'),
    ('parameters.crane_recorder.bag_path', '/tmp/x', 'parameters.crane_recorder.bag_path',
     'launcher'),
    ('parameters.crane_plant.m_c', float('nan'), 'parameters.crane_plant.m_c', 'finite'),
    ('parameters.crane_plant.m_c', {'a': 1}, 'parameters.crane_plant.m_c', 'number, string'),
    ('parameters.crane_plant.x', [1, 'a'], 'parameters.crane_plant.x', 'one type'),
    ('parameters.crane_plant.x', [[1]], 'parameters.crane_plant.x', 'plain values'),
    ('parameters./**.static_stretch', -0.05, 'parameters./**.static_stretch', '>= 0'),
    ('parameters./**.static_stretch', 0.001, 'initial_state[2]', 'cable length 0.011 m < min'),
    ('parameters.crane_controller.x_range', [0, 5], 'setpoints[0].trolley_x', '[0, 5] m'),
    ('parameters.crane_plant.max_cable_length', 0.05, 'parameters.crane_plant.max_cable_length',
     'must be > min_cable_length'),
    ('parameters.crane_controller.v_max', [1, -1, 1], 'parameters.crane_controller.v_max[1]',
     '> 0'),
    ('parameters.crane_disturbance.lead_time', -1.0, 'parameters.crane_disturbance.lead_time',
     '>= 0'),
    ('parameters.crane_plant.substeps', 0, 'parameters.crane_plant.substeps', '[1, 100]'),
]


@pytest.mark.parametrize('key,value,err_key,reason', BAD,
                         ids=[f'{b[0]}={b[1]!r}'[:60] for b in BAD])
def test_bad_scenario_refused_with_key_and_reason(key, value, err_key, reason):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_edit(key, value), 'bad.yaml')
    err = info.value
    assert err.file == 'bad.yaml'
    assert err.key == err_key, str(err)
    assert reason in err.reason, str(err)
    assert str(err).startswith(f'bad.yaml: {err_key}: ')


def test_base_is_valid():
    sc = parse_scenario(BASE, 'base.yaml')
    assert sc.setpoints[1].as_dict == {'trolley_x': 5.0}
    assert sc.initial_target == {'trolley_x': 10.0, 'bridge_y': 10.0, 'drum_psi': 15.0}
    assert [s.t for s in sc.timed_setpoints] == [10.0]
    assert sc.disturbance.pulses[0].joint == 'bridge_y'
    assert not sc.disturbance.empty


@pytest.mark.parametrize('name', SHIPPED)
def test_shipped_scenarios_load(name):
    sc = load_scenario(paths.scenario_file(name))
    assert sc.name == name
    assert sc.setpoints and sc.setpoints[0].t == 0.0, 'the t=0 target makes lock-step runs exact'
    assert all(s.t <= sc.duration for s in sc.setpoints)


def test_paper_5_1_matches_the_paper():
    sc = load_scenario(paths.scenario_file('paper_5_1_step'))
    assert sc.initial_state == (0.0, 0.0, 0.0, 0.0, 0.0, 0.01)
    assert sc.initial_target == {'trolley_x': 10.0, 'bridge_y': 10.0, 'drum_psi': 15.0}
    # The paper's constant reference is shaped by the swing-aware (flat) generator (the raw
    # step swings the load by 21 deg on the consistent plant: docs/controller.md);
    # --trajectory step reproduces the paper's raw step.
    assert sc.controller.trajectory == 'flat'
    assert sc.disturbance.empty


def test_paper_5_2_and_5_3_change_references_at_20_40_60_s():
    for name in ('paper_5_2_trapezoid', 'paper_5_3_disturbed'):
        sc = load_scenario(paths.scenario_file(name))
        assert [s.t for s in sc.setpoints] == [0.0, 20.0, 40.0, 60.0]
        assert sc.controller.trajectory == 'flat'      # the paper: trapezoid
    sc2 = load_scenario(paths.scenario_file('paper_5_2_trapezoid'))
    sc3 = load_scenario(paths.scenario_file('paper_5_3_disturbed'))
    assert sc2.setpoints == sc3.setpoints
    assert sc2.disturbance.empty
    assert {p.joint for p in sc3.disturbance.pulses} == {'trolley_x', 'bridge_y', 'drum_psi'}


def test_operator_cycle_lowers_and_lifts():
    sc = load_scenario(paths.scenario_file('operator_cycle'))
    psi = [s.as_dict['drum_psi'] for s in sc.setpoints if 'drum_psi' in s.as_dict]
    assert len(psi) >= 4
    assert any(b > a for a, b in pairwise(psi)) and any(b < a for a, b in pairwise(psi))


@pytest.mark.parametrize('text,reason', [
    ('name: [unclosed\n', 'not valid YAML (line'),
    ('', 'empty'),
    ('- 1\n- 2\n', 'mapping'),
    ('name: a\nduration: 1\nname: b\n', None),   # PyYAML keeps the last duplicate; still valid
    ('{1: 2}', 'strings'),
])
def test_malformed_files(tmp_path, text, reason):
    path = tmp_path / 'sc.yaml'
    path.write_text(text)
    if reason is None:
        assert load_scenario(path).name == 'b'
        return
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert info.value.file == str(path)
    assert reason in info.value.reason


def test_unreadable_files(tmp_path):
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path / 'missing.yaml')
    binary = tmp_path / 'bin.yaml'
    binary.write_bytes(b'\xff\xfe\x00\x81')
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(binary)
    with pytest.raises(ScenarioError, match='cannot read'):
        load_scenario(tmp_path)


def test_round_trip_through_plain_data_and_yaml():
    sc = parse_scenario(_edit('disturbance.random', {
        'count': [1, 2, 0], 'amplitude_min': [1, 2, 3], 'amplitude_max': [4, 5, 6],
        'width_min': [0.1, 0.1, 0.1], 'width_max': [1, 1, 1],
        'window_start': 1.0, 'window_end': 9.0}))
    again = parse_scenario(yaml.safe_load(yaml.safe_dump(scenario_to_dict(sc))))
    assert again == sc


def test_with_overrides_revalidates():
    sc = parse_scenario(BASE)
    sc2 = sc.with_overrides(mode='realtime', duration=None, controller_type='lqr', seed=7)
    assert (sc2.mode, sc2.duration, sc2.controller.controller_type, sc2.seed) == (
        'realtime', 20.0, 'lqr', 7)
    assert sc.mode == 'lockstep'
    short = sc.with_overrides(duration=5.0)   # cut short: later setpoints, pulses dropped
    assert [s.t for s in short.setpoints] == [0.0] and short.disturbance.pulses == ()
    assert sc.with_overrides(duration=5.5).disturbance.pulses == sc.disturbance.pulses
    with pytest.raises(ScenarioError, match='duration'):
        sc.with_overrides(duration=-1.0)
    with pytest.raises(ScenarioError, match='controller'):
        sc.with_overrides(controller_type='pid')


def test_scenario_is_frozen():
    sc = parse_scenario(BASE)
    with pytest.raises(AttributeError):
        sc.duration = 1.0  # type: ignore[misc]


_finite = st.floats(min_value=-1.0, max_value=30.0, allow_nan=False)   # the default x_range


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(times=st.lists(st.floats(0, 20, allow_nan=False), min_size=1, max_size=8),
       xs=st.lists(_finite, min_size=8, max_size=8),
       psis=st.lists(st.floats(0.5, 95.0, allow_nan=False), min_size=8, max_size=8))
def test_valid_schedules_round_trip(times, xs, psis):
    times = sorted(times)
    data = {'name': 'h', 'duration': 20.0,
            'setpoints': [{'t': t, 'x': x, 'drum': p} for t, x, p in zip(times, xs, psis)]}
    sc = parse_scenario(data)
    assert [s.t for s in sc.setpoints] == times
    assert parse_scenario(scenario_to_dict(sc)) == sc


_json = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: (st.lists(inner, max_size=4)
                   | st.dictionaries(st.text(max_size=8), inner, max_size=4)),
    max_leaves=12)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(key=st.sampled_from(['name', 'duration', 'seed', 'mode', 'controller', 'initial_state',
                            'setpoints', 'disturbance', 'parameters', 'setpoint_lead',
                            'setpoints[1]', 'disturbance.pulses[0]', 'controller.type',
                            'initial_velocity', 'description']),
       value=_json)
def test_any_garbage_gives_scenario_error_or_valid_scenario(key, value):
    try:
        sc = parse_scenario(_edit(key, value), 'fuzz.yaml')
    except ScenarioError as exc:
        assert exc.file == 'fuzz.yaml' and exc.reason
        return
    assert isinstance(sc, Scenario)
    assert math.isfinite(sc.duration) and all(math.isfinite(v) for v in sc.initial_state)


def test_the_readme_scenario_example_is_valid():
    readme = (Path(__file__).parent.parent / 'README.md').read_text()
    marker = 'name: my_move'
    assert marker in readme, 'the README lost its scenario example'
    start = readme.index(marker)
    block = readme[start:readme.index('```', start)]
    sc = parse_scenario(yaml.safe_load(block), 'README.md')
    assert sc.name == 'my_move' and any(sc.disturbance.random_count)


# ----------------------------------------------------------------------------- path-aware errors
GOOD_YAML = 'name: x\nduration: 10\nsetpoints: [{t: 0, trolley_x: 1.0}]\n'

# (YAML lines added to GOOD_YAML, the error after "<file>: ") -- the node's own rule, at the
# scenario key the value came from
SNIPPETS = [
    ('disturbance: {pulses: [{joint: trolley_x, start: 1, width: -1, amplitude: 5}]}',
     'disturbance.pulses[0].width: must be > 0, got -1.0'),
    ('disturbance: {pulses: [{joint: x, start: 1, width: 1, amplitude: 5},\n'
     '                       {joint: drum, start: -2, width: 1, amplitude: 5}]}',
     'disturbance.pulses[1].start: must be >= 0, got -2.0'),
    ('disturbance: {pulses: [{joint: y, start: 1, width: 1, amplitude: 2000000.0}]}',
     'disturbance.pulses[0].amplitude: |2000000.0| exceeds 1e+06'),
    ('disturbance: {random: {count: [1, 0, 0], width_min: [0.5, 0.5, -1]}}',
     'disturbance.random.width_min[2]: must be >= 0, got -1.0'),
    ('disturbance: {random: {count: [2, 0, 0], amplitude_max: [2000000.0, 0, 0]}}',
     'disturbance.random.amplitude_max[0]: 2000000.0 exceeds 1e+06'),
    ('disturbance: {random: {count: [1, 0, 0], window_end: 0.2}}',
     'disturbance.random.window_end: must leave room for the widest random pulse'),
    ('disturbance: {lead_time: -1}', 'disturbance.lead_time: must be >= 0, got -1.0'),
    ('parameters: {crane_controller: {v_max: [1.0, 0.0, 1.0]}}',
     'parameters.crane_controller.v_max[1]: must be > 0, got 0.0'),
    ('parameters: {crane_plant: {effort_limit: [1, 2]}}',
     'parameters.crane_plant.effort_limit: must have 3 entries, got 2'),
    ('parameters: {crane_fuzzy_tuner: {max_pending: 0}}',
     'parameters.crane_fuzzy_tuner.max_pending: must be in [1, 100000], got 0'),
    ('parameters: {crane_fuzzy_tuner: {input_sigma: -1}}',
     'parameters.crane_fuzzy_tuner.input_sigma: '),
    ('parameters: {crane_recorder: {compression: brotli}}',
     'parameters.crane_recorder.compression: '),
    ('parameters: {crane_scene: {rate: 0}}', 'parameters.crane_scene.rate: '),
    ('parameters: {"/**": {m_c: -1}}', 'parameters./**.m_c: must be > 0, got -1.0'),
    ('parameters: {crane_plant: {m_cc: 1}}', 'parameters.crane_plant.m_cc: unknown parameter'),
    ('controller: {type: pid}',
     "controller.type: no controller registered as 'pid' (registered: afbhsmc, bhsmc, lqr,"),
    ('controller: {trajectory: sine}', "controller.trajectory: must be one of ['flat', "),
    ('mode: fast', "mode: must be one of ['realtime', 'lockstep'], got 'fast'"),
    ('initial_velocity: [0, 0, 0, 0, .nan, 0]', 'initial_velocity[4]: must be finite'),
    ('initial_state: [0, 0, 100, 0, 0, 0]',
     'initial_state[2]: cable length 31.1635 m > max_cable_length 30.0 m (the plant would '
     'fault at t = 0)'),
    ('setpoints: [{t: 0, bridge_y: 70}]',
     'setpoints[0].bridge_y: target 70.0 for bridge_y outside the workspace [-1, 60] m'),
    ('setpoints: [{t: 0, drum: 0.2}]',
     'setpoints[0].drum_psi: target 0.2 for drum_psi outside the workspace [0.4403, 95.6] rad '
     '(rest cable length 0.2255 m, allowed [0.3, 29.8] m)'),
]


@pytest.mark.parametrize('snippet,error', SNIPPETS, ids=[e.split(':')[0] for _, e in SNIPPETS])
def test_yaml_refusals_name_the_file_and_the_key_path(tmp_path, snippet, error):
    path = tmp_path / 'x.yaml'
    body = GOOD_YAML
    top = snippet.split(':', 1)[0]
    if top in ('setpoints',):
        body = body.replace('setpoints: [{t: 0, trolley_x: 1.0}]\n', '')
    path.write_text(body + snippet + '\n')
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value).startswith(f'{path}: {error}'), str(info.value)


def test_the_good_yaml_is_good(tmp_path):
    path = tmp_path / 'x.yaml'
    path.write_text(GOOD_YAML)
    assert load_scenario(path).name == 'x'


def test_a_scenario_holds_the_node_parameter_classes():
    from crane_ros.plant.disturbance import DisturbanceConfig, Pulse
    from crane_ros.plant.simulator import PlantConfig

    sc = parse_scenario(BASE)
    assert isinstance(sc.config.plant, PlantConfig) and sc.config.plant.mode == 'lockstep'
    assert isinstance(sc.disturbance, DisturbanceConfig)
    assert sc.disturbance.pulses == (Pulse('bridge_y', 5.0, 1.0, 500.0),)
    assert sc.config.controller.v_max == (1.0, 1.0, 2.0)       # the override
    assert sc.config.controller.controller_type == 'bhsmc'     # controller.type
    assert sc.config.disturbance.seed == 1                     # the scenario's seed
    model = parse_scenario(_edit('parameters.crane_plant', {'m_c': 6000.0}))
    assert model.config.plant_model.m_c == 6000.0 and model.config.controller_model.m_c == 5000.0
    both = parse_scenario(_edit('parameters', {'/**': {'m_c': 6000.0}}))
    assert both.config.plant_model.m_c == both.config.controller_model.m_c == 6000.0


def test_the_random_window_follows_the_duration():
    sc = parse_scenario(_edit('disturbance.random', {'count': [1, 0, 0]}))
    assert sc.disturbance.random_window_end == 20.0
    assert sc.with_overrides(duration=8.0).disturbance.random_window_end == 8.0


@pytest.mark.slow
def test_no_module_redefines_the_choices():
    """Every enum tuple lives in crane_ros.parameters.choices (argparse choices included)."""
    import ast

    from crane_ros.parameters import choices

    sets = {frozenset(getattr(choices, n)): n for n in choices.__all__}
    root = Path(choices.__file__).parents[1]
    found = []
    for path in root.rglob('*.py'):
        if path.name in ('choices.py', '_model_generated.py'):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and node.elts and all(
                    isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.elts):
                values = frozenset(e.value for e in node.elts)   # type: ignore[attr-defined]
                if values in sets:
                    found.append(f'{path.relative_to(root)}:{node.lineno} {sets[values]}')
    assert not found, found


@pytest.mark.parametrize('parameters,attr,expected', [
    ({'/**': {'substeps': 2}}, 'plant.substeps', 2),     # the shipped crane_plant sets it too
    ({'/**': {'u_max': [9e3, 9e3, 9e3]}}, 'controller.u_max', (9e3, 9e3, 9e3)),
    ({'/**': {'m_c': 6000.0}, 'crane_plant': {'m_c': 7000.0}}, 'plant_model.m_c', 7000.0),
    ({'/**': {'m_c': 6000.0}, 'crane_plant': {'m_c': 7000.0}}, 'controller_model.m_c', 6000.0),
    ({}, 'controller.lambda1_timeout', 0.5),                       # lock-step: at least 0.5 s
    ({'/**': {'lambda1_timeout': 2.0}}, 'controller.lambda1_timeout', 2.0),
    ({'crane_controller': {'lambda1_timeout': 0.1}}, 'controller.lambda1_timeout', 0.1),
])
def test_shared_overrides_beat_the_shipped_node_sections(parameters, attr, expected):
    """``parameters./**.X`` sets X for every node that has it; a node's own override wins."""
    sc = parse_scenario({'name': 'o', 'duration': 5.0, 'mode': 'lockstep',
                         'parameters': parameters})
    obj, name = attr.split('.')
    assert getattr(getattr(sc.config, obj), name) == expected


@pytest.mark.slow
def test_one_module_says_which_words_mean_unset():
    """'' / 'auto' -> None is crane_ros.parameters.fields.unset_to_none's rule; no module keeps a
    copy."""
    import ast

    from crane_ros.parameters import fields as params

    root = Path(params.__file__).parents[1]
    found = []
    for path in root.rglob('*.py'):
        if path.name == 'fields.py':
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and {'', 'auto'} <= {
                    e.value for e in node.elts if isinstance(e, ast.Constant)}:
                found.append(f'{path.relative_to(root)}:{node.lineno}')
    assert not found, found


def test_a_shipped_value_refused_because_of_an_override_names_the_override():
    """max_cable_length (shipped 30 m) must exceed min_cable_length: the scenario set that."""
    with pytest.raises(ScenarioError) as info:
        parse_scenario({'name': 'o', 'duration': 5.0,
                        'parameters': {'crane_plant': {'min_cable_length': 50.0}}}, 'x.yaml')
    assert info.value.key == 'crane_plant.max_cable_length'
    assert 'the scenario sets parameters.crane_plant.min_cable_length' in str(info.value)


@pytest.mark.parametrize('joint, value, names, not_names', [
    ('trolley_x', 200.0, ['crane_controller.x_range'], ['y_range', 'cable']),
    ('bridge_y', -5.0, ['crane_controller.y_range'], ['x_range', 'cable']),
    ('drum_psi', 500.0, ['max_cable_length', 'cable_margin'], ['x_range', 'y_range']),
])
def test_a_refused_target_names_the_parameters_of_its_workspace(joint, value, names, not_names):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_edit(f'setpoints[0].{joint}', value))
    assert info.value.key == f'setpoints[0].{joint}'
    assert all(n in info.value.reason for n in names), info.value.reason
    assert not any(n in info.value.reason for n in not_names), info.value.reason


def test_a_scenario_without_a_trajectory_gets_the_shipped_controllers(tmp_path):
    """The reference shape left out of a scenario is config/controller.yaml's, not a copy."""
    import yaml

    from crane_ros.runconfig.paths import config_file
    shipped = yaml.safe_load(config_file('controller.yaml').read_text())
    path = tmp_path / 'x.yaml'
    path.write_text('name: x\nduration: 5.0\nsetpoints:\n'
                    '  - {t: 0.0, trolley_x: 2.0, bridge_y: 2.0, drum_psi: 15.0}\n')
    sc = load_scenario(path)
    assert sc.controller.trajectory == shipped['crane_controller']['ros__parameters']['trajectory']


#: The refusal texts of a launcher-owned override, as they were before the table was derived.
_OWNED_TEXTS = {
    'use_sim_time': "the scenario's 'mode'", 'mode': "the scenario's 'mode'",
    'initial_state': "the scenario's 'initial_state'",
    'initial_velocity': "the scenario's 'initial_velocity'",
    'initial_target': "the first entry of 'setpoints'",
    'min_subscribers': 'the launcher (it counts the nodes it starts)',
    'lockstep_end': "the scenario's 'duration'", 'controller_type': "'controller.type'",
    'controller_params': "'controller.params'",
    'gain_set': "'controller.gain_set'", 'trajectory': "'controller.trajectory'",
    'seed': "the scenario's 'seed'", 'bag_path': 'the launcher (the run directory)',
    'run_info_file': 'the launcher (the run directory)',
    'expected_publishers': 'the launcher (from the layout it starts)',
    'hold_gap': "crane_plant's 'command_timeout'"}


def test_launcher_owned_is_derived_from_the_scenario_keys():
    from crane_ros.runconfig import typed
    from crane_ros.runconfig.scenario import LAUNCHER_OWNED
    assert LAUNCHER_OWNED == _OWNED_TEXTS
    for keys in typed.SCENARIO_KEYS.values():
        for param, key in keys.items():
            assert (param in LAUNCHER_OWNED) == (key not in typed.OPTIONAL_SCENARIO_KEYS)


@pytest.mark.parametrize('node, param, value', [
    ('crane_controller', 'controller_type', 'lqr'), ('crane_plant', 'mode', 'realtime'),
    ('crane_disturbance', 'seed', 3), ('crane_plant', 'lockstep_end', 1.0),
    ('crane_recorder', 'expected_publishers', ['/crane/lambda1=1']),
    ('crane_controller', 'hold_gap', 0.05)])
def test_a_launcher_owned_override_is_refused(node, param, value):
    with pytest.raises(ScenarioError) as err:
        parse_scenario({'name': 'o', 'duration': 5.0, 'parameters': {node: {param: value}}})
    assert str(err.value).endswith(f'parameters.{node}.{param}: set by {_OWNED_TEXTS[param]}, '
                                   'not as a parameter override')


def test_an_optional_scenario_key_may_be_overridden():
    sc = parse_scenario({'name': 'o', 'duration': 5.0,
                         'parameters': {'crane_disturbance': {'lead_time': 0.5}}})
    assert sc.config.disturbance.lead_time == 0.5
