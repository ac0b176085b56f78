"""Recovering the bag of a killed recorder (simulated: the file as left on disk)."""

from __future__ import annotations

import shutil

from bag_synth import write_synthetic_bag
import pytest
import yaml

from crane_ros import cdr, names
from crane_ros.bag.metadata import BagFormatError
from crane_ros.bag.reader import read_raw
from crane_ros.bag.recording import contract_qos
from crane_ros.bag.reindex import reindex
from crane_ros.bag.scan import McapScan
from crane_ros.bag.writer import BagWriter


def _killed_bag(tmp_path, n_flushed=400, n_lost=25, chunk_size=4096):
    """A bag dir holding what a recorder killed after ``n_flushed`` messages left behind."""
    w = BagWriter(tmp_path / 'live', compression='zstd', chunk_size=chunk_size,
                  flush_interval=0.0, run_info={'scenario': {'name': 'killed'}})
    for t in (names.TOPIC_JOINT_STATES, names.TOPIC_FAULT):
        w.add_topic(t, names.TOPIC_TYPES[t], contract_qos(t))
    sent = []
    for k in range(n_flushed + n_lost):
        if k == n_flushed:
            w.flush()
        d = cdr.joint_state(k * 1_000_000, names.ACTUATED_JOINTS, [k, 0, 0], [0, 0, 0])
        w.write(names.TOPIC_JOINT_STATES, d, 10**18 + k)
        sent.append(d)
        if k % 100 == 0:
            w.write(names.TOPIC_FAULT, cdr.string(f'x: y: {k}'), 10**18 + k)
    killed = tmp_path / 'killed'
    killed.mkdir()
    shutil.copy(w.path, killed / 'killed_0.mcap')
    w.close()
    return killed, sent


def test_reindex_recovers_everything_flushed(tmp_path):
    bag, sent = _killed_bag(tmp_path)
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(BagFormatError, match='reindex'):
        list(read_raw(bag))
    report = reindex(bag)
    assert not report.was_complete and 'truncated' in report.dropped
    got = [m.data for m in read_raw(bag, [names.TOPIC_JOINT_STATES])]
    assert 400 <= len(got) <= 425 and got == sent[:len(got)]
    assert report.counts[names.TOPIC_JOINT_STATES] == len(got)
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == report.message_count
    assert not (bag / 'killed_0.mcap.orig').exists()
    # independent readers agree, run info survived
    from rosbags.highlevel import AnyReader
    with AnyReader([bag]) as reader:
        n = sum(1 for con, _, raw in reader.messages()
                if reader.deserialize(raw, con.msgtype) is not None)
    assert n == report.message_count
    from crane_ros.bag import bag_info
    assert bag_info(bag).run_info['scenario'] == {'name': 'killed'}
    scan = McapScan(bag / 'killed_0.mcap')
    assert sum(1 for _ in scan.messages()) == report.message_count and scan.complete


def test_torn_chunk_is_dropped(tmp_path):
    bag, sent = _killed_bag(tmp_path, n_flushed=300, n_lost=0)
    mcap = bag / 'killed_0.mcap'
    mcap.write_bytes(mcap.read_bytes()[:-50])  # tear the last record
    report = reindex(bag, keep_original=True)
    got = [m.data for m in read_raw(bag, [names.TOPIC_JOINT_STATES])]
    assert 0 < len(got) < 300 and got == sent[:len(got)]
    assert (bag / 'killed_0.mcap.orig').exists()
    assert report.message_count == len(got) + report.counts[names.TOPIC_FAULT]


def test_reindex_complete_bag_keeps_messages(tmp_path):
    bag = tmp_path / 'ok'
    write_synthetic_bag(bag, 0.05, compression='lz4')
    before = [(m.topic, m.data, m.log_time, m.publish_time) for m in read_raw(bag)]
    report = reindex(bag, compression='none')
    assert report.was_complete
    after = [(m.topic, m.data, m.log_time, m.publish_time) for m in read_raw(bag)]
    assert after == before


@pytest.mark.parametrize('content', [b'', b'garbage' * 20])
def test_reindex_refuses_non_mcap(tmp_path, content):
    bag = tmp_path / 'bad'
    bag.mkdir()
    (bag / 'bad_0.mcap').write_bytes(content)
    with pytest.raises(BagFormatError):
        reindex(bag)
    assert (bag / 'bad_0.mcap').read_bytes() == content


@pytest.mark.slow
def test_reindex_cli(tmp_path):
    import subprocess
    import sys

    bag, _ = _killed_bag(tmp_path)
    res = subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', 'bag', 'reindex',
                          str(bag)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert 'was truncated' in res.stdout and (bag / 'metadata.yaml').exists()


# ------------------------------------------- why crane_ros.bag.scan keeps its own framing
def test_the_mcap_library_cannot_read_a_killed_writers_file(tmp_path):
    """The reasons in crane_ros.bag.scan's docstring (mcap 1.6): if a later mcap reads a
    killed writer's file and says where it ends, the own framing can go."""
    import io
    import struct

    from mcap.exceptions import McapError
    from mcap.reader import make_reader
    from mcap.records import Message
    from mcap.stream_reader import StreamReader

    bag, _ = _killed_bag(tmp_path, n_flushed=300, n_lost=0)
    mcap = bag / 'killed_0.mcap'
    data = mcap.read_bytes()[:-50]              # a killed writer: no summary, torn last chunk
    mcap.write_bytes(data)
    with pytest.raises((McapError, struct.error, ValueError)):   # no footer: cannot open
        list(make_reader(io.BytesIO(data)).iter_messages())
    lib, raised = [], None
    try:
        for rec in StreamReader(io.BytesIO(data)).records:
            if isinstance(rec, Message):
                lib.append(rec.data)
    except (McapError, struct.error) as exc:    # the complete records, then a bare error
        raised = exc
    assert raised is not None and 'at byte' not in str(raised)   # no offset, no reason
    scan = McapScan(mcap, tolerant=True)
    ours = [d for _, _, _, _, d in scan.messages()]
    assert ours == lib and len(ours) > 0        # the same complete records ...
    assert 'truncated record (opcode 0x' in scan.error and 'at byte' in scan.error   # + where
    assert scan.valid_end < len(data) and not scan.complete


def test_a_zeroed_record_header_is_corruption_not_a_record_to_skip(tmp_path):
    """StreamReader skips an opcode-0x00 record silently; the scan stops there."""
    import io
    import struct

    from mcap.stream_reader import StreamReader

    bag = tmp_path / 'ok'
    write_synthetic_bag(bag, 0.05)
    mcap = next(bag.glob('*.mcap'))
    data = mcap.read_bytes()
    (_, n), first = struct.unpack_from('<BQ', data, 8), 8
    end = first + 9 + n                         # after the header record
    bad = data[:end] + bytes(9) + data[end:]
    mcap.write_bytes(bad)
    list(StreamReader(io.BytesIO(bad)).records)   # no complaint
    scan = McapScan(mcap, tolerant=True)
    assert list(scan.messages()) == []
    assert f'unknown record opcode 0x00 at byte {end}' in scan.error
    with pytest.raises(BagFormatError, match='corrupted'):
        list(read_raw(bag, require_metadata=False))
