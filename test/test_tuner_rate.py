"""The tuner-rate rule shared by the tuner and the controller (crane_ros.tuner_rate)."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st
import pytest

from crane_ros.tuner_rate import DT_NS, is_tick, lambda1_tick


@given(k=st.integers(0, 10**7), n=st.integers(1, 200), offset=st.integers(0, DT_NS - 1),
       base=st.integers(0, 10**6))
def test_the_latest_tick_at_least_one_tick_old(k, n, offset, base):
    t0 = base * DT_NS + offset            # real time: any origin; lock-step: 0
    stamp = t0 + k * DT_NS
    tick = lambda1_tick(stamp, n)
    if tick is None:
        assert (stamp // DT_NS) // n == 0   # no tick one tick old yet
        return
    assert is_tick(tick, n)                              # it is a tick the tuner answers
    assert n <= (stamp - tick) // DT_NS < 2 * n          # at least one tick old, the latest
    assert (stamp - tick) % DT_NS == 0                   # on the same stamp grid


@pytest.mark.parametrize('n, expect', [
    (1, [None, 0, 1, 2, 3]),              # the contract's k-1 rule
    (2, [None, None, 0, 0, 2]),
    (3, [None, None, None, 0, 0]),
])
def test_small_cases(n, expect):
    got = [lambda1_tick(k * DT_NS, n) for k in range(5)]
    assert got == [None if e is None else e * DT_NS for e in expect]


def test_ticks_are_every_nth_state():
    assert [k for k in range(25) if is_tick(k * DT_NS, 10)] == [0, 10, 20]
    assert all(is_tick(k * DT_NS, 1) for k in range(5))


@pytest.mark.parametrize('cls, field', [
    ('crane_ros.controller:ControllerConfig', 'lambda1_decimation'),
    ('crane_ros.nodes.fuzzy_tuner_node:TunerNodeParams', 'lambda1_decimation'),
])
@pytest.mark.parametrize('bad', [0, -1, 1001])
def test_bad_decimation_is_refused_naming_the_parameter(cls, field, bad):
    import importlib
    mod, name = cls.split(':')
    if 'nodes' in mod:
        pytest.importorskip('rclpy')
    klass = getattr(importlib.import_module(mod), name)
    from crane_ros.params import ParameterError
    with pytest.raises((ParameterError, ValueError), match=field):
        klass(**{field: bad})
