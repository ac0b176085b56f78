"""``crane_plant``: integrates the 6-DOF crane model and publishes its state at 1 kHz.

Thin node over :class:`crane_ros.plant.simulator.PlantSim`: converts messages, calls
``advance`` once
per 1 ms step and publishes ``/crane/joint_states``, ``/crane/swing_states`` and
``/crane/payload`` with the same stamp (plus ``/clock`` in lock-step).

Time modes (docs/contract.md section 7):

* real-time: step k is due at ``wall0 + k * 1 ms`` on the steady clock; missed steps are
  caught up (up to 20 steps; further behind it resynchronises, with a warning) so graph time
  tracks wall time; stamps are ``t0 + k * 1 ms`` in ROS time. While commands flow, a
  catch-up step waits for the command answering the previous state (it comes within the
  controller's compute time) instead of reusing a stale one; a longer catch-up chain goes on
  only while it gains on wall time (:class:`crane_ros.plant.simulator.CatchUp`). The plant steps
  from a thread of its own that sleeps to each step's absolute deadline
  (:func:`crane_ros.nodes.sched.sleep_until`), with the composed controller,
  tuner, disturbance node and recorder served by local delivery on that thread; the
  executor keeps the low-rate work (parameters, setpoints, diagnostics, DDS subscriptions),
  and every executor callback of the process runs under :attr:`PlantNode.step_lock`
  (:func:`crane_ros.nodes.spin.guard_callbacks`), so a step never runs beside one.
  ``CRANE_PLANT_THREAD=0`` steps on a 1 ms executor timer instead (the design before).
* lock-step: publish ``/clock`` and state k (stamp ``k * 1 ms``), wait for the command stamped
  k, then step. If no command comes for ``lockstep_wall_timeout`` the plant switches to safe
  hold and steps on the 1 ms timer until commands return. The plant is the clock source: it
  turns its own ``use_sim_time`` off, so it does not receive its ``/clock`` back each step.
  Back-pressure: once a recorder reports its progress on ``/crane/recorder/progress``, the
  plant never computes a state more than ``recorder_window`` ahead of the latest state the
  recorder has written (:class:`crane_ros.plant.simulator.RecorderPacer`), so a recorder slowed
  by CPU
  contention slows the run instead of losing states; a stalled recorder is waited for at most
  ``recorder_wait_timeout``.

Hot path: the state messages are packed as CDR bytes and published raw, commands
arrive on a raw subscription and are parsed without rclpy message objects
(:mod:`crane_ros.contract.cdr`); 1 kHz publishers keep a deep history
(``QOS_PUBLISH_DEEP``), so a subscriber stalled by CPU contention loses no state.

Composed in a ``crane_graph`` process (:mod:`crane_ros.nodes.local`), the state goes to the
composed controller, tuner and disturbance node as one object, commands, disturbance edges
and the recorder's progress come from the local bus (no DDS subscription for them), the
simulated time of the other nodes is set locally, and the DDS topics are written only while
another process listens (a composed recorder gets the bytes directly).
Health on ``/diagnostics`` (``crane_plant: simulation``, 5 Hz,
:mod:`crane_ros.contract.diagnostics`):
steps, graph time, rate, commands, late commands, foreign commands, holds, faults,
recorder waits; the launcher's monitor reads only that.

Trust (:mod:`crane_ros.contract.sources`): commands over DDS are applied only from the run token in
``header.frame_id`` (``CRANE_RUN_TOKEN``; without one, the first source's), the others counted;
the joint and swing states carry the same token. ``/crane/reset`` clears a latched model
fault where the held state allows (:mod:`crane_ros.plant.fault_reset`): the plant resumes from
the held positions at rest; answered on ``/crane/fault`` (``reset`` / ``reset_refused``).
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import os
import sys
import threading
import time
from typing import cast

from geometry_msgs.msg import PointStamped
import numpy as np
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from crane_ros.contract import names
from crane_ros.contract.cdr import (
    encode_clock,
    encode_point_stamped,
    JointStateDecoder,
    stamp_from_cdr,
)
from crane_ros.contract.decode import decode_effort, joint_vector, Rejected
from crane_ros.contract.diagnostics import plant_status, PlantHealth, RateWindow, Status
from crane_ros.contract.sources import frame_id_from_cdr, run_token, SourceBinding, state_encoders
from crane_ros.nodes import local
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.local import LocalPublisher
from crane_ros.nodes.messages import stamp_to_ns
from crane_ros.nodes.parameters import declare_dataclass, use_sim_time
from crane_ros.nodes.qos import QOS_DEFAULT, QOS_LATCHED, QOS_PUBLISH_DEEP
from crane_ros.nodes.sched import set_timer_slack, sleep_until
from crane_ros.nodes.spin import run_nodes, StepLock
from crane_ros.plant.fault_reset import reset_blocker
from crane_ros.plant.model import CraneParams
from crane_ros.plant.simulator import CatchUp, DT_NS, PlantConfig, PlantSim, RecorderPacer

__all__ = ['PLANT_THREAD_ENV', 'PlantNode', 'main']

_MAX_CATCH_UP = 20
PLANT_THREAD_ENV = 'CRANE_PLANT_THREAD'
"""Environment variable: ``0`` steps the real-time plant on an executor timer (no thread)."""
_SWITCH_INTERVAL_S = 2e-4   # GIL hand-over to the woken step thread (CPython default 5 ms)
_HIST_BIN_NS = 10_000
_HIST_BINS = 10_000


def _command_source() -> tuple[SourceBinding, JointStateDecoder]:
    """The commands the plant believes over DDS (the run token's, ``CRANE_RUN_TOKEN``, else
    the first source's: :mod:`crane_ros.contract.sources`) and the fast decoder of their layout."""
    binding = SourceBinding(run_token(os.environ))
    return binding, JointStateDecoder(*names.LAYOUT_EFFORT_COMMAND, frame_id=binding.bound or '')


class PlantNode(Node):
    """The plant-simulator node (name ``crane_plant``)."""

    #: With CRANE_SCHED_PRIORITY set, the plant's process runs one priority level above the
    #: other node processes (see :func:`crane_ros.nodes.spin.run_nodes`).
    sched_boost = 1

    def __init__(self) -> None:
        super().__init__('crane_plant')
        self.params = declare_dataclass(self, CraneParams)
        self.cfg = declare_dataclass(self, PlantConfig)
        self.sim = PlantSim(self.params, self.cfg)
        self.lockstep = self.cfg.mode == 'lockstep'
        self.exit_code: int | None = None

        if self.lockstep and use_sim_time(self):
            # The plant is the clock source: receiving its own /clock back costs a message
            # and a callback per step and tells it nothing.
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        self.bus = bus = local.current()
        deep = QOS_PUBLISH_DEEP
        self.pub_joint = self.create_publisher(JointState, names.TOPIC_JOINT_STATES, deep)
        self.out_joint = LocalPublisher(self.pub_joint, bus, names.TOPIC_JOINT_STATES)
        self.out_swing = LocalPublisher(
            self.create_publisher(JointState, names.TOPIC_SWING_STATES, deep), bus,
            names.TOPIC_SWING_STATES)
        self.out_payload = LocalPublisher(
            self.create_publisher(PointStamped, names.TOPIC_PAYLOAD, deep), bus,
            names.TOPIC_PAYLOAD)
        self.pub_fault = self.create_publisher(String, names.TOPIC_FAULT, QOS_DEFAULT)
        self.out_clock = (LocalPublisher(self.create_publisher(ClockMsg, names.TOPIC_CLOCK, deep),
                                         bus, names.TOPIC_CLOCK) if self.lockstep else None)
        self._enc_joint, self._enc_swing = state_encoders(run_token(os.environ))
        self._cmd_source, self._fast_cmd = _command_source()
        # Local edges (composed peers) are taken from the bus and have no DDS subscription.
        if bus is not None and bus.has('controller'):
            bus.subscribe(local.LOCAL_COMMAND, self._on_command_local)
        else:
            self.create_subscription(JointState, names.TOPIC_EFFORT_COMMAND, self._on_command,
                                     QOS_DEFAULT, raw=True)
        if bus is not None and bus.has('disturbance'):
            bus.subscribe(local.LOCAL_DISTURBANCE, self._on_disturbance_local)
        else:
            self.create_subscription(JointState, names.TOPIC_DISTURBANCE, self._on_disturbance,
                                     QOS_DEFAULT)
        # lock-step back-pressure on the recorder (unused in real time)
        self.pacer = RecorderPacer(round(self.cfg.recorder_window * 1e9),
                                   self.cfg.recorder_wait_timeout)
        self._paced = False                 # lock-step: a command waits for the recorder
        self._end_ns = round(self.cfg.lockstep_end * 1e9) if self.lockstep else 0
        self._ended = False
        if self.lockstep:
            if bus is not None and bus.has('recorder'):
                bus.subscribe(local.LOCAL_PROGRESS, self._on_progress)
            else:
                self.create_subscription(ClockMsg, names.TOPIC_RECORDER_PROGRESS,
                                         self._on_recorder_progress, QOS_LATCHED, raw=True)

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._t0_ns: int | None = None      # ROS-time origin of the stamps (real-time mode)
        self._wall0 = 0.0                   # steady time of step 0 (real-time mode)
        self._started = False
        self._catch_up = CatchUp(window=_MAX_CATCH_UP)   # command-driven catch-up steps
        self._waiting_since = 0.0           # lock-step: wall time the current state went out
        self._warn_last = 0.0
        self._n_published = 0
        self._last_pub_ns = 0
        self._period_hist = [0] * _HIST_BINS   # wall time between published states
        self._period_max_ns = 0             # the histogram's last bin holds all >= 100 ms
        self.create_subscription(String, names.TOPIC_RESET, self._on_reset, QOS_DEFAULT)
        self._holds = 0
        self._n_commands = 0
        self._rate = RateWindow()
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # 5 Hz, for the launcher
        # Real time: a thread of its own (start_stepping); lock-step: the 1 ms executor timer.
        self.step_lock: StepLock | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        if self.lockstep or os.environ.get(PLANT_THREAD_ENV, '1').strip() in ('0', 'off'):
            self._timer = self.create_timer(DT_NS * 1e-9, self._on_tick, clock=self._steady)
        else:
            self.step_lock = StepLock()
        self.get_logger().info(
            f'mode={self.cfg.mode}, chi0={list(self.cfg.initial_state)}, '
            f'cable length {self._cable_length():.3f} m, waiting for '
            f'{self.cfg.min_subscribers} subscriber(s) of {names.TOPIC_JOINT_STATES}')

    # ----------------------------------------------------------------- helpers
    def _cable_length(self) -> float:
        from crane_ros.plant.model import cable_length
        return float(cable_length(cast(Sequence[float], self.sim.x[:6]), self.params))

    def _stamp(self) -> int:
        """ROS stamp of the current state."""
        return self.sim.stamp_ns + (self._t0_ns or 0)

    def _warn(self, text: str) -> None:
        now = time.monotonic()
        if now - self._warn_last > 1.0:
            self._warn_last = now
            self.get_logger().warning(text)

    def _fault(self, code_text: str) -> None:
        msg = String()
        msg.data = f'crane_plant: {code_text}'
        self.pub_fault.publish(msg)
        self.get_logger().error(msg.data)

    def _publish_state(self) -> None:
        stamp = self._stamp()
        bus = self.bus
        if self.out_clock is not None:
            if bus is not None:
                bus.publish(local.LOCAL_CLOCK, stamp)
            if self.out_clock.wanted():
                self.out_clock.publish(encode_clock(stamp))
        x = self.sim.x.tolist()
        if self.out_joint.wanted():
            self.out_joint.publish(self._enc_joint.encode(stamp, x[0:3], x[6:9],
                                                          self._applied.tolist()))
        if self.out_swing.wanted():
            self.out_swing.publish(self._enc_swing.encode(stamp, x[3:6], x[9:12]))
        if self.sim.k % self.cfg.payload_decimation == 0 and self.out_payload.wanted():
            px, py, pz = self.sim.payload().tolist()
            self.out_payload.publish(encode_point_stamped(stamp, px, py, pz, 'crane'))
        self._n_published += 1
        if bus is not None:
            bus.publish(local.LOCAL_STATE, (stamp, x))
        now = time.monotonic_ns()
        if self._last_pub_ns:
            period = now - self._last_pub_ns
            self._period_hist[min(period // _HIST_BIN_NS, _HIST_BINS - 1)] += 1
            if period > self._period_max_ns:
                self._period_max_ns = period
        self._last_pub_ns = now

    def period_stats(self) -> tuple[float, float, float, int]:
        """(p50, p99, max) of the wall time between two published states [us] and the count.

        p50 and p99 from a 10 us histogram (its last bin collects everything above 100 ms);
        the maximum is exact.
        """
        hist = self._period_hist
        n = sum(hist)
        if n == 0:
            return math.nan, math.nan, math.nan, 0
        out = []
        for q in (0.5, 0.99):
            acc, want = 0, q * n
            for i, c in enumerate(hist):
                acc += c
                if acc >= want:
                    out.append((i + 0.5) * _HIST_BIN_NS / 1000)
                    break
        return out[0], out[1], self._period_max_ns / 1000, n

    def health(self) -> list[Status]:
        """The plant's /diagnostics status
        (:func:`crane_ros.contract.diagnostics.plant_status`)."""
        s = self.sim
        waiting = ('' if self._started else
                   f'{self.pub_joint.get_subscription_count()} of {self.cfg.min_subscribers} '
                   f'subscriptions of {names.TOPIC_JOINT_STATES}')
        return [plant_status(PlantHealth(
            mode=self.cfg.mode, started=self._started, steps=s.k,
            rate=self._rate.add(time.monotonic(), s.k), commands=self._n_commands,
            late_commands=s.late_commands, rejected_commands=s.rejected_commands,
            holds=self._holds, holding=s.holding, fault=s.faulted,
            recorder_waits=self.pacer.waits if self.pacer else 0,
            late_disturbances=s.late_disturbances, period_max_ms=self._period_max_ns * 1e-6,
            waiting_for=waiting, t0_ns=self._t0_ns or 0,
            foreign_commands=self._cmd_source.foreign))]

    def _step(self, command_fresh: bool | None = None) -> None:
        if self._end_ns and self._stamp() >= self._end_ns:
            # lock-step end (set by the launcher): the last state stays published, the
            # process stays alive, so every subscriber gets (and can repair) the tail
            if not self._ended:
                self._ended = True
                self.get_logger().info(f'lock-step end at {self._stamp() * 1e-9:.3f} s: '
                                       'no further step')
            return
        res = self.sim.advance(command_fresh=command_fresh)
        self._applied = res.applied
        if res.fault is not None:
            self._fault(f'model_invalid: {res.fault}; integration stopped, last valid state '
                        'held')
        if res.hold_started:
            self._holds += 1
            self._fault('command_timeout: no command, safe hold (zero trolley/bridge force, '
                        'drum holding torque)')
        if res.command_lost:
            self._fault(f'command_lost: safe hold for {self.cfg.command_loss_timeout:g} s '
                        'without a command')
        if res.hold_ended:
            self.get_logger().info('commands are back: normal control resumed')
        self._publish_state()

    # ----------------------------------------------------------------- callbacks
    def _start(self) -> None:
        self._started = True
        self._applied = np.array([0.0, 0.0, self.sim._safe_hold_input()[2]])
        if not self.lockstep:
            self._t0_ns = self.get_clock().now().nanoseconds
            self._wall0 = time.monotonic()
        self._waiting_since = time.monotonic()
        self._publish_state()

    def _on_tick(self) -> None:
        if not self._started:
            if self._state_subscribers() >= self.cfg.min_subscribers:
                self._start()
            return
        if self.lockstep:
            now = time.monotonic()
            if self._paced:
                if self._recorder_stalled(now):
                    self._paced_step()
                return
            waited = now - self._waiting_since
            # Degraded lock-step: step on the wall timer with safe hold until a command
            # answers the current state again (paced on the recorder like normal steps).
            if (self.sim.holding or waited > self.cfg.lockstep_wall_timeout) and (
                    self.pacer.may_step(self._stamp() + DT_NS, now)
                    or self._recorder_stalled(now)):
                self._step(command_fresh=False)
            return
        behind = self._behind()
        if behind > _MAX_CATCH_UP:
            self._warn(f'plant fell {behind} steps behind wall time; resynchronising')
            self._wall0 += (behind - 1) * DT_NS * 1e-9
            self._catch_up.reset()
            behind = 1
        # While commands flow, catch-up steps after the first wait for the command answering
        # the state just published (_on_command steps on at once): a step behind wall time
        # then does not also use a stale command. Without commands, catch up here.
        flowing = self.sim.command_stamp_ns is not None and not self.sim.holding
        for _ in range(min(max(behind, 0), 1) if flowing else max(behind, 0)):
            cmd = self.sim.command_stamp_ns
            if cmd is not None and cmd != self._stamp():
                self.sim.late_commands += 1
            self._step()

    # ----------------------------------------------------------------- step thread
    def start_stepping(self) -> None:
        """Start the real-time step thread (called by run_nodes once the executor exists)."""
        if self.step_lock is None or self._thread is not None:
            return
        sys.setswitchinterval(_SWITCH_INTERVAL_S)
        self._thread = threading.Thread(target=self._run_steps, name='crane_plant_steps',
                                        daemon=True)
        self._thread.start()

    def _run_steps(self) -> None:
        """Real time: sleep to the next step's absolute deadline, step under the lock.

        Before the start the subscribers are checked every 1 ms (as the timer did). A
        deadline already past (the plant is behind) returns at once: the catch-up policy of
        :meth:`_on_tick` is unchanged. Local delivery left queued by a drain that spent its
        budget (a catch-up chain) goes on here, one budget per hold of the lock, so waiting
        executor callbacks get in between (:meth:`StepLock.yield_to_waiters`).
        """
        assert self.step_lock is not None
        lock, handover = self.step_lock.step, self.step_lock
        set_timer_slack(1000)
        bus = self.bus
        try:
            while not self._stop.is_set():
                pending = bus is not None and bus.pending > 0
                if not pending:
                    sleep_until(self._wall0 + (self.sim.k + 1) * DT_NS * 1e-9 if self._started
                                else time.monotonic() + DT_NS * 1e-9)
                handover.yield_to_waiters()   # a plant behind wall time does not sleep
                with lock:
                    if self._stop.is_set():
                        break
                    if pending and bus is not None:
                        bus.drain()   # the rest of a catch-up chain (one budget per hold)
                    else:
                        self._on_tick()
                if bus is not None and self._started:
                    for work in bus.between_steps:
                        work()
        except Exception as exc:   # a crash of the step thread ends the process
            self.get_logger().error(f'step thread crashed: {exc!r}')
            self.exit_code = 1

    def stop_stepping(self) -> None:
        """Stop the step thread and wait for it (idempotent)."""
        self._stop.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)

    def _state_subscribers(self) -> int:
        """Subscribers of the joint states: over DDS, plus the composed nodes taking them."""
        n = self.pub_joint.get_subscription_count()
        bus = self.bus
        if bus is not None:
            n += bus.subscribers(local.LOCAL_STATE)
            n += bus.taps(names.TOPIC_JOINT_STATES)   # a composed recorder, scene node
        return n

    def _behind(self) -> int:
        """Real time: steps the plant is behind wall time (0: on time)."""
        return int((time.monotonic() - self._wall0) * 1e9) // DT_NS - self.sim.k

    def _on_command(self, data: bytes) -> None:
        if not self._cmd_source.admit(frame_id_from_cdr(data)):
            self._warn(f'foreign command ignored ({self._cmd_source.foreign} so far, first '
                       f'from frame_id {self._cmd_source.first_foreign}; believed: '
                       f'{self._cmd_source.bound!r})')
            return
        try:   # the controller's layout on the fast path
            stamp, effort = decode_effort(data, names.ACTUATED_JOINTS, self._fast_cmd)
        except (Rejected, ValueError) as exc:
            self.sim.rejected_commands += 1
            self._warn(f'command rejected, previous command held: {exc}')
            return
        self._command(stamp, effort)

    def _on_command_local(self, cmd: tuple[int, tuple[float, float, float]]) -> None:
        stamp, u = cmd
        if not (math.isfinite(u[0]) and math.isfinite(u[1]) and math.isfinite(u[2])):
            self.sim.rejected_commands += 1
            self._warn(f'command rejected, previous command held: non-finite effort {u}')
            return
        self._command(stamp, np.array(u, dtype=float))

    def _command(self, stamp: int, effort: np.ndarray) -> None:
        if not self._started:
            return
        self._n_commands += 1
        if self.lockstep:
            if stamp != self._stamp():
                return  # answers an older state (e.g. after a resend): ignore
            self.sim.set_command(stamp, effort)
            if self.pacer.may_step(stamp + DT_NS, time.monotonic()):
                self._step(command_fresh=True)
                self._waiting_since = time.monotonic()
            else:
                self._paced = True   # stepped by _on_recorder_progress (or _on_tick on stall)
        else:
            self.sim.set_command(stamp, effort)
            if stamp == self._stamp() and self._catch_up.allow(self._behind()):
                self._step()   # catching up (see _on_tick), with the fresh command

    def _recorder_stalled(self, now: float) -> bool:
        """True (once, with a warning) when the current wait for the recorder times out."""
        if not self.pacer.stall_check(now):
            return False
        self.get_logger().warning(
            f'recorder progress stalled for {self.cfg.recorder_wait_timeout:g} s at '
            f'{(self.pacer.recorded_ns or 0) * 1e-9:.3f} s: not waiting for it (the bag may miss '
            'states)')
        return True

    def _paced_step(self) -> None:
        self._paced = False
        self._step(command_fresh=True)
        self._waiting_since = time.monotonic()

    def _on_recorder_progress(self, data: bytes) -> None:
        stamp = stamp_from_cdr(data)
        if stamp is not None:
            self._on_progress(stamp)

    def _on_progress(self, stamp: int) -> None:
        if self.pacer.update(stamp):
            self.get_logger().info('recorder progress moves again: pacing on it')
        if self._paced and self.pacer.may_step(self._stamp() + DT_NS, time.monotonic()):
            self._paced_step()

    def _on_reset(self, msg: String) -> None:
        """``/crane/reset``: clear a latched model fault where the held state allows it
        (:func:`crane_ros.plant.fault_reset.reset_blocker`); answered on ``/crane/fault``."""
        fault = self.sim.faulted
        why = reset_blocker(list(self.sim.x), self.params)
        if fault is not None and why is not None:
            self._fault(f'reset_refused: {why}; fault kept: {fault}')
            return
        if fault is not None:
            self.sim.clear_fault()
        out = String()
        out.data = (f'crane_plant: reset: cleared {fault or "no fault"}; resumed from the held '
                    f'positions at rest (requested by {msg.data or "?"})')
        self.pub_fault.publish(out)
        self.get_logger().info(out.data)

    def _on_disturbance(self, msg: JointState) -> None:
        try:
            effort = joint_vector(msg.name, msg.effort, names.ACTUATED_JOINTS)
        except Rejected as exc:
            self._warn(f'disturbance rejected: {exc}')
            return
        self._disturbance(stamp_to_ns(msg.header.stamp), effort)

    def _on_disturbance_local(self, edge: tuple[int, tuple[float, float, float]]) -> None:
        stamp, effort = edge
        self._disturbance(stamp, np.array(effort, dtype=float))

    def _disturbance(self, ros_stamp: int, effort: np.ndarray) -> None:
        stamp = ros_stamp - (self._t0_ns or 0)
        if self.sim.add_disturbance(stamp, effort):
            self._warn(f'disturbance edge stamped {stamp * 1e-9:.3f} s arrived late; applied '
                       'on arrival')

    def close(self) -> None:
        """Log the run's counters (called by run_nodes on shutdown)."""
        self.stop_stepping()
        s = self.sim
        p50, p99, pmax, _ = self.period_stats()
        try:
            self.diagnostics.publish_now()   # the final counters, for the launcher
        except Exception:
            pass
        print(f'[crane_plant] steps={s.k} published={self._n_published} '
              f'late_commands={s.late_commands} rejected_commands={s.rejected_commands} '
              f'foreign_commands={self._cmd_source.foreign} '
              f'late_disturbances={s.late_disturbances} fault={s.faulted} '
              f'recorder_waits={self.pacer.waits} '
              f'period_p50_us={p50:.0f} period_p99_us={p99:.0f} period_max_us={pmax:.0f}',
              file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_plant``."""
    import sys
    sys.exit(run_nodes([PlantNode], args=args))


if __name__ == '__main__':
    main()
