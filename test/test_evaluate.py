"""crane-sil evaluate: the yardstick, the move figures, batteries, verdicts, the scorecard,
and the engines and executors (simulate / local pool, Dask, lock-step graph)."""

from __future__ import annotations

import copy
import csv
import io
import math
from pathlib import Path
import subprocess
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import yaml

from crane_ros import metrics
from crane_ros.cli.controller_args import parse_controller_params
from crane_ros.contract import names
from crane_ros.evaluate import battery as bt
from crane_ros.evaluate import scorecard as scm
from crane_ros.evaluate import yardstick as ys
from crane_ros.evaluate.figures import score_case, SCORE_COLUMNS
from crane_ros.runconfig.paths import config_dir
from crane_ros.sweep import engine, runner

PY = sys.executable
G6 = 9.81 * math.tan(math.radians(6.0))

#: Two 1.5 s cases: a diagonal move and a target replaced mid-move.
TINY = {
    'name': 'tiny',
    'criteria': {'no_fault': True, 'swing_max_deg': 6.0, 'final_error_mm': 1000.0},
    'cases': [
        {'name': 'move', 'base': 'paper_5_1_step', 'duration': 1.5,
         'set': {'initial_state': [0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
                 'setpoints': [{'t': 0.0, 'trolley_x': 0.5, 'bridge_y': 0.3}]}},
        {'name': 'retarget', 'base': 'paper_5_1_step', 'duration': 1.5,
         'set': {'initial_state': [0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
                 'setpoints': [{'t': 0.0, 'trolley_x': 1.0},
                               {'t': 0.7, 'trolley_x': 0.4}]},
         'criteria': {'swing_max_deg': 0.01}},
    ],
}
#: Figures that are measurements of the machine, not of the run.
MACHINE = {'cpu_p50_us', 'cpu_p99_us', 'wall_s', 'worker', 'bag'}


def _cli(*args, **kw):
    return subprocess.run([PY, '-m', 'crane_ros.cli.main', 'evaluate', *args],
                          capture_output=True, text=True, timeout=600, **kw)


def _battery(tmp_path, data=TINY):
    path = tmp_path / 'battery.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


# ----------------------------------------------------------------------------- yardstick

@pytest.mark.parametrize('d, v_max, a, t_end', [
    (4.0, 10.0, 1.0, 4.0),            # triangular: 2 sqrt(d / a)
    (10.0, 2.0, 1.0, 7.0),            # cruise: d / v + v / a
    (-4.0, 10.0, 1.0, 4.0),           # backwards
])
def test_rest_to_rest_profiles_have_the_closed_form_times(d, v_max, a, t_end):
    prof = ys.axis_profile(d, 0.0, v_max, a)
    assert sum(t for t, _ in prof) == pytest.approx(t_end)
    # entering a 2 % band: the last 2 % of the way is covered braking at a from rest
    assert ys.band_entry(prof, d, 0.0, 0.02 * abs(d)) == pytest.approx(
        t_end - math.sqrt(2 * 0.02 * abs(d) / a))


def test_a_moving_start_past_its_target_brakes_and_comes_back():
    prof = ys.axis_profile(1.0, 2.0, 3.0, 1.0)      # stopping takes 2 m, 1 m more than d
    assert prof == [(2.0, -1.0), (1.0, -1.0), (1.0, 1.0)]
    # the first pass through the band does not count: entered for good at 3.8 s
    assert ys.band_entry(prof, 1.0, 2.0, 0.02) == pytest.approx(3.8)
    lim = ys.YardstickLimits((3.0, 3.0, 4.0), (1.0, 1.0, 2.0), 1.0)
    assert ys.overshoot_floor((0, 0, 0), (2.0, 0, 0), (1.0, 0, 0), (0,), lim) \
        == pytest.approx(100.0)


def _sample(prof, v0, dt=1e-4):
    x, v, xs, vs = 0.0, v0, [0.0], [v0]
    for dur, acc in prof:
        n = max(1, round(dur / dt))
        h = dur / n
        for _ in range(n):
            x, v = x + v * h + 0.5 * acc * h * h, v + acc * h
            xs.append(x)
            vs.append(v)
    return np.array(xs), np.array(vs)


@settings(max_examples=60, deadline=None)
@given(d=st.floats(-20, 20), v0=st.floats(-3, 3), v_max=st.floats(0.5, 4),
       a=st.floats(0.2, 3))
def test_profiles_end_at_the_target_at_rest_within_their_bounds(d, v0, v_max, a):
    v0 = max(-v_max, min(v_max, v0))
    prof = ys.axis_profile(d, v0, v_max, a)
    assert prof is not None
    assert all(t >= -1e-9 and abs(acc) <= a + 1e-12 for t, acc in prof)
    x, v = _sample(prof, v0)
    assert x[-1] == pytest.approx(d, abs=1e-6 * max(1.0, abs(d)))
    assert v[-1] == pytest.approx(0.0, abs=1e-9)
    assert np.max(np.abs(v)) <= v_max + 1e-9


def test_the_paper_5_1_yardstick():
    """10 m x 10 m: the horizontal bound g tan 6 deg split evenly, 14.1 m along the diagonal
    braking into the 2 % band (docs/scorecard.md)."""
    lim = ys.YardstickLimits((3.0, 3.0, 4.0), (1.0, 1.0, 2.0), G6)
    t = ys.move_yardstick((0, 0, 0), (0, 0, 0), (10.0, 10.0, 15.0), (0, 1, 2), lim)
    length = math.hypot(10, 10)
    assert t == pytest.approx(2 * math.sqrt(length / G6) - math.sqrt(2 * 0.02 * length / G6),
                              rel=1e-6)


def test_limits_follow_the_plant_and_the_effort_limits():
    from crane_ros.runconfig.scenario import parse_scenario

    doc = yaml.safe_load((config_dir() / 'scenarios' / 'paper_5_1_step.yaml').read_text())
    doc['parameters'] = {'crane_plant': {'effort_limit': [1000.0, 15000.0, 30000.0]}}
    lim = ys.limits_of(parse_scenario(doc), math.radians(6.0))
    assert lim.a[0] == pytest.approx(1000.0 / (372.0 + 5000.0))     # trolley + payload
    assert lim.a[1] == 1.0 and lim.v == (3.0, 3.0, 4.0)             # the reference limits
    assert lim.horizontal == pytest.approx(G6)


# ----------------------------------------------------------------------------- figures

def _bag(t, x, targets):
    """A simulated-style bag: joint states x (n, 3) with zero rates and efforts."""
    n = len(t)
    stamp = np.rint(np.asarray(t) * 1e9).astype(np.int64)
    zeros = np.zeros((n, 3))
    topics = {
        names.TOPIC_JOINT_STATES: engine._topic(
            names.TOPIC_JOINT_STATES, 'sensor_msgs/msg/JointState', stamp,
            names.ACTUATED_JOINTS, position=np.asarray(x, float), velocity=zeros,
            effort=zeros),
        names.TOPIC_TARGET: engine._topic(
            names.TOPIC_TARGET, 'sensor_msgs/msg/JointState',
            np.array([round(s * 1e9) for s, _ in targets]), names.ACTUATED_JOINTS,
            position=np.array([p for _, p in targets], float),
            velocity=np.full((len(targets), 3), math.nan),
            effort=np.full((len(targets), 3), math.nan)),
    }
    from crane_ros.bag.arrays import BagData
    return BagData(Path('<test>'), topics, 0, {})


def test_a_new_target_mid_move_is_measured_against_the_distance_left():
    t = np.arange(0, 10.0, 0.01)
    x = np.where(t < 2.0, t, np.where(t < 4.0, 2.0 + 0.6 * (t - 2.0), 3.2 - 0.1 * (t - 4.0)))
    x = np.maximum(x, 3.0)
    x[t < 3.0] = np.minimum(t, 3.0)[t < 3.0]
    q = np.column_stack([x, np.zeros_like(t), np.full_like(t, 5.0)])
    mv = metrics.move_metrics(_bag(t, q, [(0.0, (10.0, 0.0, 5.0)), (2.0, (3.0, 0.0, 5.0))]))
    assert len(mv) == 2 and mv[1].axes == (0,)
    assert mv[1].start[0] == pytest.approx(2.0)
    # the second move is 1 m; the trolley peaked at 3.2 m: 20 % (not 2 % of the first 10 m)
    assert mv[1].overshoot_pct == pytest.approx(20.0, abs=0.5)
    assert mv[0].t_end == pytest.approx(2.0) and math.isnan(mv[0].settling_time)


def test_an_axis_whose_target_a_move_keeps_is_not_part_of_it():
    """y sits 0.1 mm off its target when only x gets a new one: the second move is x's."""
    t = np.arange(0, 10.0, 0.01)
    x = np.where(t < 5.0, 1.0, np.minimum(1.0 + (t - 5.0), 3.0))
    q = np.column_stack([x, np.full_like(t, 2.0 - 1e-4), np.full_like(t, 5.0)])
    mv = metrics.move_metrics(_bag(t, q, [(0.0, (1.0, 2.0, 5.0)), (5.0, (3.0, 2.0, 5.0))]))
    assert [m.axes for m in mv] == [(1,), (0,)]
    assert mv[1].settling_time == pytest.approx(1.96, abs=0.011)
    assert mv[1].overshoot_pct == 0.0


def test_saturation_time_and_energy():
    t = np.arange(5) * 0.1
    u = np.array([[10.0, 0], [10.0, 0], [5.0, 0], [-10.0, 0], [0.0, 0]])
    assert metrics.saturation_time(t, u, np.array([10.0, 1.0])) == pytest.approx(0.3)
    qd = np.array([[1.0, 0], [1.0, 0], [-1.0, 0], [-1.0, 0], [0.0, 0]])
    # 10 W, 10 W, braking (none back), 10 W, 0 over 0.1 s each
    assert metrics.actuator_energy(t, u, qd) == pytest.approx(3.0)


def test_the_spatial_swing_is_the_cable_angle():
    th = math.radians(10.0)
    exact = math.degrees(float(metrics.spatial_swing(np.array([th]), np.array([th]))[0]))
    assert exact == pytest.approx(math.degrees(math.acos(math.cos(th) ** 2)))
    assert exact < math.degrees(math.hypot(th, th))


# ----------------------------------------------------------------------------- batteries

@pytest.mark.parametrize('change, key', [
    ({'colour': 'red'}, 'colour'),
    ({'cases': []}, 'cases'),
    ({'criteria': {'speed': 1.0}}, 'criteria.speed'),
    ({'criteria': {'swing_max_deg': -1.0}}, 'criteria.swing_max_deg'),
    ({'criteria': {'no_fault': 'yes'}}, 'criteria.no_fault'),
])
def test_battery_refusals_name_the_key(change, key):
    data = {**copy.deepcopy(TINY), **change}
    with pytest.raises(bt.BatteryError) as info:
        bt.parse_battery(data)
    assert info.value.key == key


@pytest.mark.parametrize('case, key, words', [
    ({'base': 'paper_5_1_step', 'name': 'a b'}, 'cases[0].name', 'name'),
    ({'name': 'x'}, 'cases[0].base', 'missing'),
    ({'name': 'x', 'base': 'no_such_scenario'}, 'cases[0].base', 'no_such_scenario'),
    ({'name': 'x', 'base': 'paper_5_1_step', 'duration': 0}, 'cases[0].duration', '> 0'),
    ({'name': 'x', 'base': 'paper_5_1_step', 'wind': 1}, 'cases[0].wind', 'unknown'),
    ({'name': 'x', 'base': 'paper_5_1_step', 'set': {'parameters.crane_plant.rho': 0.0}},
     'cases[0] (x)', 'rho'),
])
def test_case_refusals_name_the_case_and_key(case, key, words):
    with pytest.raises(bt.BatteryError) as info:
        bt.parse_battery({'cases': [case]})
    assert info.value.key == key and words in str(info.value)


def test_a_case_name_given_twice_is_refused():
    data = copy.deepcopy(TINY)
    data['cases'][1]['name'] = 'move'
    with pytest.raises(bt.BatteryError, match=r"cases\[1\].name: 'move' is given twice"):
        bt.parse_battery(data)


def test_every_controller_gets_the_same_case_but_its_type():
    b = bt.parse_battery(copy.deepcopy(TINY))
    cases = bt.expand_battery(b, ['lqr', 'bhsmc'])
    assert [c.values for c in cases[:2]] == [{'battery_case': 'move', 'controller': 'lqr'},
                                             {'battery_case': 'move', 'controller': 'bhsmc'}]
    a, c = cases[0].doc, cases[1].doc
    assert a['controller'] == {**c['controller'], 'type': 'lqr'}
    strip = [{k: v for k, v in d.items() if k != 'controller'} for d in (a, c)]
    assert strip[0] == strip[1]          # seeds, pulses, setpoints: common random numbers
    assert cases[2].extra == (0.01,) and len({x.hash for x in cases}) == 4
    mine = bt.with_controller(b.cases[0].doc, 'pkg.mod:Law', {'k': 2.0})
    assert mine['controller'] == {**b.cases[0].doc['controller'], 'type': 'pkg.mod:Law',
                                  'params': {'k': 2.0}}
    assert 'params' not in b.cases[0].doc['controller']


def test_the_shipped_standard_battery_loads_with_every_builtin():
    b = bt.load_battery('standard')
    names_ = [c.name for c in b.cases]
    assert {'paper_5_1', 'paper_5_2', 'paper_5_3', 'new_target_mid_move',
            'short_cable_start', 'payload_minus_30', 'stiffness_plus_30'} <= set(names_)
    assert len(bt.expand_battery(b, ['afbhsmc', 'bhsmc', 'lqr'])) == 3 * len(names_)
    assert b.cases[0].criteria['yardstick_ratio'] == 1.10    # the case's override
    pulses = next(c for c in b.cases if c.name == 'pulses')
    assert 'swing_residual_deg' not in pulses.criteria          # dropped with null


@pytest.mark.parametrize('items, expected', [
    (['gain=2.5', 'on=true', 'w=[1, 2]', 'name=abc'],
     {'gain': 2.5, 'on': True, 'w': [1, 2], 'name': 'abc'}),
    ([], {}),
])
def test_controller_params_are_read_as_yaml(items, expected):
    assert parse_controller_params(items) == expected


@pytest.mark.parametrize('items, words', [
    (['gain'], 'KEY=VALUE'), (['=1'], 'KEY=VALUE'), (['a=1', 'a=2'], 'twice'),
    (['a=[1'], 'cannot read'),
])
def test_bad_controller_params_are_refused(items, words):
    with pytest.raises(ValueError, match=words.replace('[', r'\[')):
        parse_controller_params(items)


def test_verdicts_against_the_criteria():
    b = bt.parse_battery(copy.deepcopy(TINY))
    rows = [{'battery_case': 'move', 'controller': 'a', 'status': 'ok',
             'swing_max_deg': '5.0', 'yardstick_ratio': '1.2', 'final_error_mm': '3.0'},
            {'battery_case': 'move', 'controller': 'b', 'status': 'cable_too_short',
             'swing_max_deg': '7.0', 'yardstick_ratio': 'inf', 'final_error_mm': 'inf'},
            {'battery_case': 'retarget', 'controller': 'a', 'status': 'ok',
             'swing_max_deg': '5.0', 'yardstick_ratio': '', 'final_error_mm': ''}]
    j = scm.judge(rows[::-1], b, ['a', 'b'])      # battery order, then controller order
    assert [(x.case, x.controller) for x in j] == [('move', 'a'), ('move', 'b'),
                                                   ('retarget', 'a')]
    assert [x.failed for x in j] == [(), ('no_fault', 'swing_max_deg', 'final_error_mm'),
                                     ('swing_max_deg', 'final_error_mm')]
    s = {x['controller']: x for x in scm.summary(j, ['a', 'b'])}
    assert s['a']['passed'] == 1 and s['a']['cases'] == 2 and s['b']['faults'] == 1
    assert s['a']['median_ratio'] == 1.2 and s['b']['worst_swing_case'] == 'move'


# ----------------------------------------------------------------------------- the CLI

@pytest.mark.slow
def test_cli_refusals_exit_2(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'cases': [{'name': 'x', 'base': 'paper_5_1_step',
                                              'criteria': {'speed': 1}}]}))
    for args, words in (
            (['--controller', 'bhsmc', '--battery', str(bad)], 'cases[0].criteria.speed'),
            (['--controller', 'bhsmc', '--battery', 'nope'], 'shipped: standard'),
            (['--controller', 'nope', '--battery', str(_battery(tmp_path))], 'controller'),
            (['--controller', 'bhsmc', '--controller-param', 'x'], 'KEY=VALUE'),
            (['--controller', 'bhsmc', '--workers', '0'], '--workers')):
        proc = _cli(*args, '--out', str(tmp_path / 'o'))
        assert proc.returncode == 2, (args, proc.stderr)
        assert words in proc.stderr, (args, proc.stderr)
    assert not (tmp_path / 'o').exists()


def test_cli_controller_params_reach_the_scenario_loader(tmp_path):
    """``--controller-param`` goes into the evaluated controller's ``controller.params``.

    The scenario loader checks it against the law's constructor before anything runs: an
    unknown key is refused naming the case, the controller and the key.
    """
    proc = _cli('--controller', 'bhsmc', '--controller-param', 'gain=2.0',
                '--battery', str(_battery(tmp_path)), '--out', str(tmp_path / 'o'))
    assert proc.returncode == 2, proc.stderr
    assert 'move / bhsmc' in proc.stderr and 'controller.params.gain' in proc.stderr
    assert "bhsmc takes no parameter 'gain'" in proc.stderr


@pytest.fixture(scope='module')
def local_run(tmp_path_factory):
    """The tiny battery, bhsmc against lqr, on the local pool through the CLI."""
    tmp = tmp_path_factory.mktemp('local')
    out = tmp / 'out'
    proc = _cli('--controller', 'bhsmc', '--against', 'lqr', '--battery',
                str(_battery(tmp)), '--out', str(out), '--workers', '2',
                '--progress', 'plain')
    return proc, out


@pytest.mark.slow
def test_cli_writes_the_scorecard(local_run):
    proc, out = local_run
    assert proc.returncode == 0, proc.stderr
    assert 'evaluate: 4/4 cases' in proc.stderr
    with open(out / 'scorecard.csv') as f:
        rows = list(csv.DictReader(f))
    assert [(r['battery_case'], r['controller']) for r in rows] == [
        ('move', 'bhsmc'), ('move', 'lqr'), ('retarget', 'bhsmc'), ('retarget', 'lqr')]
    for r in rows:
        assert r['status'] == 'ok' and float(r['graph_time_s']) == pytest.approx(1.5)
        assert 0 < float(r['cpu_p50_us']) <= float(r['cpu_p99_us'])
        assert float(r['cpu_steps']) == 1501 and float(r['energy_kj']) > 0
    # the retarget case's swing bound of 0.01 deg fails everyone, the move passes
    assert [r['passed'] for r in rows] == ['1', '1', '0', '0']
    assert rows[2]['failed_criteria'] == 'swing_max_deg'
    md = (out / 'scorecard.md').read_text()
    assert '| `bhsmc` | 1 / 2 | 0 |' in md and 'FAIL: swing_max_deg' in md
    assert (out / 'scorecard.png').stat().st_size > 10_000
    again = _cli('--controller', 'bhsmc', '--against', 'lqr', '--battery',
                 str(out.parent / 'battery.yaml'), '--out', str(out), '--progress', 'plain')
    assert again.returncode == 0 and '4 of 4 cases already in' in again.stderr


@pytest.mark.slow
@pytest.mark.filterwarnings('ignore::DeprecationWarning')
def test_dask_local_cluster_gives_the_same_figures(local_run, tmp_path):
    import distributed

    _, out = local_run
    _, local = runner.read_results(out / 'results.csv')
    b = bt.parse_battery(copy.deepcopy(TINY))
    cases = bt.expand_battery(b, ['bhsmc', 'lqr'])
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = runner.run_cases(cases, ['battery_case', 'controller'], tmp_path,
                               scheduler=client, stream=io.StringIO(), case_fn=score_case,
                               metric_columns=SCORE_COLUMNS)
        addresses = set(client.scheduler_info()['workers'])
    assert res.ran == 4 and {r['worker'] for r in res.rows} <= addresses

    def figures(rows):
        return {r['hash']: {k: v for k, v in r.items() if k not in MACHINE} for r in rows}
    assert figures(res.rows) == figures(local)


@pytest.mark.integration
def test_graph_engine_gives_the_simulation_figures(tmp_path, rosenv):
    """One case as a lock-step SIL graph with its bag kept: the simulation's figures."""
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    data = copy.deepcopy(TINY)
    data['cases'] = data['cases'][:1]
    proc = _cli('--controller', 'bhsmc', '--against', '', '--battery',
                str(_battery(tmp_path, data)), '--out', str(tmp_path / 'g'),
                '--engine', 'graph', '--timeout', '240', '--progress', 'plain', env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with open(tmp_path / 'g' / 'scorecard.csv') as f:
        (row,) = list(csv.DictReader(f))
    assert row['status'] == 'ok' and list(Path(row['bag']).glob('*.mcap'))
    assert math.isnan(float(row['cpu_p50_us']))          # measured by the simulate engine
    case = bt.expand_battery(bt.parse_battery(data), ['bhsmc'])[0]
    sim = score_case(case.doc, 'simulate', None, None, *case.extra)
    for k in SCORE_COLUMNS:
        if k in MACHINE or k == 'cpu_steps':
            continue
        g, s = float(row[k]), sim.metrics[k]
        assert (math.isnan(g) and math.isnan(s)) or g == pytest.approx(s, rel=1e-9,
                                                                          abs=1e-12), k


JERK_LIM = ys.YardstickLimits((3.0, 3.0, 4.0), (1.0, 1.0, 2.0), 1.0, (2.0, 2.0, 4.0))


def test_the_yardstick_from_rest_ignores_the_jerk_bound():
    free = ys.YardstickLimits((3.0, 3.0, 4.0), (1.0, 1.0, 2.0), 1.0)
    args = ((0, 0, 0), (0, 0, 0), (10.0, 10.0, 15.0), (0, 1, 2))
    assert ys.move_yardstick(*args, JERK_LIM) == ys.move_yardstick(*args, free)
    assert ys.move_yardstick(*args, JERK_LIM, acceleration=(0, 0, 0)) == \
        ys.move_yardstick(*args, free)


@pytest.mark.parametrize('a0', [0.8, 0.3, -0.5, -1.0])
def test_the_unavoidable_overshoot_counts_the_acceleration_at_acceptance(a0):
    """Braking from 2 m/s over 2 m at 1 m/s^2 stops at the target; accelerating on at
    acceptance, or still ramping its deceleration up, it cannot."""
    args = ((0, 0, 0), (2.0, 0, 0), (2.0, 0, 0), (0,), JERK_LIM)
    floor = ys.overshoot_floor(*args, acceleration=(a0, 0, 0))
    # the same stop integrated: jerk 2 down to -1 m/s^2, then -1 m/s^2
    x, v, a, dt = 0.0, 2.0, a0, 1e-5
    while v > 0:
        a = max(-1.0, a - 2.0 * dt)
        x, v = x + v * dt + 0.5 * a * dt * dt, v + a * dt
    assert floor == pytest.approx(100.0 * max(0.0, x - 2.0) / 2.0, abs=0.05)
    assert (floor > 0) == (a0 > -1.0)
