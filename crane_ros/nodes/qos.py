"""QoS profiles of the contract (docs/contract.md section 5) and the deep publisher history."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from crane_ros.contract import names

__all__ = ['QOS_DEFAULT', 'QOS_LATCHED', 'QOS_PUBLISH_DEEP', 'QOS_SETPOINT', 'QOS_TARGET']

QOS_DEFAULT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""Contract default: RELIABLE, VOLATILE, KEEP_LAST 10."""

QOS_SETPOINT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""`/crane/setpoint` and `/crane/target` (:data:`crane_ros.contract.names.LATCHED_TOPICS`):
TRANSIENT_LOCAL depth 1, so a late-joining controller (or CLI, or recorder) gets the last one."""

QOS_TARGET = QOS_SETPOINT
"""`/crane/target`: the setpoint's profile (docs/contract.md section 5)."""

QOS_LATCHED = QOS_SETPOINT
"""Latest-value topics (``/crane/recorder/progress``): the setpoint's profile, a late
subscriber gets the last one."""

QOS_PUBLISH_DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=names.DEEP_PUBLISHER_DEPTH,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
"""For *publishers* of 1 kHz topics: QOS_DEFAULT with a 1 s resend history (compatible with every
contract subscriber). With depth 10, a subscriber process stalled for more than 10 ms (CPU
contention, a chunk flush) loses samples for good: measured, a 0.3 s stall of crane_recorder
lost 46 of 3000 messages at depth 10 and none at depth 1000 (reliable repair needs the samples
still in the writer's history)."""
