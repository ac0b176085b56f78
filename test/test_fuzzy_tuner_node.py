"""Tests of ``crane_fuzzy_tuner``: the stamp join (unit) and the node as a real process."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
import re
import signal
import sys
import time

import pytest
from rosgraph import GraphProbe, wait_for
import yaml

from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner
from crane_ros.nodes.fuzzy_tuner_node import StampJoin, TunerNodeParams
from crane_ros.parameters.fields import ParameterError, to_dict

CONFIG = Path(__file__).resolve().parent.parent / 'config'
S = ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0))
R = ((0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


# ------------------------------------------------------------------------ unit: StampJoin
def test_join_either_order():
    j = StampJoin(8)
    assert j.add(0, 1, S) is None
    assert j.add(1, 1, R) == (S, R)
    assert j.add(1, 2, R) is None
    assert j.add(0, 2, S) == (S, R)
    assert j.unmatched == 0


def test_join_once_per_stamp():
    j = StampJoin(8)
    j.add(0, 5, S)
    assert j.add(1, 5, R) == (S, R)
    assert j.add(0, 5, S) is None  # repeated state: no second output
    assert j.add(1, 5, R) is None


def test_join_drops_older_unmatched():
    j = StampJoin(8)
    for k in (1, 2, 3):
        j.add(0, k, S)
    j.add(1, 2, R)  # matches 2; 1 can never match any more
    assert 1 not in j.pending[0] and 3 in j.pending[0]
    assert j.unmatched == 1


def test_join_bounded():
    j = StampJoin(4)
    for k in range(10):
        j.add(0, k, S)
    assert list(j.pending[0]) == [6, 7, 8, 9]
    assert j.unmatched == 6


def test_join_restart_when_stamps_go_back():
    j = StampJoin(8)
    j.add(0, 100, S)
    j.add(0, 101, S)
    assert j.add(0, 3, S) is None  # a new run from a lower stamp
    assert list(j.pending[0]) == [3]
    assert j.add(1, 3, R) == (S, R)


@pytest.mark.parametrize('field,value', [('max_pending', 0), ('warn_period', 0.0),
                                         ('warn_period', math.nan)])
def test_node_params_refused(field, value):
    with pytest.raises(ParameterError, match=field):
        TunerNodeParams(**{field: value})


def test_shipped_yaml_is_exactly_the_defaults():
    doc = yaml.safe_load((CONFIG / 'fuzzy_tuner.yaml').read_text())
    values = doc['crane_fuzzy_tuner']['ros__parameters']
    expected = {**to_dict(FuzzyParams()), **to_dict(TunerNodeParams())}
    del expected['lambda1']  # shared: /** section of config/gains_*.yaml
    assert set(values) == set(expected)
    for key, val in expected.items():
        assert values[key] == pytest.approx(val), key
    names_fuzzy = {f.name for f in dataclasses.fields(FuzzyParams)}
    assert not names_fuzzy & {f.name for f in dataclasses.fields(TunerNodeParams)}


# ------------------------------------------------------------------ integration: the node
LAMBDA1 = (0.1, 0.2, 0.03)
HANDSHAKE_NS = 1000 * 1_000_000_000


def _tuner_cmd(tmp_path, *params: str) -> list[str]:
    shared = tmp_path / 'shared.yaml'
    shared.write_text(yaml.safe_dump({'/**': {'ros__parameters': {'lambda1': list(LAMBDA1)}}}))
    return [sys.executable, '-m', 'crane_ros.nodes.fuzzy_tuner_node', '--ros-args',
            '--params-file', str(CONFIG / 'fuzzy_tuner.yaml'), '--params-file', str(shared),
            *[a for p in params for a in ('-p', p)]]


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _case(k: int):
    """State and reference of step k: errors sweep the rule base, k = 0 has zero error."""
    s = 0.0 if k == 0 else math.sin(0.37 * k)
    pos = (5.0 + 2.0 * s, -1.0 + 1.5 * math.cos(0.21 * k) * (k > 0), 10.0 - 4.0 * s)
    vel = (0.8 * math.cos(0.5 * k) * (k > 0), -0.6 * s, 2.0 * s)
    ref = ((5.0, -1.0, 10.0), (0.0, 0.0, 0.0))
    return (pos, vel), ref


@pytest.mark.integration
def test_node_joins_by_stamp_and_publishes_lambda1(rosenv, procs, tmp_path):
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_DEFAULT

    n = 40
    bad = {7: 'nan', 13: 'short', 21: 'names', 30: 'inf_ref'}
    expected_stamps = {k * 1_000_000 for k in range(n) if k not in bad}
    tuner = FuzzyTuner(FuzzyParams(lambda1=LAMBDA1))

    with GraphProbe(rosenv) as probe:
        out = probe.collect(Vector3Stamped, names.TOPIC_LAMBDA1)
        spub = probe.node.create_publisher(JointState, names.TOPIC_JOINT_STATES, QOS_DEFAULT)
        rpub = probe.node.create_publisher(JointState, names.TOPIC_REFERENCE, QOS_DEFAULT)
        proc = procs.start(_tuner_cmd(tmp_path), rosenv, 'tuner')
        assert wait_for(lambda: spub.get_subscription_count() > 0
                        and rpub.get_subscription_count() > 0
                        and probe.node.count_publishers(names.TOPIC_LAMBDA1) > 0, 15.0), \
            proc.output()[-2000:]
        # Handshake: discovery is matched on both ends once a lambda1 comes back. Stamps from
        # 1000 s on; the run below starts again at 0, which the tuner treats as a new run.
        for i in range(100):
            stamp = HANDSHAKE_NS + i * 1_000_000
            spub.publish(make_joint_state(stamp, names.ACTUATED_JOINTS, *_case(0)[0]))
            rpub.publish(make_joint_state(stamp, names.ACTUATED_JOINTS, *_case(0)[1]))
            if wait_for(lambda: len(out) > 0, 0.1):
                break
        assert out, proc.output()[-2000:]
        for k in range(n):
            (pos, vel), (rp, rv) = _case(k)
            stamp = k * 1_000_000
            state = make_joint_state(stamp, names.ACTUATED_JOINTS, pos, vel, (0.0, 0.0, 0.0))
            ref = make_joint_state(stamp, names.ACTUATED_JOINTS, rp, rv)
            if bad.get(k) == 'nan':
                state.position[1] = math.nan
            elif bad.get(k) == 'short':
                state.velocity = [0.0, 0.0]
            elif bad.get(k) == 'names':
                state.name = ['trolley_x', 'bridge_y', 'hoist']
            elif bad.get(k) == 'inf_ref':
                ref.velocity[2] = math.inf
            # The controller publishes the reference after the state; swap sometimes anyway.
            first, second = ((ref, rpub), (state, spub)) if k % 5 == 3 else \
                ((state, spub), (ref, rpub))
            first[1].publish(first[0])
            second[1].publish(second[0])
            time.sleep(0.003)
        # A last good state after the run: the tuner answers in order, so once its answer is
        # here nothing of the run is still to come.
        last = n * 1_000_000
        (pos, vel), (rp, rv) = _case(0)
        spub.publish(make_joint_state(last, names.ACTUATED_JOINTS, pos, vel, (0.0, 0.0, 0.0)))
        rpub.publish(make_joint_state(last, names.ACTUATED_JOINTS, rp, rv))
        assert wait_for(lambda: any(_stamp_ns(m) == last for m in list(out)), 10.0), \
            proc.output()[-2000:]
        got = [m for m in list(out) if _stamp_ns(m) < last]

    assert len(got) == len(expected_stamps)
    assert [_stamp_ns(m) for m in got] == sorted(expected_stamps)  # in order, one per state
    for m in got:
        k = _stamp_ns(m) // 1_000_000
        (pos, vel), (rp, rv) = _case(k)
        want = tuner.step_from_states(pos, vel, rp, rv)
        vec = (m.vector.x, m.vector.y, m.vector.z)
        assert all(math.isfinite(v) and v > 0 for v in vec)
        assert vec == pytest.approx(want, rel=1e-12)
    assert (got[0].vector.x, got[0].vector.y, got[0].vector.z) == pytest.approx(LAMBDA1)
    assert len({round(m.vector.x, 9) for m in got}) > 5  # it does tune

    proc.signal(signal.SIGINT)
    assert proc.wait(10.0) == 0
    log = proc.output()
    m = re.search(r'published=(\d+) rejected_states=3 rejected_references=1', log)
    assert m and int(m.group(1)) >= 36 + 1, log[-2000:]
    assert 'state ignored' in log and 'reference ignored' in log


@pytest.mark.slow
@pytest.mark.integration
def test_node_refuses_bad_parameters(rosenv, procs, tmp_path):
    proc = procs.start(_tuner_cmd(tmp_path, 'output_centres:=[0.0,1.0,2.0]'), rosenv, 'bad')
    assert proc.wait(15.0) == 2
    assert 'output_centres' in proc.output()
