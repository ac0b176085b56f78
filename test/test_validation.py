"""Validation of setpoint, effort-command and lambda1 message contents."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from crane_ros.contract import names
from crane_ros.contract.cdr import JointStateDecoder, JointStateEncoder
from crane_ros.contract.decode import (
    decode_effort,
    decode_state_half,
    joint_vector,
    lambda1_vector,
    Rejected,
    stamp_ns,
)
from crane_ros.contract.names import ACTUATED_JOINTS
from crane_ros.plant.workspace import psi_range, setpoint_targets, Workspace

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


# ----------------------------------------------------------------------------- the one rule
def _default_workspace():
    from crane_ros.control.pipeline import ControllerConfig
    from crane_ros.plant.model import CraneParams
    return ControllerConfig().workspace(CraneParams())


@pytest.mark.parametrize('joint, value, text', [
    ('trolley_x', 100.0, 'target 100.0 for trolley_x outside the workspace [-1, 30] m'),
    ('bridge_y', -1.5, 'target -1.5 for bridge_y outside the workspace [-1, 60] m'),
    ('drum_psi', 96.0, 'target 96.0 for drum_psi outside the workspace [0.4403, 95.6] rad '
                       '(rest cable length 29.92 m, allowed [0.3, 29.8] m)'),
    ('trolley_x', math.nan, 'non-finite target nan for trolley_x'),
    ('swing_x', 0.0, "unknown joint 'swing_x'"),
])
def test_check_target_names_the_joint_the_value_and_the_limit(joint, value, text):
    from crane_ros.plant.workspace import check_target
    with pytest.raises(Rejected) as info:
        check_target(joint, value, _default_workspace())
    assert str(info.value).startswith(text), str(info.value)


def _crane(m_c, rho, r, lmin, span, stretch):
    from crane_ros.plant.model import CraneParams
    return CraneParams(m_c=m_c, rho=rho, r=r, static_stretch=stretch, min_cable_length=lmin,
                       max_cable_length=lmin + span)


_cranes = st.builds(_crane, m_c=st.floats(100.0, 2e4), rho=st.floats(1e4, 1e7),
                    r=st.floats(0.05, 1.0), lmin=st.floats(0.01, 5.0),
                    span=st.floats(0.05, 100.0),
                    stretch=st.none() | st.floats(0.0, 0.5))


@pytest.mark.slow
@settings(max_examples=400, deadline=None)
@given(crane=_cranes, margin=st.just(0.0) | st.floats(0.0, 1.0),
       psi=st.floats(-500.0, 500.0) | st.floats(-1e6, 1e6))
def test_a_target_the_rule_accepts_never_faults_the_model_at_rest(crane, margin, psi):
    """The setpoint rule and the plant's own workspace check (model.check_state) agree: an
    accepted drum target is a valid rest state; with no margin they are the same test."""
    from crane_ros.control.pipeline import ControllerConfig
    from crane_ros.plant.model import check_state, ModelFault, rest_state
    from crane_ros.plant.workspace import check_target

    ws = ControllerConfig(cable_margin=margin).workspace(crane)
    try:
        check_target('drum_psi', psi, ws)
        accepted = True
    except Rejected:
        accepted = False
    try:
        check_state(rest_state(5.0, 5.0, psi, crane), crane)
        faults = False
    except ModelFault:
        faults = True
    if accepted:
        assert not faults
    if margin == 0.0:
        assert accepted == (not faults)


def test_the_node_and_a_scenario_share_the_pulse_rule():
    from crane_ros.parameters.fields import ParameterError
    from crane_ros.plant.disturbance import DisturbanceConfig, Pulse

    with pytest.raises(ParameterError, match=r"'width' must be > 0, got -1.0"):
        Pulse('trolley_x', 0.0, -1.0, 5.0)
    with pytest.raises(ParameterError, match=r"'pulse_width\[0\]' must be > 0, got -1.0"):
        DisturbanceConfig(pulse_joint=('trolley_x',), pulse_start=(0.0,), pulse_width=(-1.0,),
                          pulse_amplitude=(5.0,))
    with pytest.raises(ParameterError, match=r"'pulse_amplitude\[0\]' \|2000000.0\| exceeds"):
        DisturbanceConfig(pulse_joint=('trolley_x',), pulse_start=(0.0,), pulse_width=(1.0,),
                          pulse_amplitude=(2e6,))


# ----------------------------------------------------------------- state halves, commands
_SWING = names.SWING_JOINTS
_FAST_JOINT = JointStateDecoder(*names.LAYOUT_JOINT_STATES)
_FAST_SWING = JointStateDecoder(*names.LAYOUT_SWING_STATES)
_FAST_CMD = JointStateDecoder(*names.LAYOUT_EFFORT_COMMAND)


@pytest.mark.parametrize('layout', ['LAYOUT_JOINT_STATES', 'LAYOUT_SWING_STATES',
                                    'LAYOUT_EFFORT_COMMAND', 'LAYOUT_REFERENCE'])
def test_the_nodes_own_messages_take_the_fast_path(layout):
    """What the plant and controller write (their encoders use these layouts, as do the
    readers' decoders) hits the fast path: a drift would only cost speed, caught here."""
    import ast
    from pathlib import Path

    spec = getattr(names, layout)
    raw = JointStateEncoder(*spec).encode(1, *([0.25] * n for n in spec[1:]))
    assert JointStateDecoder(*spec).decode(raw) is not None
    pkg = Path(__file__).resolve().parent.parent / 'crane_ros'
    files = [*(pkg / 'nodes').glob('*.py'), pkg / 'contract' / 'sources.py']   # the run token's

    def built_with_layout(n: ast.AST, kind: str) -> bool:
        return (isinstance(n, ast.Call) and getattr(n.func, 'id', '') == kind
                and any(isinstance(a, ast.Starred) and ast.unparse(a.value) == f'names.{layout}'
                        for a in n.args))
    uses = {kind: [p.name for p in files
                   if any(built_with_layout(n, kind) for n in ast.walk(ast.parse(p.read_text())))]
            for kind in ('JointStateEncoder', 'JointStateDecoder')}
    assert uses['JointStateEncoder'] and uses['JointStateDecoder'], uses


def test_a_fast_decoder_for_other_joints_is_refused():
    """A decoder of another joint order would read values in its own order: refused."""
    raw = JointStateEncoder(*names.LAYOUT_SWING_STATES).encode(1, (0,) * 3, (0,) * 3, ())
    with pytest.raises(ValueError, match='fast decoder'):
        decode_state_half(raw, tuple(reversed(_SWING)), _FAST_SWING)
    cmd = JointStateEncoder(*names.LAYOUT_EFFORT_COMMAND).encode(1, (), (), (0,) * 3)
    with pytest.raises(ValueError, match='fast decoder'):
        decode_effort(cmd, _SWING, _FAST_CMD)
any_value = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=100, deadline=None)
@given(st.lists(any_value, min_size=9, max_size=9), st.integers(0, 10**12))
def test_a_state_half_reads_the_same_on_both_paths(values, stamp):
    """The plant's layout: the fast path and the general one accept the same halves and
    read the same values; a non-finite position or velocity is refused with its reason."""
    pos, vel, eff = values[0:3], values[3:6], values[6:9]
    raw = JointStateEncoder(ACTUATED_JOINTS, 3, 3, 3).encode(stamp, pos, vel, eff)
    outcomes = []
    for fast in (_FAST_JOINT, None):
        try:
            outcomes.append(decode_state_half(raw, ACTUATED_JOINTS, fast))
        except Rejected as exc:
            outcomes.append(str(exc))
    assert outcomes[0] == outcomes[1]
    if all(math.isfinite(v) for v in pos + vel):
        assert outcomes[0] == (stamp, pos, vel)   # the effort (applied input) is not checked
    else:
        assert 'non-finite' in outcomes[0]


def test_a_state_half_of_another_layout_takes_the_general_path():
    """Names in another order, no effort, a frame id: read in ``joints`` order all the same;
    a half of the wrong joints is refused naming them."""
    order = ('swing_y', 'cable_delta', 'swing_x')
    raw = JointStateEncoder(order, 3, 3, 0, frame_id='crane').encode(5, (2.0, 3.0, 1.0),
                                                                     (0.2, 0.3, 0.1))
    assert _FAST_SWING.decode(raw) is None
    assert decode_state_half(raw, _SWING, _FAST_SWING) == (5, [1.0, 2.0, 3.0], [0.1, 0.2, 0.3])
    joint = JointStateEncoder(ACTUATED_JOINTS, 3, 3, 3).encode(5, (0,) * 3, (0,) * 3, (0,) * 3)
    with pytest.raises(Rejected, match='swing_x'):
        decode_state_half(joint, _SWING, _FAST_SWING)
    with pytest.raises(ValueError):
        decode_state_half(joint[:20], _SWING, _FAST_SWING)


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(st.lists(any_value, min_size=3, max_size=3), st.integers(0, 10**12))
def test_a_command_reads_the_same_on_both_paths(effort, stamp):
    """The controller's layout: both paths agree; a non-finite effort is refused."""
    raw = JointStateEncoder(ACTUATED_JOINTS, 0, 0, 3).encode(stamp, (), (), effort)
    outcomes = []
    for fast in (_FAST_CMD, None):
        try:
            s, u = decode_effort(raw, ACTUATED_JOINTS, fast)
            outcomes.append((s, u.tolist()))
        except Rejected as exc:
            outcomes.append(str(exc))
    assert outcomes[0] == outcomes[1]
    if all(math.isfinite(v) for v in effort):
        assert outcomes[0] == (stamp, effort)
    else:
        assert 'non-finite effort' in outcomes[0]
