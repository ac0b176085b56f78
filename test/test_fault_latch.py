"""Latched faults: setpoints refused with the fault's reason, ``status`` shows it,
``crane-sil reset`` clears it where the state allows (:mod:`crane_ros.plant.fault_reset`)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from rosgraph import GraphProbe, wait_for

from crane_ros.plant.fault_reset import at_rest, latched_plant_fault, reset_blocker
from crane_ros.plant.model import CraneParams

CRANE = CraneParams()
REST = [1.0, 2.0, 10.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.1, 0.0, 0.0]


def _with(index: int, value: float) -> list[float]:
    out = list(REST)
    out[index] = value
    return out


@pytest.mark.parametrize('x, why', [
    (None, 'no state known'),
    (REST[:6], 'no state known'),
    (_with(0, float('nan')), 'not finite'),
    (_with(2, -1e3), 'cable_too_short'),
    (_with(2, 1e5), 'cable_too_long'),
    (_with(5, -1.0), 'slack_rope'),
    (_with(3, 0.6), 'swing 0.6 rad'),
    (_with(4, -0.7), 'swing 0.7 rad'),
])
def test_a_reset_needs_a_state_that_allows_it(x, why):
    assert why in (reset_blocker(x, CRANE) or '')


def test_a_reset_is_allowed_from_a_valid_state_and_resumes_at_rest():
    assert reset_blocker(REST, CRANE) is None
    assert at_rest(REST) == REST[:6] + [0.0] * 6


@pytest.mark.parametrize('text, latched', [
    ('crane_plant: cable_too_short: cable length 0.09 m < 0.1 m', True),
    ('crane_plant: non_finite: integration failed', True),
    ('crane_plant: command_timeout: no command, safe hold', False),
    ('crane_plant: command_lost: safe hold for 1 s', False),
    ('crane_plant: reset: cleared x', False),
    ('crane_controller: diverged: demand', False),
    ('garbage', False),
])
def test_which_plant_faults_latch(text, latched):
    assert latched_plant_fault(text) is latched


def _cli(env, *args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', *args], env=env,
                          capture_output=True, text=True, timeout=120)


def _graph_cmd() -> list[str]:
    from crane_ros.runconfig.paths import config_file
    args = [sys.executable, '-m', 'crane_ros.nodes.container', 'plant', 'controller',
            '--ros-args']
    for f in ('crane.yaml', 'controller.yaml', 'gains_paper.yaml'):
        args += ['--params-file', str(config_file(f))]
    for p in ('crane_plant:mode:=lockstep', 'use_sim_time:=true',
              'crane_plant:min_subscribers:=2', 'crane_controller:trajectory:=step',
              'crane_plant:initial_state:=[0.0,0.0,0.0,0.0,0.0,0.01]'):
        args += ['-p', p]
    return args


@pytest.mark.integration
@pytest.mark.slow
def test_after_a_latched_fault_setpoints_are_refused_until_a_reset(rosenv, procs):
    """The paper gains on a raw step diverge (a latched law fault). Then ``crane-sil
    setpoint`` refuses (exit 1) naming it, ``status`` shows it, ``reset`` clears it (the
    held crane is inside the model) and both nodes answer."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_SETPOINT

    domain = ['--domain', rosenv['ROS_DOMAIN_ID']]
    with GraphProbe(rosenv) as probe:
        sp = probe.node.create_publisher(JointState, names.TOPIC_SETPOINT, QOS_SETPOINT)
        sp.publish(make_joint_state(0, names.ACTUATED_JOINTS, position=[10.0, 10.0, 15.0]))
        faults = probe.collect(String, names.TOPIC_FAULT)
        graph = procs.start(_graph_cmd(), rosenv, 'graph')
        assert probe.collect_states_once_matched(faults) is not None, graph.output()[-3000:]
        assert wait_for(lambda: any('crane_controller: diverged' in m.data for m in faults),
                        60.0), graph.output()[-3000:]

        refused = _cli(rosenv, 'setpoint', *domain, '--trolley', '1')
        assert refused.returncode == 1, refused.stdout + refused.stderr
        assert 'diverged' in refused.stdout + refused.stderr
        assert 'accepted' not in refused.stdout

        status = _cli(rosenv, 'status', *domain)
        assert 'LATCHED FAULT: crane_controller: diverged' in status.stdout, \
            status.stdout + status.stderr

        reset = _cli(rosenv, 'reset', *domain)
        text = reset.stdout + reset.stderr
        assert reset.returncode == 0, text
        assert 'crane_controller: cleared crane_controller: diverged' in text
        # the plant answers too: nothing to clear, or its own latched model fault (the
        # paper gains' divergence can take the short start-up cable below its minimum first)
        assert 'crane_plant: cleared ' in text
        assert wait_for(lambda: any(m.data.startswith('crane_controller: reset:')
                                    for m in faults), 5.0)
