"""Integration tests of ``crane_controller`` with a real ``crane_plant`` in lock-step."""

from __future__ import annotations

import math
import sys

import pytest
from rosgraph import GraphProbe, wait_for

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MS = 1_000_000


def _stamp_ns(msg) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


def _graph_cmd(nodes, *params: str, gain_set: str = 'tuned', subscribers: int = 2) -> list[str]:
    """``crane_graph`` in lock-step; the plant starts once ``subscribers`` (the controller, the
    tuner, the probe) subscribe to the joint states, so the probe sees every step."""
    from crane_ros.runconfig.paths import config_file
    files = [config_file('crane.yaml'), config_file('controller.yaml'),
             config_file(f'gains_{gain_set}.yaml')]
    if 'fuzzy_tuner' in nodes:
        files.append(config_file('fuzzy_tuner.yaml'))
    args = [sys.executable, '-m', 'crane_ros.nodes.container', *nodes, '--ros-args']
    for f in files:
        args += ['--params-file', str(f)]
    # plant values go to the crane_plant section (a node section wins over a global -p)
    for p in ('crane_plant:mode:=lockstep', 'use_sim_time:=true',
              f'crane_plant:min_subscribers:={subscribers}',
              'crane_plant:initial_state:=[0.0,0.0,0.0,0.0,0.0,0.01]', *params):
        args += ['-p', p]
    return args


def _setpoint(names_, positions, stamp_ns=0):
    from crane_ros.nodes.messages import make_joint_state
    return make_joint_state(stamp_ns, names_, position=positions)


#: stamp of the refused setpoint that shows the fault edge is matched [ns]
WARM_UP_STAMP = 999


@pytest.fixture(scope='module')
def step_run(tmp_path_factory):
    """One lock-step run of the 5.1 step (12 s graph time) with bad setpoints first."""
    from rclpy.qos import QoSProfile
    from rosgraph import Proc, ros_env
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, String

    from crane_ros.contract import names
    from crane_ros.nodes.qos import QOS_SETPOINT

    tmp = tmp_path_factory.mktemp('ctl')
    env = ros_env(tmp)
    with GraphProbe(env) as probe:
        node = probe.node
        sp = node.create_publisher(JointState, names.TOPIC_SETPOINT, QOS_SETPOINT)
        swings = probe.collect(JointState, names.TOPIC_SWING_STATES)
        cmds = probe.collect(JointState, names.TOPIC_EFFORT_COMMAND)
        refs = probe.collect(JointState, names.TOPIC_REFERENCE)
        surf = probe.collect(Float64MultiArray, names.TOPIC_SURFACES)
        faults = probe.collect(String, names.TOPIC_FAULT)
        targets = probe.collect(JointState, names.TOPIC_TARGET,
                                QoSProfile(depth=100, durability=QOS_SETPOINT.durability))
        graph = Proc(_graph_cmd(['plant', 'controller']), env, tmp / 'graph.log')
        try:
            assert wait_for(lambda: sp.get_subscription_count() > 0, 30.0), graph.output()
            # The fault edge (controller -> probe) matched on both sides first: a refused
            # warm-up setpoint comes back on /crane/fault (a volatile reader that matches
            # late gets nothing: with two busy loops the first refusal was lost once).
            def warm_up() -> bool:
                sp.publish(_setpoint(['swing_x'], [1.0], WARM_UP_STAMP))
                return wait_for(lambda: any(f'(stamp {WARM_UP_STAMP} ns)' in m.data
                                            for m in faults), 1.0)
            assert any(warm_up() for _ in range(30)), graph.output()[-3000:]
            base = graph.output().count('setpoint rejected')
            # invalid setpoints (one at a time: depth 1): each is rejected, nothing moves
            bad = [(['trolley_x'], [math.nan]), (['swing_x'], [1.0]), (['bridge_y'], [1e6]),
                   (['trolley_x', 'bridge_y'], [1.0])]
            for i, (n, v) in enumerate(bad):
                sp.publish(_setpoint(n, v, 1000 + i))
                assert wait_for(lambda i=i: graph.output().count('setpoint rejected') > base + i,
                                20.0), \
                    graph.output()[-3000:]
            # The valid setpoint applies from a future stamp, accepted before the plant takes
            # its first step (it waits for the probe's joint-state subscription, made only
            # once the answer is in): deterministic however far the probe lags the graph.
            t_sp = 2000 * MS
            sp.publish(_setpoint(list(names.ACTUATED_JOINTS), [10.0, 10.0, 15.0], t_sp))
            assert wait_for(lambda: any(_stamp_ns(m) == t_sp for m in targets), 20.0), \
                graph.output()[-3000:]
            assert not swings, 'the plant stepped before the probe subscribed to its states'
            joints = probe.collect(JointState, names.TOPIC_JOINT_STATES)
            done = wait_for(lambda: (joints and _stamp_ns(joints[-1]) >= t_sp + 16_000 * MS)
                            or _failures(faults), 240.0)
            assert done, graph.output()[-3000:]
        finally:
            graph.stop()
        yield {'joints': list(joints), 'swings': list(swings), 'cmds': list(cmds),
               'refs': list(refs), 'surf': list(surf), 'faults': list(faults),
               'log': graph.log_path.read_text(errors='replace'), 't_sp': t_sp,
               'targets': list(targets)}


def _failures(faults) -> list[str]:
    """Faults other than the answers to refused setpoints."""
    return [m.data for m in faults if 'setpoint_rejected' not in m.data]


def test_step_converges_in_the_real_graph(step_run):
    assert not _failures(step_run['faults'])
    t_sp = step_run['t_sp']
    joints = {_stamp_ns(m): m for m in step_run['joints']}
    swings = {_stamp_ns(m): m for m in step_run['swings']}
    late = [k for k in joints if k >= t_sp + 10_000 * MS and k in swings]
    assert len(late) > 100
    for k in late:
        pos = joints[k].position
        assert abs(pos[0] - 10.0) <= 0.2 and abs(pos[1] - 10.0) <= 0.2
        assert abs(pos[2] - 15.0) <= 0.3
    # Residual swing over a fixed window (the graph may be stopped anywhere after
    # t_sp + 16 s; lock-step is deterministic, so the check does not depend on when; the
    # pure closed loop gives an envelope of 0.15 deg there, 0.50 deg one second earlier).
    window = sorted(k for k in swings if t_sp + 15_000 * MS <= k <= t_sp + 16_000 * MS)
    # the probe in this process may drop samples on a loaded machine; the envelope needs the
    # window covered (the swing period is about 6 s), not every sample
    assert len(window) >= 20, len(window)
    gaps = [b - a for a, b in zip([t_sp + 15_000 * MS, *window], [*window, t_sp + 16_000 * MS])]
    assert max(gaps) <= 100 * MS, max(gaps) / MS
    assert max(abs(v) for k in window for v in swings[k].position[:2]) < math.radians(0.5)
    assert max(abs(swings[k].position[2]) for k in window) < 1e-3


def test_real_graph_reproduces_the_pure_closed_loop(step_run):
    """Lock-step with a future-stamped setpoint is deterministic: same states as simulate()."""
    import numpy as np

    from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

    t_sp = step_run['t_sp']
    t_end = (t_sp + 12_000 * MS) * 1e-9
    res = simulate(make_controller('bhsmc'), paper_initial_state(), t_end,
                   setpoints=[(t_sp * 1e-9, {0: 10.0, 1: 10.0, 2: 15.0})])
    joints = {_stamp_ns(m): m for m in step_run['joints']}
    swings = {_stamp_ns(m): m for m in step_run['swings']}
    checked = 0
    for k in range(0, len(res.t), 50):
        stamp = k * MS
        if stamp in joints and stamp in swings:
            graph_x = list(joints[stamp].position) + list(swings[stamp].position)
            np.testing.assert_allclose(graph_x, res.x[k, :6], rtol=0, atol=1e-9)
            checked += 1
    assert checked > 10


def test_commands_answer_states_with_their_stamps_and_limits(step_run):
    cmds = step_run['cmds']
    assert cmds, step_run['log'][-2000:]
    # (the probe may drop messages under load: compare sets, not sequences)
    stamps = [_stamp_ns(m) for m in cmds]
    assert stamps == sorted(stamps) and len(set(stamps)) == len(stamps)
    assert all(s % MS == 0 for s in stamps)
    state_stamps = {_stamp_ns(m) for m in step_run['joints']}
    assert len(set(stamps) & state_stamps) > 0.5 * len(stamps)
    assert all(list(m.name) == ['trolley_x', 'bridge_y', 'drum_psi'] for m in cmds[:10])
    lim = (10e3, 15e3, 30e3)
    assert all(abs(v) <= lim[i] + 1e-6 for m in cmds for i, v in enumerate(m.effort))
    refs = step_run['refs']
    assert len({_stamp_ns(m) for m in refs} & set(stamps)) > 0.5 * len(refs)
    assert list(refs[-1].position) == pytest.approx([10.0, 10.0, 15.0])


def test_rejected_setpoints_are_logged_with_reasons(step_run):
    log = step_run['log']
    for reason in ('non-finite', 'unknown joint names', 'outside the workspace', 'positions'):
        assert reason in log, reason
    # ... and answered on /crane/fault, each naming the stamp of the setpoint it refuses
    rejected = [m.data for m in step_run['faults'] if 'setpoint_rejected' in m.data
                and f'(stamp {WARM_UP_STAMP} ns)' not in m.data]
    assert len(rejected) == 4, rejected
    for i, (text, reason) in enumerate(zip(rejected, ('non-finite', 'unknown joint names',
                                                      'outside the workspace', 'positions'))):
        assert text.startswith('crane_controller: setpoint_rejected: ') and reason in text
        assert text.endswith(f'(stamp {1000 + i} ns)'), text
    # the reference held the first state until the valid setpoint applied: x, y exactly; the
    # drum moves only by what the cable's stretch settling from the initial delta (1 cm) to
    # the static m_c g / rho asks of it (at most |static - 1 cm| / r), not towards 15 rad
    from crane_ros.plant.model import CraneParams
    p = CraneParams()
    bound = abs(p.m_c * p.g / p.rho - 0.01) / p.r
    before = [m for m in step_run['refs'] if _stamp_ns(m) < step_run['t_sp']]
    assert before and all(list(m.position[:2]) == [0.0, 0.0] for m in before)
    assert all(abs(m.position[2]) <= bound for m in before), \
        (max(abs(m.position[2]) for m in before), bound)


def test_accepted_setpoints_are_answered_on_the_target_topic(step_run):
    from crane_ros.contract import names
    targets = step_run['targets']
    assert targets, step_run['log'][-2000:]
    assert all(list(m.name) == list(names.ACTUATED_JOINTS) for m in targets)
    # the valid setpoint, answered before the first state and stamped with its stamp; the
    # first state then publishes no held target (a full one was answered); the refused ones
    # are never answered here
    assert [list(m.position) for m in targets] == [[10.0, 10.0, 15.0]]
    assert _stamp_ns(targets[-1]) == step_run['t_sp']
    assert not any(1000 <= _stamp_ns(m) < 1004 for m in targets)


def test_surfaces_layout(step_run):
    msg = step_run['surf'][-1]
    assert [d.label for d in msg.layout.dim] == ['surface', 'axis']
    assert [d.size for d in msg.layout.dim] == [3, 3]
    assert len(msg.data) == 9 and all(math.isfinite(v) for v in msg.data)


def test_paper_gains_fault_explicitly(rosenv, procs):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from crane_ros.contract import names
    from crane_ros.nodes.qos import QOS_SETPOINT

    with GraphProbe(rosenv) as probe:
        sp = probe.node.create_publisher(JointState, names.TOPIC_SETPOINT, QOS_SETPOINT)
        sp.publish(_setpoint(list(names.ACTUATED_JOINTS), [10.0, 10.0, 15.0]))
        faults = probe.collect(String, names.TOPIC_FAULT)
        graph = procs.start(_graph_cmd(['plant', 'controller'],
                                       'crane_controller:trajectory:=step', gain_set='paper'),
                            rosenv, 'graph')
        assert probe.collect_states_once_matched(faults) is not None, graph.output()[-3000:]
        assert wait_for(lambda: any('crane_controller: diverged' in m.data for m in faults),
                        60.0), graph.output()[-3000:]
    assert 'nan' not in ' '.join(m.data for m in faults).lower().replace('non_finite', '')


def test_afbhsmc_runs_with_the_tuner(rosenv, procs):
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from crane_ros.contract import names
    from crane_ros.nodes.qos import QOS_SETPOINT

    with GraphProbe(rosenv) as probe:
        sp = probe.node.create_publisher(JointState, names.TOPIC_SETPOINT, QOS_SETPOINT)
        sp.publish(_setpoint(['trolley_x'], [2.0]))
        cmds = probe.collect(JointState, names.TOPIC_EFFORT_COMMAND)
        lam = probe.collect(Vector3Stamped, names.TOPIC_LAMBDA1)
        faults = probe.collect(String, names.TOPIC_FAULT)
        graph = procs.start(_graph_cmd(['plant', 'controller', 'fuzzy_tuner'],
                                       'crane_controller:controller_type:=afbhsmc',
                                       subscribers=3), rosenv, 'graph')
        # the plant starts on the probe's state subscription: made once its readers matched
        assert probe.collect_states_once_matched(cmds, lam, faults) is not None, \
            graph.output()[-3000:]
        assert wait_for(lambda: len(cmds) >= 2000 and len(lam) >= 1000, 120.0), \
            graph.output()[-3000:]
        graph.stop()
    assert not faults, [m.data for m in faults]
    assert _stamp_ns(cmds[0]) == 0
    assert all(math.isfinite(v) for m in lam for v in (m.vector.x, m.vector.y, m.vector.z))
    # lambda1 arrived in time for (nearly) every step: few or no nominal fallbacks
    out = graph.log_path.read_text(errors='replace')
    assert 'nominal_fallbacks=' in out
    fallbacks = int(out.split('nominal_fallbacks=')[1].split()[0])
    assert fallbacks < 50, out[-2000:]
    print(f'afbhsmc: {len(cmds)} commands, {fallbacks} nominal fallbacks')


def test_afbhsmc_without_tuner_falls_back_to_nominal_and_says_so(rosenv, procs):
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names

    with GraphProbe(rosenv) as probe:
        cmds = probe.collect(JointState, names.TOPIC_EFFORT_COMMAND)
        graph = procs.start(_graph_cmd(['plant', 'controller'],
                                       'crane_controller:controller_type:=afbhsmc',
                                       'crane_controller:lambda1_timeout:=0.02'),
                            rosenv, 'graph')
        # the first command (stamp 0) was lost once in CI: the command reader matched after
        # it; the plant now starts only once it matched
        assert probe.collect_states_once_matched(cmds) is not None, graph.output()[-3000:]
        assert wait_for(lambda: len(cmds) >= 30, 60.0), graph.output()[-3000:]
        graph.stop()
    out = graph.log_path.read_text(errors='replace')
    assert 'nominal gains in force' in out
    assert int(out.split('nominal_fallbacks=')[1].split()[0]) >= 29
    stamps = [_stamp_ns(m) for m in cmds]
    assert stamps[:30] == [k * MS for k in range(30)]
