"""``crane_controller``: reference generation + BHSMC / AFBHSMC / LQR, one command per state.

Thin node over :class:`crane_ros.control.pipeline.Controller`:

* joins ``/crane/joint_states`` and ``/crane/swing_states`` by ``header.stamp`` and computes
  once both halves of a state are in (the join and the lambda1 arbitration below are
  :class:`crane_ros.control.closed_loop.ControlKernel`, the code ``simulate`` runs too);
  composed with the
  plant (or the tuner) it takes the state (lambda1) from the local bus instead
  (:mod:`crane_ros.nodes.edges`); composed with the tuner but not the plant (the SIL layout)
  it hands the tuner each state it answered;
* real time over DDS: a controller that fell behind (CPU contention, a pause) answers the
  newest complete state, not the queue: each state callback first takes every half still
  queued on both subscriptions (the EventsExecutor then finds those events served: its take
  returns nothing and it calls no callback) and computes only the newest stamp whose two
  halves are in; the older states are counted (``skipped states`` on ``/diagnostics``). In
  lock-step every state is answered (the plant waits for each command: no queue forms);
* publishes ``/crane/effort_command`` (stamp = the state's stamp), ``/crane/reference``
  (position and velocity of the actuated joints, same stamp) and
  ``/crane/controller/surfaces`` (Float64MultiArray, dims ``surface`` (s1, s2, S) x ``axis``);
  the two derived topics on every Nth command only with ``reference_decimation`` /
  ``surfaces_decimation`` N > 1 (commands 0, N, 2N, ...; a composed tuner still gets every
  reference; with afbhsmc and the tuner in another process ``reference_decimation`` must be
  1, or the tuner would join only every Nth state);
* ``/crane/setpoint`` (TRANSIENT_LOCAL): any subset of the actuated joints, validated
  (:func:`crane_ros.plant.workspace.setpoint_targets`), applied from its stamp on (stamp 0 or in
  the past: from the next state). Every setpoint is answered: the full accepted target on latched
  ``/crane/target`` (stamp = the setpoint's), or ``setpoint_rejected`` with the reason and the
  setpoint's stamp on ``/crane/fault`` (the previous target stays); an ``initial_target``
  parameter outside the workspace is refused at start (exit code 2). Bursts are coalesced
  (``max_replan_rate``, :class:`crane_ros.control.pipeline.Controller`); while a fault latches (its
  own law fault, or a plant model fault seen on ``/crane/fault``) every setpoint is refused
  naming it; ``/crane/reset`` clears the law fault where the last state allows
  (:mod:`crane_ros.plant.fault_reset`) and restarts from there;
* believed sources over DDS (:mod:`crane_ros.contract.sources`): the states of the run's plant and
  the lambda1 of its tuner (the run token in ``header.frame_id``; the rest counted as
  ``foreign <topic>`` on ``/diagnostics``); its commands and references carry the same token;
* ``afbhsmc``: ``/crane/lambda1``; the command for state k uses the lambda1 stamped k-1. In
  lock-step (``use_sim_time``) the node waits for it while a tuner publishes the topic, up to
  ``lambda1_timeout`` (wall time; after a time-out it stops waiting until lambda1 returns),
  then falls back to the nominal gains and says so; in real time it uses the latest valid
  value not older than ``lambda1_timeout``. Invalid values are ignored with a warning;
* faults on ``/crane/fault`` as ``crane_controller: <code>: <text>``; after a control-law
  fault (``diverged``, ``non_finite``, ``singular``) the node stops commanding (the plant's
  watchdog then holds safely). In real time a missing state for ``state_timeout`` is the
  ``stale_state`` fault (cleared when states return);
* health on ``/diagnostics`` (``crane_controller: control``, 5 Hz).
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import os
import sys
import time

from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.subscription import Subscription
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, String

from crane_ros.contract import names
from crane_ros.contract.cdr import (
    decode_vector3_stamped,
    encode_float64_multi_array,
    JointStateEncoder,
    stamp_from_cdr,
)
from crane_ros.contract.decode import decode_state_half, Rejected
from crane_ros.contract.diagnostics import CONTROLLER_SOURCES, controller_status, Status
from crane_ros.contract.sources import (
    run_token,
    state_decoders,
    TopicSources,
)
from crane_ros.control import registry
from crane_ros.control.bhsmc import BhsmcGains, GAIN_SETS
from crane_ros.control.closed_loop import ControlKernel
from crane_ros.control.lqr import LqrParams
from crane_ros.control.pipeline import Controller, ControllerConfig, StepOutput
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.local import LocalPublisher
from crane_ros.nodes.messages import make_joint_state, stamp_to_ns
from crane_ros.nodes.parameters import declare_dataclass, use_sim_time
from crane_ros.nodes.polling import take_all
from crane_ros.nodes.qos import QOS_DEFAULT, QOS_PUBLISH_DEEP, QOS_SETPOINT, QOS_TARGET
from crane_ros.nodes.spin import run_nodes
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.fault_reset import at_rest, latched_plant_fault, reset_blocker
from crane_ros.plant.model import CraneParams
from crane_ros.plant.workspace import setpoint_targets

__all__ = ['ControllerNode', 'main']

#: layout of /crane/controller/surfaces: (label, size, stride)
_SURFACE_DIMS = (('surface', 3, 9), ('axis', 3, 3))


def _targets_text(targets: dict[int, float]) -> str:
    return ', '.join(f'{names.ACTUATED_JOINTS[a]}={v:.4g}' for a, v in sorted(targets.items()))


def _command_encoder() -> JointStateEncoder:
    """The command encoder; ``header.frame_id`` = the run token (``CRANE_RUN_TOKEN``), the
    identity the plant believes (:mod:`crane_ros.contract.sources`)."""
    return JointStateEncoder(*names.LAYOUT_EFFORT_COMMAND, frame_id=run_token(os.environ) or '')


class ControllerNode(CraneNode):
    """The controller node (name ``crane_controller``)."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_controller')
        self.crane = declare_dataclass(self, CraneParams)
        self.cfg = declare_dataclass(self, ControllerConfig)
        self.gains = declare_dataclass(self, BhsmcGains, defaults=GAIN_SETS[self.cfg.gain_set])
        self.lqr = declare_dataclass(self, LqrParams)
        # refuses an initial_target outside the workspace (the one setpoint rule)
        self.ctl = Controller(self.cfg, self.gains, self.crane, self.lqr)
        self.workspace = self.ctl.workspace
        self.lockstep = use_sim_time(self)
        # a composed tuner: its lambda1 and the references over the local edges
        self._tuner_local = edges.takes_locally(names.TOPIC_LAMBDA1)
        if self.ctl.adaptive and not self._tuner_local and self.cfg.reference_decimation > 1:
            raise ParameterError(
                "parameter 'reference_decimation' must be 1 with controller_type afbhsmc "
                "unless the fuzzy tuner runs in the controller's process (a tuner elsewhere "
                f'joins every state with /crane/reference), got {self.cfg.reference_decimation}')
        self.kernel = ControlKernel(self.ctl, lockstep=self.lockstep, emit=self._publish,
                                    on_fault=self._law_fault, log=self._log,
                                    lambda1_publishers=self._lambda1_publishers)

        self.out_cmd, self.out_ref, self.out_surf = self._outputs(edges)
        # a composed tuner without a composed plant takes the answered states from here
        self._send_state = edges.sender(names.TOPIC_JOINT_STATES)
        self._send_ref = edges.sender(names.TOPIC_REFERENCE)
        self._send_cmd = edges.sender(names.TOPIC_EFFORT_COMMAND)
        self.pub_fault = self.create_publisher(String, names.TOPIC_FAULT, QOS_DEFAULT)
        # Setpoint feedback (docs/contract.md section 9): the accepted target, latched; stamp = the
        # setpoint it answers. Rejections go to /crane/fault as setpoint_rejected.
        self.pub_target = self.create_publisher(JointState, names.TOPIC_TARGET, QOS_TARGET)
        self._answered: int | None = None      # stamp of the latest accepted setpoint
        self._first_answered = False           # the first state's target has been published
        self._target_had_gaps = False          # the answered target named held axes (NaN)
        # Hot path (docs/performance.md): states and lambda1 arrive on raw
        # subscriptions and are parsed without rclpy message objects; the three outputs are
        # published as packed CDR bytes (crane_ros.contract.cdr). Composed peers: the local bus.
        self._enc_ref = JointStateEncoder(*names.LAYOUT_REFERENCE,
                                          frame_id=run_token(os.environ) or '')
        self._enc_cmd = _command_encoder()
        # the plant's own layouts of the two halves, parsed without the general decoder
        self._fast_halves = state_decoders(run_token(os.environ))
        self._lam_publishers = (0, -1.0)        # (count, monotonic time of the count)
        # the two halves of a state; composed with the plant one object on the joint edge
        joint = edges.subscribe(self, JointState, names.TOPIC_JOINT_STATES, QOS_DEFAULT,
                                self._on_joint, local_callback=self._on_state_local, raw=True)
        swing = edges.subscribe(self, JointState, names.TOPIC_SWING_STATES, QOS_DEFAULT,
                                self._on_swing, raw=True)
        self._state_subs: tuple[Subscription, Subscription] | None = (
            None if joint.sub is None or swing.sub is None else (joint.sub, swing.sub))
        self._intake()
        if self.ctl.adaptive:
            edges.subscribe(self, Vector3Stamped, names.TOPIC_LAMBDA1, QOS_DEFAULT,
                            self._on_lambda1, local_callback=self._on_lambda1_local, raw=True)

        self._stale = False
        self._last_state_wall = time.monotonic()
        self._warned: dict[str, float] = {}
        self.n_commands = 0
        self.n_drained = 0                     # state halves taken from a DDS backlog
        self.n_rejected_setpoints = 0
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.005, self._on_timer, clock=self._steady)
        self.get_logger().info(
            f'controller_type={self.cfg.controller_type}, gain_set={self.cfg.gain_set}, '
            f'trajectory={self.cfg.trajectory}, lambda1={list(self.gains.lambda1)}, '
            f'u_max={list(self.cfg.u_max)}, workspace x={list(self.workspace.x)} '
            f'y={list(self.workspace.y)} psi=[{self.workspace.psi[0]:.4g}, '
            f'{self.workspace.psi[1]:.4g}], time={"lock-step" if self.lockstep else "real"}')

    def _outputs(self, edges: Edges
                 ) -> tuple[LocalPublisher | None, LocalPublisher, LocalPublisher | None]:
        """The command, reference and surface publishers; with ``controller_type: external``
        a reference generator only, without command and surfaces (a foreign node publishes
        the commands; docs/contract.md, section 13)."""
        if self.cfg.external and edges.feeds(names.TOPIC_EFFORT_COMMAND):
            # the plant takes its commands from the local bus when composed with this node,
            # and this node sends none: the launcher runs it in a process of its own
            raise ParameterError(
                "parameter 'controller_type': external needs crane_controller in a process "
                "apart from crane_plant (the plant then takes the foreign node's "
                f'{names.TOPIC_EFFORT_COMMAND} over DDS)')

        def out(msg_type: type, topic: str) -> LocalPublisher:
            return edges.publisher(self, msg_type, topic, QOS_PUBLISH_DEEP)
        if self.cfg.external:
            return None, out(JointState, names.TOPIC_REFERENCE), None
        return (out(JointState, names.TOPIC_EFFORT_COMMAND), out(JointState,
                names.TOPIC_REFERENCE), out(Float64MultiArray, names.TOPIC_SURFACES))

    @property
    def n_nominal_fallbacks(self) -> int:
        """States answered with the nominal lambda1 (afbhsmc)."""
        return self.kernel.n_nominal_fallbacks

    # ----------------------------------------------------------------- helpers
    def _warn(self, key: str, text: str, period: float = 2.0) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= period:
            self._warned[key] = now
            self.get_logger().warning(text)

    def _log(self, level: str, key: str, text: str) -> None:
        if level == 'info':
            self.get_logger().info(text)
        else:
            self._warn(key, text, period=0.0 if key == 'nominal' else 2.0)

    def _fault(self, code: str, text: str, *, log: bool = True) -> None:
        msg = String()
        msg.data = f'crane_controller: {code}: {text}'
        self.pub_fault.publish(msg)
        if log:
            self.get_logger().error(msg.data)

    def _publish_target(self, stamp: int) -> None:
        """``/crane/target``: the full accepted target, stamped ``stamp``."""
        self.pub_target.publish(make_joint_state(stamp, names.ACTUATED_JOINTS,
                                                 self.ctl.accepted_target()))

    # ----------------------------------------------------------------- states
    def _on_joint(self, data: bytes) -> None:
        self._on_half(0, data)

    def _on_swing(self, data: bytes) -> None:
        self._on_half(1, data)

    def _on_half(self, side: int, data: bytes) -> None:
        """A state half from DDS. In real time, first take every half still queued on both
        state subscriptions and answer only the newest complete state: a
        controller that fell behind (CPU contention, a pause) answers the present, not a
        backlog of stale states one after the other. In lock-step there is no backlog (the
        plant waits for each command): every state is answered."""
        if self.lockstep or self._state_subs is None:
            half = self._decode_half(side, data)
            if half is not None:
                self._state_seen()
                self.kernel.add_half(side, half[0], half[1], half[2])
            return
        batch: list[tuple[int, int, bytes]] = []
        for s, payload in [(side, data), *self._take_queued()]:
            stamp = stamp_from_cdr(payload)
            if stamp is None:
                self._warn(f'state{s}', 'state ignored: malformed JointState')
                continue
            batch.append((s, stamp, payload))
        if batch:
            self._state_seen()
            self.n_drained += len(batch) - 1
            self.kernel.add_halves(batch, self._decode_pair)

    def _take_queued(self) -> list[tuple[int, bytes]]:
        """The state halves waiting on both subscriptions, taken now (the executor then finds
        their events already served: a take that returns nothing calls no callback)."""
        assert self._state_subs is not None
        return [(s, data) for s, sub in enumerate(self._state_subs)
                for data, _ in take_all(sub)]

    def _decode_half(self, side: int, data: bytes) -> tuple[int, list[float], list[float]] | None:
        """``(stamp, pos, vel)`` of a joint (side 0) or swing (1) half; None (warned) if bad
        (:func:`crane_ros.contract.decode.decode_state_half`; the plant's layout on its fast
        path)."""
        joints = names.ACTUATED_JOINTS if side == 0 else names.SWING_JOINTS
        topic = names.TOPIC_JOINT_STATES if side == 0 else names.TOPIC_SWING_STATES
        if not self._sources.admit(topic, data):
            self._warn('foreign', f'state ignored: not from the plant of this run '
                                  f'({self._sources.total()} foreign messages so far)')
            return None
        try:
            return decode_state_half(data, joints, self._fast_halves[side])
        except (Rejected, ValueError) as exc:
            self._warn(f'state{side}', f'state ignored: {exc}')
            return None

    def _decode_pair(self, side: int, data: bytes) -> tuple[list[float], list[float]] | None:
        half = self._decode_half(side, data)
        return None if half is None else (half[1], half[2])

    def _on_state_local(self, state: tuple[int, list[float]]) -> None:
        self._state_seen()
        self.kernel.add_state(state[0], state[1])

    def _state_seen(self) -> None:
        self._last_state_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info('states are back')

    def _lambda1_publishers(self) -> int:
        """Publishers of lambda1, counted at most every 5 ms (a graph query costs ~14 us)."""
        if self._tuner_local:
            return 1
        count, when = self._lam_publishers
        now = time.monotonic()
        if now - when > 0.005:
            count = self.count_publishers(names.TOPIC_LAMBDA1)
            self._lam_publishers = (count, now)
        return count

    def _publish(self, stamp: int, out: StepOutput) -> None:
        if not self._first_answered:
            # At the first state the held axes become known: answer again in full if no
            # setpoint was answered yet or the answered target had gaps (held axes).
            self._first_answered = True
            if self._answered is None or self._target_had_gaps:
                self._publish_target(stamp if self._answered is None else self._answered)
        if out.resync_gap_ns:
            self.get_logger().warning(
                f'no state answered for {out.resync_gap_ns * 1e-9:.3f} s (graph time) before '
                f'{stamp * 1e-9:.3f} s: restarted bumplessly (reference re-planned from the '
                'measured state, integrals re-initialised)')
        for _, targets in out.applied_setpoints:
            self.get_logger().info(f'setpoint applied at {stamp * 1e-9:.3f} s: '
                                   + _targets_text(targets))
        # DDS (and a composed recorder) first, the local bus last: a local delivery may run
        # the next steps of the loop before it returns (plant -> state k+1 -> controller ...),
        # and their messages must not overtake this one on the topics. The command first:
        # it is the critical path of a plant in another process (the SIL layout).
        out_cmd, out_surf = self.out_cmd, self.out_surf
        if out_cmd is not None and out_cmd.wanted():
            out_cmd.publish(self._enc_cmd.encode(stamp, (), (), out.u))
        n, cfg = self.n_commands, self.cfg   # decimated derived topics: commands 0, N, 2N ...
        if n % cfg.reference_decimation == 0 and self.out_ref.wanted():
            self.out_ref.publish(self._enc_ref.encode(stamp, out.ref_pos, out.ref_vel))
        if out_surf is not None and n % cfg.surfaces_decimation == 0 and out_surf.wanted():
            out_surf.publish(encode_float64_multi_array(_SURFACE_DIMS,
                                                        (*out.s1, *out.s2, *out.S)))
        self.n_commands = n + 1
        # the reference first: the tuner's lambda1 k before state k+1
        self._send_state((stamp, self.kernel.last_x))
        self._send_ref((stamp, out.ref_pos, out.ref_vel))
        if out_cmd is not None:
            self._send_cmd((stamp, out.u))

    # ----------------------------------------------------------------- lambda1
    def _on_lambda1(self, data: bytes) -> None:
        if not self._sources.admit(names.TOPIC_LAMBDA1, data):
            self._warn('foreign', f'lambda1 ignored: not from the tuner of this run '
                                  f'({self._sources.total()} foreign messages so far)')
            return
        try:
            stamp, lx, ly, lz = decode_vector3_stamped(data)
        except ValueError as exc:
            self._warn('lambda1', f'lambda1 ignored: {exc}')
            return
        self.kernel.add_lambda1(stamp, (lx, ly, lz))

    def _on_lambda1_local(self, lam: tuple[int, Sequence[float]]) -> None:
        self.kernel.add_lambda1(lam[0], lam[1])

    # ----------------------------------------------------------------- setpoints
    def _reject(self, stamp: int, reason: str) -> None:
        """Answer a refused setpoint on /crane/fault (a recoverable fault: target kept)."""
        self.n_rejected_setpoints += 1
        text = f'{reason}; previous target kept (stamp {stamp} ns)'
        self.get_logger().warning(f'setpoint rejected: {text}')
        self._fault('setpoint_rejected', text, log=False)

    def _intake(self) -> None:
        """Setpoints, resets, and the plant's faults (a latched one refuses setpoints); the
        sources of the states and lambda1 over DDS (the run token, else the first source)."""
        self._sources = TopicSources(run_token(os.environ), CONTROLLER_SOURCES)
        self._latched: str | None = None        # this node's law fault: commanding stopped
        self._plant_fault: str | None = None    # the plant's latched model fault
        self.create_subscription(JointState, names.TOPIC_SETPOINT, self._on_setpoint,
                                 QOS_SETPOINT)
        self.create_subscription(String, names.TOPIC_RESET, self._on_reset, QOS_DEFAULT)
        self.create_subscription(String, names.TOPIC_FAULT, self._on_fault_seen, QOS_DEFAULT)

    def _law_fault(self, code: str, text: str) -> None:
        self._latched = f'crane_controller: {code}: {text}'
        self._fault(code, text)

    def _on_fault_seen(self, msg: String) -> None:
        if latched_plant_fault(msg.data):
            self._plant_fault = msg.data
        elif msg.data.startswith('crane_plant: reset:'):
            self._plant_fault = None

    def _on_reset(self, msg: String) -> None:
        """``/crane/reset``: clear the latched law fault where the last state allows
        (:func:`crane_ros.plant.fault_reset.reset_blocker`) and restart bumplessly from the held
        positions at rest, as the plant resumes; answered on ``/crane/fault``."""
        last, x = self.kernel.last_stamp, self.kernel.last_x
        why = reset_blocker(x if last is not None else None, self.crane, self.cfg.max_swing)
        if why is not None:
            self._fault('reset_refused', f'{why}; fault kept: {self._latched or "none"}')
            return
        assert last is not None
        self.kernel.fault_code = None
        self.ctl.resync(last, at_rest(x))
        cleared, self._latched = self._latched, None
        self._fault('reset', f'cleared {cleared or "no fault"}; restarted from the state at '
                             f'{last * 1e-9:.3f} s (requested by {msg.data or "?"})', log=False)
        self.get_logger().info(f'reset: cleared {cleared or "no fault"}')

    def _on_setpoint(self, msg: JointState) -> None:
        stamp = stamp_to_ns(msg.header.stamp)
        blocked = self._latched or self._plant_fault
        if blocked is not None:
            self._reject(stamp, f'the graph is faulted ({blocked}), nothing commands the '
                                'crane; crane-sil reset clears the fault where the state '
                                'allows')
            return
        try:
            targets = setpoint_targets(msg.name, msg.position, names.ACTUATED_JOINTS,
                                       self.workspace)
        except Rejected as exc:
            self._reject(stamp, str(exc))
            return
        if not self.ctl.push_setpoint(stamp, targets):
            self._reject(stamp, f'setpoint queue full ({self.cfg.max_pending_setpoints} '
                                'pending)')
            return
        self._answered = stamp
        self._publish_target(stamp)
        self._target_had_gaps = any(math.isnan(v) for v in self.ctl.accepted_target())
        when = 'next state' if stamp == 0 else f'{stamp * 1e-9:.3f} s'
        self.get_logger().info(f'setpoint accepted for {when}: ' + _targets_text(targets))

    # ----------------------------------------------------------------- timer
    def _on_timer(self) -> None:
        self.kernel.poll()
        last = self.kernel.last_stamp
        if (not self.lockstep and last is not None and not self._stale
                and time.monotonic() - self._last_state_wall > self.cfg.state_timeout):
            self._stale = True
            self._fault('stale_state', f'no complete state for {self.cfg.state_timeout} s '
                                       f'(last at {last * 1e-9:.3f} s)')

    def health(self) -> list[Status]:
        """The controller's /diagnostics status."""
        return [controller_status(
            commands=self.n_commands, nominal_fallbacks=self.n_nominal_fallbacks,
            rejected_setpoints=self.n_rejected_setpoints, resyncs=self.ctl.resyncs,
            fault=self.kernel.fault_code, adaptive=self.ctl.adaptive,
            skipped=self.kernel.n_skipped, reanchors=self.ctl.reanchors,
            law=self.ctl.runner.name if self.ctl.runner else registry.EXTERNAL,
            law_figures=self.ctl.runner.diagnostics() if self.ctl.runner else None,
            foreign=self._sources.foreign())]

    def close(self) -> None:
        """Log the run's counters (called by run_nodes on shutdown)."""
        print(f'[crane_controller] commands={self.n_commands} '
              f'rejected_setpoints={self.n_rejected_setpoints} '
              f'nominal_fallbacks={self.n_nominal_fallbacks} resyncs={self.ctl.resyncs} '
              f'reanchors={self.ctl.reanchors} skipped_states={self.kernel.n_skipped} '
              f'drained_halves={self.n_drained} '
              f'fault={self.kernel.fault_code}',
              file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_controller``."""
    sys.exit(run_nodes([ControllerNode], args=args))


if __name__ == '__main__':
    main()
