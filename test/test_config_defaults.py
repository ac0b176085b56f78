"""The shipped parameter YAML files agree with the parameter dataclasses' defaults."""

from __future__ import annotations

import dataclasses

import pytest
import yaml

from crane_ros.disturbance import DisturbanceConfig
from crane_ros.model import CraneParams
from crane_ros.params import from_dict
from crane_ros.paths import config_file
from crane_ros.plant import PlantConfig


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
