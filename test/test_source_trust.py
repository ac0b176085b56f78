"""Every consumer believes only its own run's messages on the token topics
(:mod:`crane_ros.contract.sources`): states, payload, references and lambda1 as well as
commands."""

from __future__ import annotations

import math
from pathlib import Path
import re
import subprocess
import sys

import pytest
from rosgraph import GraphProbe
import yaml

from crane_ros.contract import diagnostics, names
from crane_ros.contract.cdr import encode_point_stamped
from crane_ros.contract.sources import TopicSources

ROOT = Path(__file__).resolve().parents[1]
#: what the foreign publisher sends: values no run of paper 5.3 ever has
FAKE_X, FAKE_LAMBDA = 20.0, 99.0
FOREIGN_FRAMES = ('intruder', '')


def test_topic_sources_check_each_topic_on_its_own():
    src = TopicSources('crane-00000000deadbeef', (names.TOPIC_PAYLOAD, names.TOPIC_LAMBDA1))
    ours = encode_point_stamped(1, 0.0, 0.0, 1.0, 'crane-00000000deadbeef')
    theirs = encode_point_stamped(1, 0.0, 0.0, 1.0, 'intruder')
    assert src.admit(names.TOPIC_PAYLOAD, ours) and not src.admit(names.TOPIC_PAYLOAD, theirs)
    assert not src.admit(names.TOPIC_LAMBDA1, b'\x00\x01')       # malformed: foreign
    assert src.admit(names.TOPIC_SETPOINT, theirs)                # not a token topic here
    assert src.foreign() == {names.TOPIC_PAYLOAD: 1, names.TOPIC_LAMBDA1: 1}
    assert src.total() == 2
    untokened = TopicSources(None, (names.TOPIC_PAYLOAD, names.TOPIC_REFERENCE))
    assert untokened.admit(names.TOPIC_PAYLOAD, theirs)           # the first source binds
    assert untokened.admit(names.TOPIC_REFERENCE, ours)           # each topic on its own
    assert not untokened.admit(names.TOPIC_PAYLOAD, ours)


def test_foreign_counts_are_status_keys():
    status = diagnostics.recorder_status(written=5, failed=False,
                                         foreign={names.TOPIC_PAYLOAD: 3})
    values = status.as_dict()
    assert values['foreign /crane/payload'] == '3' and values['foreign /crane/lambda1'] == '0'
    assert status.level == diagnostics.WARN
    assert diagnostics.recorder_status(written=5, failed=False).level == diagnostics.OK


def _flood(probe):
    """A foreign publisher on each token topic but the commands (2 ms period): fake states
    at x = 20 m, payloads, references and lambda1 = 99, 'intruder' or '' in frame_id."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from sensor_msgs.msg import JointState

    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT

    node = probe.node
    pubs = {t: node.create_publisher(ty, t, QOS_DEFAULT) for t, ty in (
        (names.TOPIC_JOINT_STATES, JointState), (names.TOPIC_SWING_STATES, JointState),
        (names.TOPIC_REFERENCE, JointState), (names.TOPIC_PAYLOAD, PointStamped),
        (names.TOPIC_LAMBDA1, Vector3Stamped))}
    sent = [0]

    def tick() -> None:
        k = sent[0]
        frame = FOREIGN_FRAMES[k % 2]
        stamp = k * 1_000_000 + 500_000
        msgs = {
            names.TOPIC_JOINT_STATES: make_joint_state(
                stamp, names.ACTUATED_JOINTS, [FAKE_X, 0.0, 0.0], [0.0] * 3, [0.0] * 3),
            names.TOPIC_SWING_STATES: make_joint_state(
                stamp, names.SWING_JOINTS, [0.5, 0.5, 0.0], [0.0] * 3),
            names.TOPIC_REFERENCE: make_joint_state(
                stamp, names.ACTUATED_JOINTS, [FAKE_X, 0.0, 0.0], [0.0] * 3),
        }
        for topic, msg in msgs.items():
            msg.header.frame_id = frame
            pubs[topic].publish(msg)
        point = PointStamped()
        point.header.stamp.nanosec, point.header.frame_id = stamp, frame
        point.point.x = FAKE_X
        pubs[names.TOPIC_PAYLOAD].publish(point)
        lam = Vector3Stamped()
        lam.header.stamp.nanosec, lam.header.frame_id = stamp, frame
        lam.vector.x = lam.vector.y = lam.vector.z = FAKE_LAMBDA
        pubs[names.TOPIC_LAMBDA1].publish(lam)
        sent[0] += 1
    node.create_timer(0.002, tick)
    return sent


def _diagnostics_maxima(probe) -> dict[tuple[str, str], int]:
    """The largest value of every ``foreign ...`` key per status name seen on /diagnostics."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import QoSProfile

    seen: dict[tuple[str, str], int] = {}

    def on(msg) -> None:
        for st in msg.status:
            for kv in st.values:
                if kv.key.startswith('foreign '):
                    key = (st.name, kv.key)
                    seen[key] = max(seen.get(key, 0), int(kv.value))
    probe.node.create_subscription(DiagnosticArray, names.TOPIC_DIAGNOSTICS, on,
                                   QoSProfile(depth=100))
    return seen


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _bag_frames(bag_dir) -> dict[str, list[tuple[str, bytes]]]:
    from mcap.reader import make_reader

    from crane_ros.contract.sources import frame_id_from_cdr

    out: dict[str, list[tuple[str, bytes]]] = {}
    with open(next(bag_dir.glob('*.mcap')), 'rb') as fh:
        for _schema, channel, message in make_reader(fh).iter_messages():
            out.setdefault(channel.topic, []).append(
                (frame_id_from_cdr(message.data) or '', message.data))
    return out


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.reliability(
    case='foreign publishers of states, payload, references and lambda1 (split layout)',
    behaviour='every consumer believes only the run token in header.frame_id (without one, '
              "each topic's first source): not applied, drawn, shown or recorded; counted "
              "per topic as foreign <topic> on each node's /diagnostics and in the "
              "recorder's closing lines",
    loss='nothing of the run')
def test_foreign_publishers_on_every_token_topic_are_counted_never_believed(tmp_path, rosenv):
    """paper 5.3 (afbhsmc, pulses), lock-step, 1.5 s, every node in its own process (every
    edge over DDS) while a foreign node publishes fake states (x = 20 m), swing states,
    payloads, references and lambda1 = 99 every 2 ms: the run ends cleanly, the bag holds
    only the run's messages on those topics (one frame_id, never a fake value), and every
    consumer (the live view too) reports its foreign counts on /diagnostics."""
    from crane_ros.contract.cdr import decode_joint_state

    out = tmp_path / 'runs'
    scenario = yaml.safe_load((ROOT / 'config' / 'scenarios' / 'paper_5_3_disturbed.yaml')
                              .read_text())
    pulse = {'joint': 'trolley_x', 'start': 1.0, 'width': 0.2, 'amplitude': 100.0}
    scenario.update(duration=1.5, setpoints=scenario['setpoints'][:1],   # one pulse in 1.5 s
                    disturbance={'pulses': [pulse]})
    (tmp_path / 'short.yaml').write_text(yaml.safe_dump(scenario))
    with GraphProbe(rosenv) as probe:
        seen = _diagnostics_maxima(probe)
        sent = _flood(probe)
        proc = subprocess.run(
            [sys.executable, '-m', 'crane_ros.cli.main', 'run', str(tmp_path / 'short.yaml'),
             '--mode', 'lockstep', '--no-analysis', '--join-domain',
             '--live', '--live-port', str(_free_port()),
             '--layout', 'plant;controller;fuzzy_tuner;disturbance;recorder;scene;live',
             '--out', str(out)],
            env=rosenv, capture_output=True, text=True, timeout=300)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 0, text[-3000:]
    assert sent[0] > 200
    run_dir = next(d for d in out.iterdir() if d.is_dir())
    bag = _bag_frames(run_dir / 'bag')
    token_topics = (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_PAYLOAD,
                    names.TOPIC_REFERENCE, names.TOPIC_LAMBDA1, names.TOPIC_EFFORT_COMMAND)
    frames = {f for t in token_topics for f, _ in bag.get(t, [])}
    assert len(frames) == 1 and re.fullmatch(r'crane-[0-9a-f]{16}', frames.pop()), frames
    assert 1400 <= len(bag[names.TOPIC_JOINT_STATES]) <= 1501
    xs = [decode_joint_state(d).position[0] for _, d in bag[names.TOPIC_JOINT_STATES]]
    refs = [decode_joint_state(d).position[0] for _, d in bag[names.TOPIC_REFERENCE]]
    assert all(math.isfinite(x) and x < 10.5 for x in xs + refs)     # never the fake 20 m
    assert len(bag[names.TOPIC_LAMBDA1]) > 1000 and len(bag[names.TOPIC_PAYLOAD]) > 100
    assert not any(b'\x00\x00\x00\x00\x00\xc0X@' in d for _, d in bag[names.TOPIC_LAMBDA1])
    # every consumer counted what it refused, per topic, on /diagnostics
    for status, topics in (
            ('crane_recorder: bag', token_topics[:5]),
            ('crane_controller: control', diagnostics.CONTROLLER_SOURCES),
            ('crane_fuzzy_tuner: lambda1', diagnostics.TUNER_SOURCES),
            ('crane_scene: scene', diagnostics.SCENE_SOURCES),
            ('crane_live: view', token_topics[:5])):
        for topic in topics:
            assert seen.get((status, f'foreign {topic}'), 0) > 0, (status, topic, seen)
    assert ('crane_disturbance: pulses', 'foreign /crane/joint_states') in seen, seen
    logs = run_dir / 'logs'
    rec_log = (logs / 'recorder.log').read_text(errors='replace')
    for topic in token_topics[:5]:
        assert re.search(rf'\d+ messages on {topic} from another source', rec_log), \
            rec_log[-2000:]
    plant_log = '\n'.join(p.read_text(errors='replace') for p in logs.glob('*plant*'))
    assert 'fault=None' in plant_log, plant_log[-2000:]
