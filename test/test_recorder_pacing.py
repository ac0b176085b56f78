"""Unit tests of the lock-step back-pressure (plant side ``RecorderPacer``, recorder side
``StateProgress``), no ROS; the graph test is in test_faults.py (three loaded graphs)."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from crane_ros.bag.recording import StateProgress
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.simulator import DT_NS, PlantConfig, RecorderPacer

MS = 1_000_000
WINDOW = 250 * MS


def test_without_a_report_the_plant_never_waits():
    pacer = RecorderPacer(WINDOW, 2.0)
    assert all(pacer.may_step(k * MS, 0.0) for k in range(0, 10_000, 7))
    assert pacer.waits == 0


@pytest.mark.parametrize('lead_ms, allowed', [(0, True), (1, True), (249, True), (250, True),
                                              (251, False), (10_000, False)])
def test_the_window_bounds_the_lead_over_the_recorded_stamp(lead_ms, allowed):
    pacer = RecorderPacer(WINDOW, 2.0)
    pacer.update(1000 * MS)
    assert pacer.may_step((1000 + lead_ms) * MS, 0.0) is allowed
    assert pacer.waits == (0 if allowed else 1)


def test_window_zero_turns_pacing_off():
    pacer = RecorderPacer(0, 2.0)
    pacer.update(0)
    assert pacer.may_step(3600_000 * MS, 0.0)


def test_a_wait_counts_once_and_ends_with_progress():
    pacer = RecorderPacer(WINDOW, 2.0)
    pacer.update(0)
    assert not pacer.may_step(WINDOW + DT_NS, 0.0)
    assert not pacer.may_step(WINDOW + DT_NS, 0.5)   # same wait, asked again
    assert pacer.waits == 1
    assert not pacer.stall_check(1.0)
    assert pacer.update(50 * MS) is False            # progress, not the end of a stall
    assert pacer.may_step(WINDOW + DT_NS, 1.1)
    assert not pacer.may_step(WINDOW + 60 * MS, 1.2)
    assert pacer.waits == 2


def test_a_stalled_recorder_is_not_waited_for_until_it_moves_again():
    pacer = RecorderPacer(WINDOW, 2.0)
    pacer.update(0)
    assert not pacer.may_step(WINDOW + DT_NS, 10.0)
    assert not pacer.stall_check(11.9)
    assert pacer.stall_check(12.0)                   # once
    assert not pacer.stall_check(12.1)
    assert pacer.stalled
    assert pacer.may_step(100 * WINDOW, 12.2)        # free running while stalled
    assert pacer.update(0) is False                  # a report that does not move: still stalled
    assert pacer.stalled
    assert pacer.update(90 * WINDOW) is True         # it moves: pacing again
    assert not pacer.stalled
    assert not pacer.may_step(100 * WINDOW, 13.0)


def test_a_stall_check_without_a_wait_never_fires():
    pacer = RecorderPacer(WINDOW, 2.0)
    pacer.update(0)
    assert pacer.may_step(DT_NS, 0.0)
    assert not pacer.stall_check(1e6)


def test_reports_going_backwards_are_ignored():
    pacer = RecorderPacer(WINDOW, 2.0)
    pacer.update(500 * MS)
    pacer.update(100 * MS)                           # stale report (e.g. a second recorder)
    assert pacer.recorded_ns == 500 * MS
    assert pacer.may_step(750 * MS, 0.0)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=400), min_size=1, max_size=60))
def test_paced_plant_never_leads_the_recorder_by_more_than_the_window(recorder_lags):
    """A simulated run: the recorder writes state by state, each burst of the plant is paced;
    whatever the recorder's lags, the plant's lead stays within the window."""
    pacer = RecorderPacer(WINDOW, 2.0)
    progress = StateProgress(report_every=50)
    k = 0            # plant: stamp of the latest state computed, in ms
    written = -1     # recorder: latest state written, in ms
    pacer.update(0)
    for lag in recorder_lags:
        while pacer.may_step((k + 1) * MS, 0.0):     # the plant runs until it must wait
            k += 1
            assert k * MS - pacer.recorded_ns <= WINDOW
        for _ in range(min(lag, k - written)):       # the recorder catches up a bit
            written += 1
            if progress.observe(written * MS):
                pacer.update(written * MS)
    assert progress.missing == 0 and progress.count == written + 1


@pytest.mark.parametrize('stamps_ms, missing, gaps', [
    ([0, 1, 2, 3], 0, 0),
    ([0, 1, 3, 4], 1, 1),
    ([0, 10, 11, 20], 17, 2),
    ([5], 0, 0),
    ([0, 1, 1, 2], 0, 0),           # a duplicate is not a gap
])
def test_state_progress_counts_missing_stamps(stamps_ms, missing, gaps):
    prog = StateProgress()
    for s in stamps_ms:
        prog.observe(s * MS)
    assert (prog.missing, prog.gaps, prog.count) == (missing, gaps, len(stamps_ms))
    assert prog.last_ns == max(stamps_ms) * MS


def test_state_progress_reports_on_the_first_state_and_every_nth():
    prog = StateProgress(report_every=50)
    due = [k for k in range(200) if prog.observe(k * MS)]
    assert due == [0, 49, 99, 149, 199]


@pytest.mark.parametrize('kw, name', [
    (dict(recorder_window=-1.0), 'recorder_window'),
    (dict(recorder_window=0.005), 'recorder_window'),
    (dict(recorder_window=float('nan')), 'recorder_window'),
    (dict(recorder_wait_timeout=0.0), 'recorder_wait_timeout'),
    (dict(recorder_wait_timeout=float('inf')), 'recorder_wait_timeout'),
])
def test_bad_pacing_parameters_are_refused_by_name(kw, name):
    with pytest.raises(ParameterError, match=name):
        PlantConfig(**kw)
