"""``crane_disturbance``: publishes square force/torque pulses on ``/crane/disturbance``.

One message per edge of the schedule (:func:`crane_ros.plant.disturbance.edges`), stamped with the
edge time and published ``lead_time`` ahead of it, so the plant applies it exactly at its
stamp. Graph time 0 is the stamp of the first ``/crane/joint_states`` message of the run's
plant (the run token in ``header.frame_id``, :mod:`crane_ros.contract.sources`; another source's
are counted as ``foreign /crane/joint_states`` on ``/diagnostics``). Composed with
the plant (:mod:`crane_ros.nodes.edges`), it hands the plant every edge at the first state.
"""

from __future__ import annotations

import math
import os
import sys

from sensor_msgs.msg import JointState

from crane_ros.contract import names
from crane_ros.contract.cdr import encode_joint_state
from crane_ros.contract.diagnostics import DISTURBANCE_SOURCES, disturbance_status, Status
from crane_ros.contract.sources import run_token, TopicSources
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.messages import stamp_to_ns
from crane_ros.nodes.parameters import declare_dataclass
from crane_ros.nodes.qos import QOS_DEFAULT
from crane_ros.nodes.spin import run_nodes
from crane_ros.plant import disturbance

__all__ = ['DisturbanceNode', 'main']


class DisturbanceNode(CraneNode):
    """The disturbance node (name ``crane_disturbance``)."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_disturbance')
        self.cfg = declare_dataclass(self, disturbance.DisturbanceConfig)
        self.pulses = disturbance.schedule(self.cfg)
        self.edges = disturbance.edges(self.pulses)
        self._next = 0
        self._t0_ns: int | None = None
        self._sources = TopicSources(run_token(os.environ), DISTURBANCE_SOURCES)
        self.out = edges.publisher(self, JointState, names.TOPIC_DISTURBANCE, QOS_DEFAULT)
        self._send = edges.sender(names.TOPIC_DISTURBANCE)
        # graph time 0: the first state (then the input is closed)
        self._first = edges.subscribe(self, JointState, names.TOPIC_JOINT_STATES, QOS_DEFAULT,
                                      self._on_first_state,
                                      local_callback=self._on_first_state_local)
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz
        self._timer = self.create_timer(0.01, self._on_timer)
        for p in self.pulses:
            self.get_logger().info(f'pulse {p.joint}: {p.amplitude:+.1f} from {p.start:.3f} s '
                                   f'for {p.width:.3f} s')
        self.get_logger().info(f'{len(self.pulses)} pulses, {len(self.edges)} edges')

    def health(self) -> list[Status]:
        """The disturbance node's /diagnostics status."""
        return [disturbance_status(published=self._next, total=len(self.edges),
                                   foreign=self._sources.foreign())]

    def _on_first_state(self, msg: JointState) -> None:
        if not self._sources.admit_frame(names.TOPIC_JOINT_STATES, msg.header.frame_id):
            return      # not the run's plant: counted, its stamp is not graph time 0
        if self._t0_ns is None and self._first.sub is not None:
            self._t0_ns = stamp_to_ns(msg.header.stamp)
            self._first.close()

    def _on_first_state_local(self, state: tuple[int, list[float]]) -> None:
        """Composed with the plant: every edge at once (the plant queues them by stamp), so
        no edge depends on when this node's timer runs."""
        if self._t0_ns is None and self._first.local:
            self._t0_ns = state[0]
            self._first.close()
            self._publish_due(math.inf)

    def _on_timer(self) -> None:
        if self._t0_ns is None or self._next >= len(self.edges):
            return
        now = self.get_clock().now().nanoseconds - self._t0_ns
        self._publish_due(now + int(self.cfg.lead_time * 1e9))

    def _publish_due(self, horizon: float) -> None:
        """Publish the edges stamped up to ``horizon`` [ns after t0]."""
        assert self._t0_ns is not None
        while self._next < len(self.edges):
            edge = self.edges[self._next]
            t_ns = round(edge.t * 1e9)
            if t_ns > horizon:
                break
            stamp = self._t0_ns + t_ns
            effort = tuple(float(v) for v in edge.effort)
            self._send((stamp, effort))
            if self.out.wanted():
                self.out.publish(encode_joint_state(stamp, names.ACTUATED_JOINTS,
                                                    effort=effort))
            self._next += 1


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_disturbance``."""
    sys.exit(run_nodes([DisturbanceNode], args=args))


if __name__ == '__main__':
    main()
