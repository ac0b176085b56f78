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
  and every executor callback of the process runs under the step lock
  (:func:`crane_ros.nodes.spin.guard_callbacks`), so a step never runs beside one. The
  thread belongs to the process's wiring (:class:`crane_ros.nodes.edges.StepThread`); the
  plant declares its period and deadlines (:meth:`PlantNode.on_tick`,
  :meth:`PlantNode.next_deadline`).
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

Composed in a ``crane_graph`` process (:mod:`crane_ros.nodes.edges`), the state goes to the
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
the joint states, swing states and payload carry the same token. ``/crane/reset`` clears a
latched model fault where the held state allows (:mod:`crane_ros.plant.fault_reset`): the plant
resumes from the held positions at rest; answered on ``/crane/fault`` (``reset`` /
``reset_refused``).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import math
import os
import sys
import time
from typing import cast

from geometry_msgs.msg import PointStamped
import numpy as np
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
from crane_ros.contract.sources import (
    frame_id_from_cdr,
    payload_frame_id,
    run_token,
    SourceBinding,
    state_encoders,
)
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.local import LocalPublisher
from crane_ros.nodes.messages import stamp_to_ns
from crane_ros.nodes.parameters import declare_dataclass, use_sim_time
from crane_ros.nodes.qos import QOS_DEFAULT, QOS_LATCHED, QOS_PUBLISH_DEEP
from crane_ros.nodes.spin import run_nodes
from crane_ros.plant.fault_reset import reset_blocker
from crane_ros.plant.model import CraneParams
from crane_ros.plant.simulator import CatchUp, DT_NS, PlantConfig, PlantSim, RecorderPacer

__all__ = ['PlantNode', 'main']

_MAX_CATCH_UP = 20
_HIST_BIN_NS = 10_000
_HIST_BINS = 10_000


def _command_source() -> tuple[SourceBinding, JointStateDecoder]:
    """The commands the plant believes over DDS (the run token's, ``CRANE_RUN_TOKEN``, else
    the first source's: :mod:`crane_ros.contract.sources`) and the fast decoder of their layout."""
    binding = SourceBinding(run_token(os.environ))
    return binding, JointStateDecoder(*names.LAYOUT_EFFORT_COMMAND, frame_id=binding.bound or '')


class PlantNode(CraneNode):
    """The plant-simulator node (name ``crane_plant``)."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_plant')
        self.edges = edges
        self.params = declare_dataclass(self, CraneParams)
        self.cfg = declare_dataclass(self, PlantConfig)
        self.sim = PlantSim(self.params, self.cfg)
        self.lockstep = self.cfg.mode == 'lockstep'

        if self.lockstep and use_sim_time(self):
            # The plant is the clock source: receiving its own /clock back costs a message
            # and a callback per step and tells it nothing.
            self.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, False)])
        deep = QOS_PUBLISH_DEEP
        self.out_joint = edges.publisher(self, JointState, names.TOPIC_JOINT_STATES, deep)
        self.pub_joint = self.out_joint.pub
        self.out_swing = edges.publisher(self, JointState, names.TOPIC_SWING_STATES, deep)
        self.out_payload = edges.publisher(self, PointStamped, names.TOPIC_PAYLOAD, deep)
        self.pub_fault = self.create_publisher(String, names.TOPIC_FAULT, QOS_DEFAULT)
        self._send_state = edges.sender(names.TOPIC_JOINT_STATES)
        self._enc_joint, self._enc_swing = state_encoders(run_token(os.environ))
        self._payload_frame = payload_frame_id(run_token(os.environ))
        self._cmd_source, self._fast_cmd = _command_source()
        edges.subscribe(self, JointState, names.TOPIC_EFFORT_COMMAND, QOS_DEFAULT,
                        self._on_command, local_callback=self._on_command_local, raw=True)
        edges.subscribe(self, JointState, names.TOPIC_DISTURBANCE, QOS_DEFAULT,
                        self._on_disturbance, local_callback=self._on_disturbance_local)
        # lock-step: the plant is the clock source, paced on the recorder's progress
        self.pacer = RecorderPacer(round(self.cfg.recorder_window * 1e9),
                                   self.cfg.recorder_wait_timeout)
        self._paced = False                 # lock-step: a command waits for the recorder
        self._end_ns = round(self.cfg.lockstep_end * 1e9) if self.lockstep else 0
        self._ended = False
        self.out_clock: LocalPublisher | None = None
        self._send_clock: Callable[[int], None] | None = None
        if self.lockstep:
            self.out_clock, self._send_clock = self._lockstep_edges(edges)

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
        # Real time: against wall-clock deadlines (a thread of its own); lock-step: the
        # commands step it, a 1 ms timer watches for missing ones. With CRANE_SCHED_PRIORITY
        # set, the plant's process runs one priority level above the other node processes.
        edges.step(self, DT_NS * 1e-9, wall_clock=not self.lockstep)
        edges.sched_boost(1)
        self.get_logger().info(
            f'mode={self.cfg.mode}, chi0={list(self.cfg.initial_state)}, '
            f'cable length {self._cable_length():.3f} m, waiting for '
            f'{self.cfg.min_subscribers} subscriber(s) of {names.TOPIC_JOINT_STATES}')

    def _lockstep_edges(self, edges: Edges) -> tuple[LocalPublisher, Callable[[int], None]]:
        """Lock-step only: the ``/clock`` output and the recorder's progress input."""
        edges.subscribe(self, ClockMsg, names.TOPIC_RECORDER_PROGRESS, QOS_LATCHED,
                        self._on_recorder_progress, local_callback=self._on_progress, raw=True)
        return (edges.publisher(self, ClockMsg, names.TOPIC_CLOCK, QOS_PUBLISH_DEEP),
                edges.sender(names.TOPIC_CLOCK))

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
        if self.out_clock is not None:
            if self._send_clock is not None:
                self._send_clock(stamp)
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
            self.out_payload.publish(encode_point_stamped(stamp, px, py, pz,
                                                           self._payload_frame))
        self._n_published += 1
        self._send_state((stamp, x))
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

    def on_tick(self) -> None:
        """Every 1 ms (the step thread or the lock-step timer): the start check, a step."""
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

    def next_deadline(self) -> float | None:
        """Real time: steady time step k+1 is due (None before the start: ticks every 1 ms).
        A deadline already past (the plant is behind) is stepped at once: the catch-up
        policy of :meth:`on_tick`."""
        return self._wall0 + (self.sim.k + 1) * DT_NS * 1e-9 if self._started else None

    def _state_subscribers(self) -> int:
        """Subscribers of the joint states: over DDS, plus the composed nodes taking them."""
        # composed: the controller, tuner, disturbance node; a recorder, scene node (taps)
        dds: int = self.pub_joint.get_subscription_count()
        return dds + self.edges.local_takers(names.TOPIC_JOINT_STATES)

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
                self._paced = True   # stepped by _on_recorder_progress (or on_tick on stall)
        else:
            self.sim.set_command(stamp, effort)
            if stamp == self._stamp() and self._catch_up.allow(self._behind()):
                self._step()   # catching up (see on_tick), with the fresh command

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
        """Log the run's counters (called by run_nodes on shutdown, the stepping stopped)."""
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
