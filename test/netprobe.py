"""Stand-alone probe process for the network tests: count or answer plant states.

``python netprobe.py count SECONDS``: print how many /crane/joint_states arrived.
``python netprobe.py answer STEPS``: answer every state with the drum holding torque (a
minimal external controller) until STEPS states were answered; print the last trolley x.
"""

from __future__ import annotations

import sys
import time


def main() -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT
    from crane_ros.plant import model

    mode, arg = sys.argv[1], float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node('netprobe')
    pub = node.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND, QOS_DEFAULT)
    seen = []
    p = model.CraneParams()

    def on_state(msg: JointState) -> None:
        seen.append(msg)
        if mode == 'answer':
            q = [msg.position[0], msg.position[1], msg.position[2], 0, 0, 0]
            pub.publish(make_joint_state(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec,
                                         names.ACTUATED_JOINTS,
                                         effort=[200.0, 0.0, model.holding_torque(q, p)]))

    node.create_subscription(JointState, names.TOPIC_JOINT_STATES, on_state, QOS_DEFAULT)
    ex = EventsExecutor()
    ex.add_node(node)
    deadline = time.monotonic() + (arg if mode == 'count' else 60.0)
    while rclpy.ok() and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.05)
        if mode == 'answer' and len(seen) > arg:
            break
    last_x = seen[-1].position[0] if seen else float('nan')
    print(f'count={len(seen)} last_x={last_x!r}', flush=True)
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
