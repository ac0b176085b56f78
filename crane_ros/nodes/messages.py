"""Small message helpers: ``builtin_interfaces/Time`` <-> ns, ``sensor_msgs/JointState``."""

from __future__ import annotations

from collections.abc import Iterable, Sequence

from builtin_interfaces.msg import Time as TimeMsg
from sensor_msgs.msg import JointState

__all__ = ['make_joint_state', 'ns_to_stamp', 'stamp_to_ns']


def ns_to_stamp(ns: int) -> TimeMsg:
    """Convert integer nanoseconds to a ``builtin_interfaces/Time``."""
    msg = TimeMsg()
    msg.sec, msg.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


def stamp_to_ns(stamp: TimeMsg) -> int:
    """Convert a ``builtin_interfaces/Time`` to integer nanoseconds."""
    return int(stamp.sec * 1_000_000_000 + stamp.nanosec)


def make_joint_state(stamp_ns: int, joint_names: Sequence[str],
                     position: Iterable[float] | None = None,
                     velocity: Iterable[float] | None = None,
                     effort: Iterable[float] | None = None) -> JointState:
    """Build a ``sensor_msgs/JointState`` (fields left empty where ``None``)."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(joint_names)
    if position is not None:
        msg.position = [float(v) for v in position]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if effort is not None:
        msg.effort = [float(v) for v in effort]
    return msg
