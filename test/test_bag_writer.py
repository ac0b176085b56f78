"""BagWriter output checked with independent readers (mcap + ROS 2 decoder, rosbags)."""

from __future__ import annotations

import shutil
import struct
import time

from bag_synth import write_synthetic_bag
from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml

from crane_ros.bag.metadata import QosSpec
from crane_ros.bag.reader import read_raw
from crane_ros.bag.recording import contract_qos
from crane_ros.bag.scan import McapScan
from crane_ros.bag.writer import BagExistsError, BagWriter, stamp_from_cdr
from crane_ros.contract import cdr, names


def _mcap_messages(path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        header = reader.get_header()
        summary = reader.get_summary()
        msgs = [(ch.topic, m, dec) for _, ch, m, dec in reader.iter_decoded_messages()]
        metas = list(reader.iter_metadata())
        atts = list(reader.iter_attachments())
    return header, summary, msgs, metas, atts


@pytest.mark.slow
@pytest.mark.parametrize('compression', ['none', 'lz4', 'zstd'])
def test_synthetic_bag_with_independent_readers(tmp_path, compression):
    bag = tmp_path / 'syn'
    write_synthetic_bag(bag, 0.2, compression=compression)
    header, summary, msgs, metas, atts = _mcap_messages(bag / 'syn_0.mcap')
    assert header.profile == 'ros2'
    assert {s.encoding for s in summary.schemas.values()} == {'ros2msg'}
    assert {c.message_encoding for c in summary.channels.values()} == {'cdr'}
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    qos_yaml = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
                for t in meta['topics_with_message_count']}
    for ch in summary.channels.values():
        assert ch.metadata['offered_qos_profiles'] == qos_yaml[ch.topic]
        assert ch.metadata['topic_type_hash'].startswith('RIHS01_')
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    by_topic = {}
    for topic, m, dec in msgs:
        by_topic.setdefault(topic, []).append((m, dec))
    assert counts == {t: len(by_topic.get(t, [])) for t in names.ALL_TOPICS}
    assert summary.statistics.message_count == meta['message_count']
    js = by_topic[names.TOPIC_JOINT_STATES]
    assert [m.publish_time for m, _ in js] == [k * 1_000_000 for k in range(200)]
    assert list(js[3][1].name) == list(names.ACTUATED_JOINTS)
    fault = by_topic[names.TOPIC_FAULT][0]
    assert fault[1].data == 'crane_plant: test: synthetic fault'
    assert fault[0].publish_time == fault[0].log_time
    names_ = [m.name for m in metas]
    assert 'rosbag2' in names_ and 'crane_ros' in names_
    rosbag2 = next(m for m in metas if m.name == 'rosbag2').metadata
    assert yaml.safe_load(rosbag2['serialized_metadata']) == {
        'rosbag2_bagfile_information': meta}
    assert [a.name for a in atts] == ['run_info.yaml']
    assert yaml.safe_load(atts[0].data)['scenario']['name'] == 'synthetic'

    from rosbags.highlevel import AnyReader
    seen = {}
    with AnyReader([bag]) as reader:
        assert reader.message_count == meta['message_count']
        for con, _ts, raw in reader.messages():
            msg = reader.deserialize(raw, con.msgtype)
            seen[con.topic] = seen.get(con.topic, 0) + 1
            if con.topic == names.TOPIC_SWING_STATES:
                assert list(msg.name) == list(names.SWING_JOINTS)
    assert seen == {t: c for t, c in counts.items() if c}


def test_bytes_and_order_unchanged(tmp_path):
    datas = [cdr.string(f'msg {i}' + 'x' * (i % 7)) for i in range(500)]
    with BagWriter(tmp_path / 'b', compression='lz4', chunk_size=2048) as w:
        w.add_topic(names.TOPIC_FAULT, 'std_msgs/msg/String', QosSpec())
        for i, d in enumerate(datas):
            w.write(names.TOPIC_FAULT, d, 10**18 + i)
    got = list(read_raw(tmp_path / 'b'))
    assert [m.data for m in got] == datas
    assert [m.sequence for m in got] == list(range(500))
    assert [m.log_time for m in got] == [10**18 + i for i in range(500)]


@settings(max_examples=30, deadline=None)
@given(st.integers(-2**31, 2**31 - 1), st.integers(0, 999_999_999))
def test_stamp_from_cdr(sec, nsec):
    le = b'\x00\x01\x00\x00' + struct.pack('<iI', sec, nsec) + b'\0' * 8
    be = b'\x00\x00\x00\x00' + struct.pack('>iI', sec, nsec)
    assert stamp_from_cdr(le) == sec * 10**9 + nsec == stamp_from_cdr(be)
    assert stamp_from_cdr(b'\x00\x01\x00\x00\x01') is None


def test_refuses_to_overwrite(tmp_path):
    write_synthetic_bag(tmp_path / 'b', 0.01)
    before = (tmp_path / 'b' / 'b_0.mcap').read_bytes()
    with pytest.raises(BagExistsError, match='refusing to overwrite'):
        BagWriter(tmp_path / 'b')
    assert (tmp_path / 'b' / 'b_0.mcap').read_bytes() == before


@pytest.mark.parametrize('kw', [{'compression': 'gzip'}, {'chunk_size': 0},
                                {'flush_interval': -1}])
def test_bad_writer_arguments(tmp_path, kw):
    with pytest.raises(ValueError):
        BagWriter(tmp_path / 'b', **kw)


def test_topic_registration(tmp_path):
    with BagWriter(tmp_path / 'b') as w:
        cid = w.add_topic('/x', 'std_msgs/msg/String', QosSpec())
        assert w.add_topic('/x', 'std_msgs/msg/String') == cid
        with pytest.raises(ValueError, match='registered as'):
            w.add_topic('/x', 'sensor_msgs/msg/JointState')
        with pytest.raises(KeyError):
            w.write('/unregistered', b'')
    assert w.closed
    w.close()  # idempotent


def test_empty_bag(tmp_path):
    with BagWriter(tmp_path / 'e') as w:
        for t, ty in names.TOPIC_TYPES.items():
            w.add_topic(t, ty, contract_qos(t))
    meta = yaml.safe_load((tmp_path / 'e' / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    assert info['message_count'] == 0
    assert len(info['topics_with_message_count']) == len(names.TOPIC_TYPES)
    assert list(read_raw(tmp_path / 'e')) == []
    from rosbags.highlevel import AnyReader
    with AnyReader([tmp_path / 'e']) as reader:
        assert list(reader.messages()) == []


def test_flushed_data_survives_a_kill(tmp_path):
    """Everything written before a flush is on disk as complete chunks (no close needed)."""
    w = BagWriter(tmp_path / 'k', compression='zstd', flush_interval=0.0)
    w.add_topic(names.TOPIC_CLOCK, 'rosgraph_msgs/msg/Clock', QosSpec())
    for k in range(300):
        w.write(names.TOPIC_CLOCK, cdr.clock(k), 10**18 + k)
    w.flush()
    for k in range(300, 310):
        w.write(names.TOPIC_CLOCK, cdr.clock(k), 10**18 + k)  # not flushed
    snap = tmp_path / 'snap.mcap'
    shutil.copy(w.path, snap)
    scan = McapScan(snap, tolerant=True)
    got = [pt for _, _, _, pt, _ in scan.messages()]
    assert got == list(range(300))
    assert not scan.complete and 'truncated' in scan.error
    w.close()


def test_flush_interval_triggers_flush(tmp_path):
    w = BagWriter(tmp_path / 'f', flush_interval=0.001)
    w.add_topic(names.TOPIC_CLOCK, 'rosgraph_msgs/msg/Clock', QosSpec())
    w.write(names.TOPIC_CLOCK, cdr.clock(1), 5)
    time.sleep(0.01)  # let the interval pass (no timing is asserted)
    w.tick()
    scan = McapScan(w.path, tolerant=True)
    assert [pt for _, _, _, pt, _ in scan.messages()] == [1]
    w.close()


def _bag_of_chunks(path, n):
    """A bag of ``n`` messages, each in a chunk of its own, clock fixed (the same bytes)."""
    w = BagWriter(path, compression='none', chunk_size=1, flush_interval=0.0,
                  clock=lambda: 7)
    for topic in (names.TOPIC_CLOCK, names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND):
        w.add_topic(topic, names.TOPIC_TYPES[topic], QosSpec())
    _write_clocks(w, 0, n)
    return w


def _write_clocks(w, a, b):
    for k in range(a, b):
        w.write(names.TOPIC_CLOCK, cdr.clock(k), 10**18 + k)


def test_chunk_indexes_are_kept_packed(tmp_path):
    """The chunk index of every chunk waits for the summary as serialized bytes in one
    buffer, not as an object per chunk (the mcap Writer's: ~1.4 KB each, two chunks a
    second); byte identity with the mcap Writer: test_bag_chunks.py."""
    import gc
    import sys

    w = _bag_of_chunks(tmp_path / 'packed' / 'bag', 100)
    gc.collect()
    before = sys.getallocatedblocks()
    _write_clocks(w, 100, 2100)
    grown = sys.getallocatedblocks() - before
    assert grown < 100, f'{grown} blocks for 2000 chunks (a ChunkIndex object is ~9 each)'
    w.close()
    _, summary, msgs, _, _ = _mcap_messages(w.path)
    assert len(summary.chunk_indexes) == 2100
    assert [m.publish_time for _, m, _ in msgs] == list(range(2100))
