"""crane_ros.bag.chunks: the packed chunk builder writes what the mcap Writer writes itself."""

from __future__ import annotations

import io

from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer
import pytest

from crane_ros import cdr, names
from crane_ros.bag import chunks
from crane_ros.bag.metadata import QosSpec
from crane_ros.bag.writer import BagWriter

_TOPICS = (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_EFFORT_COMMAND,
           names.TOPIC_CLOCK)

#: one message: (topic index, log time offset [ns], payload size, flush after it)
_MESSAGE = st.tuples(st.integers(0, len(_TOPICS) - 1), st.integers(0, 10**9),
                     st.integers(0, 300), st.booleans())


def _bag_bytes(tmp_path, name, messages, *, packed, compression='none', auto_flush=False,
               chunk_size=40):
    """The file of ``messages``; ``chunk_size`` 40 B: the Writer's size cap (40 B, or 64 x
    with ``auto_flush=False``) closes chunks too."""
    import mcap._chunk_builder as plain_builder

    path = tmp_path / name / 'bag'
    w = BagWriter(path, compression=compression, chunk_size=chunk_size, flush_interval=0.0,
                  clock=lambda: 5, auto_flush=auto_flush)
    if packed:
        assert w._chunks is not None, 'the packed chunk builder was not installed'
    else:   # the mcap Writer's own builder and add_message, as without this module
        w._chunks = None
        w._writer._Writer__chunk_builder = plain_builder.ChunkBuilder()
    half = len(messages) // 2
    for topic in _TOPICS[:-1]:
        w.add_topic(topic, names.TOPIC_TYPES[topic], QosSpec())
    for i, (ti, dt, size, flush) in enumerate(messages):
        if i == half:
            w.add_topic(_TOPICS[-1], names.TOPIC_TYPES[_TOPICS[-1]], QosSpec())
        topic = _TOPICS[ti] if i >= half else _TOPICS[ti % (len(_TOPICS) - 1)]
        data = cdr.clock(i) + bytes(size)
        w.write(topic, data, 10**18 + dt, publish_time_ns=i)
        if flush:
            w.flush()
    w.close()
    return w.path.read_bytes()


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(messages=st.lists(_MESSAGE, min_size=0, max_size=60), auto_flush=st.booleans(),
       compression=st.sampled_from(['none', 'zstd', 'lz4']))
def test_packed_chunks_are_byte_identical_to_the_writers_own(tmp_path_factory, messages,
                                                             auto_flush, compression):
    """Any order of log times, chunk closes by flush and by the Writer's size cap (both
    modes), a channel registered mid-recording, empty chunks, every compression: the same
    file, byte for byte (message records, message indexes, chunk indexes, statistics,
    summary offsets)."""
    tmp = tmp_path_factory.mktemp('chunks')
    kw = {'compression': compression, 'auto_flush': auto_flush}
    packed = _bag_bytes(tmp, 'packed', messages, packed=True, **kw)
    plain = _bag_bytes(tmp, 'plain', messages, packed=False, **kw)
    assert packed == plain


@pytest.mark.parametrize('auto_flush', [False, True])
def test_the_size_cap_closes_chunks_without_a_tick(tmp_path, auto_flush):
    """The recorder's writer (auto_flush off) closes chunks only on its tick, but a chunk
    never grows past the Writer's cap (64 x chunk_size) when the tick stalls."""
    from mcap.reader import make_reader as reader_of

    messages = [(3, k, 0, False) for k in range(2000)]   # clock messages, no flush
    packed = _bag_bytes(tmp_path, 'packed', messages, packed=True, auto_flush=auto_flush,
                        chunk_size=100)
    plain = _bag_bytes(tmp_path, 'plain', messages, packed=False, auto_flush=auto_flush,
                       chunk_size=100)
    assert packed == plain
    summary = reader_of(io.BytesIO(packed)).get_summary()
    assert summary is not None
    assert len(summary.chunk_indexes) >= 2000 * 24 // (100 * (1 if auto_flush else 64))
    assert max(c.uncompressed_size for c in summary.chunk_indexes) <= 100 * 64 + 100


def test_the_writers_own_add_message_is_counted_once():
    """Messages given to the Writer's ``add_message`` while the packed builder is installed
    (the Writer counts them itself): the statistics count each message once."""
    def build(install):
        out = io.BytesIO()
        w = Writer(out, compression=CompressionType.NONE)
        if install:
            assert chunks.install(w) is not None
        w.start(profile='ros2', library='test')
        sid = w.register_schema(name='s', encoding='ros2msg', data=b'')
        a = w.register_channel(topic='/a', message_encoding='cdr', schema_id=sid)
        b = w.register_channel(topic='/b', message_encoding='cdr', schema_id=sid)
        for k, (cid, t) in enumerate([(a, 30), (b, 10), (a, 20), (b, 40), (a, 5)]):
            w.add_message(channel_id=cid, log_time=t, data=bytes(k), publish_time=k,
                          sequence=k)
            if k == 2:
                w.flush()
        w.finish()
        return out.getvalue()

    packed, plain = build(True), build(False)
    assert packed == plain
    summary = make_reader(io.BytesIO(packed)).get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == 5
    assert dict(stats.channel_message_counts) == {1: 3, 2: 2}
    assert (stats.message_start_time, stats.message_end_time) == (5, 40)


def test_install_leaves_an_unknown_writer_alone():
    """An mcap version that keeps its chunk builder elsewhere: nothing is replaced."""
    class Other:
        pass

    assert chunks.install(Other()) is None   # type: ignore[arg-type]
    assert chunks.install(Writer(io.BytesIO(), use_chunking=False)) is None
    started = Writer(io.BytesIO())
    started.start(profile='ros2', library='test')
    started.register_schema(name='s', encoding='ros2msg', data=b'')   # a record in the chunk
    assert chunks.install(started) is None


@pytest.mark.parametrize('version', ['1.4.0', '1.7.0', '2.0.0', 'unknown'])
def test_install_keeps_the_writers_builder_for_unchecked_mcap_versions(monkeypatch, version):
    """Outside the mcap versions read against (1.5-1.6) the Writer builds its own chunks."""
    import mcap

    monkeypatch.setattr(mcap, '__version__', version)
    assert chunks.install(Writer(io.BytesIO())) is None
    monkeypatch.setattr(mcap, '__version__', '1.6.0')
    assert chunks.install(Writer(io.BytesIO())) is not None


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
