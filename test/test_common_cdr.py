"""Raw CDR helpers of crane_ros/contract/cdr.py against rclpy's own (de)serialisation.

rmw_fastrtps leaves padding bytes uninitialised and may append bytes, so equality is checked
through deserialisation in both directions, not byte by byte.
"""

from __future__ import annotations

import math
import struct

from geometry_msgs.msg import PointStamped, Vector3Stamped
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from crane_ros.contract.cdr import (
    decode_joint_state,
    decode_vector3_stamped,
    encode_clock,
    encode_float64_multi_array,
    encode_joint_state,
    encode_point_stamped,
    JointStateDecoder,
    JointStateEncoder,
)
from crane_ros.nodes.messages import make_joint_state, ns_to_stamp, stamp_to_ns

stamps = st.integers(min_value=0, max_value=2 ** 31 * 1_000_000_000 - 1)
floats = st.floats(allow_nan=True, allow_infinity=True)
arrays = st.one_of(st.none(), st.lists(floats, max_size=7))
joint_names = st.lists(st.text(max_size=12).filter(lambda s: '\0' not in s), max_size=6)
frames = st.text(max_size=9).filter(lambda s: '\0' not in s)


def _same(a, b) -> bool:
    a, b = list(a), list(b)
    return len(a) == len(b) and all(x == y or (math.isnan(x) and math.isnan(y))
                                    for x, y in zip(a, b))


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(stamps, joint_names, arrays, arrays, arrays, frames)
def test_encode_joint_state_deserialises_to_the_message(stamp, names_, pos, vel, eff, frame):
    data = encode_joint_state(stamp, names_, pos, vel, eff, frame_id=frame)
    msg = deserialize_message(data, JointState)
    assert stamp_to_ns(msg.header.stamp) == stamp
    assert msg.header.frame_id == frame
    assert list(msg.name) == names_
    for got, want in ((msg.position, pos), (msg.velocity, vel), (msg.effort, eff)):
        assert _same(got, want or [])


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(stamps, joint_names, arrays, arrays, arrays, frames)
def test_decode_joint_state_reads_rclpy_bytes(stamp, names_, pos, vel, eff, frame):
    msg = make_joint_state(stamp, names_, pos, vel, eff)
    msg.header.frame_id = frame
    out = decode_joint_state(serialize_message(msg))
    assert out.stamp_ns == stamp and out.frame_id == frame and out.name == names_
    assert _same(out.position, pos or []) and _same(out.velocity, vel or [])
    assert _same(out.effort, eff or [])


def test_joint_state_encoder_refuses_wrong_lengths():
    enc = JointStateEncoder(('a', 'b', 'c'), 3, 3, 0)
    assert len(enc.encode(1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))) > 0
    with pytest.raises(struct.error):
        enc.encode(1, (1.0, 2.0), (4.0, 5.0, 6.0))
    with pytest.raises(struct.error):
        enc.encode(1, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0,))


@pytest.mark.parametrize('data', [
    b'', b'\x00\x01\x00\x00', b'\x00\x01\x00\x00' + b'\x00' * 8 + b'\xff\xff\xff\x7f',
    encode_joint_state(5, ['a', 'b'], [1.0, 2.0])[:-3],
    encode_joint_state(5, ['a', 'b'], [1.0, 2.0])[:30],
])
def test_decode_joint_state_rejects_malformed_bytes(data):
    with pytest.raises(ValueError):
        decode_joint_state(data)


@settings(max_examples=60, deadline=None)
@given(stamps, floats, floats, floats, frames)
def test_point_and_vector_stamped(stamp, x, y, z, frame):
    data = encode_point_stamped(stamp, x, y, z, frame)
    for cls, field in ((PointStamped, 'point'), (Vector3Stamped, 'vector')):
        msg = deserialize_message(data, cls)
        v = getattr(msg, field)
        assert stamp_to_ns(msg.header.stamp) == stamp and msg.header.frame_id == frame
        assert _same((v.x, v.y, v.z), (x, y, z))


@settings(max_examples=30, deadline=None)
@given(stamps)
def test_clock(stamp):
    assert stamp_to_ns(deserialize_message(encode_clock(stamp), Clock).clock) == stamp


@pytest.mark.parametrize('value', ['', '0', 'abc', '-3', '100', '12.5'])
def test_sched_priority_bad_or_off_values_change_nothing(value, monkeypatch):
    import os

    from crane_ros.nodes import sched as common

    calls = []
    monkeypatch.setattr(os, 'sched_setscheduler', lambda *a: calls.append(a))
    assert common.apply_sched_priority(value) == 0
    assert calls == []


def test_sched_priority_applies_to_every_thread_and_survives_refusal(monkeypatch):
    import os

    from crane_ros.nodes import sched as common

    calls = []
    monkeypatch.setattr(os, 'sched_setscheduler',
                        lambda tid, pol, param: calls.append((tid, pol, param.sched_priority)))
    assert common.apply_sched_priority('7') == 7
    assert os.getpid() in {c[0] for c in calls}   # the main thread's tid is the pid
    assert all(c[1] == os.SCHED_FIFO and c[2] == 7 for c in calls)

    def refuse(*a):
        raise PermissionError(1, 'Operation not permitted')
    monkeypatch.setattr(os, 'sched_setscheduler', refuse)
    assert common.apply_sched_priority(7) == 0


@settings(max_examples=60, deadline=None)
@given(stamps, floats, floats, floats, frames)
def test_decode_vector3_stamped_reads_rclpy_bytes(stamp, x, y, z, frame):
    msg = Vector3Stamped()
    msg.header.stamp = ns_to_stamp(stamp)
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = x, y, z
    got = decode_vector3_stamped(serialize_message(msg))
    assert got[0] == stamp and _same(got[1:], (x, y, z))


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00' + b'\x00' * 10,
                                  encode_point_stamped(1, 1.0, 2.0, 3.0, 'f')[:-1]])
def test_decode_vector3_stamped_rejects_malformed_bytes(data):
    with pytest.raises(ValueError):
        decode_vector3_stamped(data)


labels = st.text(max_size=8).filter(lambda s: '\0' not in s)
dims_st = st.lists(st.tuples(labels, st.integers(0, 2 ** 32 - 1), st.integers(0, 2 ** 32 - 1)),
                   max_size=3)


@settings(max_examples=80, deadline=None)
@given(dims_st, st.lists(floats, max_size=12), st.integers(0, 2 ** 32 - 1))
def test_encode_float64_multi_array(dims, data, offset):
    from std_msgs.msg import Float64MultiArray

    msg = deserialize_message(encode_float64_multi_array(dims, data, offset), Float64MultiArray)
    assert [(d.label, d.size, d.stride) for d in msg.layout.dim] == dims
    assert msg.layout.data_offset == offset and _same(msg.data, data)


sizes = st.tuples(*(st.integers(0, 4) for _ in range(3)))


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(stamps, joint_names, sizes, frames, st.data())
def test_joint_state_decoder_reads_its_encoders_bytes(stamp, names_, n, frame, data):
    """The fast path takes exactly the layout its encoder writes, values bit for bit."""
    values = [data.draw(st.lists(floats, min_size=k, max_size=k)) for k in n]
    raw = JointStateEncoder(names_, *n, frame_id=frame).encode(stamp, *values)
    out = JointStateDecoder(names_, *n, frame_id=frame).decode(raw)
    assert out is not None
    assert out[0] == stamp
    assert all(_same(got, want) for got, want in zip(out[1], values))


_LAYOUTS = [(('a', 'bb', 'ccc'), (3, 3, 3), ''),
            (('swing_x', 'swing_y', 'cable_delta'), (3, 3, 0), ''),
            (('a',), (0, 0, 1), 'crane')]


def _fast_agrees(layout, raw: bytes) -> None:
    """The fast path gives None or exactly what the general decoder reads, with the
    decoder's names and frame."""
    names_, n, frame = layout
    out = JointStateDecoder(names_, *n, frame_id=frame).decode(raw)
    if out is None:
        return
    ref = decode_joint_state(raw)
    assert (ref.name, ref.frame_id, ref.stamp_ns) == (list(names_), frame, out[0])
    assert all(_same(got, want) for got, want in zip(out[1], (ref.position, ref.velocity,
                                                              ref.effort)))


def _layout_bytes(layout, stamp: int = 123) -> bytearray:
    names_, n, frame = layout
    return bytearray(JointStateEncoder(names_, *n, frame_id=frame).encode(
        stamp, *([1.5] * k for k in n)))


@pytest.mark.parametrize('layout', _LAYOUTS)
def test_joint_state_decoder_with_any_one_byte_changed(layout):
    """Every byte of the message changed in turn (header, names, lengths, padding,
    values): the fast path never reads something the general decoder would not."""
    raw = _layout_bytes(layout)
    for i in range(len(raw)):
        for delta in (1, 128):
            changed = bytearray(raw)
            changed[i] = (changed[i] + delta) % 256
            _fast_agrees(layout, bytes(changed))


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(stamps, st.sampled_from(_LAYOUTS),
       st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)),
                max_size=4))
def test_joint_state_decoder_never_disagrees_with_the_general_decoder(stamp, layout, flips):
    """Several bytes changed anywhere: None or the general decoder's reading."""
    raw = _layout_bytes(layout, stamp)
    for at, byte in flips:
        raw[int(at * len(raw))] = byte
    _fast_agrees(layout, bytes(raw))


@pytest.mark.parametrize('other', [
    (('trolley_x', 'bridge_y'), (3, 3, 3), ''),            # other names
    (('bridge_y', 'trolley_x', 'drum_psi'), (3, 3, 3), ''),  # other order
    (('trolley_x', 'bridge_y', 'drum_psi'), (3, 3, 0), ''),  # other lengths
    (('trolley_x', 'bridge_y', 'drum_psi'), (3, 3, 3), 'crane'),   # another frame
])
def test_joint_state_decoder_refuses_other_layouts(other):
    """Bytes of any other layout are left to the general decoder (None)."""
    names_, n, frame = other
    raw = JointStateEncoder(names_, *n, frame_id=frame).encode(7, *([0.5] * k for k in n))
    assert JointStateDecoder(('trolley_x', 'bridge_y', 'drum_psi'), 3, 3, 3).decode(raw) is None
    big_endian = b'\x00\x00' + raw[2:]
    assert JointStateDecoder(names_, *n, frame_id=frame).decode(big_endian) is None
