"""Hypothesis fuzz of every message handler's validation and the nodes' conversion helpers.

docs/reliability.md section 2 (bad input). For arbitrary message contents (names drawn from the
contract and from junk, any float including NaN and infinities, any bytes on a raw
subscription) each function a handler calls either returns a finite value inside its documented
range, or raises its documented rejection (:class:`crane_ros.contract.decode.Rejected`,
``ValueError`` for the CDR decoder); anything else is a bug that a message from the wire could
trigger.

Handlers and what they call (``crane_ros/nodes``):

========================================  ================================================
handler                                   validation / conversion
========================================  ================================================
plant ``_on_command`` (raw)               ``decode_effort`` (fast path, else
                                          ``decode_joint_state`` -> ``joint_vector``)
plant ``_on_disturbance``                 ``joint_vector`` -> ``stamp_to_ns``
controller ``_on_joint`` / ``_on_swing``  ``decode_state_half`` (fast path, else
                                          ``joint_vector``: position, velocity)
controller ``_on_setpoint``               ``setpoint_targets`` (the controller's workspace)
controller ``_on_lambda1``                ``lambda1_vector`` (the controller's bounds)
tuner ``_on_state`` / ``_on_reference``   ``decode_state_half`` -> ``StampJoin`` -> ``FuzzyTuner``
launcher monitor                          ``stamp_from_cdr``, ``parse_fault``
========================================  ================================================
"""

from __future__ import annotations

import math
import struct

from hypothesis import example, given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.contract import names
from crane_ros.contract.decode import joint_vector, lambda1_vector, Rejected, stamp_ns
from crane_ros.control.bhsmc import GAIN_SETS
from crane_ros.control.fuzzy import FuzzyTuner
from crane_ros.control.pipeline import ControllerConfig
from crane_ros.plant.model import CraneParams
from crane_ros.plant.workspace import setpoint_targets

FUZZ = settings(max_examples=200, deadline=None)
ACT = names.ACTUATED_JOINTS
SWING = names.SWING_JOINTS
WORKSPACE = ControllerConfig().workspace(CraneParams())
NOMINAL = GAIN_SETS['tuned'].lambda1
LAM_LO, LAM_HI = ControllerConfig().lambda1_bounds(NOMINAL)

any_float = st.floats(allow_nan=True, allow_infinity=True)
a_name = st.sampled_from([*ACT, *SWING, '', 'trolley', 'TROLLEY_X', 'x\0y', 'é'])
name_lists = st.lists(a_name, max_size=6)


@st.composite
def joint_msgs(draw, expected=ACT):
    """(names, values): mostly well-formed, often with one defect."""
    kind = draw(st.sampled_from(['random', 'permuted', 'permuted']))
    if kind == 'random':
        n = draw(name_lists)
    else:
        n = draw(st.permutations(list(expected)))
    length = draw(st.sampled_from([len(n), len(n), len(n), max(len(n) - 1, 0), len(n) + 1]))
    values = draw(st.lists(any_float, min_size=length, max_size=length))
    return n, values


# ----------------------------------------------------------------------------- validation

@pytest.mark.slow
@FUZZ
@given(joint_msgs(), st.sampled_from(['effort', 'position', 'velocity']),
       st.one_of(st.none(), st.floats(0.0, 1e6)))
def test_joint_vector_returns_finite_in_order_or_rejects(msg, field, limit):
    n, values = msg
    try:
        out = joint_vector(n, values, ACT, field=field, limit=limit)
    except Rejected as exc:
        assert str(exc)
        return
    assert isinstance(out, np.ndarray) and out.shape == (3,)
    assert np.all(np.isfinite(out))
    if limit is not None:
        assert np.all(np.abs(out) <= limit)
    assert sorted(n) == sorted(ACT)
    assert out.tolist() == [float(values[n.index(j)]) for j in ACT]


@pytest.mark.slow
@FUZZ
@given(joint_msgs(SWING))
def test_controller_state_halves_finite_or_rejected(msg):
    n, values = msg
    try:
        out = joint_vector(n, values, SWING, field='position')
    except Rejected:
        return
    assert np.all(np.isfinite(out)) and out.shape == (3,)


@pytest.mark.slow
@FUZZ
@given(st.lists(a_name, max_size=4), st.lists(any_float, max_size=4))
@example(['drum_psi'], [1e308])
@example(['trolley_x', 'bridge_y'], [0.0, -0.0])
def test_setpoint_targets_inside_the_workspace_or_rejected(n, values):
    try:
        out = setpoint_targets(n, values, ACT, WORKSPACE)
    except Rejected as exc:
        assert str(exc)
        return
    assert out and set(out) <= {0, 1, 2}
    for axis, v in out.items():
        lo, hi = WORKSPACE.ranges()[axis]
        assert math.isfinite(v) and lo <= v <= hi


@FUZZ
@given(st.lists(any_float, max_size=5))
def test_lambda1_inside_bounds_or_rejected(values):
    try:
        out = lambda1_vector(values, LAM_LO, LAM_HI)
    except Rejected as exc:
        assert str(exc)
        return
    assert len(out) == 3
    for v, lo, hi in zip(out, LAM_LO, LAM_HI):
        assert math.isfinite(v) and v > 0 and lo <= v <= hi


@pytest.mark.slow
@FUZZ
@given(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1))
def test_stamp_ns_non_negative_or_rejected(sec, nsec):
    try:
        out = stamp_ns(sec, nsec)
    except Rejected:
        assert sec < 0 or nsec >= 10**9
        return
    assert out >= 0 and out == sec * 10**9 + nsec


# ----------------------------------------------------------------------------- tuner -> controller

@FUZZ
@given(*[st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=3, max_size=3)
         for _ in range(4)])
def test_tuner_output_finite_and_accepted_by_the_controller(pos, vel, ref_pos, ref_vel):
    """Any validated state/reference pair gives a lambda1 the controller accepts."""
    tuner = _tuner()
    out = tuner.step_from_states(pos, vel, ref_pos, ref_vel)
    lo, hi = tuner.bounds
    for v, a, b in zip(out, lo, hi):
        assert math.isfinite(v) and a - 1e-12 <= v <= b + 1e-12
    assert lambda1_vector(out, LAM_LO, LAM_HI) == tuple(out)


_TUNER: list[FuzzyTuner] = []


def _tuner() -> FuzzyTuner:
    if not _TUNER:
        _TUNER.append(FuzzyTuner())
    return _TUNER[0]


@pytest.mark.slow
@FUZZ
@given(st.lists(st.tuples(st.sampled_from([0, 1]), st.integers(0, 200)), max_size=200),
       st.integers(1, 8))
def test_stamp_join_bounded_and_pairs_equal_stamps(events, max_pending):
    from crane_ros.nodes.fuzzy_tuner_node import StampJoin
    join = StampJoin(max_pending)
    for side, stamp in events:
        pair = join.add(side, stamp, ((float(stamp),) * 3, (0.0,) * 3))
        if pair is not None:
            assert pair[0][0][0] == pair[1][0][0] == float(stamp)
        assert len(join.pending[0]) <= max_pending and len(join.pending[1]) <= max_pending


# ----------------------------------------------------------------------------- CDR helpers



@FUZZ
@given(st.binary(max_size=200))
@example(b'')
@example(b'\x00\x01\x00\x00')
@example(b'\x00\x01\x00\x00' + b'\xff' * 40)
def test_decode_joint_state_of_any_bytes_is_data_or_value_error(data):
    from crane_ros.contract import cdr as common
    try:
        msg = common.decode_joint_state(data)
    except ValueError:
        return
    assert isinstance(msg.name, list) and all(isinstance(n, str) for n in msg.name)
    assert all(isinstance(v, float) for v in (*msg.position, *msg.velocity, *msg.effort))
    assert isinstance(msg.stamp_ns, int) and isinstance(msg.frame_id, str)


@st.composite
def encoded_commands(draw):
    n = draw(name_lists)
    arrays = [draw(st.lists(any_float, max_size=4)) for _ in range(3)]
    stamp = draw(st.integers(0, 2**31 * 10**9 - 1))
    return stamp, n, arrays


@pytest.mark.slow
@FUZZ
@given(encoded_commands(), st.data())
def test_command_path_round_trip_and_mutations(cmd, data):
    """encode -> decode is exact; a mutated or cut message is data or ValueError, and the
    plant's joint_vector then accepts finite efforts only."""
    from crane_ros.contract import cdr as common
    stamp, n, (pos, vel, eff) = cmd
    raw = common.encode_joint_state(stamp, n, pos, vel, eff)
    msg = common.decode_joint_state(raw)
    assert msg.stamp_ns == stamp and msg.name == n
    for got, want in zip((msg.position, msg.velocity, msg.effort), (pos, vel, eff)):
        assert struct.pack(f'<{len(want)}d', *want) == struct.pack(f'<{len(got)}d', *got)
    cut = data.draw(st.integers(0, len(raw)))
    flips = data.draw(st.lists(st.tuples(st.integers(0, max(len(raw) - 1, 0)),
                                         st.integers(0, 255)), max_size=4))
    mutated = bytearray(raw[:cut] if data.draw(st.booleans()) else raw)
    for i, b in flips:
        if i < len(mutated):
            mutated[i] = b
    from crane_ros.contract.decode import decode_effort

    fast = common.JointStateDecoder(ACT, len(pos or ()), len(vel or ()), len(eff or ()))
    for decoder in (fast, None):   # the plant's handler: the fast path, and without it
        try:
            _, effort = decode_effort(bytes(mutated), ACT, decoder)
        except (ValueError, Rejected):   # Rejected is a ValueError too
            continue
        assert np.all(np.isfinite(effort)) and effort.shape == (3,)


@FUZZ
@given(st.integers(-2**31, 2**31 - 1), st.integers(0, 2**32 - 1), st.binary(max_size=40))
def test_monitor_stamp_from_cdr_reads_the_header(sec, nsec, tail):
    from crane_ros.launcher import monitor
    for encap, fmt in ((b'\x00\x01\x00\x00', '<iI'), (b'\x00\x00\x00\x00', '>iI')):
        data = encap + struct.pack(fmt, sec, nsec) + tail
        assert monitor.stamp_from_cdr(data) == sec * 10**9 + nsec


fault_texts = st.one_of(st.text(max_size=120), st.lists(st.text(max_size=30), min_size=2,
                                                        max_size=4).map(': '.join))


@FUZZ
@given(fault_texts)
@example('crane_plant: command_timeout: no command')
@example(':::')
@example('')
def test_parse_fault_never_raises(raw):
    from crane_ros.launcher import monitor
    fault = monitor.parse_fault(raw, 1.5)
    assert fault.raw == raw and fault.node and isinstance(str(fault), str)
    parts = [p.strip() for p in raw.split(':', 2)]
    if len(parts) == 3 and parts[0] and parts[1]:
        assert (fault.node, fault.code) == (parts[0], parts[1])
