"""Only the graph's own command source is believed: :mod:`crane_ros.contract.sources` and the
plant."""

from __future__ import annotations

import math
import re

import pytest
from rosgraph import GraphProbe, wait_for

from crane_ros.contract.cdr import encode_joint_state
from crane_ros.contract.sources import frame_id_from_cdr, new_run_token, run_token, SourceBinding

PSI0 = 10.0


@pytest.mark.parametrize('frame', ['', 'crane-0123456789abcdef', 'ü/frame'])
def test_frame_id_is_read_from_the_cdr_bytes(frame):
    data = encode_joint_state(5, ['a'], [1.0], [], [], frame_id=frame)
    assert frame_id_from_cdr(data) == frame


@pytest.mark.parametrize('data', [b'', b'\x00\x01\x00\x00' + bytes(8),
                                  b'\x00\x01\x00\x00' + bytes(8) + b'\xff\x00\x00\x00ab'])
def test_a_malformed_header_has_no_frame_id(data):
    assert frame_id_from_cdr(data) is None


def test_a_token_binding_believes_the_token_only():
    token = new_run_token()
    assert re.fullmatch(r'crane-[0-9a-f]{16}', token) and token != new_run_token()
    assert new_run_token('scenario a') == new_run_token('scenario a') != new_run_token('b')
    assert run_token({'CRANE_RUN_TOKEN': token}) == token and run_token({}) is None
    b = SourceBinding(token)
    assert not b.admit('')                 # the first message does not rebind a token
    assert b.admit(token)
    assert not b.admit('intruder') and not b.admit(None)
    assert (b.foreign, b.first_foreign, b.bound) == (3, "''", token)


def test_without_a_token_the_first_source_is_bound():
    b = SourceBinding(None)
    assert not b.admit(None)               # malformed: never binds
    assert b.admit('external') and b.admit('external')
    assert not b.admit('')
    assert (b.bound, b.foreign) == ('external', 2)


def _plant_cmd() -> list[str]:
    import sys
    return [sys.executable, '-m', 'crane_ros.nodes.plant_node', '--ros-args',
            '-p', 'min_subscribers:=1', '-p', 'mode:=lockstep',
            '-p', f'initial_state:=[0.0,0.0,{PSI0},0.0,0.0,0.0]']


@pytest.mark.integration
@pytest.mark.parametrize('token', ['crane-00000000deadbeef', None])
@pytest.mark.reliability(
    case='a foreign /crane/effort_command publisher (1e12 N, stamped like the real commands) in '
         'a split layout',
    behaviour='not applied: the plant believes only the run token in header.frame_id (without '
              'one, the first source), counts the rest (foreign commands on /diagnostics, '
              'foreign_commands= in its exit line); the run ends as if it were not there',
    loss='nothing of the run')
def test_a_foreign_command_publisher_is_counted_never_applied(rosenv, procs, token):
    """A foreign node publishes 1e12 N commands, stamped like the real ones, at every state:
    the plant applies only its own controller's (the run token's, or without one the first
    source's), counts the others on /diagnostics and in its exit line, and does not fault."""
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT
    from crane_ros.plant import model

    own_frame = token or 'my-external-controller'
    env = dict(rosenv)
    env.pop('CRANE_RUN_TOKEN', None)
    if token:
        env['CRANE_RUN_TOKEN'] = token
    u_hold = model.holding_torque([0, 0, PSI0, 0, 0, 0], model.CraneParams())
    steps = 400
    with GraphProbe(rosenv) as probe:
        node = probe.node
        own = node.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND, QOS_DEFAULT)
        foreign = node.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND, QOS_DEFAULT)
        diags = probe.collect(DiagnosticArray, '/diagnostics')
        joints: list = []

        def answer(msg):
            joints.append(msg)
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            if stamp // 1_000_000 >= steps:
                return
            cmd = make_joint_state(stamp, names.ACTUATED_JOINTS, effort=[0.0, 0.0, u_hold])
            cmd.header.frame_id = own_frame
            if stamp >= 10_000_000:      # bound first; then the intruder before each answer
                bad = make_joint_state(stamp, names.ACTUATED_JOINTS,
                                       effort=[1e12, -1e12, 1e12])
                bad.header.frame_id = 'intruder' if stamp % 2_000_000 else ''
                foreign.publish(bad)
            own.publish(cmd)

        node.create_subscription(JointState, names.TOPIC_JOINT_STATES, answer, 100)
        plant = procs.start(_plant_cmd(), env, 'plant')
        assert wait_for(lambda: len(joints) > steps, 60.0), plant.output()[-2000:]

        def foreign_count() -> int:
            for arr in list(diags)[::-1]:
                for st in arr.status:
                    values = {kv.key: kv.value for kv in st.values}
                    if 'foreign commands' in values:
                        return int(values['foreign commands'])
            return 0
        assert wait_for(lambda: foreign_count() > 100, 10.0)
    assert plant.stop() is not None
    out = plant.output()
    assert 'fault=None' in out, out[-2000:]
    count = int(re.search(r'foreign_commands=(\d+)', out).group(1))
    assert count >= steps // 2, out[-2000:]
    assert 'foreign command ignored' in out
    assert all(math.isfinite(v) for m in joints for v in m.position)
    assert max(abs(m.position[0]) for m in joints) < 1e-9      # no trolley force applied
    assert max(abs(m.position[1]) for m in joints) < 1e-9


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.reliability(
    case='a foreign /crane/effort_command publisher (1e12 N, stamped like the real commands) in '
         'a split layout')
def test_a_split_layout_run_ignores_a_foreign_controller(tmp_path, rosenv):
    """``plant;controller;recorder`` (every edge over DDS), lock-step, 1.5 s of paper 5.1
    while a foreign node publishes a 1e12 command and a fake joint state (x = 20 m) every
    2 ms: the run ends as if it were not there (exit 0, no fault, the trolley never beyond
    its target), the plant counts the commands, the controller ignores the states, and the
    bag read back with ``mcap`` holds only the states the plant computed."""
    import subprocess
    import sys

    from mcap.reader import make_reader
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.contract.cdr import decode_joint_state
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT

    out = tmp_path / 'runs'
    with GraphProbe(rosenv) as probe:
        pub = probe.node.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND, QOS_DEFAULT)
        fake = probe.node.create_publisher(JointState, names.TOPIC_JOINT_STATES, QOS_DEFAULT)
        sent = [0]

        def flood() -> None:
            stamp = sent[0] * 1_000_000
            pub.publish(make_joint_state(stamp, names.ACTUATED_JOINTS,
                                         effort=[1e12, 1e12, -1e12]))
            fake.publish(make_joint_state(stamp + 500_000, names.ACTUATED_JOINTS,
                                          [20.0, 0.0, 0.0], [0.0] * 3, [0.0] * 3))
            sent[0] += 1
        probe.node.create_timer(0.002, flood)
        proc = subprocess.run(
            [sys.executable, '-m', 'crane_ros.cli.main', 'run', 'paper_5_1_step',
             '--controller', 'bhsmc', '--mode', 'lockstep', '--duration', '1.5',
             '--layout', 'plant;controller;recorder', '--out', str(out), '--no-analysis',
             '--join-domain'],      # the foreign publisher is on the domain on purpose
            env=rosenv, capture_output=True, text=True, timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-3000:]
    assert sent[0] > 200
    run_dir = next(d for d in out.iterdir() if d.is_dir())
    plant_log = '\n'.join(p.read_text(errors='replace')
                          for p in (run_dir / 'logs').glob('*plant*'))
    found = re.search(r'foreign_commands=(\d+)', plant_log)
    assert found and int(found.group(1)) > 100, plant_log[-3000:]
    assert 'fault=None' in plant_log
    xs = []
    with open(next((run_dir / 'bag').glob('*.mcap')), 'rb') as fh:
        for _schema, _channel, message in make_reader(fh).iter_messages(
                topics=[names.TOPIC_JOINT_STATES]):
            xs.append(decode_joint_state(message.data).position[0])
    assert 1400 <= len(xs) <= 1501       # the plant's states only: 1.5 s at 1 kHz
    assert all(math.isfinite(x) for x in xs) and max(xs) < 10.5     # never the fake 20 m
    rec_log = (run_dir / 'logs' / 'recorder.log').read_text(errors='replace')
    assert re.search(r'\d+ messages on /crane/joint_states from another source', rec_log), \
        rec_log[-2000:]


@pytest.mark.integration
def test_the_wheels_have_no_dds_security(tmp_path, rosenv):
    """SROS2 needs Fast DDS built with its security plugins; the pip wheels' is not: with
    security enforced and an enclave in place, creating a node fails saying so. (When this
    test fails, the wheels support DDS security: test the SROS2 path of docs/security.md.)"""
    import subprocess
    import sys

    (tmp_path / 'keystore' / 'enclaves' / 'probe').mkdir(parents=True)
    env = {**rosenv, 'ROS_SECURITY_ENABLE': 'true', 'ROS_SECURITY_STRATEGY': 'Enforce',
           'ROS_SECURITY_KEYSTORE': str(tmp_path / 'keystore'),
           'ROS_SECURITY_ENCLAVE_OVERRIDE': '/probe'}
    proc = subprocess.run([sys.executable, '-c', 'import rclpy; rclpy.init(); '
                           "rclpy.create_node('probe'); print('created')"],
                          env=env, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0 and 'created' not in proc.stdout
    assert "doesn't have the security libraries" in proc.stderr, proc.stderr[-2000:]
    assert subprocess.run([sys.executable, '-c', 'import sros2'], env=rosenv,
                          capture_output=True).returncode != 0
