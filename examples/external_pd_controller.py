#!/usr/bin/env python3
"""A crane controller node of your own, in plain rclpy: the template to copy.

It follows docs/contract.md and nothing else (it imports nothing from crane_ros):

- it joins the two halves of each state, /crane/joint_states and /crane/swing_states
  (RELIABLE, depth 10), on equal header.stamp;
- it follows the accepted target on /crane/target (RELIABLE, TRANSIENT_LOCAL: it gets the
  latest one when it joins); until one comes it holds the first state's position;
- it answers every complete state with one /crane/effort_command (names trolley_x, bridge_y,
  drum_psi; efforts [N, N, N m]) stamped with the stamp of that state: PD towards the target
  (the position error clipped, so a long move cruises instead of saturating), the drum's
  holding torque, and a little anti-sway damping.

It needs no clock of its own (every command carries the stamp of the state it answers), so it
runs unchanged in lock-step and in real time; `crane-sil --controller-command` sets
CRANE_USE_SIM_TIME=1 in lock-step, and the node then turns use_sim_time on.

    crane-sil run paper_5_1_step --controller external \\
        --controller-command "python3 examples/external_pd_controller.py"
    # or: crane-sil up --controller external, and in a terminal with its ROS_DOMAIN_ID:
    python3 examples/external_pd_controller.py
"""

import os

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile
from sensor_msgs.msg import JointState

ACTUATED = ('trolley_x', 'bridge_y', 'drum_psi')   # x [m], y [m], psi [rad]
SWING = ('swing_x', 'swing_y', 'cable_delta')      # thx [rad], thy [rad], delta [m]


def pd_law(pos, vel, target, p):
    """Efforts (u_t [N], u_b [N], u_d [N m]) for positions ``pos`` = (x, y, psi, thx, thy,
    delta), rates ``vel`` and ``target`` = (x, y, psi); ``p`` the gains (a dict)."""
    u = []
    for i in range(3):
        error = max(-p['error_clip'][i], min(p['error_clip'][i], target[i] - pos[i]))
        u.append(p['kp'][i] * error - p['kd'][i] * vel[i])
    weight = p['payload_mass'] * p['g']
    u[0] += p['anti_sway'] * weight * vel[3]   # push along the swing rate: damps the swing
    u[1] += p['anti_sway'] * weight * vel[4]
    u[2] -= weight * p['drum_radius']          # holding torque (z down: gravity pays out)
    return u


class PdController(Node):
    def __init__(self):
        super().__init__('my_pd_controller')   # any name but the graph's own (crane_*)
        if os.environ.get('CRANE_USE_SIM_TIME') == '1':
            self.set_parameters([Parameter('use_sim_time', value=True)])
        defaults = {'kp': [3000.0, 4500.0, 3000.0], 'kd': [7000.0, 10000.0, 2500.0],
                    'error_clip': [1.5, 1.5, 3.0], 'anti_sway': 0.5,
                    # nominal model (docs/contract.md, section 12)
                    'payload_mass': 5000.0, 'g': 9.81, 'drum_radius': 0.31}
        self.p = {k: self.declare_parameter(k, v).value for k, v in defaults.items()}
        self.target = None       # (x, y, psi)
        self.pending = {}        # stamp -> [joint half, swing half]
        self.answered = 0
        self.pub = self.create_publisher(JointState, '/crane/effort_command', 10)
        self.create_subscription(JointState, '/crane/joint_states',
                                 lambda m: self.on_half(m, 0), 10)
        self.create_subscription(JointState, '/crane/swing_states',
                                 lambda m: self.on_half(m, 1), 10)
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        self.create_subscription(JointState, '/crane/target', self.on_target, latched)

    def on_target(self, msg):
        by_name = dict(zip(msg.name, msg.position))
        self.target = tuple(by_name[j] for j in ACTUATED)
        self.get_logger().info(f'target {self.target}')

    def on_half(self, msg, side):
        key = (msg.header.stamp.sec, msg.header.stamp.nanosec)
        pair = self.pending.setdefault(key, [None, None])
        pair[side] = msg
        if pair[0] is None or pair[1] is None:
            return
        for older in [k for k in self.pending if k <= key]:   # this state and any older
            del self.pending[older]
        joint, swing = pair
        pos = dict(zip(joint.name, joint.position)) | dict(zip(swing.name, swing.position))
        vel = dict(zip(joint.name, joint.velocity)) | dict(zip(swing.name, swing.velocity))
        names = ACTUATED + SWING
        pos, vel = [pos[n] for n in names], [vel[n] for n in names]
        if self.target is None:
            self.target = tuple(pos[:3])
        cmd = JointState()
        cmd.header.stamp = joint.header.stamp     # the stamp of the state it answers
        cmd.name = list(ACTUATED)
        cmd.effort = [float(u) for u in pd_law(pos, vel, self.target, self.p)]
        self.pub.publish(cmd)
        self.answered += 1


def main():
    rclpy.init()
    node = PdController()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass   # SIGINT: how crane-sil stops it
    finally:
        print(f'my_pd_controller: answered {node.answered} states', flush=True)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
