"""Progress display of a run: sim time, real-time factor, loop rate, late commands (no rclpy).

On a terminal one line is redrawn in place with a progress bar; otherwise (a log file, CI)
a plain line is printed every ``interval`` seconds.
"""

from __future__ import annotations

from bisect import bisect_right
from collections import deque
from dataclasses import dataclass
import sys
import time
from typing import TextIO

__all__ = ['STEP', 'LoopCounter', 'Progress', 'ProgressSnapshot', 'format_bar']

#: Plant step [s of graph time] (docs/contract.md section 2).
STEP = 1e-3


@dataclass(frozen=True)
class ProgressSnapshot:
    """Rates over the last window: graph time [s], RTF, states/s, late commands (total)."""

    graph_time: float
    rtf: float
    rate: float
    states: int
    commands: int
    late: int

    @property
    def late_percent(self) -> float:
        """Late commands in percent of the commands seen."""
        return 100.0 * self.late / self.commands if self.commands else 0.0


class LoopCounter:
    """States, commands and late commands of a running graph, from their receive times.

    The launcher takes the 1 kHz topics in batches (it polls them), so arrival order between
    the two topics is not the order it sees them in; each message carries its middleware
    receive time instead. A command answering state ``k`` is *late* when the first state
    stamped after ``k`` was received before it (the definition of
    :func:`crane_ros.metrics.command_timing`). States arrive in stamp order.

    Parameters
    ----------
    count_late
        False in lock-step (there a command is never late by construction).
    keep
        Recent states remembered for the late check.
    """

    def __init__(self, count_late: bool = True, keep: int = 4096):
        self.count_late = count_late
        self.keep = int(keep)
        self.states = 0
        self.commands = 0
        self.late_commands = 0
        self._stamps: list[int] = []        # recent state stamps, increasing
        self._recv: list[int] = []          # their receive times [ns]
        self._pending: list[tuple[int, int]] = []   # commands whose next state is unseen

    def state(self, stamp_ns: int, recv_ns: int) -> None:
        """Account for one state."""
        self.states += 1
        if not self.count_late:
            return
        if self._stamps and stamp_ns <= self._stamps[-1]:
            return                          # out of order or repeated: not a next state
        self._stamps.append(stamp_ns)
        self._recv.append(recv_ns)
        if len(self._stamps) > 2 * self.keep:
            del self._stamps[:self.keep], self._recv[:self.keep]
        if self._pending:
            still = []
            for cmd_stamp, cmd_recv in self._pending:
                if stamp_ns > cmd_stamp:
                    self.late_commands += recv_ns < cmd_recv
                else:
                    still.append((cmd_stamp, cmd_recv))
            self._pending = still

    def command(self, stamp_ns: int, recv_ns: int) -> None:
        """Account for one command (answering the state stamped ``stamp_ns``)."""
        self.commands += 1
        if not self.count_late:
            return
        i = bisect_right(self._stamps, stamp_ns)
        if i < len(self._stamps):
            self.late_commands += self._recv[i] < recv_ns
        elif len(self._pending) < self.keep:
            self._pending.append((stamp_ns, recv_ns))


def format_bar(fraction: float, width: int = 24) -> str:
    """``[#########---------------]`` for ``fraction`` in [0, 1] (clipped)."""
    fraction = min(max(fraction, 0.0), 1.0)
    n = round(fraction * width)
    return '[' + '#' * n + '-' * (width - n) + ']'


class Progress:
    """Collects counters from the monitor and renders them.

    Parameters
    ----------
    duration
        Run length [s of graph time], or None for an open-ended run (``crane-sil up``).
    stream
        Where to write (default ``sys.stderr``).
    tty
        Force terminal (bar) or plain output; default: ``stream.isatty()``.
    interval
        Seconds between plain lines (terminal redraws are 5 per second).
    lockstep
        Commands are never late by construction: the count is not shown.
    """

    def __init__(self, duration: float | None, stream: TextIO | None = None,
                 tty: bool | None = None, interval: float = 5.0, window: float = 1.0,
                 lockstep: bool = False):
        self.duration = duration
        self.lockstep = lockstep
        self.stream = stream if stream is not None else sys.stderr
        if tty is None:
            try:
                tty = self.stream.isatty()
            except (AttributeError, ValueError):
                tty = False
        self.tty = tty
        self.interval = 0.2 if tty else interval
        self.window = window
        self._samples: deque[tuple[float, float, int]] = deque()
        self._last_draw = -1e9
        self._drawn = False
        self._last_text = ''
        self.last = ProgressSnapshot(0.0, 0.0, 0.0, 0, 0, 0)
        self._running: tuple[float, float] | None = None   # (rtf, rate) while it ran

    def update(self, graph_time: float, states: int, commands: int, late: int,
               now: float | None = None) -> ProgressSnapshot:
        """Record the current counters; redraw if it is time. Returns the snapshot."""
        now = time.monotonic() if now is None else now
        prev_g = self._samples[-1][1] if self._samples else None
        self._samples.append((now, graph_time, states))
        while len(self._samples) > 2 and now - self._samples[1][0] >= self.window:
            self._samples.popleft()
        t0, g0, _ = self._samples[0]
        dt = now - t0
        rtf = (graph_time - g0) / dt if dt > 0 else 0.0
        # Loop rate from the stamps (one state per 1 ms of graph time): exact even when the
        # monitor itself misses messages on a loaded machine.
        rate = rtf / STEP
        ended = self.duration is not None and graph_time >= self.duration
        if ended and prev_g is not None and graph_time <= prev_g and self._running:
            # The graph stopped at its end (the launcher waits for the recorder's tail):
            # keep the figures of the last window in which it ran, not 0.
            rtf, rate = self._running
        elif prev_g is None or graph_time > prev_g:
            self._running = (rtf, rate)
        self.last = ProgressSnapshot(graph_time, rtf, rate, states, commands, late)
        if now - self._last_draw >= self.interval:
            self._last_draw = now
            self.draw()
        return self.last

    def line(self, snap: ProgressSnapshot | None = None) -> str:
        """The text of one progress line (without bar)."""
        s = snap or self.last
        end = f'/{self.duration:.1f}' if self.duration else ''
        # the plant's counter (steps taken without the command answering the previous
        # state); late and missed commands by the bag's definition are in result.yaml
        late = ('stale steps n/a (lock-step)' if self.lockstep
                else f'stale steps {s.late} ({s.late_percent:.2f}%)')
        return f't={s.graph_time:7.2f}{end} s  RTF {s.rtf:5.2f}  loop {s.rate:5.0f} Hz  {late}'

    def draw(self) -> None:
        """Write the current line (in place on a terminal; plain lines are not repeated)."""
        text = self.line()
        if not self.tty and text == self._last_text:
            return
        self._last_text = text
        if self.tty:
            if self.duration:
                frac = self.last.graph_time / self.duration
                text = f'{format_bar(frac)} {100 * min(frac, 1.0):3.0f}%  {text}'
            self.stream.write('\r\x1b[2K' + text)
            self._drawn = True
        else:
            self.stream.write(f'progress: {text}\n')
        self.stream.flush()

    def message(self, text: str) -> None:
        """Print a message line without breaking the bar."""
        if self.tty and self._drawn:
            self.stream.write('\r\x1b[2K')
        self.stream.write(text + '\n')
        if self.tty and self._drawn:
            self.draw()
        else:
            self.stream.flush()

    def finish(self) -> None:
        """Final line; ends the in-place line on a terminal."""
        self.draw()
        if self.tty:
            self.stream.write('\n')
            self.stream.flush()
