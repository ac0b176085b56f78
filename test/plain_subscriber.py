"""A foreign, plain rclpy subscriber (default executor, default QoS) for stall tests.

``python plain_subscriber.py TOPIC...`` subscribes to each topic (type from the contract:
JointState, or PointStamped for /crane/payload), prints ``ready`` and spins; it counts
nothing and is as slow as any plain ``rclpy`` tool (``ros2 topic echo`` without printing).
"""

import sys

from geometry_msgs.msg import PointStamped
import rclpy
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState


def main() -> None:
    rclpy.init()
    node = rclpy.create_node('plain_subscriber')
    for topic in sys.argv[1:]:
        kind = PointStamped if topic.endswith('payload') else JointState
        node.create_subscription(kind, topic, lambda _m: None, QoSProfile(depth=10))
    print('ready', flush=True)
    try:
        rclpy.spin(node)
    except Exception:
        pass
    finally:
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
