"""Test helper process: publishes known, deterministic messages on the contract topics.

``python bag_publisher.py --count N [--rate HZ] [--topics T ...] [--duration S]``

Each message's content is a function of (topic, k) (:func:`expected`); it is published as
serialized CDR bytes (rclpy's ``serialize_message`` appends garbage bytes to JointStates with
empty arrays that never go on the wire; they are cut). Padding bytes are not deterministic, so
``--dump`` pickles the bytes actually published, for a byte-for-byte check of the bag.
Prints ``READY`` once every topic has a subscriber, ``START <wall ns>`` before the first and
``DONE <counts>`` after the last message.
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time

from crane_ros.contract import names
from crane_ros.contract.cdr import Cursor

N_JOINTS = 3


def _exact_joint_state(data: bytes) -> bytes:
    c = Cursor(data)
    c.stamp()
    c.string()
    for _ in range(c.u32()):
        c.string()
    for _ in range(3):
        c.f64seq()
    return data[:c.o]


def expected(topic: str, k: int) -> bytes:
    """The CDR bytes of message ``k`` on ``topic``."""
    from builtin_interfaces.msg import Time
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rclpy.serialization import serialize_message
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension, String

    stamp = Time(sec=k // 1000, nanosec=(k % 1000) * 1_000_000)
    x = 0.001 * k
    if names.TOPIC_TYPES[topic] == 'sensor_msgs/msg/JointState':
        m = JointState()
        m.header.stamp = stamp
        if topic == names.TOPIC_SWING_STATES:
            m.name = list(names.SWING_JOINTS)
        elif topic == names.TOPIC_SETPOINT:
            m.name = ['bridge_y']
        else:
            m.name = list(names.ACTUATED_JOINTS)
        n = len(m.name)
        if topic in (names.TOPIC_EFFORT_COMMAND, names.TOPIC_DISTURBANCE):
            m.effort = [x + i for i in range(n)]
        elif topic == names.TOPIC_SETPOINT:
            m.position = [x]
        else:
            m.position = [x + i for i in range(n)]
            m.velocity = [-x - i for i in range(n)]
            if topic == names.TOPIC_JOINT_STATES:
                m.effort = [10 * x + i for i in range(n)]
        return _exact_joint_state(bytes(serialize_message(m)))
    if topic == names.TOPIC_PAYLOAD:
        m = PointStamped()
        m.header.stamp = stamp
        m.point.x, m.point.y, m.point.z = x, 2 * x, 10.0 + x
    elif topic == names.TOPIC_LAMBDA1:
        m = Vector3Stamped()
        m.header.stamp = stamp
        m.vector.x, m.vector.y, m.vector.z = 1.0 + x, 2.0, 3.0
    elif topic == names.TOPIC_SURFACES:
        m = Float64MultiArray()
        m.layout.dim = [MultiArrayDimension(label='surface', size=3, stride=9),
                        MultiArrayDimension(label='axis', size=3, stride=3)]
        m.data = [x + i for i in range(9)]
    elif topic == names.TOPIC_FAULT:
        m = String(data=f'test_pub: code{k}: text {k}')
    elif topic == names.TOPIC_CLOCK:
        m = Clock(clock=stamp)
    elif topic == names.TOPIC_SCENE:
        from crane_ros.analysis.scene import scene_markers
        from crane_ros.nodes.scene_node import marker_array
        m = marker_array(scene_markers(x, 2 * x, (x, 2 * x, 10.0 + x)), k * 1_000_000)
    elif topic == names.TOPIC_DIAGNOSTICS:
        from crane_ros.contract.diagnostics import HARDWARE_ID, Status
        from crane_ros.nodes.diag import to_message
        m = to_message([Status(k % 3, 'test_pub: health', f'report {k}', HARDWARE_ID,
                               (('k', str(k)),))], k * 1_000_000)
    else:
        raise KeyError(topic)
    return bytes(serialize_message(m))


def main() -> int:
    import rclpy
    from rclpy.duration import Duration
    from rclpy.node import Node
    from rclpy.qos import QoSProfile

    from crane_ros.nodes.qos import QOS_DEFAULT, QOS_SETPOINT
    from crane_ros.nodes.recorder_node import msg_class

    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument('--count', type=int, default=100)
    ap.add_argument('--rate', type=float, default=0.0, help='messages per topic per s (0: max)')
    ap.add_argument('--topics', nargs='*', default=list(names.ALL_TOPICS))
    ap.add_argument('--wait', type=float, default=15.0, help='max wait for subscribers [s]')
    ap.add_argument('--linger', type=float, default=1.0,
                    help='wait up to S seconds for the subscribers to acknowledge everything')
    ap.add_argument('--dump', default='', help='pickle {topic: [bytes published]} here')
    ap.add_argument('--depth', type=int, default=10, help='history depth of volatile topics')
    args = ap.parse_args()

    rclpy.init()
    node = Node('bag_test_publisher')
    pubs = []
    for t in args.topics:
        qos = QOS_SETPOINT if t in names.LATCHED_TOPICS else QoSProfile(
            history=QOS_DEFAULT.history, depth=args.depth, reliability=QOS_DEFAULT.reliability,
            durability=QOS_DEFAULT.durability)
        pubs.append((t, node.create_publisher(msg_class(names.TOPIC_TYPES[t]), t, qos)))
    deadline = time.monotonic() + args.wait
    while time.monotonic() < deadline and not all(p.get_subscription_count() for _, p in pubs):
        rclpy.spin_once(node, timeout_sec=0.05)
    print('READY', flush=True)
    time.sleep(0.3)
    data = {t: [expected(t, k) for k in range(args.count)] for t in args.topics}
    print(f'START {time.time_ns()}', flush=True)
    t0 = time.monotonic()
    sent: dict[str, list[bytes]] = {t: [] for t in args.topics}
    setpoints = set(setpoint_indices(args.count))
    for k in range(args.count):
        for t, p in pubs:
            if t in names.LATCHED_TOPICS and k not in setpoints:
                continue
            p.publish(data[t][k])
            sent[t].append(data[t][k])
        if args.rate > 0:
            delay = t0 + (k + 1) / args.rate - time.monotonic()
            if delay > 0:
                time.sleep(delay)
    if args.dump:
        with open(args.dump, 'wb') as f:
            pickle.dump(sent, f)
    print('DONE', flush=True)
    for _, p in pubs:
        p.wait_for_all_acked(Duration(nanoseconds=int(args.linger * 1e9)))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def setpoint_indices(count: int) -> list[int]:
    """Indices ``k`` of the setpoint messages :func:`main` publishes for ``count``."""
    if count <= 1:
        return list(range(count))
    step = max(1, count // 5)
    return [k for k in range(count) if k % step == 0 or k == count - 1]


if __name__ == '__main__':
    sys.exit(main())
