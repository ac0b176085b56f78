"""Unit tests of the plant logic (ZOH, watchdog, disturbance queue, fault latch), no ROS."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.simulator import DT_NS, model, PlantConfig, PlantSim

P = model.CraneParams()
PSI0 = 10.0


def _sim(**kw) -> PlantSim:
    kw.setdefault('initial_state', (0.0, 0.0, PSI0, 0.0, 0.0, 0.0))
    return PlantSim(P, PlantConfig(**kw))


def _hold() -> float:
    return model.holding_torque([0, 0, PSI0, 0, 0, 0], P)


def test_before_first_command_the_drum_holds_the_load_without_fault():
    sim = _sim()
    for _ in range(100):
        res = sim.advance()
        assert not res.hold_started and res.fault is None
    assert np.allclose(sim.x, model.rest_state(psi=PSI0, p=P), atol=1e-9)


def test_command_is_held_between_updates():
    sim = _sim()
    sim.set_command(0, [1000.0, 0.0, _hold()])
    applied = [sim.advance().applied[0] for _ in range(10)]
    assert applied == [1000.0] * 10
    assert sim.x[6] > 0


def test_watchdog_safe_hold_fault_and_resume():
    sim = _sim(command_timeout=0.02)
    sim.set_command(0, [5000.0, -5000.0, _hold()])
    results = [sim.advance() for _ in range(40)]
    started = [i for i, r in enumerate(results) if r.hold_started]
    assert started == [21]   # first step more than 20 ms after the command (k = 0)
    assert list(results[30].applied[:2]) == [0.0, 0.0]
    assert math.isclose(results[30].applied[2], model.holding_torque(sim.x[:6], P), rel_tol=1e-3)
    sim.set_command(sim.stamp_ns, [100.0, 0.0, _hold()])
    res = sim.advance()
    assert res.hold_ended and res.applied[0] == 100.0


def test_long_safe_hold_reports_command_lost_once():
    sim = _sim(command_timeout=0.02, command_loss_timeout=0.1)
    sim.set_command(0, [0.0, 0.0, _hold()])
    results = [sim.advance() for _ in range(400)]
    lost = [i for i, r in enumerate(results) if r.command_lost]
    assert lost == [121]   # hold from step 21, lost 100 ms later, reported once
    assert sim.holding


def test_effort_limits_saturate_the_applied_input():
    sim = _sim(effort_limit=(1000.0, 2000.0, 30000.0))
    sim.set_command(0, [1e6, -1e6, _hold()])
    res = sim.advance()
    assert list(res.applied[:2]) == [1000.0, -2000.0]


def test_disturbance_applies_from_its_stamp():
    sim = _sim()
    sim.set_command(0, [0.0, 0.0, _hold()])
    assert not sim.add_disturbance(5 * DT_NS, np.array([2000.0, 0.0, 0.0]))
    xs = []
    for _ in range(10):
        sim.set_command(sim.stamp_ns, [0.0, 0.0, _hold()])
        sim.advance()
        xs.append(sim.x[6])
    assert xs[4] == pytest.approx(0.0, abs=1e-12)   # steps 0..4 undisturbed
    assert xs[5] > 0.0


def test_late_disturbance_is_counted_and_applied_now():
    sim = _sim()
    for _ in range(10):
        sim.advance()
    assert sim.add_disturbance(2 * DT_NS, np.array([0.0, 100.0, 0.0]))
    assert sim.late_disturbances == 1
    sim.advance()
    assert list(sim.disturbance) == [0.0, 100.0, 0.0]


def test_model_fault_latches_and_holds_last_valid_state():
    # Drum torque far beyond the holding torque winds the cable in until it is too short.
    sim = _sim(initial_state=(0.0, 0.0, 0.5, 0.0, 0.0, 0.0), effort_limit=(1e4, 1e4, 1e6))
    fault = None
    for _ in range(3000):
        sim.set_command(sim.stamp_ns, [0.0, 0.0, 2e5])
        res = sim.advance()
        if res.fault:
            fault = res.fault
            break
    assert fault is not None and fault.split(':')[0] in ('cable_too_short', 'slack_rope')
    frozen = sim.x.copy()
    for _ in range(5):
        sim.advance()
    assert np.array_equal(sim.x, frozen) and np.all(np.isfinite(frozen))


@pytest.mark.parametrize('kw, name', [
    (dict(mode='fast'), 'mode'),
    (dict(substeps=0), 'substeps'),
    (dict(initial_state=(0.0,) * 5), 'initial_state'),
    (dict(initial_state=(0.0, 0.0, math.nan, 0.0, 0.0, 0.0)), 'initial_state[2]'),
    (dict(effort_limit=(1.0, -1.0, 1.0)), 'effort_limit[1]'),
    (dict(command_timeout=0.0), 'command_timeout'),
    (dict(command_loss_timeout=-1.0), 'command_loss_timeout'),
])
def test_bad_plant_config_is_refused(kw, name):
    with pytest.raises(ParameterError, match=re.escape(f"'{name}'")):
        PlantConfig(**kw)


def test_invalid_initial_state_is_refused():
    with pytest.raises(ParameterError, match='initial_state'):
        _sim(initial_state=(0.0, 0.0, -5.0, 0.0, 0.0, 0.0))  # cable shorter than minimum


@pytest.mark.parametrize('lags, expected', [
    ([0, -3], [False, False]),                          # on time: nothing to catch up
    ([1, 5, 20], [True, True, True]),                   # within the window: always
    ([1001], [False]),                                  # beyond the cap: resynchronise
    # beyond the window, gaining 1 step per chain step (cheap steps): goes on
    (list(range(120, 40, -1)), [True] * 80),
    # treading water 25 behind (a step costs 1 ms): stops at the end of the first window
    ([25] * 25, [True] * 19 + [False] + [True] * 5),
    # losing ground (a step costs more than 1 ms): stops at the end of the first window
    (list(range(30, 60)), [True] * 19 + [False] + [True] * 10),
])
def test_catch_up_chains_go_on_only_while_they_gain(lags, expected):
    """``CatchUp.allow``: within 20 steps of wall time a fresh command always steps on;
    further behind only while the chain gains at least 5 steps per 20, within 1000 steps
    (after a refusal the next chain starts afresh)."""
    from crane_ros.plant.simulator import CatchUp
    c = CatchUp(window=20, min_gain=5, cap=1000)
    assert [c.allow(lag) for lag in lags] == expected


def test_catch_up_forgets_a_chain_after_a_resynchronisation():
    from crane_ros.plant.simulator import CatchUp
    c = CatchUp(window=20, min_gain=5, cap=1000)
    assert all(c.allow(30) for _ in range(19))      # 19 steps of a chain treading water
    c.reset()                                       # the tick resynchronised
    assert all(c.allow(30) for _ in range(19))      # a new chain gets a whole window
    assert not c.allow(30)
    with pytest.raises(ValueError):
        CatchUp(window=20, min_gain=0)
