"""Controller configuration: shipped YAML equals the dataclass defaults; validation."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml

from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.control.lqr import LqrParams
from crane_ros.control.pipeline import Controller, ControllerConfig
from crane_ros.parameters.fields import from_dict, ParameterError
from crane_ros.plant.model import CraneParams

ROOT = Path(__file__).resolve().parent.parent


def test_shipped_controller_yaml_equals_defaults():
    doc = yaml.safe_load((ROOT / 'config' / 'controller.yaml').read_text())
    values = {k: (None if v == '' else v)
              for k, v in doc['crane_controller']['ros__parameters'].items()}
    lqr_keys = {f.name for f in dataclasses.fields(LqrParams)}
    assert from_dict(ControllerConfig, {k: v for k, v in values.items()
                                        if k not in lqr_keys}) == ControllerConfig()
    assert from_dict(LqrParams, {k: v for k, v in values.items()
                                 if k in lqr_keys}) == LqrParams()


@pytest.mark.parametrize('field, value', [
    ('controller_type', 'pid'), ('trajectory', 'cubic'), ('v_max', (1.0, 0.0, 1.0)),
    ('x_range', (5.0, 1.0)), ('u_max', (1.0, 1.0)), ('lambda1_timeout', 0.0),
    ('lambda1_ratio_range', (0.0, 2.0)), ('gain_set', 'fast'),
    ('initial_target', (1.0, 2.0)), ('initial_target', (1.0, 2.0, float('nan'))),
    ('payload_estimator_time_constant', 0.0), ('payload_mass_range', (1.1, 2.0)),
    ('payload_mass_range', (0.5,)), ('payload_estimation', 'yes'),
    ('cable_stiffness_margin', -0.1),
])
def test_config_validation(field, value):
    with pytest.raises(ParameterError, match=field):
        dataclasses.replace(ControllerConfig(), **{field: value})


def test_workspace_psi_from_cable_limits():
    crane = CraneParams()
    cfg = ControllerConfig()
    ws = cfg.workspace(crane)
    margin = cfg.cable_margin
    assert margin > 0.0
    assert crane.dd + crane.r * ws.psi[0] == pytest.approx(crane.min_cable_length + margin)
    assert crane.dd + crane.r * ws.psi[1] == pytest.approx(crane.max_cable_length - margin)


def test_pipeline_holds_first_state_then_follows_setpoint():
    ctl = Controller(ControllerConfig(), TUNED_GAINS, CraneParams())
    x = [1.0, 2.0, 3.0] + [0.0] * 9
    out = ctl.step(0, x)
    assert out.ref_pos == [1.0, 2.0, 3.0]
    ctl.push_setpoint(5_000_000, {2: 4.0})
    assert ctl.step(1_000_000, x).ref_pos == [1.0, 2.0, 3.0]
    out = ctl.step(5_000_000, x)
    assert out.applied_setpoints == [(5_000_000, {2: 4.0})]
    assert ctl.reference.targets == (1.0, 2.0, 4.0)


def test_initial_target_is_applied_at_the_first_state():
    cfg = ControllerConfig(initial_target=(2.0, 3.0, 4.0))
    ctl = Controller(cfg, TUNED_GAINS, CraneParams())
    out = ctl.step(0, [0.0] * 12)
    assert out.applied_setpoints == [(0, {0: 2.0, 1: 3.0, 2: 4.0})]
    # a start below the workspace's shortest cable: the trolley and bridge wait for the
    # payload estimate's first sample (cable_floor), the drum moves at once
    assert ctl.reference.targets == (0.0, 0.0, 4.0)
    for k in (1, 2):
        ctl.step(k * 1_000_000, [0.0] * 12)
    assert ctl.reference.targets == (2.0, 3.0, 4.0)


@pytest.mark.parametrize('target, axis', [
    ((100.0, 3.0, 4.0), 0), ((2.0, -5.0, 4.0), 1), ((2.0, 3.0, 1e4), 2), ((2.0, 3.0, -1e4), 2)])
def test_controller_refuses_an_initial_target_outside_the_workspace(target, axis):
    # the node's rule applies to a controller built directly (a pure simulation)
    cfg = ControllerConfig(initial_target=target)
    match = rf"'initial_target\[{axis}\]'.*outside the workspace"
    with pytest.raises(ParameterError, match=match):
        Controller(cfg, TUNED_GAINS, CraneParams())


def test_accepted_target_merges_setpoints_over_the_held_first_state():
    ctl = Controller(ControllerConfig(), TUNED_GAINS, CraneParams())
    assert all(math.isnan(v) for v in ctl.accepted_target())     # nothing known yet
    assert ctl.push_setpoint(0, {1: 3.0})
    got = ctl.accepted_target()
    assert math.isnan(got[0]) and got[1] == 3.0 and math.isnan(got[2])
    ctl.step(0, [1.0, 2.0, 5.0] + [0.0] * 9)
    assert ctl.accepted_target() == (1.0, 3.0, 5.0)              # held x and psi known now
    assert ctl.push_setpoint(7_000_000, {0: 4.0, 2: 6.0})        # future: accepted already
    assert ctl.accepted_target() == (4.0, 3.0, 6.0)


def test_a_full_queue_accepts_nothing():
    ctl = Controller(ControllerConfig(max_pending_setpoints=1), TUNED_GAINS, CraneParams())
    assert ctl.push_setpoint(5, {0: 1.0})
    assert not ctl.push_setpoint(6, {0: 2.0})
    assert ctl.accepted_target()[0] == 1.0


def test_afbhsmc_pipeline_applies_lambda1():
    x = [0.0, 0.0, 5.0] + [0.0] * 9
    outs = []
    for lam in (None, (20.0, 20.0, 20.0)):
        ctl = Controller(ControllerConfig(controller_type='afbhsmc'), TUNED_GAINS,
                         CraneParams())
        ctl.step(0, x)
        ctl.push_setpoint(0, {0: 1.0})
        ctl.step(1_000_000, x)
        outs.append(ctl.step(100_000_000, x, lam))
    assert outs[0].u != outs[1].u
