"""Unit and property tests of the disturbance pulse schedules."""

from __future__ import annotations

from itertools import pairwise

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.disturbance import (
    DisturbanceConfig,
    Edge,
    edges,
    effort_at,
    Pulse,
    random_pulses,
    schedule,
)


def _cfg(**kw) -> DisturbanceConfig:
    return DisturbanceConfig(**kw)


def test_explicit_pulse_gives_two_edges():
    cfg = _cfg(pulse_joint=('trolley_x',), pulse_start=(2.0,), pulse_width=(1.0,),
               pulse_amplitude=(500.0,))
    assert edges(schedule(cfg)) == [Edge(2.0, (500.0, 0.0, 0.0)), Edge(3.0, (0.0, 0.0, 0.0))]


def test_overlapping_pulses_on_one_joint_add_up():
    pulses = [Pulse('bridge_y', 1.0, 2.0, 100.0), Pulse('bridge_y', 2.0, 2.0, 50.0)]
    e = edges(pulses)
    assert [(x.t, x.effort[1]) for x in e] == [(1.0, 100.0), (2.0, 150.0), (3.0, 50.0),
                                                (4.0, 0.0)]
    assert effort_at(pulses, 2.5)[1] == 150.0
    assert effort_at(pulses, 4.0)[1] == 0.0


def test_back_to_back_equal_pulses_merge():
    pulses = [Pulse('drum_psi', 0.0, 1.0, 10.0), Pulse('drum_psi', 1.0, 1.0, 10.0)]
    assert [(x.t, x.effort[2]) for x in edges(pulses)] == [(0.0, 10.0), (2.0, 0.0)]


RANDOM = dict(random_count=(3, 2, 1), random_amplitude_min=(100.0, 200.0, 50.0),
              random_amplitude_max=(300.0, 400.0, 80.0), random_width_min=(0.2, 0.3, 0.4),
              random_width_max=(0.5, 0.6, 0.7), random_window_start=5.0,
              random_window_end=20.0)


def test_same_seed_same_pulses_other_seed_other_pulses():
    a = random_pulses(_cfg(seed=7, **RANDOM))
    b = random_pulses(_cfg(seed=7, **RANDOM))
    c = random_pulses(_cfg(seed=8, **RANDOM))
    assert a == b
    assert a != c
    assert [p.joint for p in a].count('trolley_x') == 3


@settings(max_examples=50, deadline=None)
@given(seed=st.integers(0, 2**31 - 1))
def test_random_pulses_respect_ranges(seed):
    cfg = _cfg(seed=seed, **RANDOM)
    for p in random_pulses(cfg):
        i = p.index
        assert cfg.random_window_start <= p.start and p.end <= cfg.random_window_end + 1e-12
        assert cfg.random_width_min[i] <= p.width <= cfg.random_width_max[i]
        assert cfg.random_amplitude_min[i] <= abs(p.amplitude) <= cfg.random_amplitude_max[i]


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(['trolley_x', 'bridge_y', 'drum_psi']),
                          st.floats(0, 10), st.floats(0.01, 3), st.floats(-1e4, 1e4)),
                max_size=8))
def test_edges_reproduce_effort_at_every_time(specs):
    pulses = [Pulse(j, round(s, 3), round(w, 3), a) for j, s, w, a in specs if round(w, 3) > 0]
    e = edges(pulses)
    assert all(a.t < b.t for a, b in pairwise(e))
    for t in [x / 10 for x in range(140)]:
        current = (0.0, 0.0, 0.0)
        for edge in e:
            if edge.t <= t:
                current = edge.effort
        assert list(current) == pytest.approx(list(effort_at(pulses, t)), abs=1e-6)
    if e:  # zero-amplitude pulses give no edge at all
        assert e[-1].effort == (0.0, 0.0, 0.0)


@pytest.mark.parametrize('kw, fragment', [
    (dict(pulse_joint=('trolley_x',)), "'pulse_start'"),
    (dict(pulse_joint=('nope',), pulse_start=(1.0,), pulse_width=(1.0,),
          pulse_amplitude=(1.0,)), "'pulse_joint[0]'"),
    (dict(pulse_joint=('trolley_x',), pulse_start=(1.0,), pulse_width=(0.0,),
          pulse_amplitude=(1.0,)), "'pulse_width[0]'"),
    (dict(pulse_joint=('trolley_x',), pulse_start=(-1.0,), pulse_width=(1.0,),
          pulse_amplitude=(1.0,)), "'pulse_start[0]'"),
    (dict(pulse_joint=('trolley_x',), pulse_start=(1.0,), pulse_width=(1.0,),
          pulse_amplitude=(float('nan'),)), "'pulse_amplitude[0]'"),
    (dict(random_count=(-1, 0, 0)), "'random_count[0]'"),
    (dict(random_amplitude_min=(5.0, 0.0, 0.0), random_amplitude_max=(1.0, 0.0, 0.0)),
     "'random_amplitude_min[0]'"),
    (dict(random_count=(1, 0, 0), random_window_start=0.0, random_window_end=0.1),
     "'random_window_end'"),
    (dict(lead_time=-0.1), "'lead_time'"),
])
def test_bad_schedules_are_refused_naming_the_parameter(kw, fragment):
    with pytest.raises(ParameterError, match=fragment.replace('[', r'\[').replace(']', r'\]')):
        _cfg(**kw)
