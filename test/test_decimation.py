"""Decimated derived topics: every Nth reference, surfaces, payload.

``reference_decimation`` and ``surfaces_decimation`` (crane_controller) and
``payload_decimation`` (crane_plant): integers >= 1, default 1 (full rate), refused at the
scenario key they come from otherwise; a recorded run with decimated topics is analysed
like a full-rate one (metrics, plots, the joined arrays with NaN between the published
samples), and afbhsmc with the tuner in another process refuses a decimated reference.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from test_scenario import _edit
import yaml

from crane_ros.control.pipeline import ControllerConfig
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.simulator import PlantConfig
from crane_ros.runconfig import RunConfig
from crane_ros.runconfig.scenario import parse_scenario, ScenarioError

MS = 1_000_000
PARAMS = (('crane_controller', 'reference_decimation'), ('crane_controller',
                                                         'surfaces_decimation'),
          ('crane_plant', 'payload_decimation'))


def test_the_default_is_full_rate():
    cfg = RunConfig()
    assert (cfg.controller.reference_decimation, cfg.controller.surfaces_decimation,
            cfg.plant.payload_decimation) == (1, 1, 1)


@pytest.mark.parametrize('node, name', PARAMS)
@pytest.mark.parametrize('value', [0, -3, 1.5, True, 'ten'])
def test_a_bad_decimation_is_refused_at_its_key(node, name, value):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(_edit(f'parameters.{node}.{name}', value), 'bad.yaml')
    assert info.value.key == f'parameters.{node}.{name}', str(info.value)
    assert 'integer' in info.value.reason, str(info.value)


def test_a_decimation_is_typed_into_the_run_configuration_and_its_parameter_file():
    data = _edit('parameters.crane_controller.reference_decimation', 10.0)
    data = _edit('parameters.crane_plant.payload_decimation', 4, base=data)
    sc = parse_scenario(data, 'a.yaml')
    assert sc.config.controller.reference_decimation == 10    # 10.0 -> int
    assert sc.config.plant.payload_decimation == 4
    assert sc.config.controller.surfaces_decimation == 1
    from crane_ros.runconfig import ros_parameters
    params = ros_parameters(sc.config, use_sim_time=True)
    assert params['crane_controller']['ros__parameters']['reference_decimation'] == 10
    assert params['crane_plant']['ros__parameters']['payload_decimation'] == 4


@pytest.mark.parametrize('cls, name', [(ControllerConfig, 'reference_decimation'),
                                       (ControllerConfig, 'surfaces_decimation'),
                                       (PlantConfig, 'payload_decimation')])
def test_the_dataclasses_refuse_a_decimation_below_one(cls, name):
    with pytest.raises(ParameterError, match=f"'{name}' must be an integer >= 1"):
        cls(**{name: 0})
    assert getattr(cls(**{name: 7}), name) == 7


# ----------------------------------------------------------------------------- a real bag

def _run(tmp_path, rosenv, params: dict, layout: str | None = None, analysis: bool = True
         ) -> subprocess.CompletedProcess:
    from crane_ros.runconfig.paths import scenario_file
    scenario = yaml.safe_load(scenario_file('paper_5_1_step').read_text())
    scenario['parameters'] = params
    (tmp_path / 'dec.yaml').write_text(yaml.safe_dump(scenario))
    env = dict(rosenv)
    env.pop('ROS_DOMAIN_ID')
    argv = [sys.executable, '-m', 'crane_ros.cli.main', 'run', str(tmp_path / 'dec.yaml'),
            '--mode', 'lockstep', '--duration', '1.5', '--out', str(tmp_path),
            '--progress', 'plain']
    argv += [] if analysis else ['--no-analysis']
    argv += ['--layout', layout] if layout else []
    return subprocess.run(argv, env=env, capture_output=True, text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.integration
def test_a_run_with_decimated_topics_is_recorded_and_analysed(tmp_path, rosenv):
    res = _run(tmp_path, rosenv, {
        'crane_controller': {'reference_decimation': 10, 'surfaces_decimation': 4},
        'crane_plant': {'payload_decimation': 5}})
    assert res.returncode == 0, res.stdout + res.stderr
    run_dir = next(tmp_path.glob('*/bag')).parent
    from crane_ros.bag import load_bag
    from crane_ros.bag.reader import read_bag
    from crane_ros.metrics import run_metrics
    run = load_bag(run_dir / 'bag')
    n = len(run)
    assert n >= 1400, f'{n} states'
    first = int(run.stamp[0])
    for topic, every, field in (('/crane/reference', 10, 'reference'),
                                ('/crane/controller/surfaces', 4, 'surfaces'),
                                ('/crane/payload', 5, 'payload')):
        td = run.get(topic)
        assert td is not None, f'{topic} not recorded'
        # lock-step answers every state: the published samples are exactly every Nth one
        assert set(np.diff(np.sort(td.stamp)).tolist()) == {every * MS}, topic
        assert abs(len(td) - n / every) <= 2, (topic, len(td), n)
        rows = np.isfinite(getattr(run, field)).all(axis=1)
        assert rows.sum() == len(td), f'{field}: {rows.sum()} finite rows, {len(td)} samples'
        assert np.array_equal(run.stamp[rows], np.sort(td.stamp)), field
        assert ((run.stamp[rows] - first) // MS % every == (td.stamp.min() - first) // MS
                % every).all()
    # the command and the states stay full rate; every state answered
    assert np.isfinite(run.u).all(axis=1).sum() >= n - 1
    # payload where not published: from the state by the model (bag.dataset.payload_path)
    from crane_ros.bag.dataset import payload_path
    assert np.isfinite(payload_path(run)).all()
    m = run_metrics(read_bag(run_dir / 'bag'))
    for surface, figures in m.surfaces.items():
        assert all(np.isfinite(v) for v in figures.values()), (surface, figures)
    assert m.counts['/crane/reference'] == len(run.get('/crane/reference'))
    plots = sorted((run_dir / 'plots').glob('*.png'))
    assert len(plots) >= 3, f'plots: {plots}\n{res.stdout}'
    assert 'reference' in res.stdout or 'surface' in res.stdout, res.stdout


@pytest.mark.slow
@pytest.mark.integration
def test_afbhsmc_with_a_remote_tuner_refuses_a_decimated_reference(tmp_path, rosenv):
    res = _run(tmp_path, rosenv, {'crane_controller': {'reference_decimation': 10}},
               layout='plant,controller;fuzzy_tuner;recorder', analysis=False)
    text = res.stdout + res.stderr
    logs = ''.join(p.read_text() for p in tmp_path.glob('*/logs/*.log'))
    assert res.returncode != 0, text
    assert "'reference_decimation' must be 1 with controller_type afbhsmc" in text + logs, (
        text + logs)
