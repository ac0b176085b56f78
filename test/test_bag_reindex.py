"""Recovering the bag of a killed recorder (simulated: the file as left on disk).

The damaged-file cases (corrupt chunks, flipped bytes, truncations, fuzzed) are in
``test_bag_reindex_fuzz.py``.
"""

from __future__ import annotations

import hashlib
import shutil

from bag_synth import write_synthetic_bag
import pytest
import yaml

from crane_ros.bag.metadata import BagFormatError
from crane_ros.bag.reader import read_raw
from crane_ros.bag.recording import contract_qos
from crane_ros.bag.reindex import reindex
from crane_ros.bag.scan import McapScan
from crane_ros.bag.writer import BagWriter
from crane_ros.contract import cdr, names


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


def _tree(bag):
    """``{name: sha256}`` of every file in a bag directory."""
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


@pytest.mark.reliability(
    case='reindex of a killed recording (cut short: no data end, summary, footer or '
         'metadata.yaml)',
    behaviour='everything up to the last flush is written to <bag>.reindexed/, the input left '
              'byte for byte; the torn last chunk is named with its byte range; exit 0: the '
              'file claims nothing more (no summary, chunk index or metadata.yaml), every chunk '
              'it completed is read',
    loss='the torn last chunk: at most flush_interval (1 s) of messages before the kill')
def test_reindex_recovers_everything_flushed(tmp_path):
    bag, sent = _killed_bag(tmp_path)
    before = _tree(bag)
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(BagFormatError, match='reindex'):
        list(read_raw(bag))
    report = reindex(bag)
    assert _tree(bag) == before                         # the input is only read
    out = tmp_path / 'killed.reindexed'
    assert report.out == out and report.full and report.exit_code == 0
    assert not report.was_complete and report.tail is not None and not report.skipped
    assert 'truncated' in report.tail.reason and not report.claimed
    got = [m.data for m in read_raw(out, [names.TOPIC_JOINT_STATES])]
    assert 400 <= len(got) <= 425 and got == sent[:len(got)]
    assert report.counts[names.TOPIC_JOINT_STATES] == len(got)
    meta = yaml.safe_load((out / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == report.message_count
    assert meta['relative_file_paths'] == ['killed_0.mcap']
    assert sorted(p.name for p in out.iterdir()) == ['killed_0.mcap', 'metadata.yaml']
    assert out.stat().st_mode & 0o777 == bag.stat().st_mode & 0o777
    assert not any(p.name.endswith('.partial') for p in tmp_path.iterdir())
    # independent readers agree, run info survived
    from rosbags.highlevel import AnyReader
    with AnyReader([out]) as reader:
        n = sum(1 for con, _, raw in reader.messages()
                if reader.deserialize(raw, con.msgtype) is not None)
    assert n == report.message_count
    from crane_ros.bag import bag_info
    assert bag_info(out).run_info['scenario'] == {'name': 'killed'}
    scan = McapScan(out / 'killed_0.mcap')
    assert sum(1 for _ in scan.messages()) == report.message_count and scan.complete
    text = report.summary()
    assert f'repaired bag: {out} (the original is unchanged)' in text
    assert f'mv {bag} {bag}.damaged && mv {out} {bag}' in text and 'full recovery' in text


@pytest.mark.reliability(
    case='reindex of a killed recording (cut short: no data end, summary, footer or '
         'metadata.yaml)')
def test_torn_chunk_is_dropped(tmp_path):
    bag, sent = _killed_bag(tmp_path, n_flushed=300, n_lost=0)
    mcap = bag / 'killed_0.mcap'
    torn = mcap.read_bytes()[:-50]              # tear the last record
    mcap.write_bytes(torn)
    report = reindex(bag)
    assert mcap.read_bytes() == torn
    got = [m.data for m in read_raw(report.out, [names.TOPIC_JOINT_STATES])]
    assert 0 < len(got) < 300 and got == sent[:len(got)]
    assert report.message_count == len(got) + report.counts[names.TOPIC_FAULT]
    assert report.tail is not None and report.tail.end == len(torn)
    assert f'bytes {report.tail.start}-{len(torn)}' in report.summary()


def test_reindex_complete_bag_keeps_messages(tmp_path):
    bag = tmp_path / 'ok'
    write_synthetic_bag(bag, 0.05, compression='lz4')
    before = [(m.topic, m.data, m.log_time, m.publish_time) for m in read_raw(bag)]
    report = reindex(bag, compression='none', out=tmp_path / 'copy')
    assert report.was_complete and report.full and report.tail is None
    assert report.claimed == report.counts      # metadata.yaml, summary, rosbag2 record
    after = [(m.topic, m.data, m.log_time, m.publish_time) for m in read_raw(tmp_path / 'copy')]
    assert after == before
    assert [(m.topic, m.data) for m in read_raw(bag)] == [(t, d) for t, d, _, _ in before]


@pytest.mark.parametrize('content', [b'', b'garbage' * 20])
def test_reindex_refuses_non_mcap(tmp_path, content):
    bag = tmp_path / 'bad'
    bag.mkdir()
    (bag / 'bad_0.mcap').write_bytes(content)
    with pytest.raises(BagFormatError):
        reindex(bag)
    assert (bag / 'bad_0.mcap').read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bad']


def test_reindex_refuses_an_existing_output_or_one_inside_the_bag(tmp_path):
    bag, _ = _killed_bag(tmp_path)
    before = _tree(bag)
    (tmp_path / 'taken').mkdir()
    with pytest.raises(FileExistsError, match='taken exists'):
        reindex(bag, out=tmp_path / 'taken')
    with pytest.raises(BagFormatError, match='inside the bag'):
        reindex(bag, out=bag / 'fixed')
    reindex(bag)
    with pytest.raises(FileExistsError, match=r'killed\.reindexed exists'):
        reindex(bag)                             # a second run never overwrites the first
    assert _tree(bag) == before and not (bag / 'fixed').exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ['killed', 'killed.reindexed',
                                                           'live', 'taken']


@pytest.mark.slow
def test_reindex_cli(tmp_path):
    import subprocess
    import sys

    bag, _ = _killed_bag(tmp_path)
    before = _tree(bag)
    res = subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', 'bag', 'reindex',
                          str(bag), '--out', str(tmp_path / 'fixed')],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr
    assert 'not closed' in res.stdout and 'full recovery' in res.stdout
    assert (tmp_path / 'fixed' / 'metadata.yaml').exists() and _tree(bag) == before
    res = subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', 'bag', 'reindex',
                          str(bag), '--out', str(tmp_path / 'fixed')],
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.startswith('crane-sil: error: '), res.stderr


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


# ------------------------------------------------------ what the repaired bag lets a user check
@pytest.mark.reliability(
    case='a repaired bag changed after bag reindex wrote it',
    behaviour="the repaired metadata.yaml holds every topic's message count and the data "
              "file's SHA-256 (custom_data data_file_sha256); crane-sil bag info checks both "
              'and says check: FAILED naming the SHA-256 (exit 1)',
    loss='nothing (the change is named)')
def test_a_repaired_bags_metadata_lets_bag_info_check_it(tmp_path):
    from crane_ros.analysis.report import info_text
    from crane_ros.bag.metadata import file_sha256, SHA256_KEY

    bag, _ = _killed_bag(tmp_path)
    report = reindex(bag)
    assert report.out is not None
    meta = yaml.safe_load((report.out / 'metadata.yaml').read_text())
    info = meta['rosbag2_bagfile_information']
    mcap = report.out / 'killed_0.mcap'
    assert info['custom_data'][SHA256_KEY] == file_sha256(mcap)
    assert {t['topic_metadata']['name']: t['message_count']
            for t in info['topics_with_message_count']} == report.counts
    text, ok = info_text(report.out)
    assert ok and 'counts and SHA-256 match' in text, text
    data = bytearray(mcap.read_bytes())
    data[len(data) // 2] ^= 0x01            # one flipped bit inside the file
    mcap.write_bytes(bytes(data))
    text, ok = info_text(report.out)
    assert not ok and 'SHA-256' in text and 'check:     FAILED' in text, text


@pytest.mark.reliability(
    case='reindex of a bag whose magic or header bytes are damaged',
    behaviour='the damaged magic (bytes 0-8) is skipped, and a damaged header record alone '
              'where its length field leads to the next record (run info, schemas and '
              'channels after it kept), else up to the next intact chunk; every intact '
              'chunk is read, the report names each skipped byte range, exit 1; a file '
              'with no intact chunk at all is refused (not MCAP, exit 2, nothing written)',
    loss='no message of an intact chunk; a damaged header record (profile, library: the '
         'copy is written as ros2)')
def test_a_damaged_magic_is_skipped_and_named(tmp_path):
    bag = tmp_path / 'ok'
    write_synthetic_bag(bag, 0.05, compression='zstd')
    before = [(m.topic, m.data) for m in read_raw(bag)]
    mcap = next(bag.glob('*.mcap'))
    data = bytearray(mcap.read_bytes())
    data[3] ^= 0x10                          # 'MCAP' -> 'MSAP'
    mcap.write_bytes(bytes(data))
    from crane_ros.bag import bag_info
    with pytest.raises(BagFormatError, match=r'bad magic.*bag reindex'):
        bag_info(bag)                        # a reader refuses it and names the way out
    report = reindex(bag, out=tmp_path / 'copy')
    assert mcap.read_bytes() == bytes(data)
    assert [(d.start, d.end) for d in report.skipped] == [(0, 8)]
    assert report.exit_code == 1 and 'bytes 0-8 (8 B): damaged magic' in report.summary()
    assert [(m.topic, m.data) for m in read_raw(tmp_path / 'copy')] == before


@pytest.mark.parametrize('offset, bit, skipped', [
    (3, 4, (0, 8)),             # the magic
    (21, 7, (8, None)),         # the header's profile: not UTF-8
    (8, 7, (8, None)),          # the header's opcode: unknown
])
@pytest.mark.reliability(case='reindex of a bag whose magic or header bytes are damaged')
def test_a_damaged_header_record_is_skipped_alone_and_the_run_info_kept(tmp_path, offset, bit,
                                                                        skipped):
    from crane_ros.bag import bag_info

    _, sent = _killed_bag(tmp_path, n_lost=0)
    w_bag = tmp_path / 'live'                  # _killed_bag closed the writer's own bag
    mcap = next(w_bag.glob('*.mcap'))
    data = bytearray(mcap.read_bytes())
    data[offset] ^= 1 << bit
    mcap.write_bytes(bytes(data))
    report = reindex(w_bag, out=tmp_path / 'copy')
    assert report.exit_code == 1 and len(report.skipped) == 1
    start, end = skipped
    header_end = 8 + 9 + int.from_bytes(data[9:17], 'little')   # by its own length field
    assert (report.skipped[0].start, report.skipped[0].end) == (start, end or header_end)
    assert bag_info(tmp_path / 'copy').run_info['scenario'] == {'name': 'killed'}
    got = [m.data for m in read_raw(tmp_path / 'copy', [names.TOPIC_JOINT_STATES])]
    assert got == sent


def test_a_chunk_the_summary_indexes_but_that_was_not_read_is_a_loss(tmp_path):
    from crane_ros.bag.reindex import ReindexReport

    report = ReindexReport(tmp_path, tmp_path / 'x.mcap', tmp_path, {'/a': 1}, {'/a': 1},
                           ['summary'], [], None, True, [], unread_chunks=[(120, 4000)])
    assert not report.full and report.exit_code == 1
    assert 'the chunk at byte 120 (4000 B) that the summary indexes: not recovered' in \
        report.summary()
