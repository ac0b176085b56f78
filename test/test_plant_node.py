"""Integration tests of ``crane_plant`` as a real process on an isolated domain."""

from __future__ import annotations

import itertools
import math

import pytest
from rosgraph import GraphProbe, wait_for

pytestmark = pytest.mark.integration

PSI0 = 10.0  # rad: about 3.3 m of cable


def _plant_cmd(*params: str) -> list[str]:
    import sys
    return [sys.executable, '-m', 'crane_ros.nodes.plant_node', '--ros-args',
            '-p', 'min_subscribers:=1', *[a for p in params for a in ('-p', p)]]


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _run_lockstep(rosenv, procs, steps, *, nan_steps=(), disturbance=None):
    """Answer every state with the holding torque; return the received joint/swing states."""
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT
    from crane_ros.plant import model

    p = model.CraneParams()
    u_hold = model.holding_torque([0, 0, PSI0, 0, 0, 0], p)
    with GraphProbe(rosenv) as probe:
        node = probe.node
        pub = node.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND, QOS_DEFAULT)
        dpub = node.create_publisher(JointState, names.TOPIC_DISTURBANCE, QOS_DEFAULT)
        joints: list = []
        swings = probe.collect(JointState, names.TOPIC_SWING_STATES)

        def answer(msg):
            joints.append(msg)
            k = _stamp_ns(msg) // 1_000_000
            if k >= steps:
                return
            if k in nan_steps:
                pub.publish(make_joint_state(_stamp_ns(msg), names.ACTUATED_JOINTS,
                                             effort=[math.nan, 0.0, u_hold]))
                pub.publish(make_joint_state(_stamp_ns(msg), ['trolley_x', 'bogus', 'drum_psi'],
                                             effort=[1e4, 0.0, u_hold]))
            pub.publish(make_joint_state(_stamp_ns(msg), names.ACTUATED_JOINTS,
                                         effort=[0.0, 0.0, u_hold]))

        node.create_subscription(JointState, names.TOPIC_JOINT_STATES, answer, 100)
        if disturbance is not None:
            # Published before the plant starts, stamped at its edge times.
            wait_for(lambda: True, 0.0)
        plant = procs.start(_plant_cmd('mode:=lockstep',
                                       f'initial_state:=[0.0,0.0,{PSI0},0.0,0.0,0.0]'),
                            rosenv, 'plant')
        if disturbance is not None:
            assert wait_for(lambda: dpub.get_subscription_count() > 0, 10.0)
            for t, eff in disturbance:
                dpub.publish(make_joint_state(int(t * 1e9), names.ACTUATED_JOINTS, effort=eff))
        ok = wait_for(lambda: len(joints) > steps and len(swings) > steps, 30.0)
        assert ok, plant.output()[-2000:]
        return joints[:steps + 1], swings[:steps + 1], plant


def test_realtime_publishes_contract_topics_with_joint_stamps(rosenv, procs):
    from geometry_msgs.msg import PointStamped
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names

    with GraphProbe(rosenv) as probe:
        joints = probe.collect(JointState, names.TOPIC_JOINT_STATES)
        swings = probe.collect(JointState, names.TOPIC_SWING_STATES)
        payload = probe.collect(PointStamped, names.TOPIC_PAYLOAD)
        plant = procs.start(_plant_cmd('mode:=realtime'), rosenv, 'plant')
        assert wait_for(lambda: len(payload) > 300, 20.0), plant.output()[-2000:]
    assert list(joints[0].name) == list(names.ACTUATED_JOINTS)
    assert list(swings[0].name) == list(names.SWING_JOINTS)
    assert len(joints[0].position) == len(joints[0].velocity) == len(joints[0].effort) == 3
    stamps_j = {_stamp_ns(m) for m in joints}
    sets = [stamps_j, {_stamp_ns(m) for m in swings}, {_stamp_ns(m) for m in payload}]
    # The three subscriptions match the plant at slightly different times: compare the
    # window in which all three were receiving.
    lo, hi = max(min(x) for x in sets), min(max(x) for x in sets)
    window = [{t for t in x if lo <= t <= hi} for x in sets]
    common = window[0] & window[1] & window[2]
    assert len(common) > 200
    assert len(common) >= 0.95 * max(len(w) for w in window)
    ordered = sorted(stamps_j)
    assert all(b - a == 1_000_000 for a, b in itertools.pairwise(ordered[:51]))
    assert all(math.isfinite(v) for m in joints for v in (*m.position, *m.effort))
    # The payload hangs below the trolley (z down) by the cable length.
    assert payload[-1].point.z > 0.1


@pytest.mark.slow
def test_lockstep_holding_torque_keeps_crane_at_rest(rosenv, procs):
    joints, swings, _ = _run_lockstep(rosenv, procs, 800)
    assert [_stamp_ns(m) for m in joints] == [k * 1_000_000 for k in range(801)]
    last_j, last_s = joints[-1], swings[-1]
    assert abs(last_j.position[0]) < 1e-9 and abs(last_j.position[1]) < 1e-9
    assert abs(last_j.position[2] - PSI0) < 1e-7
    assert max(abs(v) for v in last_s.position) < 1e-7


@pytest.mark.slow
def test_nan_and_bad_commands_change_nothing(rosenv, procs):
    joints, swings, plant = _run_lockstep(rosenv, procs, 400, nan_steps=set(range(50, 60)))
    efforts = [tuple(m.effort) for m in joints[1:]]
    assert all(math.isfinite(v) for e in efforts for v in e)
    assert {e[0] for e in efforts} == {0.0}
    assert max(abs(v) for v in swings[-1].position) < 1e-7
    assert abs(joints[-1].position[0]) < 1e-9
    assert wait_for(lambda: 'command rejected' in plant.output(), 5.0)


@pytest.mark.slow
@pytest.mark.parametrize('amplitude', [3000.0, -3000.0])
def test_trolley_pulse_moves_trolley_in_its_direction(rosenv, procs, amplitude):
    joints, _swings, _ = _run_lockstep(
        rosenv, procs, 700,
        disturbance=[(0.1, [amplitude, 0.0, 0.0]), (0.4, [0.0, 0.0, 0.0])])
    x_at = {(_stamp_ns(m) // 1_000_000): m.position[0] for m in joints}
    assert abs(x_at[100]) < 1e-9             # nothing before the pulse's stamp
    assert math.copysign(1.0, x_at[700]) == math.copysign(1.0, amplitude)
    assert abs(x_at[700]) > 1e-3
    # Bridge and drum untouched by a trolley pulse (beyond coupling through the swing).
    assert abs(joints[-1].position[1]) < 1e-6
