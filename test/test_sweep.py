"""crane-sil sweep: spec expansion and refusals, engines, local pool vs Dask, resume, report."""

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
import pytest
import yaml

from crane_ros.runconfig.paths import scenario_file
from crane_ros.runconfig.scenario import parse_scenario
from crane_ros.sweep import engine, report, runner
from crane_ros.sweep import spec as sp
from crane_ros.sweep.spec import SweepError

PY = sys.executable
BASE = yaml.safe_load(scenario_file('paper_5_1_step').read_text())

#: 4 short cases: 2 controllers x 2 plant payloads; the light plant (-44 %, outside the
#: +-30 % the cable floor is designed for) faults with both (cable_too_short: the drum starts
#: at 0 rad, the cable just above its minimum), so the sweep has fault rows.
SMALL = {
    'base': 'paper_5_1_step', 'duration': 2.5,
    'vary': {'controller.type': ['bhsmc', 'lqr'],
             'parameters.crane_plant.m_c': [2800.0, 6000.0]},
}


def _spec(**changes):
    data = copy.deepcopy(SMALL)
    data.update(changes)
    return sp.parse_spec({k: v for k, v in data.items() if v is not None})


def _refused(data) -> SweepError:
    with pytest.raises(SweepError) as info:
        sp.expand(sp.parse_spec(data))
    return info.value


# ----------------------------------------------------------------------------- paths

@pytest.mark.parametrize('path, parts', [
    ('parameters./**.m_c', ['parameters', '/**', 'm_c']),
    ('setpoints.0.trolley_x', ['setpoints', 0, 'trolley_x']),
    ('setpoints[0].trolley_x', ['setpoints', 0, 'trolley_x']),
    ('seed', ['seed']),
])
def test_split_path(path, parts):
    assert sp.split_path(path) == parts


@pytest.mark.parametrize('path', ['', 'a..b', '.seed', 'seed.'])
def test_split_path_refuses_empty_parts(path):
    with pytest.raises(SweepError):
        sp.split_path(path)


def test_set_path_creates_mappings_and_indexes_lists():
    doc = copy.deepcopy(BASE)
    sp.set_path(doc, 'parameters.crane_plant.rho', 2.0e5)
    sp.set_path(doc, 'setpoints.0.bridge_y', 3.0)
    assert doc['parameters'] == {'crane_plant': {'rho': 2.0e5}}
    assert sp.get_path(doc, 'setpoints.0.bridge_y') == 3.0
    assert BASE['setpoints'][0]['bridge_y'] == 10.0    # the base is not touched


@pytest.mark.parametrize('path, words', [
    ('setpoints.3.trolley_x', 'no entry 3'),
    ('setpoints.x', 'index it with a number'),
    ('seed.value', 'plain value'),
])
def test_set_path_refusals_name_the_path(path, words):
    with pytest.raises(SweepError) as info:
        sp.set_path(copy.deepcopy(BASE), path, 1.0)
    assert info.value.key == path and words in str(info.value)


# ----------------------------------------------------------------------------- expansion

def test_grid_is_the_cross_product_first_key_slowest():
    cases = sp.expand(_spec())
    assert [tuple(c.values.values()) for c in cases] == [
        ('bhsmc', 2800.0), ('bhsmc', 6000.0), ('lqr', 2800.0), ('lqr', 6000.0)]
    assert cases[2].doc['controller']['type'] == 'lqr'
    assert cases[1].doc['parameters']['crane_plant']['m_c'] == 6000.0
    assert all(c.doc['duration'] == 2.5 for c in cases)
    assert len({c.hash for c in cases}) == 4
    assert [c.case_id[:5] for c in cases] == ['c0000', 'c0001', 'c0002', 'c0003']
    # the hash is stable and depends on the engine
    again = sp.expand(_spec())
    assert [c.hash for c in again] == [c.hash for c in cases]
    assert sp.expand(_spec(), 'graph')[0].hash != cases[0].hash


def test_random_draws_are_reproducible_per_key_and_crossed_with_the_grid():
    rnd = {'n': 3, 'seed': 7, 'setpoints.0.trolley_x': {'uniform': [5.0, 15.0]},
           'keys': {'seed': {'integers': [0, 9]}}}
    cases = sp.expand(_spec(vary={'controller.type': ['bhsmc', 'lqr']}, random=rnd))
    assert len(cases) == 6
    xs = [c.values['setpoints.0.trolley_x'] for c in cases]
    assert xs[:3] == xs[3:]                      # common random numbers across the grid
    assert all(5.0 <= x < 15.0 for x in xs) and len(set(xs)) == 3
    assert all(isinstance(c.doc['seed'], int) and 0 <= c.doc['seed'] <= 9 for c in cases)
    # same seed, same draws; adding a key does not change the others
    more = dict(rnd, **{'setpoints.0.bridge_y': {'normal': [10.0, 1.0]}})
    cases2 = sp.expand(_spec(vary={'controller.type': ['bhsmc', 'lqr']}, random=more))
    assert [c.values['setpoints.0.trolley_x'] for c in cases2] == xs
    other = sp.expand(_spec(vary={'controller.type': ['bhsmc']}, random=dict(rnd, seed=8)))
    assert [c.values['setpoints.0.trolley_x'] for c in other] != xs[:3]


def test_random_only_sweep_and_choice():
    cases = sp.expand(_spec(vary=None, random={
        'n': 5, 'controller.type': {'choice': ['bhsmc', 'afbhsmc', 'lqr']}}))
    assert len(cases) == 5
    assert {c.doc['controller']['type'] for c in cases} <= {'bhsmc', 'afbhsmc', 'lqr'}


@settings(max_examples=25, deadline=None)
@given(lo=st.floats(-50.0, 50.0), width=st.floats(0.01, 50.0), n=st.integers(1, 40),
       seed=st.integers(0, 2 ** 32))
def test_draws_stay_in_their_bounds(lo, width, n, seed):
    vals = sp.draw(seed, 'k', 'uniform', (lo, lo + width), n)
    assert len(vals) == n and all(lo <= v <= lo + width for v in vals)
    ints = sp.draw(seed, 'k', 'integers', (int(lo), int(lo) + 3), n)
    assert all(int(lo) <= v <= int(lo) + 3 and isinstance(v, int) for v in ints)
    assert sp.draw(seed, 'k', 'uniform', (lo, lo + width), n) == vals


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(masses=st.lists(st.floats(1000.0, 9000.0), min_size=1, max_size=4, unique=True),
       targets=st.lists(st.floats(2.0, 25.0), min_size=1, max_size=3, unique=True))
def test_expansion_sets_every_value_and_every_case_parses(masses, targets):
    spec = sp.parse_spec({'base': 'paper_5_1_step', 'set': {'initial_state.2': 1.0},
                          'vary': {'parameters./**.m_c': masses,
                                   'setpoints.0.trolley_x': targets}})
    cases = sp.expand(spec)
    assert len(cases) == len(masses) * len(targets)
    assert len({c.hash for c in cases}) == len(cases)
    for c in cases:
        for key, value in c.values.items():
            assert sp.get_path(c.doc, key) == value
        parse_scenario(c.doc)


# ----------------------------------------------------------------------------- refusals

@pytest.mark.parametrize('data, key, words', [
    ({'vary': {}}, 'vary', 'empty'),
    ({'vary': {'controller.type': []}}, 'vary.controller.type', 'empty list'),
    ({'vary': None, 'random': None}, 'vary', 'empty sweep'),
    ({'vary': {'seed': 3}}, 'vary.seed', 'list'),
    ({'random': {'seed': 1, 'seed2': {'uniform': [0, 1]}}}, 'random.n', 'missing'),
    ({'random': {'n': 0, 'seed': {'uniform': [0, 1]}}}, 'random.n', '>= 1'),
    ({'random': {'n': 2, 'duration': {'uniform': [3, 1]}}}, 'random.duration', 'lo < hi'),
    ({'random': {'n': 2, 'duration': {'normal': [3, 0]}}}, 'random.duration', 'sigma'),
    ({'random': {'n': 2, 'duration': {'beta': [3, 1]}}}, 'random.duration', 'distribution'),
    ({'random': {'n': 2, 'controller.type': {'uniform': [0, 1]}}}, 'random.controller.type',
     'also in vary'),
    ({'random': {'n': 2}}, 'random', 'no random key'),
    ({'bogus': 1}, 'bogus', 'unknown key'),
    ({'base': 'no_such_scenario'}, 'base', 'neither a file'),
    ({'duration': -1.0}, 'duration', '> 0'),
])
def test_spec_refusals_name_the_key(data, key, words):
    merged = copy.deepcopy(SMALL)
    merged.update(data)
    merged = {k: v for k, v in merged.items() if v is not None}
    with pytest.raises(SweepError) as info:
        sp.parse_spec(merged)
    assert info.value.key == key, info.value
    assert words in str(info.value)


@pytest.mark.parametrize('vary, key, words', [
    ({'controller.typo': ['x']}, 'vary.controller.typo', 'unknown key'),
    ({'controller.type': ['bhsmc', 'pid']}, 'vary.controller.type', "'pid'"),
    ({'parameters.crane_plant.m_cx': [1.0]}, 'vary.parameters.crane_plant.m_cx',
     'unknown parameter'),
    ({'parameters.crane_plant.m_c': [5000.0, -1.0]}, 'vary.parameters.crane_plant.m_c',
     'm_c'),
    ({'parameters.crane_fuzzy.x': [1.0]}, 'vary.parameters.crane_fuzzy.x', 'unknown node'),
    ({'setpoints.0.trolley_x': [5.0, 100.0]}, 'vary.setpoints.0.trolley_x', 'workspace'),
    ({'setpoints.4.trolley_x': [5.0]}, 'setpoints.4.trolley_x', 'no entry 4'),
    ({'seed': [-3]}, 'vary.seed', 'seed'),
    ({'parameters.crane_controller.controller_type': ['lqr']},
     'vary.parameters.crane_controller.controller_type', 'controller.type'),
])
def test_values_the_scenario_refuses_are_refused_before_running(vary, key, words):
    exc = _refused({'base': 'paper_5_1_step', 'vary': vary})
    assert exc.key == key, exc
    assert words in str(exc), exc


def test_a_refused_fixed_change_names_the_set_key():
    exc = _refused({'base': 'paper_5_1_step', 'set': {'mode': 'fast'},
                    'vary': {'seed': [1, 2]}})
    assert exc.key == 'set.mode'


def test_a_grid_value_given_twice_is_refused():
    with pytest.raises(SweepError, match='given twice') as info:
        sp.parse_spec({'base': 'paper_5_1_step', 'vary': {'seed': [1, 2, 1]}})
    assert info.value.key == 'vary.seed'


# ----------------------------------------------------------------------------- semantics

@pytest.mark.parametrize('section, plant, model', [
    ('/**', 6500.0, 6500.0),             # shared: a true model change
    ('crane_plant', 6500.0, 5000.0),     # plant only: the controller keeps the nominal model
    ('crane_controller', 5000.0, 6500.0),
])
def test_parameter_sections_reach_plant_and_controller_as_in_the_graph(section, plant, model):
    from crane_ros.launcher import graph

    doc = copy.deepcopy(BASE)
    sp.set_path(doc, f'parameters.{section}.m_c', 6500.0)
    sc = parse_scenario(doc)
    setup = engine.sim_setup(sc)
    assert setup.plant.m_c == plant
    assert setup.controller.crane.m_c == model
    merged = graph.build_params(sc, min_subscribers=0)
    assert merged['crane_plant']['ros__parameters']['m_c'] == plant
    assert merged['crane_controller']['ros__parameters']['m_c'] == model


def test_the_simulate_engine_runs_the_plant_configuration_of_the_scenario():
    """``parameters.crane_plant.effort_limit`` clips the applied effort in the pure loop as
    in the graph (the engine once built its plant from the controller's u_max)."""
    doc = copy.deepcopy(BASE)
    doc.update(duration=0.3, controller={'type': 'bhsmc', 'trajectory': 'step'})
    free, _ = engine.run_sim_case(parse_scenario(doc))
    sp.set_path(doc, 'parameters.crane_plant.effort_limit', [500.0, 500.0, 30000.0])
    clipped, _ = engine.run_sim_case(parse_scenario(doc))
    # 500 N on a 5.5 t load cannot move the trolley as far as the controller's 10 kN does
    assert abs(clipped.x[-1, 0]) < 0.5 * abs(free.x[-1, 0]), (clipped.x[-1, 0], free.x[-1, 0])


def test_run_case_statuses():
    doc = copy.deepcopy(BASE)
    doc['duration'] = 0.3
    ok = engine.run_case(doc)
    assert ok.status == 'ok' and ok.metrics['graph_time_s'] == pytest.approx(0.3)
    assert set(ok.metrics) == set(engine.METRIC_COLUMNS)
    bad = engine.run_case({**doc, 'mode': 'fast'})
    assert bad.status == 'error' and 'mode' in bad.fault
    assert all(math.isnan(v) for v in bad.metrics.values())
    assert engine.run_case(doc, engine='nope').status == 'error'
    assert engine.fault_code('crane_plant: cable_too_short: cable 0.09 m') == 'cable_too_short'


# ----------------------------------------------------------------------------- sweeps

_FIGURES = [*list(engine.METRIC_COLUMNS), 'status', 'case', 'hash', 'seed']


def _figures(rows):
    return {r['hash']: {k: r[k] for k in _FIGURES} for r in rows}


@pytest.fixture(scope='module')
def local_rows(tmp_path_factory):
    out = tmp_path_factory.mktemp('local')
    spec = _spec()
    res = runner.run_cases(sp.expand(spec), spec.varied, out, workers=2, stream=io.StringIO())
    assert res.ran == 4 and not res.interrupted
    return out, res


@pytest.mark.slow
def test_local_sweep_rows(local_rows):
    out, _res = local_rows
    header, rows = runner.read_results(out / 'results.csv')
    assert header == runner.columns(['controller.type', 'parameters.crane_plant.m_c'])
    assert len(rows) == 4
    by = {(r['controller.type'], float(r['parameters.crane_plant.m_c'])): r for r in rows}
    for ctl in ('bhsmc', 'lqr'):   # the light plant's start-up cable: a fault row, early
        light = by[(ctl, 2800.0)]
        assert light['status'] == 'cable_too_short' and 'cable_too_short' in light['fault']
        assert float(light['graph_time_s']) < 1.0
    for key in (('lqr', 6000.0), ('bhsmc', 6000.0)):
        r = by[key]
        assert r['status'] == 'ok', r
        assert 0 < float(r['swing_max_deg']) < 30 and float(r['graph_time_s']) == 2.5
        assert '/' in r['worker'] and float(r['wall_s']) > 0 and r['seed'] == '1'


@pytest.mark.slow
@pytest.mark.filterwarnings('ignore::DeprecationWarning')
def test_dask_local_cluster_gives_the_same_figures(local_rows, tmp_path):
    import distributed
    _, local = local_rows
    spec = _spec()
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        res = runner.run_cases(sp.expand(spec), spec.varied, tmp_path, scheduler=client,
                               stream=io.StringIO())
        addresses = set(client.scheduler_info()['workers'])
    assert res.ran == 4
    assert _figures(res.rows) == _figures(local.rows)
    assert {r['worker'] for r in res.rows} <= addresses


@pytest.mark.slow
def test_resume_after_an_interruption(local_rows, tmp_path):
    _, full = local_rows
    spec = _spec()
    cases = sp.expand(spec)
    seen = []

    def interrupt(row):
        seen.append(row)
        if len(seen) == 2:
            raise KeyboardInterrupt
    first = runner.run_cases(cases, spec.varied, tmp_path, workers=1, stream=io.StringIO(),
                             on_row=interrupt)
    assert first.interrupted and first.ran == 2
    assert len(runner.read_results(tmp_path / 'results.csv')[1]) == 2
    # a torn last line (killed mid-write) is dropped and rerun
    with open(tmp_path / 'results.csv', 'a') as f:
        f.write('c0009-xx,deadbeef,ok')
    log = io.StringIO()
    second = runner.run_cases(cases, spec.varied, tmp_path, workers=2, stream=log)
    assert second.skipped == 2 and second.ran == 2 and not second.interrupted
    assert 'already in' in log.getvalue()
    rows = runner.read_results(tmp_path / 'results.csv')[1]
    assert len(rows) == 4 and _figures(rows) == _figures(full.rows)
    third = runner.run_cases(cases, spec.varied, tmp_path, stream=io.StringIO())
    assert third.ran == 0 and third.skipped == 4


@pytest.mark.slow
def test_results_of_another_sweep_are_not_mixed(local_rows):
    out, _ = local_rows
    spec = _spec(vary={'controller.type': ['bhsmc']})
    with pytest.raises(ValueError, match='other columns'):
        runner.run_cases(sp.expand(spec), spec.varied, out, stream=io.StringIO())


@pytest.mark.slow
def test_report_tables_and_plots(local_rows, tmp_path):
    _, res = local_rows
    paths = report.write_report(res.rows, tmp_path, ['controller.type',
                                                     'parameters.crane_plant.m_c'], [], 'small')
    md = (tmp_path / 'summary.md').read_text()
    assert '## `controller.type`' in md and '## `parameters.crane_plant.m_c`' in md
    assert '| bhsmc | 2 | 1 |' in md and '| lqr | 2 | 1 |' in md
    assert '`cable_too_short`' in md
    assert {p.name for p in paths} == {'summary.md', 'boxplots.png'}   # one numeric key
    for p in paths:
        if p.suffix == '.png':
            assert p.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


@pytest.mark.slow
def test_heatmap_for_two_numeric_grid_keys(tmp_path):
    rows = [{'controller.type': c, 'a': str(a), 'b': str(b), 'status': 'ok',
             'swing_max_deg': str(a * b), 'settling_x_s': '1.0', 'overshoot_x_pct': '1.0'}
            for c in ('bhsmc', 'lqr') for a in (1.0, 2.0) for b in (3.0, 4.0)]
    rows[0]['status'] = 'diverged'
    paths = report.write_report(rows, tmp_path, ['controller.type', 'a', 'b'], [], 't')
    assert tmp_path / 'heatmap_swing_max_deg.png' in paths
    assert 'heatmap_swing_max_deg.png' in (tmp_path / 'summary.md').read_text()


def test_progress_plain_lines_and_bar():
    out = io.StringIO()
    prog = runner.Progress(3, stream=out, tty=False, interval=0.0)
    for s in ('ok', 'diverged', 'ok'):
        prog.update(s)
    lines = out.getvalue().splitlines()
    assert lines[-1].startswith('sweep: 3/3 cases (100 %)') and '1 not ok' in lines[-1]
    bar = io.StringIO()
    prog = runner.Progress(2, stream=bar, tty=True)
    prog.update('ok')
    assert '\r[' in bar.getvalue() and 'ETA' in bar.getvalue()


# ----------------------------------------------------------------------------- CLI

def _cli(*args, **kw):
    return subprocess.run([PY, '-m', 'crane_ros.cli.main', 'sweep', *args],
                          capture_output=True, text=True, timeout=300, **kw)


@pytest.mark.slow
def test_cli_refuses_a_bad_spec_with_exit_2_naming_the_key(tmp_path):
    spec = tmp_path / 's.yaml'
    spec.write_text(yaml.safe_dump({'base': 'paper_5_1_step',
                                    'vary': {'parameters.crane_plant.rho': [3e5, 0.0]}}))
    proc = _cli(str(spec), '--out', str(tmp_path / 'o'))
    assert proc.returncode == 2, proc.stderr
    assert 'vary.parameters.crane_plant.rho' in proc.stderr
    assert not (tmp_path / 'o' / 'results.csv').exists()


@pytest.mark.slow
def test_cli_dry_run_and_shipped_robustness_spec(tmp_path):
    proc = _cli(str(Path(scenario_file('paper_5_1_step')).parent.parent / 'sweeps'
                    / 'robustness.yaml'), '--out', str(tmp_path), '--dry-run')
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 108
    assert "controller.type='lqr'" in lines[-1] and 'seed=' in lines[-1]


@pytest.mark.slow
def test_cli_sweep_writes_results_summary_and_resumes(tmp_path):
    spec = tmp_path / 's.yaml'
    spec.write_text(yaml.safe_dump({'base': 'paper_5_1_step', 'duration': 0.5,
                                    'vary': {'controller.type': ['bhsmc', 'lqr']}}))
    out = tmp_path / 'o'
    proc = _cli(str(spec), '--out', str(out), '--workers', '2', '--progress', 'plain')
    assert proc.returncode == 0, proc.stderr
    assert 'sweep: 2/2 cases' in proc.stderr
    with open(out / 'results.csv') as f:
        assert sorted(r['controller.type'] + ':' + r['status'] for r in csv.DictReader(f)) \
            == ['bhsmc:ok', 'lqr:ok']
    assert (out / 'summary.md').is_file() and (out / 'boxplots.png').is_file()
    again = _cli(str(spec), '--out', str(out), '--progress', 'plain')
    assert again.returncode == 0 and '2 of 2 cases already in' in again.stderr


# ----------------------------------------------------------------------------- graph engine

@pytest.mark.slow
@pytest.mark.integration
def test_graph_engine_case_matches_the_simulation(tmp_path, rosenv):
    """One lock-step graph case with recording: its bag gives the simulation's figures."""
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    spec = tmp_path / 'g.yaml'
    spec.write_text(yaml.safe_dump({'base': 'paper_5_1_step', 'duration': 1.5,
                                    'vary': {'controller.type': ['bhsmc']}}))
    proc = _cli(str(spec), '--out', str(tmp_path / 'g'), '--engine', 'graph',
                '--timeout', '240', '--progress', 'plain', env=env)
    assert proc.returncode == 0, proc.stderr[-3000:]
    _, rows = runner.read_results(tmp_path / 'g' / 'results.csv')
    assert len(rows) == 1 and rows[0]['status'] == 'ok', rows
    bag = Path(rows[0]['bag'])
    assert bag.is_dir() and list(bag.glob('*.mcap'))
    sim = engine.run_case(sp.expand(sp.load_spec(spec))[0].doc)
    for k in engine.METRIC_COLUMNS:
        g, s = float(rows[0][k]), sim.metrics[k]
        assert (math.isnan(g) and math.isnan(s)) or g == pytest.approx(s, rel=1e-9,
                                                                          abs=1e-12), k


@pytest.mark.slow
def test_cli_ctrl_c_keeps_finished_rows_and_a_rerun_finishes(tmp_path):
    """SIGINT to the whole process group (a terminal's Ctrl-C): exit 130, rows kept."""
    import os
    import signal
    import time

    spec = tmp_path / 's.yaml'
    # 10 cases of 3 s: >= 0.3 s each even on an idle machine, time to interrupt after 2
    spec.write_text(yaml.safe_dump({'base': 'paper_5_1_step', 'duration': 3.0,
                                    'vary': {'seed': list(range(1, 11))}}))
    out = tmp_path / 'o'
    with open(tmp_path / 'log.txt', 'w') as log:
        proc = subprocess.Popen([PY, '-m', 'crane_ros.cli.main', 'sweep', str(spec), '--out',
                                 str(out), '--workers', '1', '--progress', 'plain'],
                                stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        try:
            deadline = time.monotonic() + 240
            while time.monotonic() < deadline and proc.poll() is None:
                if len(runner.read_results(out / 'results.csv')[1]) >= 2:
                    break
                time.sleep(0.1)
            assert proc.poll() is None, 'the sweep ended before it could be interrupted'
            os.killpg(proc.pid, signal.SIGINT)
            assert proc.wait(timeout=120) == 130
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    kept = runner.read_results(out / 'results.csv')[1]
    assert 2 <= len(kept) < 10 and all(r['status'] == 'ok' for r in kept), kept
    again = _cli(str(spec), '--out', str(out), '--workers', '2', '--progress', 'plain')
    assert again.returncode == 0, again.stderr
    assert f'{len(kept)} of 10 cases already in' in again.stderr
    rows = runner.read_results(out / 'results.csv')[1]
    assert sorted(int(r['seed']) for r in rows) == list(range(1, 11))


@pytest.mark.slow
def test_parquet_when_pyarrow_is_present(local_rows):
    pq = pytest.importorskip('pyarrow.parquet')
    out, res = local_rows
    table = pq.read_table(out / 'results.parquet')
    assert table.num_rows == 4
    assert table.column_names == res.header
    assert sorted(table.column('swing_max_deg').to_pylist(), key=str) == sorted(
        (float(r['swing_max_deg']) for r in res.rows), key=str)


@pytest.mark.slow
@settings(max_examples=15, deadline=None)
@given(good=st.floats(2000.0, 9000.0), bad=st.one_of(st.floats(-1e4, 0.0),
                                                     st.sampled_from(['heavy', True])),
       where=st.sampled_from(['/**', 'crane_plant', 'crane_controller']))
def test_any_refused_value_is_named_with_its_key(good, bad, where):
    key = f'parameters.{where}.m_c'
    with pytest.raises(SweepError) as info:
        sp.expand(sp.parse_spec({'base': 'paper_5_1_step', 'set': {'initial_state.2': 1.0},
                                 'vary': {key: [good, bad]}}))
    assert info.value.key == f'vary.{key}', info.value
    assert repr(bad) in str(info.value)


def test_a_refusal_caused_by_another_key_names_the_varied_key():
    # a 1000 kg plant hangs on a 0.043 m cable at psi = 0: below min_cable_length
    exc = _refused({'base': 'paper_5_1_step', 'vary': {'parameters.crane_plant.m_c': [1000.0],
                                                       'seed': [1, 2]}})
    assert exc.key == 'vary.parameters.crane_plant.m_c', exc
    assert 'initial_state[2]' in str(exc) and 'cable length' in str(exc)
