"""Reading bags: arrays, alignment, and clear errors for broken bags."""

from __future__ import annotations

import math
import shutil

from bag_synth import signals, T0_NS, write_synthetic_bag
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.bag.arrays import _to_arrays, hold, join_on_stamp
from crane_ros.bag.metadata import BagFormatError, QosSpec
from crane_ros.bag.reader import bag_info, read_bag, read_messages, read_raw
from crane_ros.bag.writer import BagWriter
from crane_ros.contract import cdr, names


@pytest.fixture(scope='module')
def synth(tmp_path_factory):
    bag = tmp_path_factory.mktemp('r') / 'syn'
    write_synthetic_bag(bag, 0.5, late=[10], missed=[20])
    return bag


def test_read_bag_arrays(synth):
    data = read_bag(synth)
    s = signals(0.5)
    js = data[names.TOPIC_JOINT_STATES]
    assert js.names == names.ACTUATED_JOINTS
    np.testing.assert_array_equal(js.fields['position'], s['pos'])
    np.testing.assert_array_equal(js.fields['effort'], s['u'])
    np.testing.assert_array_equal(js.stamp, np.arange(500) * 1_000_000)
    assert data.t0_ns == 0
    np.testing.assert_allclose(data.t(names.TOPIC_JOINT_STATES), s['t'])
    np.testing.assert_array_equal(data[names.TOPIC_SWING_STATES].fields['position'], s['swing'])
    surf = data[names.TOPIC_SURFACES]
    assert surf.names == ('surface', 'axis')
    np.testing.assert_array_equal(surf.fields['data'], s['surf'])
    # surfaces have no header: aligned to the stamp of the state received before them
    np.testing.assert_array_equal(surf.stamp, js.stamp)
    cmd = data[names.TOPIC_EFFORT_COMMAND]
    assert len(cmd) == 499 and np.isnan(cmd.fields['position']).all()
    sp = data[names.TOPIC_SETPOINT]
    np.testing.assert_array_equal(sp.fields['position'][0], s['sp'])
    assert data[names.TOPIC_FAULT].fields['text'] == ['crane_plant: test: synthetic fault']
    np.testing.assert_array_equal(data[names.TOPIC_CLOCK].fields['clock'], js.stamp)
    np.testing.assert_array_equal(data[names.TOPIC_PAYLOAD].fields['point'][:, 2], 10.0)
    assert len(data[names.TOPIC_DISTURBANCE]) == 0
    assert data.get(names.TOPIC_DISTURBANCE) is None
    assert data.run_info['scenario']['name'] == 'synthetic'


def test_topic_subset_and_missing_topic(synth):
    data = read_bag(synth, [names.TOPIC_LAMBDA1, '/not/recorded'])
    assert set(data.topics) == {names.TOPIC_LAMBDA1, '/not/recorded'}
    assert len(data['/not/recorded']) == 0
    np.testing.assert_array_equal(data[names.TOPIC_LAMBDA1].fields['vector'][0], [1, 2, 3])


def test_typed_generator_matches_arrays(synth):
    it = read_messages(synth, [names.TOPIC_SWING_STATES])
    raw, msg = next(it)
    assert raw.topic == names.TOPIC_SWING_STATES and raw.msgtype == 'sensor_msgs/msg/JointState'
    assert list(msg.name) == list(names.SWING_JOINTS)
    assert raw.log_time == T0_NS + 1000 + 20
    n = 1 + sum(1 for _ in it)
    assert n == 500


joint_msgs = st.lists(st.tuples(
    st.integers(0, 10**12),
    st.lists(st.sampled_from(names.ACTUATED_JOINTS), unique=True, max_size=3),
    st.booleans(), st.booleans()), min_size=1, max_size=8)


@settings(max_examples=60, deadline=None)
@given(joint_msgs)
def test_varying_joint_states_match_ros2_decoder(msgs):
    """Messages with varying names / empty arrays take the slow path; same as mcap_ros2."""
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory

    from crane_ros.bag.msgdefs import message_definition

    datas, stamps = [], []
    for stamp, jn, with_pos, with_eff in msgs:
        pos = [float(i) + 0.5 for i in range(len(jn))] if with_pos else []
        eff = [-float(i) for i in range(len(jn))] if with_eff else []
        datas.append(cdr.joint_state(stamp, jn, pos, (), eff))
        stamps.append(stamp)
    td = _to_arrays('/x', 'sensor_msgs/msg/JointState', stamps, stamps, datas)
    text = message_definition('sensor_msgs/msg/JointState').encode()
    dec = DecoderFactory().decoder_for('cdr', Schema(
        id=1, name='sensor_msgs/msg/JointState', encoding='ros2msg', data=text))
    for i, d in enumerate(datas):
        m = dec(d)
        assert td.stamp[i] == m.header.stamp.sec * 10**9 + m.header.stamp.nanosec
        for field in ('position', 'effort'):
            vals = dict(zip(m.name, getattr(m, field)))
            for j, name in enumerate(td.names):
                got = td.fields[field][i, j]
                if name in vals:
                    assert got == vals[name]
                else:
                    assert math.isnan(got)


def test_hold_and_join():
    stamps = np.array([10, 30])
    vals = np.array([[1.0, np.nan], [np.nan, 5.0]])
    out = hold(stamps, vals, np.array([0, 10, 20, 30, 40]), initial=0.0)
    np.testing.assert_array_equal(out, [[0, 0], [1, 0], [1, 0], [1, 5], [1, 5]])
    ia, ib = join_on_stamp(np.array([1, 2, 3, 5]), np.array([0, 2, 3, 4, 5]))
    assert ia.tolist() == [1, 2, 3] and ib.tolist() == [1, 2, 4]


def _run_cli(*args):
    import subprocess
    import sys
    return subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', *args],
                          capture_output=True, text=True, timeout=60)


def _broken(tmp_path, synth, how):
    bag = tmp_path / 'broken'
    shutil.copytree(synth, bag)
    mcap = bag / 'broken_0.mcap'
    (bag / 'syn_0.mcap').rename(mcap)
    meta = bag / 'metadata.yaml'
    meta.write_text(meta.read_text().replace('syn_0.mcap', 'broken_0.mcap'))
    data = mcap.read_bytes()
    if how == 'truncated':
        mcap.write_bytes(data[:len(data) // 2])
    elif how == 'corrupted':
        b = bytearray(data)
        i = len(b) // 3
        b[i:i + 64] = bytes(64)
        mcap.write_bytes(bytes(b))
    elif how == 'no metadata':
        meta.unlink()
    elif how == 'not mcap':
        mcap.write_bytes(b'hello world, not a bag' * 10)
    elif how == 'empty file':
        mcap.write_bytes(b'')
    elif how == 'no mcap':
        mcap.unlink()
        meta.unlink()
    elif how == 'metadata names missing file':
        meta.write_text(meta.read_text().replace('broken_0.mcap', 'other_0.mcap'))
    return bag


@pytest.mark.slow
@pytest.mark.parametrize('how,match', [
    ('truncated', 'truncated'),
    ('corrupted', 'corrupted|truncated'),
    ('no metadata', 'metadata.yaml: missing'),
    ('not mcap', 'not an MCAP'),
    ('empty file', 'empty|not an MCAP'),
    ('no mcap', 'no .mcap'),
    ('metadata names missing file', 'missing file'),
])
def test_broken_bags_raise_clear_errors(tmp_path, synth, how, match):
    bag = _broken(tmp_path, synth, how)
    with pytest.raises(BagFormatError, match=match):
        read_bag(bag)
    res = _run_cli('analyze', str(bag))
    assert res.returncode == 2
    assert res.stderr.startswith('crane-sil: error: ') and 'Traceback' not in res.stderr
    assert len(res.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_missing_bag_cli_message(tmp_path):
    for args in (['analyze', str(tmp_path / 'nope')], ['bag', 'info', str(tmp_path / 'nope')],
                 ['bag', 'reindex', str(tmp_path / 'nope')],
                 ['compare', str(tmp_path / 'a'), str(tmp_path / 'b')]):
        res = _run_cli(*args)
        assert res.returncode == 2, args
        assert 'no such bag' in res.stderr and 'Traceback' not in res.stderr


def test_unknown_type_is_skipped_or_refused(tmp_path):
    with BagWriter(tmp_path / 'u') as w:
        w.add_topic('/flag', 'std_msgs/msg/Bool', QosSpec())
        w.add_topic(names.TOPIC_CLOCK, 'rosgraph_msgs/msg/Clock', QosSpec())
        w.write('/flag', b'\x00\x01\x00\x00\x01\x00\x00\x00', 1)
        w.write(names.TOPIC_CLOCK, cdr.clock(7), 2)
    data = read_bag(tmp_path / 'u')
    assert set(data.topics) == {names.TOPIC_CLOCK}
    with pytest.raises(BagFormatError, match='unsupported message type'):
        read_bag(tmp_path / 'u', strict_types=True)
    assert [m.topic for m in read_raw(tmp_path / 'u')] == ['/flag', names.TOPIC_CLOCK]


@pytest.mark.slow
def test_bag_info(synth):
    info = bag_info(synth)
    assert info.counts[names.TOPIC_JOINT_STATES] == 500
    assert info.topics[names.TOPIC_SURFACES] == 'std_msgs/msg/Float64MultiArray'
    assert info.start_ns == T0_NS
    res = _run_cli('bag', 'info', str(synth))
    assert res.returncode == 0 and '/crane/joint_states' in res.stdout
    assert 'synthetic' in res.stdout


def test_one_name_per_bag_loader():
    # the per-topic reader is read_bag (-> BagData); load_bag is the joined run (-> RunArrays)
    import crane_ros.bag as bag_api
    from crane_ros.bag import reader
    assert bag_api.read_bag is reader.read_bag and not hasattr(reader, 'load_bag')
    assert bag_api.load_bag.__module__ == 'crane_ros.bag.dataset'
    assert 'load_topics' not in bag_api.__all__
