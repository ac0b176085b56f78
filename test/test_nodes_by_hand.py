"""The nodes started by hand (README, "The nodes on their own"): the command line's ``-p``
wins over the run's parameter file, as the user means it."""

from __future__ import annotations

from pathlib import Path
import time

import pytest
import yaml

from crane_ros.launcher import graph
from crane_ros.nodes.parameters import command_line_parameters


@pytest.mark.parametrize('args,expected', [
    (['prog', '--ros-args', '-p', 'mode:=lockstep'], {'': {'mode': 'lockstep'}}),
    (['prog', '--ros-args', '--params-file', 'f.yaml', '--param', 'substeps:=4', '-p',
      'crane_plant:effort_limit:=[1.0, 2, 3]'],
     {'': {'substeps': 4}, 'crane_plant': {'effort_limit': [1.0, 2, 3]}}),
    (['prog', '-p', 'mode:=lockstep'], {}),                        # not a ROS argument
    (['prog', '--ros-args', '-p', 'a:=1', '-p', 'a:=2', '--', '-p', 'b:=3'], {'': {'a': 2}}),
    (['prog', '--ros-args', '-p', 'noassign'], {}),
])
def test_command_line_parameters(args, expected):
    assert command_line_parameters(args) == expected


def _wait_for(path: Path, text: str, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    out = ''
    while time.monotonic() < deadline:
        out = path.read_text(errors='replace') if path.exists() else ''
        if text in out:
            return out
        time.sleep(0.1)
    return out


@pytest.mark.integration
@pytest.mark.parametrize('rule,before,expected', [
    ('mode:=lockstep', False, 'mode=lockstep'),
    ('mode:=lockstep', True, 'mode=lockstep'),     # -p before --params-file
    ('crane_plant:mode:=lockstep', False, 'mode=lockstep'),
    (None, False, 'mode=realtime'),                # without -p the file's node entry holds
])
def test_a_p_on_the_command_line_beats_the_nodes_entry_in_the_file(tmp_path, procs, rosenv,
                                                                   rule, before, expected):
    """A file like the run's (a ``/**`` section and the node's own): measured with rclpy
    alone, its node entry beat ``-p`` given after the file, and any ``-p`` given before."""
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({
        '/**': {'ros__parameters': {'use_sim_time': False}},
        'crane_plant': {'ros__parameters': {'mode': 'realtime', 'min_subscribers': 5}}}))
    rules = [] if rule is None else ['-p', rule]
    file_args = ['--params-file', str(params)]
    cmd = [*graph.executable('crane_plant'), '--ros-args',
           *(rules + file_args if before else file_args + rules)]
    plant = procs.start(cmd, rosenv, name='plant')
    out = _wait_for(tmp_path / 'plant.log', 'waiting for')
    assert f'{expected},' in out, out
    plant.stop()


def _bag_run_info(bag: Path) -> dict:
    """The run info attached to the bag (mcap reader only)."""
    from mcap.reader import make_reader
    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        for att in make_reader(fh).iter_attachments():
            if att.name == 'run_info.yaml':
                return yaml.safe_load(att.data)
    return {}


@pytest.mark.integration
def test_a_recorder_started_with_a_runs_file_writes_its_own_run_info(tmp_path, procs, rosenv):
    """The run's params.yaml as crane-sil writes it: the run info goes to the run's own
    recorder on its command line, so a recorder started by hand with the file describes
    itself, not that run."""
    from crane_ros.launcher import runner
    from crane_ros.runconfig import paths
    from crane_ros.runconfig.scenario import load_scenario

    sc = load_scenario(paths.scenario_file('paper_5_1_step'))
    layout = (('plant', 'controller', 'recorder'),)
    run_dir = tmp_path / 'run'
    (run_dir / 'logs').mkdir(parents=True)
    options = runner.RunOptions(scenario=sc)
    _, specs, _ = runner._prepare(options, sc, {'plant', 'controller', 'recorder'}, layout,
                                  7, run_dir, run_dir / 'bag')
    argv = specs[0].argv
    assert f'crane_recorder:run_info_file:={run_dir / "run_info.yaml"}' in argv
    params = yaml.safe_load((run_dir / 'params.yaml').read_text())
    assert 'run_info_file' not in params['crane_recorder']['ros__parameters']
    bag = tmp_path / 'mybag'
    rec = procs.start([*graph.executable('crane_recorder'), '--ros-args', '--params-file',
                       str(run_dir / 'params.yaml'), '-p', f'bag_path:={bag}'], rosenv,
                      name='recorder')
    out = _wait_for(tmp_path / 'recorder.log', 'recording')
    assert 'recording' in out, out
    assert rec.stop() == 0, (tmp_path / 'recorder.log').read_text()
    info = _bag_run_info(bag)
    assert 'scenario' not in info, info
    assert any('crane_recorder' in a for a in info['command_line'])
    assert info['ros_domain_id'] == int(rosenv['ROS_DOMAIN_ID'])
    assert info['recorder']['bag_path'] == str(bag)


def _commands_only_bag(tmp_path: Path, keep_setpoints: bool, run_info: dict) -> Path:
    """A synthetic run as a foreign controller records it: states, commands (and the
    setpoints), no /crane/target, no /crane/reference."""
    from bag_synth import write_synthetic_bag
    from mcap.reader import make_reader

    from crane_ros.bag.recording import contract_qos
    from crane_ros.bag.writer import BagWriter
    from crane_ros.contract import names

    src = tmp_path / 'full'
    write_synthetic_bag(src, 6.0)
    keep = [names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES, names.TOPIC_EFFORT_COMMAND]
    if keep_setpoints:
        keep.append(names.TOPIC_SETPOINT)
    dst = tmp_path / 'commands_only'
    w = BagWriter(dst, run_info=run_info)
    for t in keep:
        w.add_topic(t, names.TOPIC_TYPES[t], contract_qos(t))
    with open(next(src.glob('*.mcap')), 'rb') as fh:
        for _, ch, m in make_reader(fh).iter_messages(topics=keep):
            w.write(ch.topic, m.data, m.log_time)
    w.close()
    return dst


@pytest.mark.parametrize('keep_setpoints,run_info,source', [
    (True, {}, '/crane/setpoint'),
    (False, {'scenario': {'setpoints': [{'t': 0.5, 'trolley_x': 2.0, 'bridge_y': 1.5,
                                         'drum_psi': 0.8}]}}, 'run_info'),
])
def test_analyze_gives_step_metrics_without_crane_target(tmp_path, keep_setpoints, run_info,
                                                         source):
    from crane_ros.analysis.report import analyze_bag

    bag = _commands_only_bag(tmp_path, keep_setpoints, run_info)
    text, _ = analyze_bag(bag, plots_dir=None)
    rows = {ln.split('|')[1].strip(): ln.split('|')[3].strip()
            for ln in text.splitlines() if ln.startswith('| ')}
    for axis in ('trolley_x', 'bridge_y', 'drum_psi'):
        assert rows[f'{axis} rise time 10-90%'] not in ('n/a', ''), rows
        assert rows[f'{axis} settling (2%) from the change'] != 'n/a', rows
    assert f'targets from {source}' in text, text
