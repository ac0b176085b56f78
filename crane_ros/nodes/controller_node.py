"""``crane_controller``: reference generation + BHSMC / AFBHSMC / LQR, one command per state.

Thin node over :class:`crane_ros.controller.Controller`:

* joins ``/crane/joint_states`` and ``/crane/swing_states`` by ``header.stamp`` and computes
  once both halves of a state are in;
* publishes ``/crane/effort_command`` (stamp = the state's stamp), ``/crane/reference``
  (position and velocity of the actuated joints, same stamp) and
  ``/crane/controller/surfaces`` (Float64MultiArray, dims ``surface`` (s1, s2, S) x ``axis``);
* ``/crane/setpoint`` (TRANSIENT_LOCAL): any subset of the actuated joints, validated
  (:func:`crane_ros.validation.setpoint_targets`), applied from its stamp on (stamp 0 or in the
  past: from the next state); a rejected setpoint is logged and the previous target stays;
* ``afbhsmc``: ``/crane/lambda1``; the command for state k uses the lambda1 stamped k-1. In
  lock-step (``use_sim_time``) the node waits for it while a tuner publishes the topic, up to
  ``lambda1_timeout`` (wall time; after a time-out it stops waiting until lambda1 returns),
  then falls back to the nominal gains and says so; in real time it uses the latest valid
  value not older than ``lambda1_timeout``. Invalid values are ignored with a warning. With
  a lower tuner rate (``lambda1_decimation`` N, the tuner's value) lock-step applies the
  lambda1 of the latest tick at least one tick old (:func:`crane_ros.tuner_rate.lambda1_tick`;
  nominal gains for the first N steps);
* faults on ``/crane/fault`` as ``crane_controller: <code>: <text>``; after a control-law
  fault (``diverged``, ``non_finite``, ``singular``) the node stops commanding (the plant's
  watchdog then holds safely). In real time a missing state for ``state_timeout`` is the
  ``stale_state`` fault (cleared when states return).
"""

from __future__ import annotations

from collections import OrderedDict
import math
import sys
import time

from geometry_msgs.msg import Vector3Stamped
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

from crane_ros import names
from crane_ros.bhsmc import BhsmcGains, ControllerFault, GAIN_SETS
from crane_ros.controller import Controller, ControllerConfig
from crane_ros.diagnostics import controller_status, Status
from crane_ros.lqr import LqrParams
from crane_ros.model import CraneParams
from crane_ros.nodes.common import (
    declare_dataclass,
    decode_joint_state,
    decode_vector3_stamped,
    encode_float64_multi_array,
    JointStateEncoder,
    QOS_DEFAULT,
    QOS_PUBLISH_DEEP,
    QOS_SETPOINT,
    run_nodes,
    stamp_to_ns,
    use_sim_time,
)
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.tuner_rate import lambda1_tick
from crane_ros.validation import joint_vector, lambda1_vector, Rejected, setpoint_targets

__all__ = ['ControllerNode', 'main']

_MAX_PENDING = 32
#: layout of /crane/controller/surfaces: (label, size, stride)
_SURFACE_DIMS = (('surface', 3, 9), ('axis', 3, 3))


def _surfaces_msg(values: tuple[float, ...]) -> Float64MultiArray:
    msg = Float64MultiArray()
    d0 = MultiArrayDimension(label='surface', size=3, stride=9)
    d1 = MultiArrayDimension(label='axis', size=3, stride=3)
    msg.layout.dim = [d0, d1]
    msg.data = [float(v) for v in values]
    return msg


class ControllerNode(Node):
    """The controller node (name ``crane_controller``)."""

    def __init__(self) -> None:
        super().__init__('crane_controller')
        self.crane = declare_dataclass(self, CraneParams)
        self.cfg = declare_dataclass(self, ControllerConfig)
        self.gains = declare_dataclass(self, BhsmcGains, defaults=GAIN_SETS[self.cfg.gain_set])
        self.lqr = declare_dataclass(self, LqrParams)
        self.ctl = Controller(self.cfg, self.gains, self.crane, self.lqr)
        self.workspace = self.cfg.workspace(self.crane)
        self.lam_lo, self.lam_hi = self.cfg.lambda1_bounds(self.gains.lambda1)
        self.lockstep = use_sim_time(self)
        self.exit_code: int | None = None

        self.pub_cmd = self.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND,
                                             QOS_PUBLISH_DEEP)
        self.pub_ref = self.create_publisher(JointState, names.TOPIC_REFERENCE,
                                             QOS_PUBLISH_DEEP)
        self.pub_surf = self.create_publisher(Float64MultiArray, names.TOPIC_SURFACES,
                                              QOS_PUBLISH_DEEP)
        self.pub_fault = self.create_publisher(String, names.TOPIC_FAULT, QOS_DEFAULT)
        # Hot path (issue 7, docs/performance.md): states and lambda1 arrive on raw
        # subscriptions and are parsed without rclpy message objects; the three outputs are
        # published as packed CDR bytes (nodes.common raw CDR helpers).
        self._enc_ref = JointStateEncoder(names.ACTUATED_JOINTS, 3, 3, 0)
        self._enc_cmd = JointStateEncoder(names.ACTUATED_JOINTS, 0, 0, 3)
        self._lam_publishers = (0, -1.0)        # (count, monotonic time of the count)
        self.create_subscription(JointState, names.TOPIC_JOINT_STATES, self._on_joint,
                                 QOS_DEFAULT, raw=True)
        self.create_subscription(JointState, names.TOPIC_SWING_STATES, self._on_swing,
                                 QOS_DEFAULT, raw=True)
        self.create_subscription(JointState, names.TOPIC_SETPOINT, self._on_setpoint,
                                 QOS_SETPOINT)
        if self.ctl.adaptive:
            self.create_subscription(Vector3Stamped, names.TOPIC_LAMBDA1, self._on_lambda1,
                                     QOS_DEFAULT, raw=True)

        # state join: stamp -> [joint (pos, vel) | None, swing (pos, vel) | None]
        self._pending: OrderedDict[int, list] = OrderedDict()
        self._last_stamp: int | None = None     # stamp of the last state computed
        self._fault_code: str | None = None     # latched control-law fault
        self._stale = False
        self._last_state_wall = time.monotonic()
        # lambda1 (afbhsmc)
        self._lam_valid: tuple[int, tuple[float, float, float]] | None = None
        self._lam_recent: OrderedDict[int, tuple[float, float, float]] = OrderedDict()
        self._lam_n = self.cfg.lambda1_decimation
        self._lam_seen = -1                     # stamp of the latest lambda1 (valid or not)
        self._waiting: tuple[int, list[float], float] | None = None  # (stamp, x, since)
        self._lam_stalled = False               # lock-step: the tuner missed lambda1_timeout
        self._nominal_since: bool = False
        self._warned: dict[str, float] = {}
        self.n_commands = 0
        self.n_rejected_setpoints = 0
        self.n_nominal_fallbacks = 0
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz

        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(0.005, self._on_timer, clock=self._steady)
        self.get_logger().info(
            f'controller_type={self.cfg.controller_type}, gain_set={self.cfg.gain_set}, '
            f'trajectory={self.cfg.trajectory}, lambda1={list(self.gains.lambda1)}, '
            f'u_max={list(self.cfg.u_max)}, workspace x={list(self.workspace.x)} '
            f'y={list(self.workspace.y)} psi=[{self.workspace.psi[0]:.4g}, '
            f'{self.workspace.psi[1]:.4g}], time={"lock-step" if self.lockstep else "real"}')

    # ----------------------------------------------------------------- helpers
    def _warn(self, key: str, text: str, period: float = 2.0) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= period:
            self._warned[key] = now
            self.get_logger().warning(text)

    def _fault(self, code: str, text: str) -> None:
        msg = String()
        msg.data = f'crane_controller: {code}: {text}'
        self.pub_fault.publish(msg)
        self.get_logger().error(msg.data)

    # ----------------------------------------------------------------- states
    def _on_joint(self, data: bytes) -> None:
        self._add_half(data, 0, names.ACTUATED_JOINTS)

    def _on_swing(self, data: bytes) -> None:
        self._add_half(data, 1, names.SWING_JOINTS)

    def _add_half(self, data: bytes, side: int, joints: tuple[str, ...]) -> None:
        try:
            msg = decode_joint_state(data)
            pos = joint_vector(msg.name, msg.position, joints, field='position')
            vel = joint_vector(msg.name, msg.velocity, joints, field='velocity')
        except (Rejected, ValueError) as exc:
            self._warn(f'state{side}', f'state ignored: {exc}')
            return
        stamp = msg.stamp_ns
        if self._last_stamp is not None and stamp <= self._last_stamp:
            if stamp < self._last_stamp and not self.lockstep:
                self._warn('old', f'state stamped {stamp} ns older than the last computed '
                                  f'one ({self._last_stamp} ns) ignored')
            return
        entry = self._pending.get(stamp)
        if entry is None:
            entry = [None, None]
            self._pending[stamp] = entry
            while len(self._pending) > _MAX_PENDING:
                self._pending.popitem(last=False)
        entry[side] = (pos.tolist(), vel.tolist())
        if entry[0] is not None and entry[1] is not None:
            del self._pending[stamp]
            for old in [s for s in self._pending if s < stamp]:
                del self._pending[old]
            (jp, jv), (sp, sv) = entry
            self._on_state(stamp, jp + sp + jv + sv)

    def _on_state(self, stamp: int, x: list[float]) -> None:
        self._last_state_wall = time.monotonic()
        if self._stale:
            self._stale = False
            self.get_logger().info('states are back')
        if self._fault_code is not None:
            return
        if self._waiting is not None:
            # a newer state overtook the one waiting for lambda1: answer it with what we have
            self._compute_waiting(reason='a newer state arrived')
        if not self.ctl.adaptive or self._last_stamp is None or self._want(stamp) is None:
            self._compute(stamp, x, None)
            return
        lam = self._lambda1_for(stamp)
        if lam is not None or not self.lockstep:
            self._compute(stamp, x, lam if lam is not None else self._nominal(stamp))
            return
        if self._lam_stalled or (self._lam_seen >= 0 and self._lambda1_publishers() == 0):
            # The tuner left the graph, or it stalled beyond lambda1_timeout (also when it
            # never came): nominal gains at full speed until a lambda1 arrives again, instead
            # of a wall-clock wait at every step. Before the first lambda1 the node waits, so
            # a tuner discovered late does not change a lock-step run.
            self._compute(stamp, x, self._nominal(stamp))
            return
        self._waiting = (stamp, x, time.monotonic())

    def _lambda1_publishers(self) -> int:
        """Publishers of lambda1, counted at most every 5 ms (a graph query costs ~14 us)."""
        count, when = self._lam_publishers
        now = time.monotonic()
        if now - when > 0.005:
            count = self.count_publishers(names.TOPIC_LAMBDA1)
            self._lam_publishers = (count, now)
        return count

    def _compute(self, stamp: int, x: list[float], lam) -> None:
        self._last_stamp = stamp
        try:
            out = self.ctl.step(stamp, x, lam)
        except ControllerFault as exc:
            self._fault_code = exc.code
            self._fault(exc.code, f'{exc.message}; commanding stopped at stamp {stamp} ns')
            return
        if out.resync_gap_ns:
            self.get_logger().warning(
                f'no state answered for {out.resync_gap_ns * 1e-9:.3f} s (graph time) before '
                f'{stamp * 1e-9:.3f} s: restarted bumplessly (reference re-planned from the '
                'measured state, integrals re-initialised)')
        for _sp_stamp, targets in out.applied_setpoints:
            applied = ', '.join(f'{names.ACTUATED_JOINTS[a]}={v:.4g}'
                                for a, v in sorted(targets.items()))
            self.get_logger().info(f'setpoint applied at {stamp * 1e-9:.3f} s: {applied}')
        self.pub_ref.publish(self._enc_ref.encode(stamp, out.ref_pos, out.ref_vel))
        self.pub_cmd.publish(self._enc_cmd.encode(stamp, (), (), out.u))
        self.pub_surf.publish(encode_float64_multi_array(_SURFACE_DIMS,
                                                         (*out.s1, *out.s2, *out.S)))
        self.n_commands += 1

    # ----------------------------------------------------------------- lambda1
    def _on_lambda1(self, data: bytes) -> None:
        try:
            stamp, lx, ly, lz = decode_vector3_stamped(data)
        except ValueError as exc:
            self._warn('lambda1', f'lambda1 ignored: {exc}')
            return
        self._lam_seen = max(self._lam_seen, stamp)
        self._lam_stalled = False
        try:
            lam = lambda1_vector((lx, ly, lz), self.lam_lo, self.lam_hi)
        except Rejected as exc:
            self._warn('lambda1', f'lambda1 ignored: {exc}')
        else:
            if self._lam_valid is None or stamp >= self._lam_valid[0]:
                self._lam_valid = (stamp, lam)
            self._lam_recent[stamp] = lam
            while len(self._lam_recent) > 8:
                self._lam_recent.popitem(last=False)
        if self._waiting is not None and self._lam_seen >= (self._want(self._waiting[0]) or 0):
            self._compute_waiting()

    def _prev_stamp(self) -> int:
        return self._last_stamp if self._last_stamp is not None else -1

    def _want(self, stamp: int) -> int | None:
        """Lock-step: stamp of the lambda1 that applies to the state at ``stamp``."""
        if self._lam_n == 1:
            return self._prev_stamp()     # the state k-1 (also after a gap)
        return lambda1_tick(stamp, self._lam_n)

    def _lambda1_for(self, stamp: int):
        """lambda1 for the state at ``stamp`` (the one stamped k-1), or None (not yet)."""
        want = self._want(stamp)
        if self.lockstep:
            if want is None or self._lam_seen < want:
                return None
            return self._fresh_lambda1(stamp, want) or self._nominal(stamp)
        return self._fresh_lambda1(stamp)

    def _fresh_lambda1(self, stamp: int, upto: int | None = None):
        """The latest valid lambda1 (stamped at most ``upto``), None if older than
        ``lambda1_timeout``."""
        if self._lam_valid is None:
            return None
        lam_stamp, lam = self._lam_valid
        if upto is not None and lam_stamp > upto:
            older = [s for s in self._lam_recent if s <= upto]
            if not older:
                return None
            lam_stamp, lam = older[-1], self._lam_recent[older[-1]]
        if stamp - lam_stamp > self.cfg.lambda1_timeout * 1e9:
            return None
        if self._nominal_since:
            self._nominal_since = False
            self.get_logger().info('lambda1 is back: fuzzy-tuned gains in force')
        return lam

    def _nominal(self, stamp: int):
        self.n_nominal_fallbacks += 1
        if not self._nominal_since:
            self._nominal_since = True
            self._warn('nominal', f'no valid lambda1 within lambda1_timeout '
                                  f'{self.cfg.lambda1_timeout} s at {stamp * 1e-9:.3f} s: '
                                  'nominal gains in force', period=0.0)
        return self.gains.lambda1

    def _compute_waiting(self, reason: str | None = None) -> None:
        stamp, x, _ = self._waiting  # type: ignore[misc]
        self._waiting = None
        lam = (self._fresh_lambda1(stamp, self._want(stamp) if self.lockstep else None)
               if reason is None else None)
        if lam is None:
            lam = self._nominal(stamp)
        self._compute(stamp, x, lam)

    # ----------------------------------------------------------------- setpoints
    def _on_setpoint(self, msg: JointState) -> None:
        try:
            targets = setpoint_targets(msg.name, msg.position, names.ACTUATED_JOINTS,
                                       self.workspace)
        except Rejected as exc:
            self.n_rejected_setpoints += 1
            self.get_logger().warning(f'setpoint rejected, previous target kept: {exc}')
            return
        stamp = stamp_to_ns(msg.header.stamp)
        if not self.ctl.push_setpoint(stamp, targets):
            self.get_logger().warning(
                f'setpoint queue full ({self.cfg.max_pending_setpoints}): setpoint dropped')
            return
        when = 'next state' if stamp == 0 else f'{stamp * 1e-9:.3f} s'
        accepted = ', '.join(f'{names.ACTUATED_JOINTS[a]}={v:.4g}'
                             for a, v in sorted(targets.items()))
        self.get_logger().info(f'setpoint accepted for {when}: {accepted}')

    # ----------------------------------------------------------------- timer
    def _on_timer(self) -> None:
        if self._waiting is not None and (time.monotonic() - self._waiting[2]
                                          > self.cfg.lambda1_timeout):
            self._lam_stalled = True
            self._compute_waiting(reason='timeout')
        if (not self.lockstep and self._last_stamp is not None and not self._stale
                and time.monotonic() - self._last_state_wall > self.cfg.state_timeout):
            self._stale = True
            self._fault('stale_state', f'no complete state for {self.cfg.state_timeout} s '
                                       f'(last at {self._last_stamp * 1e-9:.3f} s)')

    def health(self) -> list[Status]:
        """The controller's /diagnostics status."""
        return [controller_status(
            commands=self.n_commands, nominal_fallbacks=self.n_nominal_fallbacks,
            rejected_setpoints=self.n_rejected_setpoints, resyncs=self.ctl.resyncs,
            fault=self._fault_code, adaptive=self.ctl.adaptive)]

    def close(self) -> None:
        """Log the run's counters (called by run_nodes on shutdown)."""
        print(f'[crane_controller] commands={self.n_commands} '
              f'rejected_setpoints={self.n_rejected_setpoints} '
              f'nominal_fallbacks={self.n_nominal_fallbacks} resyncs={self.ctl.resyncs} '
              f'fault={self._fault_code}',
              file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_controller``."""
    sys.exit(run_nodes([ControllerNode], args=args))


if __name__ == '__main__':
    main()
