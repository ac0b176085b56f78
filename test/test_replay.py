"""Integration: a bag replayed with crane-sil replay and re-recorded holds the same messages."""

from __future__ import annotations

import re
import signal
import sys

from bag_synth import write_synthetic_bag
import pytest
from rosgraph import wait_for

from crane_ros.bag.reader import bag_info, read_raw
from crane_ros.contract import names

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_replay_then_rerecord(procs, rosenv, tmp_path):
    src = tmp_path / 'src'
    write_synthetic_bag(src, 0.5, compression='lz4')
    out = tmp_path / 'again'
    rec = procs.start([sys.executable, '-m', 'crane_ros.nodes.recorder_node', '--ros-args',
                       '-p', f'bag_path:={out}'], rosenv, 'recorder')
    assert wait_for(lambda: 'recording' in rec.output(), 20), rec.output()
    play = procs.start([sys.executable, '-m', 'crane_ros.cli.main', 'replay', str(src),
                        '--wait-subscribers', '15'], rosenv, 'replay')
    assert play.wait(60) == 0, play.output()
    n = sum(bag_info(src).counts.values())
    assert f'published {n} messages' in play.output()
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()

    def by_topic(bag):
        out: dict[str, list[bytes]] = {}
        for m in read_raw(bag):
            out.setdefault(m.topic, []).append(m.data)
        return out

    want, got = by_topic(src), by_topic(out)
    # the recorder records its own health too (crane_recorder: bag on /diagnostics)
    own_health = got.pop('/diagnostics', [])
    assert own_health and '/diagnostics' not in want
    assert set(got) == set(want)
    for topic in want:
        assert len(got[topic]) == len(want[topic]), topic
        assert got[topic] == want[topic], topic
    # recorded timing is kept (rate 1): the replay's pass lasts the recorded span (load can
    # only lengthen it). The re-recorded log times are the recorder's receive times, which a
    # loaded recorder may bunch up, so they are checked loosely: not one burst.
    took = re.search(r'pass took ([0-9.]+) s for ([0-9.]+) s recorded', play.output())
    assert took, play.output()
    assert float(took[1]) >= 0.99 * float(took[2]) and float(took[2]) >= 0.49
    assert bag_info(out).duration_ns * 1e-9 >= 0.25 * bag_info(src).duration_ns * 1e-9


def test_replay_uses_recorded_qos(tmp_path):
    from rclpy.qos import DurabilityPolicy

    from crane_ros.bag.metadata import qos_from_yaml
    from crane_ros.nodes.replay import _rclpy_qos

    src = tmp_path / 'src'
    write_synthetic_bag(src, 0.01)
    qos = {t['topic_metadata']['name']: t['topic_metadata']['offered_qos_profiles']
           for t in bag_info(src).metadata['topics_with_message_count']}
    sp = _rclpy_qos(qos_from_yaml(qos[names.TOPIC_SETPOINT]))
    assert sp.durability == DurabilityPolicy.TRANSIENT_LOCAL and sp.depth == 1
    js = _rclpy_qos(qos_from_yaml(qos[names.TOPIC_JOINT_STATES]))
    assert js.durability == DurabilityPolicy.VOLATILE and js.depth >= 10


def test_replay_topic_filter_and_errors(procs, rosenv, tmp_path):
    src = tmp_path / 'src'
    write_synthetic_bag(src, 0.05)
    play = procs.start([sys.executable, '-m', 'crane_ros.cli.main', 'replay', str(src),
                        '--rate', '0', '--topics', names.TOPIC_CLOCK], rosenv, 'replay')
    assert play.wait(60) == 0, play.output()
    assert 'published 50 messages' in play.output()
    bad = procs.start([sys.executable, '-m', 'crane_ros.cli.main', 'replay', str(src),
                       '--topics', '/nope'], rosenv, 'bad')
    assert bad.wait(60) == 2                 # a bad option: refused input
    assert 'not in the bag' in bad.output() and 'Traceback' not in bad.output()
