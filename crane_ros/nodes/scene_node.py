"""ROS 2 node ``crane_scene``: the crane as a 3D scene on ``/crane/scene`` (30-50 Hz).

visualization_msgs/MarkerArray (rails, bridge, trolley, cable, payload; geometry in
:mod:`crane_ros.analysis.scene`, frame ``crane``), stamped with the state it shows, one per
``1/rate`` of graph time, for Foxglove's 3D panel or RViz (fixed frame ``crane``).

Off the 1 kHz path: ``/crane/joint_states`` and ``/crane/payload`` are raw subscriptions of a
second node that no executor spins (:func:`crane_ros.nodes.polling.create_polled_subscription`);
a steady-clock timer at the scene rate takes what arrived, reads only the stamps,
decodes just the states it draws and publishes packed CDR (about 0.3 ms a scene, about 1 %
of a core at 40 Hz; rclpy's Marker messages cost 3-7 times that). Its subscriptions keep
``queue_depth`` messages (KEEP_LAST), so a stalled scene node loses old states, never slows
the plant. Composed with the plant in a ``crane_graph`` process (the default layout), it
takes the plant's CDR bytes of both topics from the local bus instead (no DDS subscription,
so the plant writes nothing to DDS for it), and a composed recorder takes the scene locally.
Over DDS it draws only the run's plant (the run token in ``header.frame_id``,
:mod:`crane_ros.contract.sources`); the rest is counted as ``foreign <topic>`` on ``/diagnostics``.
"""

from __future__ import annotations

import os
import sys
from typing import Any

from geometry_msgs.msg import Point, PointStamped
import rclpy
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from visualization_msgs.msg import Marker, MarkerArray

from crane_ros.analysis.scene import (
    CONTRACT_TO_CRANE,
    encode_marker_array,
    FRAME_ID,
    MarkerSpec,
    scene_from_cdr,
    scene_markers,
    SceneParams,
    SceneSampler,
)
from crane_ros.contract import names
from crane_ros.contract.cdr import stamp_from_cdr
from crane_ros.contract.diagnostics import SCENE_SOURCES, scene_status, Status
from crane_ros.contract.sources import run_token, TopicSources
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.messages import ns_to_stamp
from crane_ros.nodes.parameters import declare_dataclass
from crane_ros.nodes.polling import create_polled_subscription, take_all
from crane_ros.nodes.qos import QOS_DEFAULT
from crane_ros.nodes.spin import run_nodes

__all__ = ['SceneNode', 'main', 'marker_array']


def marker_array(specs: list[MarkerSpec], stamp_ns: int) -> MarkerArray:
    """The rclpy MarkerArray of ``specs`` (frame :data:`~crane_ros.analysis.scene.FRAME_ID`).

    The node publishes :func:`crane_ros.analysis.scene.encode_marker_array` instead (the same
    message as packed CDR: building this one costs milliseconds, its texture and mesh fields).
    """
    stamp = ns_to_stamp(stamp_ns)
    qx, qy, qz, qw = CONTRACT_TO_CRANE
    out = MarkerArray()
    for s in specs:
        m = Marker()
        m.header.stamp = stamp
        m.header.frame_id = FRAME_ID
        m.ns, m.id, m.type, m.action = s.ns, s.id, s.type, Marker.ADD
        m.pose.orientation.x, m.pose.orientation.y = qx, qy
        m.pose.orientation.z, m.pose.orientation.w = qz, qw
        m.scale.x, m.scale.y, m.scale.z = s.scale
        m.color.r, m.color.g, m.color.b, m.color.a = s.color
        m.points = [Point(x=p[0], y=p[1], z=p[2]) for p in s.points]
        m.frame_locked = False
        out.markers.append(m)
    return out


class SceneNode(CraneNode):
    """``crane_scene``: polls state and payload, publishes the scene at ``rate`` Hz."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_scene')
        self.params: SceneParams = declare_dataclass(self, SceneParams)
        p = self.params
        self.sampler = SceneSampler(round(1e9 / p.rate))
        self.published = 0
        self.skipped = 0
        self.out = edges.publisher(self, MarkerArray, names.TOPIC_SCENE, QOS_DEFAULT)
        self._poll: Node | None = None
        self._state_sub: Any = None
        self._payload_sub: Any = None
        # composed with the plant: its CDR bytes, handed over here (1 kHz, ~1 us each)
        if not (edges.tap(names.TOPIC_JOINT_STATES, self._tap_state)
                and edges.tap(names.TOPIC_PAYLOAD, self._tap_payload)):
            qos = QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=p.queue_depth,
                reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
            self._poll = rclpy.create_node(f'{self.get_name()}_poll', context=self.context)
            self._state_sub = create_polled_subscription(self._poll, JointState,
                                                         names.TOPIC_JOINT_STATES, qos)
            self._payload_sub = create_polled_subscription(self._poll, PointStamped,
                                                           names.TOPIC_PAYLOAD, qos)
        self._sources = TopicSources(run_token(os.environ), SCENE_SOURCES)   # the run's only
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._timer = self.create_timer(1.0 / p.rate, self.tick, clock=steady)
        self._log = self.get_logger()
        self._log.info(f'scene on {names.TOPIC_SCENE} at {p.rate:g} Hz of graph time '
                               f'(frame {FRAME_ID})')

    def _tap_state(self, _topic: str, data: bytes, _log_time: int) -> None:
        stamp = stamp_from_cdr(data)
        if stamp is not None:
            self.sampler.add_state(stamp, data)

    def _tap_payload(self, _topic: str, data: bytes, _log_time: int) -> None:
        stamp = stamp_from_cdr(data)
        if stamp is not None:
            self.sampler.add_payload(stamp, data)

    def tick(self) -> int:
        """Take what arrived, publish the scenes that are due; returns how many."""
        add_state, add_payload = self.sampler.add_state, self.sampler.add_payload
        ours = self._sources.admit
        if self._state_sub is not None:
            for data, _ in take_all(self._state_sub):
                stamp = stamp_from_cdr(data)
                if stamp is not None and ours(names.TOPIC_JOINT_STATES, data):
                    add_state(stamp, data)
        if self._payload_sub is not None:
            for data, _ in take_all(self._payload_sub):
                stamp = stamp_from_cdr(data)
                if stamp is not None and ours(names.TOPIC_PAYLOAD, data):
                    add_payload(stamp, data)
        n = 0
        for stamp, js, pl in self.sampler.due():
            try:
                x, y, pc = scene_from_cdr(js, pl)
                specs = scene_markers(x, y, pc, self.params)
            except ValueError as exc:
                self.skipped += 1
                if self.skipped == 1 or self.skipped % 1000 == 0:
                    self._log.warning(f'state at {stamp} ns not drawn ({exc}); '
                                              f'{self.skipped} skipped so far')
                continue
            if self.out.wanted():
                self.out.publish(encode_marker_array(specs, stamp))   # packed CDR
            n += 1
        self.published += n
        return n

    def health(self) -> list[Status]:
        """The scene node's /diagnostics status."""
        return [scene_status(published=self.published, skipped=self.skipped,
                             foreign=self._sources.foreign())]

    def close(self) -> None:
        """Destroy the polling node (called by run_nodes at shutdown); idempotent."""
        poll: Any = self._poll
        self._poll = None
        if poll is not None:
            try:
                poll.destroy_node()
            except Exception:
                pass


def main(args: list[str] | None = None) -> None:
    """Console entry point of ``crane_scene``."""
    sys.exit(run_nodes([SceneNode], args=args))


if __name__ == '__main__':
    main()
