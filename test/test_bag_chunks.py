"""crane_ros.bag.mcap_file: the chunked MCAP writer writes what the mcap Writer writes."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import pytest

from crane_ros.bag.mcap_file import ChunkedMcapWriter
from crane_ros.bag.metadata import QosSpec
from crane_ros.bag.writer import BagWriter
from crane_ros.contract import cdr, names

_KINDS = {'none': CompressionType.NONE, 'lz4': CompressionType.LZ4,
          'zstd': CompressionType.ZSTD}

#: one step: ('msg', channel index, log time offset, payload size) | ('flush',) |
#: ('channel',) | ('metadata', name) | ('attachment', size)
_STEP = st.one_of(
    st.tuples(st.just('msg'), st.integers(0, 3), st.integers(0, 10**9), st.integers(0, 300)),
    st.tuples(st.just('flush')), st.tuples(st.just('channel')),
    st.tuples(st.just('metadata'), st.text(max_size=5)),
    st.tuples(st.just('attachment'), st.integers(0, 50)))


def _file(steps, *, ours, compression='none', chunk_size=40):
    """The file the call sequence ``steps`` writes, with ours or the mcap Writer."""
    out = io.BytesIO()
    w = (ChunkedMcapWriter(out, chunk_size=chunk_size, compression=compression) if ours
         else Writer(out, chunk_size=chunk_size, compression=_KINDS[compression]))
    w.start(profile='ros2', library='test')
    sid = w.register_schema(name='s', encoding='ros2msg', data=b'a schema')
    channels = [w.register_channel('/a', 'cdr', sid, {'k': 'v'})]
    for k, step in enumerate(steps):
        if step[0] == 'msg':
            cid = channels[step[1] % len(channels)]
            data = cdr.clock(k) + bytes(step[3])
            if ours:
                w.add(cid, k, 10**18 + step[2], k, data)
            else:
                w.add_message(channel_id=cid, log_time=10**18 + step[2], data=data,
                              publish_time=k, sequence=k)
        elif step[0] == 'flush':
            w.flush()
        elif step[0] == 'channel':
            channels.append(w.register_channel(f'/c{k}', 'cdr', sid, {}))
        elif step[0] == 'metadata':
            w.add_metadata(step[1], {'key': step[1]})
        else:
            w.add_attachment(k, k + 1, f'a{k}', 'text/plain', bytes(step[1]))
    w.finish()
    return out.getvalue()


@pytest.mark.slow
@settings(max_examples=80, deadline=None)
@given(steps=st.lists(_STEP, max_size=60), compression=st.sampled_from(['none', 'zstd', 'lz4']),
       chunk_size=st.sampled_from([40, 500, 1 << 20]))
def test_the_file_is_byte_identical_to_the_mcap_writers(steps, compression, chunk_size):
    """Any order of log times, chunk closes by flush and by the size cap, channels
    registered mid-recording, metadata and attachments between chunks, empty chunks, every
    compression: the same file, byte for byte (message records, message indexes, chunk
    indexes, statistics, summary offsets, CRCs)."""
    kw = {'compression': compression, 'chunk_size': chunk_size}
    assert _file(steps, ours=True, **kw) == _file(steps, ours=False, **kw)


def test_the_statistics_count_each_message_once():
    steps = [('msg', 0, 30, 0), ('channel',), ('msg', 1, 10, 0), ('flush',),
             ('msg', 0, 20, 0), ('msg', 1, 40, 0), ('msg', 0, 5, 0)]
    data = _file(steps, ours=True)
    assert data == _file(steps, ours=False)
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == 5 and stats.chunk_count >= 2
    assert dict(stats.channel_message_counts) == {1: 3, 2: 2}
    assert (stats.message_start_time, stats.message_end_time) == (10**18 + 5, 10**18 + 40)


def test_a_bad_compression_is_refused():
    with pytest.raises(ValueError, match='compression'):
        ChunkedMcapWriter(io.BytesIO(), compression='gzip')


@pytest.mark.parametrize('auto_flush', [False, True])
def test_the_size_cap_closes_chunks_without_a_tick(tmp_path, auto_flush):
    """The recorder's writer (auto_flush off) closes chunks only on its tick, but a chunk
    never grows past the cap (64 x chunk_size) when the tick stalls."""
    path = tmp_path / 'bag'
    w = BagWriter(path, compression='none', chunk_size=100, flush_interval=0.0,
                  clock=lambda: 5, auto_flush=auto_flush)
    w.add_topic(names.TOPIC_CLOCK, names.TOPIC_TYPES[names.TOPIC_CLOCK], QosSpec())
    for k in range(2000):
        w.write(names.TOPIC_CLOCK, cdr.clock(k), 10**18 + k)
    w.close()
    summary = make_reader(io.BytesIO(w.path.read_bytes())).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) >= 2000 * 24 // (100 * (1 if auto_flush else 64))
    assert max(c.uncompressed_size for c in summary.chunk_indexes) <= 100 * 64 + 100


@pytest.mark.parametrize('n', [0, 1, 500])
def test_a_recorded_bag_reads_back_in_order(tmp_path, n):
    """The file reads back with the mcap reader: every message, its times and bytes."""
    path = tmp_path / 'bag'
    w = BagWriter(path, compression='zstd', chunk_size=4096, flush_interval=0.0,
                  clock=lambda: 5, auto_flush=False)
    w.add_topic(names.TOPIC_CLOCK, names.TOPIC_TYPES[names.TOPIC_CLOCK], QosSpec())
    for k in range(n):
        w.write(names.TOPIC_CLOCK, cdr.clock(k), 10**18 + k)
        if k % 97 == 0:
            w.tick()
    w.close()
    with open(w.path, 'rb') as f:
        reader = make_reader(f)
        msgs = [(m.log_time, m.publish_time, m.sequence, m.data)
                for _, _, m in reader.iter_messages()]
        stats = reader.get_summary().statistics
    assert msgs == [(10**18 + k, k, k, cdr.clock(k)) for k in range(n)]
    assert stats.message_count == n
