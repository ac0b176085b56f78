"""Validation of setpoint, effort-command and lambda1 message contents."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from crane_ros.names import ACTUATED_JOINTS
from crane_ros.validation import (
    joint_vector,
    lambda1_vector,
    psi_range,
    Rejected,
    setpoint_targets,
    stamp_ns,
    Workspace,
)

WS = Workspace(x=(-1.0, 20.0), y=(0.0, 20.0), psi=(-0.2, 90.0))


@pytest.mark.parametrize('names, positions, expected', [
    (['trolley_x', 'bridge_y', 'drum_psi'], [10.0, 10.0, 15.0], {0: 10.0, 1: 10.0, 2: 15.0}),
    (['drum_psi'], [3.0], {2: 3.0}),
    (['bridge_y', 'trolley_x'], [1.0, 2.0], {1: 1.0, 0: 2.0}),
    (['trolley_x'], [20.0], {0: 20.0}),
])
def test_setpoint_accepts_subsets(names, positions, expected):
    assert setpoint_targets(names, positions, ACTUATED_JOINTS, WS) == expected


@pytest.mark.parametrize('names, positions, reason', [
    ([], [], 'no joint'),
    (['trolley_x'], [1.0, 2.0], 'positions'),
    (['trolley_x', 'trolley_x'], [1.0, 2.0], 'duplicate'),
    (['swing_x'], [0.0], 'unknown'),
    (['trolley'], [1.0], 'unknown'),
    (['trolley_x'], [math.nan], 'non-finite'),
    (['bridge_y'], [math.inf], 'non-finite'),
    (['trolley_x'], [20.5], 'workspace'),
    (['bridge_y'], [-0.1], 'workspace'),
    (['drum_psi'], [91.0], 'workspace'),
])
def test_setpoint_rejections_name_the_reason(names, positions, reason):
    with pytest.raises(Rejected, match=reason):
        setpoint_targets(names, positions, ACTUATED_JOINTS, WS)


@settings(deadline=None)
@given(st.floats(allow_nan=True, allow_infinity=True))
def test_setpoint_result_is_always_inside_workspace(v):
    try:
        out = setpoint_targets(['drum_psi'], [v], ACTUATED_JOINTS, WS)
    except Rejected:
        assert not (math.isfinite(v) and -0.2 <= v <= 90.0)
    else:
        assert -0.2 <= out[2] <= 90.0


def test_psi_range_from_cable_limits():
    lo, hi = psi_range(0.1, 30.0, 0.1635, 0.31)
    assert 0.1635 + 0.31 * lo == pytest.approx(0.1)
    assert 0.1635 + 0.31 * hi == pytest.approx(30.0)
    lo2, hi2 = psi_range(0.1, 30.0, 0.1635, 0.31, margin=0.05)
    assert lo2 > lo and hi2 < hi


def test_effort_command_reorders_and_rejects():
    out = joint_vector(['drum_psi', 'trolley_x', 'bridge_y'], [3.0, 1.0, 2.0],
                       ACTUATED_JOINTS)
    assert out.tolist() == [1.0, 2.0, 3.0]
    with pytest.raises(Rejected, match='non-finite'):
        joint_vector(list(ACTUATED_JOINTS), [1.0, math.nan, 2.0], ACTUATED_JOINTS)
    with pytest.raises(Rejected, match='missing'):
        joint_vector(['trolley_x'], [1.0], ACTUATED_JOINTS)
    with pytest.raises(Rejected, match='beyond'):
        joint_vector(list(ACTUATED_JOINTS), [1.0, 2.0, 5e4], ACTUATED_JOINTS,
                     limit=[1e4, 1.5e4, 3e4])


@pytest.mark.parametrize('values, reason', [
    ([0.05, 0.06], '3 values'),
    ([math.nan, 0.06, 0.01], 'non-finite'),
    ([0.05, 0.0, 0.01], '> 0'),
    ([0.05, 0.06, -0.01], '> 0'),
    ([0.05, 0.06, 0.5], 'outside'),
])
def test_lambda1_rejections(values, reason):
    with pytest.raises(Rejected, match=reason):
        lambda1_vector(values, [0.01, 0.01, 0.001], [0.2, 0.2, 0.1])


def test_lambda1_accepts_in_bounds():
    assert lambda1_vector([0.05, 0.06, 0.01], [0.01] * 3, [0.2] * 3) == (0.05, 0.06, 0.01)


def test_stamp():
    assert stamp_ns(1, 5) == 1_000_000_005
    with pytest.raises(Rejected):
        stamp_ns(-1, 0)
    with pytest.raises(Rejected):
        stamp_ns(0, 1_000_000_000)
