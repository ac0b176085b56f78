"""The shipped parameter YAML files agree with the parameter dataclasses' defaults."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from crane_ros.parameters.fields import from_dict
from crane_ros.plant.disturbance import DisturbanceConfig
from crane_ros.plant.model import CraneParams
from crane_ros.plant.simulator import PlantConfig
from crane_ros.runconfig.paths import config_file


def _section(filename: str, node: str) -> dict:
    data = yaml.safe_load(config_file(filename).read_text())
    return data[node]['ros__parameters']


@pytest.mark.parametrize('filename, node, cls', [
    ('crane.yaml', '/**', CraneParams),
    ('crane.yaml', 'crane_plant', PlantConfig),
    ('disturbance.yaml', 'crane_disturbance', DisturbanceConfig),
])
def test_yaml_equals_dataclass_defaults(filename, node, cls):
    values = _section(filename, node)
    names = {f.name for f in dataclasses.fields(cls)}
    assert set(values) == names, f'{filename}:{node} keys differ from {cls.__name__} fields'
    values = {k: (None if v == 'auto' else v) for k, v in values.items()}
    assert from_dict(cls, values) == cls()


@pytest.mark.parametrize('gain_set', ['tuned', 'paper'])
def test_the_shipped_files_build_the_default_run_configuration(gain_set):
    """config/*.yaml, built into every node's parameter classes, are the classes' defaults
    (the gains: the named gain set), and serialise back to the same values."""
    from crane_ros.control.bhsmc import GAIN_SETS
    from crane_ros.runconfig import build, ros_parameters, RunConfig, shipped_parameters
    from crane_ros.runconfig.paths import config_dir

    shipped = shipped_parameters(config_dir(), gain_set)
    sections = {node: {**shipped.get('/**', {}), **shipped.get(node, {})}
                for node in shipped if node != '/**'}
    cfg = build(sections, lambda node, name: f'{node}.{name}')
    gains = GAIN_SETS[gain_set]
    default = RunConfig()
    want = RunConfig(gains=gains,
                     controller=dataclasses.replace(default.controller, gain_set=gain_set),
                     tuner=dataclasses.replace(default.tuner, lambda1=gains.lambda1))
    assert cfg == want
    params = ros_parameters(cfg, use_sim_time=False)
    again = build({n: v['ros__parameters'] for n, v in params.items()}, lambda n, k: k)
    assert again == cfg


def test_crane_ros_config_names_the_config_directory(tmp_path, monkeypatch):
    from crane_ros.runconfig.paths import config_dir
    (tmp_path / 'crane.yaml').write_text('{}\n')
    monkeypatch.setenv('CRANE_ROS_CONFIG', str(tmp_path))
    assert config_dir() == tmp_path
    monkeypatch.setenv('CRANE_ROS_CONFIG', str(tmp_path / 'missing'))   # falls back
    assert config_dir() != tmp_path and (config_dir() / 'crane.yaml').is_file()
