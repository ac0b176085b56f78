"""The launcher's loop counter (pure): late commands from receive times, taken in batches."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.launcher.progress import LoopCounter
from crane_ros.metrics import command_timing

MS = 1_000_000


@pytest.mark.parametrize('events, late', [
    # (kind, stamp [ms], receive time [ms]) in the order the launcher takes them
    ([('s', 0, 0), ('c', 0, 1), ('s', 1, 2)], 0),            # answered before the next state
    ([('s', 0, 0), ('s', 1, 2), ('c', 0, 1)], 0),            # taken after it, received before
    ([('s', 0, 0), ('s', 1, 2), ('c', 0, 3)], 1),            # received after state 1
    ([('s', 0, 0), ('c', 0, 3), ('s', 1, 2)], 1),            # pending, then judged by state 1
    ([('s', 0, 0), ('c', 0, 2), ('s', 1, 2)], 0),            # a tie is not late
    ([('s', 0, 0), ('s', 5, 2), ('c', 0, 3)], 1),            # the next state after a gap
    ([('s', 0, 0), ('c', 0, 9)], 0),                          # no next state: not judged
])
def test_late_commands(events, late):
    lc = LoopCounter()
    for kind, stamp, recv in events:
        (lc.state if kind == 's' else lc.command)(stamp * MS, recv * MS)
    assert lc.late_commands == late
    assert lc.states == sum(k == 's' for k, _, _ in events)
    assert lc.commands == sum(k == 'c' for k, _, _ in events)


def test_lock_step_counts_no_late_command():
    lc = LoopCounter(count_late=False)
    lc.state(0, 0)
    lc.state(MS, 2 * MS)
    lc.command(0, 3 * MS)
    assert (lc.states, lc.commands, lc.late_commands) == (2, 1, 0)


def test_memory_stays_bounded():
    lc = LoopCounter(keep=100)
    for k in range(10_000):
        lc.state(k * MS, k * MS)
        lc.command(k * MS, k * MS + MS // 2)
    assert len(lc._stamps) <= 200 and len(lc._pending) <= 1   # the last one waits
    assert lc.late_commands == 0 and lc.commands == 10_000


@pytest.mark.slow
@settings(max_examples=150, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3000), st.booleans()), min_size=2, max_size=150),
       st.lists(st.integers(1, 20_000), min_size=1, max_size=30))
def test_batched_counting_agrees_with_the_bag_metric(steps, polls_us):
    """Any batching of the two topics (states drained first in each batch) gives the late
    count :func:`crane_ros.metrics.command_timing` finds from the same receive times."""
    s_stamp, s_recv, c_stamp, c_recv = [], [], [], []
    for k, (latency_us, answered) in enumerate(steps):
        recv = (k + 1) * MS                         # states 1 ms apart
        s_stamp.append(k * MS)
        s_recv.append(recv)
        if answered:
            c_stamp.append(k * MS)
            c_recv.append(recv + latency_us * 1000)
    lc = LoopCounter()
    si, cmd_order, ci = 0, sorted(range(len(c_stamp)), key=lambda j: c_recv[j]), 0
    for edge in [*(np.cumsum(polls_us) * 1000), 1 << 62]:   # poll instants [ns]
        while si < len(s_stamp) and s_recv[si] <= edge:
            lc.state(s_stamp[si], s_recv[si])
            si += 1
        while ci < len(cmd_order) and c_recv[cmd_order[ci]] <= edge:
            j = cmd_order[ci]
            lc.command(c_stamp[j], c_recv[j])
            ci += 1
    want = command_timing(np.array(s_stamp), np.array(s_recv), np.array(c_stamp, np.int64),
                          np.array(c_recv, np.int64))
    assert lc.late_commands == want.late
    assert (lc.states, lc.commands) == (len(s_stamp), len(c_stamp))
