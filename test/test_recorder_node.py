"""Integration: crane_recorder records real topics from a real publisher process."""

from __future__ import annotations

from pathlib import Path
import pickle
import signal
import sys

import pytest
from rosgraph import wait_for
import yaml

from crane_ros.contract import names

HERE = Path(__file__).resolve().parent

pytestmark = pytest.mark.integration


def recorder_cmd(bag: Path, *params: str) -> list[str]:
    return [sys.executable, '-m', 'crane_ros.nodes.recorder_node', '--ros-args',
            '-p', f'bag_path:={bag}', *[x for p in params for x in ('-p', p)]]


def publisher_cmd(*args: str) -> list[str]:
    return [sys.executable, str(HERE / 'bag_publisher.py'), *args]


def _flushed_messages(bag: Path) -> int:
    """Messages in the flushed chunks of the recording being written in ``bag``."""
    from crane_ros.bag.scan import McapScan
    files = list(bag.glob('*.mcap'))
    if not files:
        return 0
    try:
        return sum(1 for _ in McapScan(files[0], tolerant=True).messages())
    except Exception:   # not even the header written yet
        return 0


def _wait_output(proc, text: str, timeout: float) -> bool:
    return wait_for(lambda: text in proc.output() or proc.popen.poll() is not None, timeout) \
        and text in proc.output()


def _record(procs, rosenv, bag: Path, pub_args: list[str], rec_params: tuple[str, ...] = ()):
    rec = procs.start(recorder_cmd(bag, *rec_params), rosenv, 'recorder')
    assert _wait_output(rec, 'recording', 20), rec.output()
    dump = bag.parent / f'{bag.name}.sent.pickle'
    pub = procs.start(publisher_cmd(*pub_args, '--dump', str(dump)), rosenv, 'publisher')
    assert pub.wait(60) == 0, pub.output()
    with open(dump, 'rb') as f:
        sent = pickle.load(f)
    return rec, sent


def wire(data: bytes) -> bytes:
    """What a subscriber receives for published CDR bytes: DDS pads payloads to 4 bytes."""
    return data + b'\0' * (-len(data) % 4)


def _by_topic_mcap(mcap: Path) -> dict[str, list[tuple[bytes, object, int, int]]]:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    out: dict[str, list] = {}
    with open(mcap, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            out.setdefault(channel.topic, []).append(
                (message.data, decoded, message.log_time, message.publish_time))
        summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    return out


def _is_recorder_status(data: bytes) -> bool:
    from crane_ros.contract.diagnostics import decode_diagnostic_array
    return any(s.name == 'crane_recorder: bag' for s in decode_diagnostic_array(data)[1])


@pytest.mark.slow
@pytest.mark.parametrize('compression,sim_time', [('zstd', False), ('none', True)])
def test_round_trip_all_topics(procs, rosenv, tmp_path, compression, sim_time):
    bag = tmp_path / 'bag'
    count = 200
    run_info = tmp_path / 'run_info.yaml'
    run_info.write_text(yaml.safe_dump({'scenario': {'name': 'unit'}, 'params': {'a': 1}}))
    # depth 1000: publishers that can resend, so that CPU contention cannot drop samples
    rec, sent = _record(procs, rosenv, bag, ['--count', str(count), '--rate', '500',
                                             '--depth', '1000'],
                        (f'compression:={compression}', f'run_info_file:={run_info}',
                         f'use_sim_time:={str(sim_time).lower()}'))
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()

    mcap = bag / 'bag_0.mcap'
    got = _by_topic_mcap(mcap)
    for topic in names.ALL_TOPICS:
        want = [wire(d) for d in sent[topic]]
        have = [d for d, _, _, _ in got.get(topic, [])]
        if topic == names.TOPIC_DIAGNOSTICS:    # the recorder's own status is recorded too
            own = [d for d in have if _is_recorder_status(d)]
            assert own, 'the recorder publishes its status on /diagnostics'
            have = [d for d in have if d not in own]
        if topic in names.LATCHED_TOPICS:
            # TRANSIENT_LOCAL depth 1 may coalesce on late join; the last one is always there.
            assert have and have[-1] == want[-1] and all(h in want for h in have)
            assert have == sorted(have, key=want.index)
        else:
            assert len(have) == len(want), topic
            assert have == want, topic
    # decoded content, publish time = header stamp, log time = receive time (non-decreasing)
    js = got[names.TOPIC_JOINT_STATES]
    assert list(js[5][1].name) == list(names.ACTUATED_JOINTS)
    assert js[5][1].position[1] == pytest.approx(0.005 + 1)
    assert [pt for _, _, _, pt in js] == [k * 1_000_000 for k in range(count)]
    logs = [lt for t in got.values() for _, _, lt, _ in t]
    assert min(logs) > 1_600_000_000 * 10**9
    from crane_ros.bag.reader import read_raw
    file_order = [m.log_time for m in read_raw(bag)]
    assert file_order == sorted(file_order)
    fault_pt = [(lt, pt) for _, _, lt, pt in got[names.TOPIC_FAULT]]
    assert all(lt == pt for lt, pt in fault_pt)

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    assert counts == {t: len(got.get(t, [])) for t in names.ALL_TOPICS}
    assert meta['message_count'] == sum(counts.values())

    # independent reader 2: rosbags
    from rosbags.highlevel import AnyReader
    seen: dict[str, int] = {}
    with AnyReader([bag]) as reader:
        for con, _, raw in reader.messages():
            msg = reader.deserialize(raw, con.msgtype)
            seen[con.topic] = seen.get(con.topic, 0) + 1
            if con.topic == names.TOPIC_SURFACES:
                assert [d.label for d in msg.layout.dim] == ['surface', 'axis']
    assert seen == {t: c for t, c in counts.items() if c}

    # run info embedded
    from crane_ros.bag import bag_info
    info = bag_info(bag)
    assert info.run_info['scenario'] == {'name': 'unit'}
    assert info.run_info['crane_ros_version']
    assert info.run_info['recorder']['compression'] == compression


def test_refuses_existing_bag(procs, rosenv, tmp_path):
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('x: 1\n')
    rec = procs.start(recorder_cmd(bag), rosenv, 'recorder')
    assert rec.wait(20) == 2
    assert 'bag_path' in rec.output() and 'Traceback' not in rec.output()
    assert (bag / 'metadata.yaml').read_text() == 'x: 1\n'


def test_bad_parameter_is_refused(procs, rosenv, tmp_path):
    rec = procs.start(recorder_cmd(tmp_path / 'b', 'compression:=gzip'), rosenv, 'recorder')
    assert rec.wait(20) == 2
    assert 'compression' in rec.output() and 'Traceback' not in rec.output()
    assert not (tmp_path / 'b').exists()


@pytest.mark.slow
def test_sigkill_then_reindex(procs, rosenv, tmp_path):
    import time

    from crane_ros.bag.reader import read_bag, read_raw
    from crane_ros.bag.reindex import reindex

    bag = tmp_path / 'killed'
    dump = tmp_path / 'sent.pickle'
    topics = [names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND]
    rec = procs.start(recorder_cmd(bag, 'flush_interval:=0.25', 'compression:=lz4'),
                      rosenv, 'recorder')
    assert _wait_output(rec, 'recording', 20), rec.output()
    pub = procs.start(publisher_cmd('--count', '6000', '--rate', '1000', '--depth', '1000',
                                    '--topics', *topics,
                                    '--dump', str(dump), '--linger', '0'),
                      rosenv, 'publisher')
    assert _wait_output(pub, 'START', 30), pub.output()
    # kill mid-publication, once flushed chunks hold a second of both topics
    assert wait_for(lambda: _flushed_messages(bag) >= 2000 or pub.popen.poll() is not None,
                    60), pub.output()
    assert pub.popen.poll() is None, 'the publisher finished before the kill'
    kill_ns = time.time_ns()
    rec.signal(signal.SIGKILL)
    rec.wait(10)
    assert not (bag / 'metadata.yaml').exists()
    with pytest.raises(Exception, match='reindex'):
        list(read_raw(bag))
    mcap = next(bag.glob('*.mcap'))
    killed = mcap.read_bytes()
    report = reindex(bag)
    assert report.message_count > 0 and not report.was_complete and report.full
    assert mcap.read_bytes() == killed and not (bag / 'metadata.yaml').exists()
    assert pub.wait(30) == 0
    with open(dump, 'rb') as f:
        sent = pickle.load(f)
    fixed = report.out
    assert fixed == tmp_path / 'killed.reindexed'
    raws = list(read_raw(fixed))
    for topic in topics:
        have = [r.data for r in raws if r.topic == topic]
        assert have and have == [wire(d) for d in sent[topic][:len(have)]]
    last_log = max(r.log_time for r in raws)
    assert kill_ns - last_log <= 1_000_000_000
    assert (len(read_bag(fixed)[names.TOPIC_JOINT_STATES])
            == report.counts[names.TOPIC_JOINT_STATES])


@pytest.mark.slow
def test_stalled_recorder_loses_nothing_with_deep_publisher_history(procs, rosenv, tmp_path):
    """A 0.3 s stall (SIGSTOP) of the recorder at 1 kHz: nothing lost when the publishers keep
    ``QOS_PUBLISH_DEEP`` (depth 1000); with the contract's depth 10 samples are lost."""
    import time

    from crane_ros.bag.reader import read_raw

    bag = tmp_path / 'stall'
    dump = tmp_path / 'sent.pickle'
    rec = procs.start(recorder_cmd(bag), rosenv, 'recorder')
    assert _wait_output(rec, 'recording', 20), rec.output()
    topics = [names.TOPIC_JOINT_STATES, names.TOPIC_CLOCK]
    pub = procs.start(publisher_cmd('--count', '2000', '--rate', '1000', '--depth', '1000',
                                    '--topics', *topics, '--dump', str(dump)),
                      rosenv, 'publisher')
    assert _wait_output(pub, 'START', 30), pub.output()
    time.sleep(0.5)
    rec.signal(signal.SIGSTOP)
    time.sleep(0.3)
    rec.signal(signal.SIGCONT)
    assert pub.wait(60) == 0, pub.output()
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()
    with open(dump, 'rb') as f:
        sent = pickle.load(f)
    for topic in topics:
        assert [m.data for m in read_raw(bag, [topic])] == [wire(d) for d in sent[topic]]


_MATCH_PROBE = r"""
import json, os, sys, time
import rclpy
from geometry_msgs.msg import Vector3Stamped
from rclpy.duration import Duration
from crane_ros.contract.cdr import vector3_stamped

rclpy.init(domain_id=int(os.environ['ROS_DOMAIN_ID']))
node = rclpy.create_node('match_probe')
states, lam = '/crane/joint_states', '/crane/lambda1'
publish = sys.argv[1] == 'publish'

def until(pred, timeout):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False

out = {'lambda1_sub_seen': until(lambda: node.count_subscribers(lam) == 1, 30)}
t0 = time.monotonic()
# the state subscription stays back while nothing publishes lambda1 (1.5 s)
out['states_early'] = until(lambda: node.count_subscribers(states) > 0, 1.5)
if publish:
    pub = node.create_publisher(Vector3Stamped, lam, 10)
out['states_seen'] = until(lambda: node.count_subscribers(states) > 0, 30)
out['after_s'] = time.monotonic() - t0
if publish:
    # at once: the recorder matched this publisher before it subscribed to the states
    pub.publish(vector3_stamped(123_000_000, (1.0, 2.0, 3.0)))
    out['acked'] = pub.wait_for_all_acked(Duration(seconds=30))  # the recorder has it
print(json.dumps(out), flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.slow
@pytest.mark.parametrize('publish', [True, False])
def test_the_state_subscription_waits_for_the_expected_publishers(procs, rosenv, tmp_path,
                                                                  publish):
    """``expected_publishers``: the recorder subscribes to the joint states (which lets a
    plant start) only once its lambda1 subscription matched a publisher: a message that
    publisher writes the moment the state subscription appears is in the bag. With no
    publisher, it subscribes after ``match_timeout`` and names what did not match."""
    import json
    import subprocess
    bag = tmp_path / 'bag'
    rec = procs.start(recorder_cmd(
        bag, "topics:=['/crane/joint_states','/crane/lambda1']",
        "expected_publishers:=['/crane/lambda1=1']",
        f'match_timeout:={30.0 if publish else 4.0}'), rosenv, 'recorder')
    res = subprocess.run([sys.executable, '-c', _MATCH_PROBE,
                          'publish' if publish else 'none'],
                         env=rosenv, capture_output=True, text=True, timeout=90)
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out['lambda1_sub_seen'] and out['states_seen'], (out, rec.output())
    rec.signal(signal.SIGINT)
    assert rec.wait(30) == 0, rec.output()
    if publish:
        assert not out['states_early'], ('the state subscription did not wait', rec.output())
        assert out['acked'], ('the recorder did not acknowledge lambda1', rec.output())
        assert 'expected publishers of the other topics matched' in rec.output()
        got = _by_topic_mcap(next(bag.glob('*.mcap'))).get('/crane/lambda1', [])
        assert [m[3] for m in got] == [123_000_000], got
    else:
        assert '/crane/lambda1 (0 of 1)' in rec.output(), rec.output()
