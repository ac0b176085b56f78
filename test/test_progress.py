"""The launcher's progress line (pure: no ROS)."""

from __future__ import annotations

import io

import pytest

from crane_ros.launcher.progress import Progress


def _lockstep_run(duration: float = 4.0) -> Progress:
    """A run at RTF 2 that reaches its end at wall time 2 s, then waits 3 s (the tail)."""
    p = Progress(duration, stream=io.StringIO(), tty=False, interval=0.5, lockstep=True)
    for k in range(5):                                 # t = 0, 1, 2, 3, 4 s of graph time
        p.update(2.0 * k / 2, 1000 * k, 1000 * k, 0, now=k / 2)
    return p


def test_final_line_keeps_the_last_running_figures_while_waiting_for_the_tail():
    p = _lockstep_run()
    assert p.last.rtf == pytest.approx(2.0)
    for now in (2.05, 2.5, 3.5, 5.0):                  # the recorder's tail: no new state
        snap = p.update(4.0, 4000, 4000, 0, now=now)
        assert snap.rtf == pytest.approx(2.0) and snap.rate == pytest.approx(2000.0)
    p.finish()
    last = p.stream.getvalue().splitlines()[-1]
    assert 'RTF  2.00' in last and 'loop  2000 Hz' in last and 't=   4.00/4.0' in last


def test_a_stall_before_the_end_shows_zero():
    p = Progress(10.0, stream=io.StringIO(), tty=False, interval=0.5)
    p.update(0.0, 0, 0, 0, now=0.0)
    p.update(2.0, 2000, 2000, 0, now=1.0)
    snap = p.update(2.0, 2000, 2000, 0, now=3.0)       # no new state for 2 s mid-run
    assert snap.rtf == 0.0 and snap.rate == 0.0


def test_open_ended_run_is_never_ended():
    p = Progress(None, stream=io.StringIO(), tty=False)
    p.update(0.0, 0, 0, 0, now=0.0)
    p.update(1.0, 1000, 1000, 0, now=1.0)
    assert p.update(1.0, 1000, 1000, 0, now=3.0).rtf == 0.0
