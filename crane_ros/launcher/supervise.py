"""The launcher's loop while a graph runs: start gate, setpoints, faults, child exits, stalls,
the end of the run, and the ordered stop with the recorder's tail.

:class:`Supervisor` is steps 4 to 6 of :mod:`crane_ros.launcher.runner`; the monitor node
(:mod:`crane_ros.launcher.monitor`) is its view of the graph.
"""

from __future__ import annotations

import signal
import time
from typing import Any, TextIO

from crane_ros.contract import names
from crane_ros.control import registry
from crane_ros.launcher import graph
from crane_ros.launcher.external import WAITING_FOR
from crane_ros.launcher.options import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    RunOptions,
    RunResult,
)
from crane_ros.launcher.process import ProcessManager
from crane_ros.launcher.progress import Progress
from crane_ros.launcher.report import describe
from crane_ros.runconfig.scenario import Scenario

__all__ = ['Expectations', 'Signals', 'Supervisor']

#: Endpoints per topic ``(publishers, subscribers)`` the start gate waits for, and node names.
Expectations = tuple[dict[str, tuple[int, int]], list[str]]

#: After the run's duration is reached, faults are still taken for this long [s wall].
_FAULT_GRACE = 0.1
#: Lock-step: scenario setpoints sent ahead of graph time at most (the controller keeps 64).
LOCKSTEP_LOOKAHEAD = 32


class Signals:
    """Turns SIGINT/SIGTERM into a flag while installed (restored on exit)."""

    def __init__(self) -> None:
        self.received: int | None = None
        self._saved: dict[int, Any] = {}

    def __enter__(self) -> Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._saved[sig] = signal.signal(sig, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        if self.received is None:
            self.received = signum

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._saved.items():
            signal.signal(sig, handler)


class Supervisor:
    """Drive and watch one started graph until it ends, then stop it (:meth:`run`).

    Parameters
    ----------
    options, sc
        The run and its scenario.
    manager
        The started child processes.
    sigs
        SIGINT/SIGTERM seen while running.
    result
        Filled in: exit code, reason, faults, counters of the monitor.
    stream
        Progress and messages.
    expect
        What the start gate waits for (:func:`crane_ros.launcher.runner._expectations`).
    """

    def __init__(self, options: RunOptions, sc: Scenario, manager: ProcessManager,
                 sigs: Signals, result: RunResult, stream: TextIO,
                 expect: Expectations) -> None:
        self.options, self.sc, self.manager = options, sc, manager
        self.sigs, self.result, self.expect = sigs, result, expect
        self.progress = Progress(None if options.open_ended else sc.duration, stream=stream,
                                 tty=options.tty, interval=options.progress_interval,
                                 lockstep=sc.mode == 'lockstep')
        self.pending = list(sc.timed_setpoints)
        # Lock-step: every setpoint goes out ahead of its stamp, the next one once the
        # controller has answered the previous one and every reader of the topic has it
        # (depth 1), the first ones before the plant's first step (_start_gate). A lock-step
        # graph with local delivery runs at several times real time: a launcher that waited
        # for graph time, starved on a loaded machine, sent setpoints late (not reproducible).
        # At most LOCKSTEP_LOOKAHEAD not yet due (the controller keeps 64 future setpoints).
        self.last_sent: int | None = None      # stamp of the latest setpoint sent (lock-step)
        self.ahead: list[float] = []           # scenario times of those not yet due
        self.initial = dict(zip(names.ACTUATED_JOINTS, graph.initial_setpoint(sc)))
        self.own: set[int] = set()             # stamps of the setpoints this launcher sent
        self.initial_stamp: int | None = None
        self.t_start = time.monotonic()
        self.gate_at: float | None = None
        self.end_at: float | None = None
        self.failures: list[str] = []
        #: a foreign node computes the commands (--controller external)
        self.external = sc.controller.controller_type == registry.EXTERNAL

    def run(self) -> None:
        """Supervise until the run ends (or fails, or is interrupted); stop the graph."""
        from crane_ros.launcher.monitor import MonitorContext

        with MonitorContext(self.result.domain_id or 0, self.sc.mode == 'lockstep') as mon:
            while not self._step(mon):
                pass
            self._stop(mon)

    def _fail(self, reason: str) -> bool:
        self.result.exit_code = EXIT_FAILED
        self.result.reason = reason
        self.result.fault = self.result.fault or reason
        self.progress.message(f'crane-sil: error: {reason}')
        return True

    def _step(self, mon: Any) -> bool:
        """One pass of the loop (every 20 ms); True when the run is over."""
        time.sleep(0.02)
        if self.sigs.received is not None:
            return self._interrupted()
        self._take_exits()
        self._take_faults(mon)
        if self.failures:
            self.result.exit_code = EXIT_FAILED
            self.result.reason = self.failures[0]
            self.result.fault = self.result.fault or self.failures[0]
            for f in self.failures:
                self.progress.message(f'crane-sil: error: {f}')
            return True
        now = time.monotonic()
        if self.gate_at is None:
            self._start_gate(mon, now)
        if self.gate_at is not None and now >= self.gate_at:
            mon.open_gate()
        if not mon.started:
            if now - self.t_start > self.options.startup_timeout:
                if self.external and not self._foreign_seen(mon):
                    return self._fail(
                        f'no external controller within --startup-timeout '
                        f'{self.options.startup_timeout:g} s: the plant waits for '
                        f'{WAITING_FOR} (see {self.manager.log_dir})')
                return self._fail(f'no state on /crane/joint_states within '
                                  f'{self.options.startup_timeout:g} s (see '
                                  f'{self.manager.log_dir})')
            return False
        mon.close_gate()   # the plant started: no DDS reader of its states is left here
        gt = mon.graph_time
        self._send_setpoints(mon, gt)
        self.progress.update(gt, mon.states, mon.commands, mon.late_commands, now)
        if mon.last_state_wall is not None and now - mon.last_state_wall \
                > self.options.stall_timeout:
            return self._fail(f'the graph stalled: no state for '
                              f'{self.options.stall_timeout:g} s at t={gt:.3f} s')
        if not self.options.open_ended and gt >= self.sc.duration:
            # One more pass of the loop for a fault already on its way (the monitor
            # thread may have taken it just after this loop looked).
            self.result.duration_reached = True
            if self.end_at is None:
                self.end_at = now + _FAULT_GRACE
            elif now >= self.end_at:
                self.result.exit_code = EXIT_OK if not self.result.reason else EXIT_FAILED
                return True
        return False

    def _interrupted(self) -> bool:
        received = self.sigs.received
        assert received is not None
        name = signal.Signals(received).name
        if self.options.open_ended:
            # crane-sil up ends with Ctrl-C by design; anything fatal ended it before
            self.result.exit_code = EXIT_OK
        else:
            self.result.exit_code = EXIT_SIGINT if received == signal.SIGINT \
                else EXIT_SIGTERM
        self.result.reason = self.result.reason or f'interrupted by {name}'
        self.progress.message(f'crane-sil: {name}: stopping the graph')
        return True

    def _take_exits(self) -> None:
        for ex in self.manager.poll():
            self.result.exits.append(ex)
            msg = f'{describe(ex)}'
            if ex.spec.critical or not self.options.keep_going:
                self.failures.append(f'node died: {msg}')
            else:
                self.progress.message(f'warning: node died, run goes on: {msg}')
                self.result.reason = self.result.reason or f'node died: {msg}'
                self.result.fault = self.result.fault or f'node died: {msg}'

    def _take_faults(self, mon: Any) -> None:
        result, options = self.result, self.options
        for fault in mon.take_faults():
            text = f'fault at t={fault.graph_time:.3f} s: {fault}'
            if fault.rejection:
                # an answer to a setpoint, not a failure of the graph: the previous target
                # is kept; only the scenario's own setpoints must be accepted
                result.rejected_setpoints += 1
                refusal = (f'setpoint refused by {fault.node} at t={fault.graph_time:.3f} s: '
                           f'{fault.text}')
                if fault.setpoint_stamp in self.own:
                    self.failures.append(f"{refusal} (the scenario's setpoint)")
                else:
                    self.progress.message(f'crane-sil: {refusal} (previous target kept)')
                continue
            if fault.recoverable:
                result.recoverable_faults += 1
            if fault.recoverable and result.recoverable_faults <= options.max_recoverable:
                # The node recovers by itself (safe hold / stale state): report, go on.
                self.progress.message(f'warning: {text} (recoverable; the run goes on)')
            elif options.keep_going:
                self.progress.message(
                    f'LATCHED FAULT: {text}: nothing commands the crane any more; setpoints '
                    'are refused until "crane-sil reset" clears it (where the state allows)'
                    if not fault.recoverable else f'warning: {text}')
                result.reason = result.reason or text
                if not fault.recoverable:     # past the cap: warned, never fatal to `up`
                    result.fault = result.fault or text
            elif fault.recoverable:
                self.failures.append(f'{text} (more than {options.max_recoverable} '
                                     'recoverable faults)')
            else:
                self.failures.append(text)

    def _start_gate(self, mon: Any, now: float) -> None:
        """Once the graph is seen: the t = 0 setpoint, its answer, then let the plant start."""
        missing = mon.missing(*self.expect)
        timed_out = now - self.t_start > self.options.ready_timeout
        if self.initial and self.initial_stamp is None and (not missing or timed_out):
            # the t = 0 setpoint over /crane/setpoint, before the plant starts
            self.initial_stamp = mon.publish_setpoint(0.0, self.initial)
            self.own.add(self.initial_stamp)
        if self.initial_stamp is not None and mon.answer(self.initial_stamp) is None:
            missing.append(f'the answer to the t = 0 setpoint on {names.TOPIC_TARGET}')
        if not missing and self.sc.mode == 'lockstep' and self.initial_stamp is not None:
            self._send_lockstep(mon, 0.0)
            if (self.pending and len(self.ahead) < LOCKSTEP_LOOKAHEAD) or (
                    self.last_sent is not None and mon.answer(self.last_sent) is None):
                missing.append('the answers to the scenario setpoints sent ahead')
        if not missing:
            self.gate_at = now + self.options.settle_time
        elif timed_out and self.external and not self._foreign_seen(mon):
            pass   # the foreign controller is waited for up to --startup-timeout (_step)
        elif timed_out:
            self.progress.message('warning: starting although the launcher does not see: '
                                  + ', '.join(missing))
            self.gate_at = now

    @staticmethod
    def _foreign_seen(mon: Any) -> bool:
        """Whether the foreign controller's command publisher is discovered."""
        return int(mon.count_publishers(names.TOPIC_EFFORT_COMMAND)) > 0

    def _send_setpoints(self, mon: Any, gt: float) -> None:
        if self.sc.mode == 'lockstep':
            self._send_lockstep(mon, gt)
            return
        while self.pending and gt >= self.pending[0].t - self.sc.setpoint_lead:
            sp = self.pending.pop(0)
            self.own.add(mon.publish_setpoint(sp.t, sp.as_dict))
            self._warn_if_late(sp.t, gt)

    def _warn_if_late(self, t: float, gt: float) -> None:
        if gt > t:
            self.progress.message(f'warning: setpoint for t={t:g} s sent late '
                                  f'(t={gt:.3f} s): the run is not exactly reproducible')

    def _send_lockstep(self, mon: Any, gt: float) -> None:
        """Lock-step: the next setpoint once the previous one is answered and delivered."""
        self.ahead = [t for t in self.ahead if t > gt]
        while self.pending and len(self.ahead) < LOCKSTEP_LOOKAHEAD:
            if self.last_sent is not None and not (mon.answer(self.last_sent) is not None
                                                   and mon.setpoint_delivered()):
                return
            sp = self.pending.pop(0)
            self.last_sent = mon.publish_setpoint(sp.t, sp.as_dict)
            self.own.add(self.last_sent)
            self.ahead.append(sp.t)
            self._warn_if_late(sp.t, gt)

    def _stop(self, mon: Any) -> None:
        """Stop the graph first (within the budget), then take the monitor down. Frozen
        producers first, until the recorder has the last state this monitor saw."""
        options, result = self.options, self.result
        recording = result.bag is not None and mon.started
        freeze = options.freeze_time
        if recording and self.sc.mode == 'lockstep' and not options.open_ended:
            # The plant stopped at the end by itself (lockstep_end): wait with every process
            # running (a frozen writer cannot resend what a lagging recorder's transport
            # dropped: measured, a frozen 2 s run lost its last 250 states), then stop
            # without freezing.
            tail_end = time.monotonic() + options.tail_timeout
            while time.monotonic() < tail_end and not mon.recorder_caught_up():
                time.sleep(0.02)
            time.sleep(min(options.tail_grace, max(0.0, tail_end - time.monotonic())))
            freeze = 0.0
        result.exits.extend(self.manager.stop(
            options.stop_timeout, freeze=freeze,
            settled=mon.recorder_caught_up if recording else None,
            settle_timeout=options.tail_timeout))
        result.last_stamp_ns = mon.last_stamp_ns
        result.recorder_stamp_ns = mon.recorder_progress_ns
        if mon.started:
            self.progress.update(mon.graph_time, mon.states, mon.commands, mon.late_commands)
            self.progress.finish()
        result.graph_time = mon.graph_time
        result.states = mon.states
        result.stale_steps = mon.late_commands
        # Faults raised while stopping are expected (e.g. command time-outs): ignored.
