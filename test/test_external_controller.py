"""A foreign controller (``--controller external``): the graph's layout and start gate for it,
``--controller-command``, and the example node of ``examples/`` driving the real graph.

The bags are read with the mcap reader and rclpy's deserialiser, not with crane_ros.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
import yaml

from crane_ros.contract import names
from crane_ros.launcher import external, graph
from crane_ros.runconfig.scenario import parse_scenario

PY = sys.executable
EXAMPLE = Path(__file__).resolve().parents[1] / 'examples' / 'external_pd_controller.py'
EXAMPLE_CMD = f'{PY} {EXAMPLE}'
TARGET = (1.0, 0.5, 1.0)     # trolley_x [m], bridge_y [m], drum_psi [rad]
R_DRUM = 0.31


def _cli(*args: str) -> list[str]:
    return [PY, '-m', 'crane_ros.cli.main', *args]


def _scenario(tmp_path: Path, mode: str, duration: float = 8.0) -> Path:
    data = {'name': f'external_{mode}', 'mode': mode, 'duration': duration, 'seed': 3,
            'controller': {'type': 'external'},
            'initial_state': [0.0, 0.0, 0.0, 0.0, 0.0, 0.01],
            'setpoints': [{'t': 0.0, 'trolley_x': TARGET[0], 'bridge_y': TARGET[1],
                           'drum_psi': TARGET[2]}]}
    path = tmp_path / f'{data["name"]}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def _run_dir(out: Path) -> Path:
    dirs = [d for d in out.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


def _messages(bag: Path, topic: str) -> list:
    """The bag's messages of ``topic``, deserialised (mcap + rclpy only)."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        return [deserialize_message(m.data, JointState)
                for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def _stamp(msg) -> int:
    return msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec


# ----------------------------------------------------------------------------- unit

@pytest.mark.parametrize('layout', [
    graph.default_layout(),
    (('plant', 'controller'), ('recorder',)),
    (('plant',), ('controller', 'recorder', 'scene')),
])
def test_the_controller_runs_alone_so_the_commands_cross_dds(layout):
    out = graph.external_layout(layout)
    assert ('controller',) in out
    assert [g for g in out if 'controller' in g] == [('controller',)]
    assert sorted(k for g in out for k in g) == sorted(k for g in layout for k in g)


def test_the_recorder_waits_for_the_foreign_command_publisher():
    sc = parse_scenario({'name': 'x', 'duration': 1.0, 'controller': {'type': 'external'}},
                        '<test>')
    params = graph.build_params(sc, min_subscribers=1)
    graph.prune_recorded_topics(params, {'plant', 'controller', 'recorder'}, external=True)
    topics = graph.recorded_topics(params)
    assert names.TOPIC_SURFACES not in topics and names.TOPIC_EFFORT_COMMAND in topics
    layout = graph.external_layout((('plant', 'controller', 'recorder'),))
    pubs = graph.recorder_publishers(layout, params, external=True)
    assert f'{names.TOPIC_EFFORT_COMMAND}=1' in pubs
    assert f'{names.TOPIC_REFERENCE}=1' in pubs   # crane_controller's, over DDS now


@pytest.mark.parametrize('command,reason', [
    ('', 'empty command'),
    ('"unbalanced', 'No closing quotation'),
    ('no-such-controller-binary --x', "'no-such-controller-binary' not found on PATH"),
    ('./no/such/file.py', "'./no/such/file.py' is not an executable file"),
])
def test_a_bad_controller_command_is_refused_naming_it(command, reason):
    with pytest.raises(ValueError, match=reason):
        external.command_argv(command)


def test_the_command_is_split_like_a_shell_and_gets_the_runs_environment(tmp_path):
    spec = external.command_spec(f"{PY} -c 'print(1)'")
    assert spec.argv == (PY, '-c', 'print(1)') and spec.critical
    assert spec.name == 'external_controller' and 'the external controller' in spec.label
    env = external.command_env({'ROS_DOMAIN_ID': '7'}, lockstep=True,
                               params_file=tmp_path / 'params.yaml', run_dir=tmp_path)
    assert env['ROS_DOMAIN_ID'] == '7' and env['CRANE_USE_SIM_TIME'] == '1'
    assert env['CRANE_MODE'] == 'lockstep' and env['CRANE_PARAMS_FILE'].endswith('params.yaml')
    assert external.command_env({}, lockstep=False, params_file=tmp_path,
                                run_dir=tmp_path)['CRANE_USE_SIM_TIME'] == '0'


@pytest.mark.parametrize('args,reason', [
    (['--controller', 'bhsmc', '--controller-command', 'true'], 'needs --controller external'),
    (['--controller', 'external', '--controller-command', '/nonexistent/ctl'],
     "'/nonexistent/ctl' is not an executable file"),
])
def test_the_cli_refuses_a_command_before_anything_starts(tmp_path, args, reason):
    proc = subprocess.run(_cli('run', 'paper_5_1_step', '--out', str(tmp_path / 'runs'),
                               *args), capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert reason in proc.stderr
    assert not (tmp_path / 'runs').exists()


def test_the_example_imports_nothing_from_crane_ros():
    text = EXAMPLE.read_text()
    assert 'crane_ros' not in text.split('"""')[2]   # its code, after the docstring
    assert len(text.splitlines()) <= 130


# ----------------------------------------------------------------------------- integration

def _final_error(states) -> float:
    """Distance of the last state's (x, y, r psi) from the target [m]."""
    pos = dict(zip(states[-1].name, states[-1].position))
    return math.sqrt((pos['trolley_x'] - TARGET[0]) ** 2 + (pos['bridge_y'] - TARGET[1]) ** 2
                     + (R_DRUM * (pos['drum_psi'] - TARGET[2])) ** 2)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_the_example_node_drives_the_graph(tmp_path, rosenv, mode):
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    out = tmp_path / 'runs'
    proc = subprocess.run(_cli('run', str(_scenario(tmp_path, mode)), '--out', str(out),
                               '--controller-command', EXAMPLE_CMD, '--no-analysis'),
                          env=env, capture_output=True, text=True, timeout=570)
    assert proc.returncode == 0, proc.stderr[-4000:]
    run_dir = _run_dir(out)
    log = (run_dir / 'logs' / 'external_controller.log').read_text()
    assert 'target (1.0, 0.5, 1.0)' in log and 'answered' in log, log
    bag = run_dir / 'bag'
    states = _messages(bag, names.TOPIC_JOINT_STATES)
    commands = _messages(bag, names.TOPIC_EFFORT_COMMAND)
    assert len(states) >= 8000 and _final_error(states) < 0.05
    assert all(list(c.name) == list(names.ACTUATED_JOINTS) for c in commands[:10])
    state_stamps = [_stamp(s) for s in states]
    command_stamps = [_stamp(c) for c in commands]
    assert set(command_stamps) <= set(state_stamps)
    result = yaml.safe_load((run_dir / 'result.yaml').read_text())
    if mode == 'lockstep':
        # one command per state, each answering it (the last state is not stepped from)
        assert sorted(command_stamps) == state_stamps[:len(command_stamps)]
        assert len(command_stamps) == len(set(command_stamps))
        assert len(command_stamps) >= len(state_stamps) - 1
        assert result['late_commands'] == 0
    else:
        assert len(command_stamps) >= 0.5 * len(state_stamps)   # answered, as they come
        assert 'late_commands' in result
    assert (bag / 'metadata.yaml').is_file()
    assert names.TOPIC_SURFACES not in _topics(bag)


def _topics(bag: Path) -> set[str]:
    from mcap.reader import make_reader
    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        return {c.topic for c in make_reader(fh).get_summary().channels.values()}


@pytest.mark.integration
@pytest.mark.slow
def test_the_external_process_dying_early_fails_the_run_naming_it(tmp_path, rosenv):
    """The example node, made to exit with code 3 after some seconds of driving."""
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    dying = (f"{PY} -c 'import os, runpy, threading; threading.Timer(15, os._exit, (3,))"
             f".start(); runpy.run_path(\"{EXAMPLE}\", run_name=\"__main__\")'")
    out = tmp_path / 'runs'
    proc = subprocess.run(_cli('run', str(_scenario(tmp_path, 'lockstep', 120.0)), '--out',
                               str(out), '--controller-command', dying, '--no-analysis'),
                          env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert 'node died: the external controller' in proc.stderr, proc.stderr[-3000:]
    assert 'process external_controller' in proc.stderr and 'code 3' in proc.stderr
    run_dir = _run_dir(out)
    assert (run_dir / 'bag' / 'metadata.yaml').is_file(), 'bag finalised'
    assert yaml.safe_load((run_dir / 'result.yaml').read_text())['exit_code'] == 1


@pytest.mark.integration
@pytest.mark.slow
def test_up_external_with_a_node_started_by_hand_takes_setpoints(tmp_path, rosenv):
    """``up --controller external`` waits for a node started by hand; ``crane-sil setpoint``
    reaches it through /crane/target and it moves the crane."""
    env = dict(rosenv, XDG_CACHE_HOME=str(tmp_path / 'cache'))
    up_log = open(tmp_path / 'up.log', 'w+')  # noqa: SIM115 (closed in finally)
    node_log = open(tmp_path / 'node.log', 'w+')  # noqa: SIM115 (closed in finally)
    up = subprocess.Popen(_cli('up', '--controller', 'external', '--no-record', '--out',
                               str(tmp_path / 'runs'), '--progress', 'plain'),
                          env=env, stdout=up_log, stderr=subprocess.STDOUT, text=True)
    node = None
    try:
        deadline = time.monotonic() + 60
        while 'start your controller node now' not in (tmp_path / 'up.log').read_text():
            assert time.monotonic() < deadline and up.poll() is None, \
                (tmp_path / 'up.log').read_text()
            time.sleep(0.2)
        assert 'a publisher of /crane/effort_command (sensor_msgs/msg/JointState, RELIABLE' \
            in (tmp_path / 'up.log').read_text()
        # by hand: the domain and the LOCALHOST range (docs/contract.md, section 14)
        hand = {k: v for k, v in env.items() if k != graph.PROFILES_ENV}
        hand['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        node = subprocess.Popen([PY, str(EXAMPLE)], env=hand, stdout=node_log,
                                stderr=subprocess.STDOUT, text=True)
        sp = subprocess.run(_cli('setpoint', '--trolley', '0.5', '--timeout', '60'), env=env,
                            capture_output=True, text=True, timeout=120)
        assert sp.returncode == 0, sp.stdout + sp.stderr + (tmp_path / 'up.log').read_text()
        assert 'trolley_x=0.5' in sp.stdout
        deadline = time.monotonic() + 90
        moved = math.nan
        while time.monotonic() < deadline:
            status = subprocess.run(_cli('status', '--timeout', '10'), env=env,
                                    capture_output=True, text=True, timeout=60).stdout
            row = [ln for ln in status.splitlines() if ln.startswith('| trolley_x')]
            moved = float(row[0].split('|')[2]) if row else math.nan
            if moved > 0.05:
                break
            time.sleep(0.5)
        assert moved > 0.05, (tmp_path / 'node.log').read_text()
        assert 'target (0.5,' in (tmp_path / 'node.log').read_text()
        up.send_signal(signal.SIGINT)
        assert up.wait(timeout=60) == 0, (tmp_path / 'up.log').read_text()
    finally:
        for p in (up, node):
            if p is not None and p.poll() is None:
                p.send_signal(signal.SIGINT)
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.kill(p.pid, signal.SIGKILL)
                    p.wait()
        up_log.close()
        node_log.close()


@pytest.mark.parametrize('code,text', [(2, 'exited with code 2'), (0, 'exited with code 0'),
                                       (-9, 'killed by SIGKILL')])
def test_the_users_exit_codes_are_not_read_as_ours(code, text):
    from crane_ros.launcher.process import ChildExit

    spec = external.command_spec(f'{PY} -c pass')
    assert ChildExit(spec, 1, code, expected=False).description == text


def test_the_hand_start_message_names_the_environment_and_the_wait():
    env = graph.child_env({}, 42, Path('/tmp/logs'))
    text = external.hand_start_message(env)
    assert 'export ROS_DOMAIN_ID=42 ROS_AUTOMATIC_DISCOVERY_RANGE=' in text
    assert 'start your controller node now' in text
    assert f'{names.TOPIC_EFFORT_COMMAND} (sensor_msgs/msg/JointState, RELIABLE, VOLATILE' in text


@pytest.mark.integration
def test_the_reference_generator_publishes_no_command(tmp_path, procs, rosenv):
    """``controller_type: external``: crane_controller keeps target and reference, creates
    no command or surface publisher (docs/contract.md, sections 5 and 13)."""
    from rosgraph import GraphProbe, wait_for

    procs.start([*graph.executable('crane_controller'), '--ros-args', '-p',
                 'controller_type:=external'], rosenv, name='controller')
    with GraphProbe(rosenv) as probe:
        node = probe.node
        assert wait_for(lambda: node.count_publishers(names.TOPIC_REFERENCE) == 1
                        and node.count_publishers(names.TOPIC_TARGET) == 1, 60.0), \
            (tmp_path / 'controller.log').read_text()
        assert node.count_publishers(names.TOPIC_EFFORT_COMMAND) == 0
        assert node.count_publishers(names.TOPIC_SURFACES) == 0
        assert node.count_subscribers(names.TOPIC_JOINT_STATES) == 1


@pytest.mark.integration
def test_the_reference_generator_refuses_to_share_the_plants_process(tmp_path, rosenv):
    proc = subprocess.run([*graph.executable('crane_graph'), 'plant', 'controller',
                           '--ros-args', '-p', 'controller_type:=external'],
                          env=rosenv, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert 'external needs crane_controller in a process apart from crane_plant' in \
        proc.stdout + proc.stderr
