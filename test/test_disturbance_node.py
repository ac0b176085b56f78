"""Integration test: ``crane_disturbance`` publishes each edge ahead of its stamp."""

from __future__ import annotations

import sys

import pytest
from rosgraph import GraphProbe, wait_for

pytestmark = pytest.mark.integration


def test_edges_published_with_stamps_relative_to_first_state(rosenv, procs):
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT

    t0 = 5_000_000_000  # stamp of the "first state"
    with GraphProbe(rosenv) as probe:
        got = probe.collect(JointState, names.TOPIC_DISTURBANCE)
        pub = probe.node.create_publisher(JointState, names.TOPIC_JOINT_STATES, QOS_DEFAULT)
        node = procs.start([sys.executable, '-m', 'crane_ros.nodes.disturbance_node',
                            '--ros-args', '-p', 'pulse_joint:=[trolley_x, drum_psi]',
                            '-p', 'pulse_start:=[0.2, 0.3]', '-p', 'pulse_width:=[0.5, 0.1]',
                            '-p', 'pulse_amplitude:=[1500.0, -200.0]', '-p', 'lead_time:=5.0'],
                           rosenv, 'disturbance')
        assert wait_for(lambda: pub.get_subscription_count() > 0, 15.0), node.output()
        pub.publish(make_joint_state(t0, names.ACTUATED_JOINTS, [0] * 3, [0] * 3, [0] * 3))
        assert wait_for(lambda: len(got) >= 4, 10.0), node.output()
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec - t0 for m in got]
    assert stamps == [200_000_000, 300_000_000, 400_000_000, 700_000_000]
    assert [list(m.effort) for m in got] == [[1500.0, 0.0, 0.0], [1500.0, 0.0, -200.0],
                                             [1500.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
    assert all(list(m.name) == list(names.ACTUATED_JOINTS) for m in got)


def test_bad_schedule_refused_at_start_naming_parameter(rosenv, procs):
    node = procs.start([sys.executable, '-m', 'crane_ros.nodes.disturbance_node', '--ros-args',
                        '-p', 'pulse_joint:=[trolley_x]', '-p', 'pulse_start:=[0.2]',
                        '-p', 'pulse_width:=[-1.0]', '-p', 'pulse_amplitude:=[1.0]'],
                       rosenv, 'disturbance')
    assert node.wait(timeout=20) == 2
    assert "'pulse_width[0]'" in node.output()
