"""The recorder's packed backlog (crane_ros.bag.backlog): order, hold-back, bounded objects."""

from __future__ import annotations

import gc
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.bag import backlog
from crane_ros.bag.backlog import PackedMessages, WRITE_SLICE

TOPICS = ('/a', '/b', '/c')


def _written(batch, cutoff=None):
    out = []
    idx, rest = batch.split(cutoff)
    batch.write(idx, lambda topic, data, t: out.append((t, topic, data)))
    return out, rest


def _messages(rest):
    return _written(rest)[0]


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 50), st.sampled_from(TOPICS), st.binary(max_size=40)),
                max_size=80),
       st.one_of(st.none(), st.integers(-1, 51)))
def test_split_writes_in_log_time_order_and_holds_back_the_rest(msgs, cutoff):
    # reference: a stable sort by log time (ties keep the order of arrival)
    ref = sorted(((t, topic, data) for t, topic, data in msgs), key=lambda m: m[0])
    n = len(ref) if cutoff is None else sum(1 for m in ref if m[0] <= cutoff)
    for small in (backlog.SMALL, 0):        # the Python path of a drain, the numpy path
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(backlog, 'SMALL', small)
            batch = PackedMessages(TOPICS)
            for t, topic, data in msgs:
                batch.add(topic, data, t)
            assert len(batch) == len(msgs)
            assert batch.nbytes == sum(len(d) for _, _, d in msgs)
            written, rest = _written(batch, cutoff)
            assert written == ref[:n]
            assert all(isinstance(d, bytes) for _, _, d in written)
            carried = PackedMessages(TOPICS)
            carried.add('/c', b'old', -5)
            carried.extend(rest)
            assert _messages(carried) == [(-5, '/c', b'old'), *ref[n:]]


def test_take_empties_the_backlog_and_extend_carries_the_held_back_messages():
    live = PackedMessages(TOPICS)
    for t in (5, 1, 9, 3):
        live.add('/a', bytes([t]), t)
    batch = live.take()
    assert len(live) == 0 and live.nbytes == 0 and len(batch) == 4
    written, carry = _written(batch, cutoff=4)
    assert [t for t, _, _ in written] == [1, 3]
    live.add('/b', b'x', 2)         # arrived meanwhile, logged before the carried ones
    nxt = live.take()
    nxt.extend(carry)
    assert _messages(nxt) == [(2, '/b', b'x'), (5, '/a', b'\x05'), (9, '/a', b'\x09')]


def test_unknown_topics_and_mixed_batches_are_refused():
    batch = PackedMessages(TOPICS)
    with pytest.raises(KeyError):
        batch.add('/other', b'', 0)
    with pytest.raises(ValueError, match='different topics'):
        batch.extend(PackedMessages(('/x',)))
    with pytest.raises(ValueError, match='twice'):
        PackedMessages(('/a', '/a'))


def test_a_large_backlog_creates_no_object_per_message():
    """The soak's step: a backlog kept as tuples left CPython's arenas behind.

    20000 messages (a 3 s stall of the composed graph) must not add Python objects per
    message: only the few flat buffers grow.
    """
    payload = bytes(range(200))
    batch = PackedMessages(TOPICS)
    gc.collect()
    before = sys.getallocatedblocks()
    for k in range(20_000):
        batch.add(TOPICS[k % 3], payload, 1_000_000 * k)
    grown = sys.getallocatedblocks() - before
    assert grown < 100, f'{grown} blocks for 20000 messages (a tuple per message would be 60k)'
    assert batch.nbytes == 20_000 * len(payload)
    count = 0

    def write(topic, data, t):
        nonlocal count
        assert data == payload and t == 1_000_000 * count
        count += 1
    idx, rest = batch.split(None)
    assert len(idx) > WRITE_SLICE   # written slice by slice
    batch.write(idx, write)
    assert count == 20_000 and len(rest) == 0
    assert np.all(np.diff(idx) > 0)
