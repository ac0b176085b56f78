"""``crane_fuzzy_tuner``: the fuzzy system of the paper's Table 1, publishing lambda1.

Thin node over :class:`crane_ros.control.closed_loop.TunerKernel`
(:class:`crane_ros.control.fuzzy.FuzzyTuner`
behind a stamp join). It joins ``/crane/joint_states`` (actual
positions and velocities of the actuated joints) with ``/crane/reference`` (their references,
published by the controller with the stamp of the state it answers) by ``header.stamp`` and
publishes, once per joined state, ``/crane/lambda1`` (``geometry_msgs/Vector3Stamped``,
``x = a, y = b, z = c``) stamped with that state's stamp. In lock-step the controller applies
the lambda1 stamped k-1 at step k, so the tuner is off the critical path. Composed with the
plant it takes the states from the local bus; composed with the controller but not the plant
(the SIL layout) it takes the states the controller answered from the controller (no DDS
subscription: it joins exactly the states a reference answers, and a controller that skips
stale states skips them for the tuner too).

Only this run's states and references are believed (:mod:`crane_ros.contract.sources`: the run
token in ``header.frame_id``, else each topic's first source); the rest is counted as
``foreign <topic>`` on ``/diagnostics``; lambda1 carries the run token too.

Bad input (wrong names or lengths, NaN or infinity) is ignored with a throttled warning; no
non-finite value is ever published. The nominal ``lambda1`` is the shared parameter set in
the ``/**:`` section of ``config/gains_*.yaml``.
"""

from __future__ import annotations

from collections.abc import Sequence
import math
import os
import sys
import time

from geometry_msgs.msg import Vector3Stamped
from sensor_msgs.msg import JointState

from crane_ros.contract import names
from crane_ros.contract.cdr import encode_point_stamped, JointStateDecoder
from crane_ros.contract.decode import decode_state_half
from crane_ros.contract.diagnostics import Status, TUNER_SOURCES, tuner_status
from crane_ros.contract.sources import run_token, state_decoders, TopicSources
from crane_ros.control.closed_loop import Sample, StampJoin, state_sample, TunerKernel
from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner, TunerNodeParams
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.parameters import declare_dataclass
from crane_ros.nodes.qos import QOS_DEFAULT, QOS_PUBLISH_DEEP
from crane_ros.nodes.spin import run_nodes

__all__ = ['FuzzyTunerNode', 'StampJoin', 'TunerNodeParams', 'main']

class FuzzyTunerNode(CraneNode):
    """The fuzzy tuner node (name ``crane_fuzzy_tuner``)."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_fuzzy_tuner')
        self.fuzzy = declare_dataclass(self, FuzzyParams)
        self.cfg = declare_dataclass(self, TunerNodeParams)
        self.tuner = FuzzyTuner(self.fuzzy)
        self.kernel = TunerKernel(self.tuner, self.cfg.max_pending,
                                  log=lambda level, key, text: self._warn(key, text))
        self.join: StampJoin = self.kernel.join
        self.n_published = 0
        self.n_rejected = {'state': 0, 'reference': 0}
        self._warned: dict[str, float] = {}
        # the plant's states and the controller's references, parsed on the fast path
        token = run_token(os.environ)
        self._fast = (state_decoders(token)[0],   # the plant's states
                      JointStateDecoder(*names.LAYOUT_REFERENCE, frame_id=token or ''))
        self._sources = TopicSources(token, TUNER_SOURCES)   # believed: this run's only
        self._lambda1_frame = token or ''

        self.out = edges.publisher(self, Vector3Stamped, names.TOPIC_LAMBDA1, QOS_PUBLISH_DEEP)
        self._send = edges.sender(names.TOPIC_LAMBDA1)
        # Hot path: raw subscriptions parsed without rclpy message objects; lambda1
        # published as packed CDR bytes (Vector3Stamped has the layout of PointStamped).
        # Composed with the plant / the controller: their local bus instead.
        # Composed with the controller but not the plant (the SIL layout): the states the
        # controller answered, from the controller (the only ones a reference answers).
        edges.subscribe(self, JointState, names.TOPIC_JOINT_STATES, QOS_DEFAULT,
                        self._on_state, local_callback=self._on_state_local, raw=True)
        edges.subscribe(self, JointState, names.TOPIC_REFERENCE, QOS_DEFAULT,
                        self._on_reference, local_callback=self._on_reference_local, raw=True)
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz
        lo, hi = self.tuner.bounds
        self.get_logger().info(
            f'nominal lambda1={list(self.fuzzy.lambda1)}, range '
            f'[{", ".join(f"{v:.4g}" for v in lo)}] .. [{", ".join(f"{v:.4g}" for v in hi)}], '
            f'error_scale={list(self.fuzzy.error_scale)}, '
            f'rate_scale={list(self.fuzzy.rate_scale)}')

    # ----------------------------------------------------------------- helpers
    def _warn(self, key: str, text: str) -> None:
        now = time.monotonic()
        if now - self._warned.get(key, -math.inf) >= self.cfg.warn_period:
            self._warned[key] = now
            self.get_logger().warning(text)

    def health(self) -> list[Status]:
        """The tuner's /diagnostics status."""
        return [tuner_status(published=self.n_published,
                             rejected=sum(self.n_rejected.values()),
                             unmatched=self.join.unmatched, foreign=self._sources.foreign())]

    # ----------------------------------------------------------------- callbacks
    def _on_state(self, data: bytes) -> None:
        self._handle(0, data, 'state')

    def _on_reference(self, data: bytes) -> None:
        self._handle(1, data, 'reference')

    def _handle(self, side: int, data: bytes, kind: str) -> None:
        if not self._sources.admit(TUNER_SOURCES[side], data):
            self._warn('foreign', f'{kind} ignored: not from this run '
                                  f'({self._sources.total()} foreign messages so far)')
            return
        try:   # the plant's states and the controller's references on the fast path
            stamp, pos, vel = decode_state_half(data, names.ACTUATED_JOINTS, self._fast[side])
        except ValueError as exc:   # malformed bytes; Rejected: names, lengths, values
            self.n_rejected[kind] += 1
            self._warn(kind, f'{kind} ignored ({self.n_rejected[kind]} so far): {exc}')
            return
        self._add(side, stamp, ((pos[0], pos[1], pos[2]), (vel[0], vel[1], vel[2])))

    def _on_state_local(self, state: tuple[int, list[float]]) -> None:
        self._add(0, state[0], state_sample(state[1]))

    def _on_reference_local(self, ref: tuple[int, Sequence[float], Sequence[float]]) -> None:
        stamp, pos, vel = ref
        self._add(1, stamp, ((pos[0], pos[1], pos[2]), (vel[0], vel[1], vel[2])))

    def _add(self, side: int, stamp: int, sample: Sample) -> None:
        lam = self.kernel.add(side, stamp, sample)
        if lam is None:
            return
        if self.out.wanted():   # DDS first: the local delivery may run the next steps
            self.out.publish(encode_point_stamped(stamp, *lam, self._lambda1_frame))
        self.n_published += 1
        self._send((stamp, lam))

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
