"""``crane_fuzzy_tuner``: the fuzzy system of the paper's Table 1, publishing lambda1.

Thin node over :class:`crane_ros.fuzzy.FuzzyTuner`. It joins ``/crane/joint_states`` (actual
positions and velocities of the actuated joints) with ``/crane/reference`` (their references,
published by the controller with the stamp of the state it answers) by ``header.stamp`` and
publishes, once per joined state, ``/crane/lambda1`` (``geometry_msgs/Vector3Stamped``,
``x = a, y = b, z = c``) stamped with that state's stamp. In lock-step the controller applies
the lambda1 stamped k-1 at step k, so the tuner is off the critical path.

``lambda1_decimation`` N (default 1: every state) makes it answer only every N-th state (the
*ticks* of :mod:`crane_ros.tuner_rate`); the others are dropped on arrival, before decoding.
The controller must use the same N (set it in the ``/**:`` section of the parameters): it
applies the lambda1 of the latest tick at least one tick old (docs/fuzzy.md, "Tuner rate").
Health on ``/diagnostics`` (``crane_fuzzy_tuner: lambda1``, 5 Hz).

Bad input (wrong names or lengths, NaN or infinity) is ignored with a throttled warning; no
non-finite value is ever published. The nominal ``lambda1`` is the shared parameter set in
the ``/**:`` section of ``config/gains_*.yaml``.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field
import math
import sys
import time

from geometry_msgs.msg import Vector3Stamped
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from crane_ros import names
from crane_ros.bag.cdr import stamp_from_cdr
from crane_ros.diagnostics import Status, tuner_status
from crane_ros.fuzzy import FuzzyParams, FuzzyTuner
from crane_ros.nodes.common import (
    declare_dataclass,
    decode_joint_state,
    encode_point_stamped,
    JointStateData,
    QOS_DEFAULT,
    QOS_PUBLISH_DEEP,
    run_nodes,
)
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.params import require_positive, require_range
from crane_ros.tuner_rate import is_tick
from crane_ros.validation import joint_vector, Rejected

__all__ = ['FuzzyTunerNode', 'StampJoin', 'TunerNodeParams', 'main']

Sample = tuple[tuple[float, float, float], tuple[float, float, float]]


@dataclass(frozen=True)
class TunerNodeParams:
    """Node-level parameters of ``crane_fuzzy_tuner`` (the fuzzy sets are FuzzyParams).

    Attributes
    ----------
    max_pending
        States (or references) kept while their partner has not arrived [-].
    warn_period
        Minimum interval between two warnings of the same kind [s].
    lambda1_decimation
        Answer every N-th state (1: every state, 1 kHz; 10: 100 Hz) [-].
    """

    max_pending: int = field(default=64, metadata={'doc': 'unmatched messages kept [-]'})
    warn_period: float = field(default=2.0, metadata={'doc': 'warning throttle period [s]'})
    lambda1_decimation: int = field(default=1, metadata={
        'doc': 'answer every N-th state (1 = 1 kHz, 10 = 100 Hz); the controller must use '
               'the same value [-]'})

    def __post_init__(self) -> None:
        require_range('max_pending', self.max_pending, 1, 100_000)
        require_positive('warn_period', self.warn_period)
        require_range('lambda1_decimation', self.lambda1_decimation, 1, 1000)


class StampJoin:
    """Join two in-order streams by integer stamp (ROS-free helper of the node).

    ``add(side, stamp, value)`` returns ``(state, reference)`` when the partner with the same
    stamp is already there, else stores the value (at most ``max_pending`` per side, oldest
    dropped). Since each stream arrives in order, a match at stamp k discards everything
    older than k on both sides: those can never match.
    """

    def __init__(self, max_pending: int):
        self.max_pending = int(max_pending)
        self.pending: tuple[OrderedDict[int, Sample], OrderedDict[int, Sample]] = (
            OrderedDict(), OrderedDict())
        self.unmatched = 0
        self.last: list[int | None] = [None, None]

    def clear(self) -> None:
        """Forget everything pending (e.g. after the clock went back)."""
        self.unmatched += len(self.pending[0]) + len(self.pending[1])
        self.pending[0].clear()
        self.pending[1].clear()
        self.last = [None, None]

    def add(self, side: int, stamp: int, value: Sample) -> tuple[Sample, Sample] | None:
        """Add a state (``side`` 0) or a reference (``side`` 1); return a joined pair or None.

        Returns ``None`` also for a repeated stamp (once per state).
        """
        last = self.last[side]
        if last is not None and stamp <= last:
            if stamp == last:
                return None
            self.clear()  # the stream went back in time: a new run
        self.last[side] = stamp
        other = self.pending[1 - side]
        if stamp in other:
            partner = other.pop(stamp)
            self._drop_older(stamp)
            return (value, partner) if side == 0 else (partner, value)
        mine = self.pending[side]
        mine[stamp] = value
        while len(mine) > self.max_pending:
            mine.popitem(last=False)
            self.unmatched += 1
        return None

    def _drop_older(self, stamp: int) -> None:
        for buf in self.pending:
            while buf and next(iter(buf)) < stamp:
                buf.popitem(last=False)
                self.unmatched += 1


class FuzzyTunerNode(Node):
    """The fuzzy tuner node (name ``crane_fuzzy_tuner``)."""

    def __init__(self) -> None:
        super().__init__('crane_fuzzy_tuner')
        self.fuzzy = declare_dataclass(self, FuzzyParams)
        self.cfg = declare_dataclass(self, TunerNodeParams)
        self.tuner = FuzzyTuner(self.fuzzy)
        self.join = StampJoin(self.cfg.max_pending)
        self.exit_code: int | None = None
        self.n_published = 0
        self.n_rejected = {'state': 0, 'reference': 0}
        self._warned: dict[str, float] = {}

        self.pub = self.create_publisher(Vector3Stamped, names.TOPIC_LAMBDA1, QOS_PUBLISH_DEEP)
        # Hot path (issue 7): raw subscriptions parsed without rclpy message objects; lambda1
        # published as packed CDR bytes (Vector3Stamped has the layout of PointStamped).
        # With decimation N the graph runs up to 2N steps ahead of the tuner (lock-step), so
        # its readers keep 4N samples: the contract's 10 would drop the very tick it needs.
        n = self.cfg.lambda1_decimation
        qos = QOS_DEFAULT if n <= 2 else QoSProfile(  # type: ignore[no-untyped-call]
            history=HistoryPolicy.KEEP_LAST, depth=4 * n,
            reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
        self.create_subscription(JointState, names.TOPIC_JOINT_STATES, self._on_state, qos,
                                 raw=True)
        self.create_subscription(JointState, names.TOPIC_REFERENCE, self._on_reference, qos,
                                 raw=True)
        self.diagnostics = DiagnosticsPublisher(self, self.health)
        lo, hi = self.tuner.bounds
        self.get_logger().info(  # type: ignore[no-untyped-call]
            f'lambda1_decimation={self.cfg.lambda1_decimation}, '
            f'nominal lambda1={list(self.fuzzy.lambda1)}, range '
            f'[{", ".join(f"{v:.4g}" for v in lo)}] .. [{", ".join(f"{v:.4g}" for v in hi)}], '
            f'error_scale={list(self.fuzzy.error_scale)}, '
            f'rate_scale={list(self.fuzzy.rate_scale)}')

    # ----------------------------------------------------------------- helpers
    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= self.cfg.warn_period:
            self._warned[key] = now
            self.get_logger().warning(text)  # type: ignore[no-untyped-call]

    def _sample(self, msg: JointStateData, kind: str) -> Sample | None:
        try:
            pos = joint_vector(msg.name, msg.position, names.ACTUATED_JOINTS, field='position')
            vel = joint_vector(msg.name, msg.velocity, names.ACTUATED_JOINTS, field='velocity')
        except Rejected as exc:
            self.n_rejected[kind] += 1
            self._warn(kind, f'{kind} ignored ({self.n_rejected[kind]} so far): {exc}')
            return None
        return ((float(pos[0]), float(pos[1]), float(pos[2])),
                (float(vel[0]), float(vel[1]), float(vel[2])))

    # ----------------------------------------------------------------- callbacks
    def _on_state(self, data: bytes) -> None:
        self._handle(0, data, 'state')

    def _on_reference(self, data: bytes) -> None:
        self._handle(1, data, 'reference')

    def health(self) -> list[Status]:
        """The tuner's /diagnostics status."""
        return [tuner_status(published=self.n_published,
                             rejected=sum(self.n_rejected.values()),
                             unmatched=self.join.unmatched,
                             decimation=self.cfg.lambda1_decimation)]

    def _handle(self, side: int, data: bytes, kind: str) -> None:
        n = self.cfg.lambda1_decimation
        if n > 1:
            stamp = stamp_from_cdr(data)
            if stamp is not None and not is_tick(stamp, n):
                return       # not a tick: not answered (malformed data is decoded below)
        try:
            msg = decode_joint_state(data)
        except ValueError as exc:
            self.n_rejected[kind] += 1
            self._warn(kind, f'{kind} ignored ({self.n_rejected[kind]} so far): {exc}')
            return
        sample = self._sample(msg, kind)
        if sample is None:
            return
        stamp = msg.stamp_ns
        pair = self.join.add(side, stamp, sample)
        if pair is None:
            return
        (pos, vel), (ref_pos, ref_vel) = pair
        try:
            a, b, c = self.tuner.step_from_states(pos, vel, ref_pos, ref_vel)
        except ValueError as exc:  # cannot happen after validation; never publish garbage
            self._warn('compute', f'lambda1 not computed: {exc}')
            return
        if not (math.isfinite(a) and math.isfinite(b) and math.isfinite(c)):
            self._warn('compute', f'lambda1 not finite ({a}, {b}, {c}); not published')
            return
        self.pub.publish(encode_point_stamped(stamp, a, b, c))
        self.n_published += 1

    def close(self) -> None:
        """Log the run's counters (called by run_nodes on shutdown)."""
        print(f'[crane_fuzzy_tuner] published={self.n_published} '
              f'rejected_states={self.n_rejected["state"]} '
              f'rejected_references={self.n_rejected["reference"]} '
              f'unmatched={self.join.unmatched}', file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_fuzzy_tuner``."""
    sys.exit(run_nodes([FuzzyTunerNode], args=args))


if __name__ == '__main__':
    main()
