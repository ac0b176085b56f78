"""The operator's path: setpoint answers, every target in the bag, counts that agree, CLI help.

Unit tests of the pure pieces (answer matching, fault parsing, the tail report) and two
integration tests: the default ``crane-sil up`` (afbhsmc, recorder on) taking ten setpoints
from the CLI and refusing one, and a short lock-step run whose result.yaml, bag and metrics
agree on the state count.
"""

from __future__ import annotations

from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
import yaml

from crane_ros.cli.launch import setpoint_answer
from crane_ros.contract import names
from crane_ros.contract.faults import parse_fault, RECOVERABLE, rejected_stamp, SETPOINT_REJECTED

PY = sys.executable

REJECTION = ('crane_controller: setpoint_rejected: target 100.0 for trolley_x outside the '
             'workspace [-1, 30]; previous target kept (stamp 1234 ns)')


# ----------------------------------------------------------------------------- answers
@pytest.mark.parametrize('kind, stamp_seen, payload, want', [
    ('target', 1234, (3.0, 2.0, 5.0), (True, 'trolley_x=3, bridge_y=2, drum_psi=5')),
    ('target', 1233, (3.0, 2.0, 5.0), None),             # another setpoint's answer
    ('target', 1234, (3.5, 2.0, 5.0), None),             # same stamp, other values
    ('target', 1234, (3.0,), (True, 'trolley_x=3')),     # only the joints asked about
    ('target', 1234, (), None),
    ('target', 1234, (3.0, float('nan'), 5.0), (True, 'trolley_x=3, bridge_y=held, drum_psi=5')),
    ('fault', None, REJECTION, (False, 'target 100.0 for trolley_x outside the workspace '
                                       '[-1, 30]; previous target kept (stamp 1234 ns)')),
    ('fault', None, REJECTION.replace('1234', '1235'), None),
    ('fault', None, 'crane_plant: command_timeout: no command (stamp 1234 ns)', None),
    ('fault', None, 'garbage', None),
])
def test_setpoint_answer(kind, stamp_seen, payload, want):
    assert setpoint_answer(1234, {'trolley_x': 3.0}, kind, stamp_seen, payload) == want


@pytest.mark.parametrize('info, readers', [
    ({}, 1), ({'layout': 'plant,controller'}, 1),
    ({'layout': 'plant,controller;fuzzy_tuner;recorder'}, 2),
    ({'layout': 'plant,controller,recorder', 'parameters': {'crane_recorder': {
        'ros__parameters': {'topics': ['/crane/joint_states']}}}}, 1),
    ({'layout': 'recorder;plant,controller', 'parameters': {'crane_recorder': {
        'ros__parameters': {'topics': ['/crane/setpoint']}}}}, 2),
    ({'layout': None, 'parameters': 'bad'}, 1)])
def test_setpoint_readers_from_the_run_info(info, readers):
    from crane_ros.cli.launch import setpoint_readers
    assert setpoint_readers(info) == readers


@pytest.mark.parametrize('text, stamp', [
    ('x; previous target kept (stamp 0 ns)', 0), ('(stamp 17 ns)  ', 17),
    ('(stamp -3 ns)', -3), ('stamp 17 ns', None), ('(stamp 17 ns) more', None), ('', None)])
def test_rejected_stamp(text, stamp):
    assert rejected_stamp(text) == stamp


def test_a_rejection_is_recoverable_and_names_its_stamp():
    f = parse_fault(REJECTION, 1.5)
    assert (f.node, f.code) == SETPOINT_REJECTED and SETPOINT_REJECTED in RECOVERABLE
    assert f.recoverable and f.rejection and f.setpoint_stamp == 1234
    other = parse_fault('crane_plant: command_timeout: late (stamp 1234 ns)')
    assert other.recoverable and not other.rejection and other.setpoint_stamp is None


# ----------------------------------------------------------------------------- counts
@pytest.mark.parametrize('states, recorded, lost, warned', [
    (2065, 2065, 0, False), (20034, 19826, 208, True), (10, 12, 0, True), (5, None, None, False)])
def test_tail_report_names_the_exact_loss(states, recorded, lost, warned):
    from crane_ros.launcher.options import RunResult
    from crane_ros.launcher.report import tail_report as _tail_report
    said: list[str] = []
    result = RunResult(0, states=states, states_recorded=recorded, last_stamp_ns=9_000_000,
                       recorder_stamp_ns=8_000_000)
    assert _tail_report(result, said.append) == lost
    assert bool(said) is warned
    if lost:
        assert f'({lost} lost; the last state seen at stamp 9000000 ns, the recorder reported ' \
               '8000000 ns)' in said[0]


@pytest.mark.parametrize('value', [-1.0, float('nan')])
def test_lockstep_end_refuses_bad_values(value):
    from crane_ros.parameters.fields import ParameterError
    from crane_ros.plant.simulator import PlantConfig
    with pytest.raises(ParameterError, match='lockstep_end'):
        PlantConfig(lockstep_end=value)


def test_run_directory_names_scenario_and_controller(tmp_path):
    from crane_ros.launcher.rundir import make_run_dir
    d = make_run_dir(tmp_path, 'paper_5_1_step-afbhsmc')
    assert re.fullmatch(r'paper_5_1_step-afbhsmc-\d{8}T\d{6}Z', d.name)


# ----------------------------------------------------------------------------- CLI help
def test_help_is_written_for_users(capsys):
    from crane_ros.cli.main import main
    with pytest.raises(SystemExit) as exc:
        main(['--help'])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert 'crane-sil run paper_5_1_step' in out and 'crane-sil analyze' in out
    for command in ('run', 'up', 'setpoint', 'status', 'analyze', 'compare', 'replay', 'bag'):
        assert re.search(rf'^\s+{command}\s+\S', out, re.M), command
    assert 'register(subparsers)' not in out        # no developer text


@pytest.mark.parametrize('where', [['--domain', '5'], []])   # [] = no graph to be found
def test_setpoint_refuses_a_non_finite_target(capsys, where):
    from crane_ros.cli.main import main
    assert main(['setpoint', '--bridge', 'inf', *where]) == 2
    assert '--bridge: non-finite target inf for bridge_y' in capsys.readouterr().err


@pytest.mark.parametrize('argv, error', [
    (['run', 'paper_5_1_step', '--duration', '0'],
     'paper_5_1_step.yaml with the command-line options: duration: must be in (0, '),
    (['up', '--seed', '-3'], '<crane-sil up> with the command-line options: seed: must be in'),
    (['run', '--startup-timeout', 'nan'], '--startup-timeout: must be a positive number'),
    (['up', '--progress-interval', '0'], '--progress-interval: must be a positive number'),
])
def test_a_refused_option_is_named_as_one(capsys, argv, error):
    from crane_ros.cli.main import main
    assert main(argv) == 2
    assert error in capsys.readouterr().err


def test_setpoint_without_a_state_file_names_it(capsys):
    from crane_ros.cli.main import main
    from crane_ros.launcher.rundir import state_file
    assert main(['setpoint', '--bridge', '1']) == 2
    assert f'no running graph found: {state_file()}' in capsys.readouterr().err


def test_setpoint_refuses_a_bad_timeout(capsys):
    from crane_ros.cli.main import main
    assert main(['setpoint', '--trolley', '1', '--timeout', 'nan', '--domain', '5']) == 2
    assert '--timeout' in capsys.readouterr().err


# ----------------------------------------------------------------------------- integration
def _cli(*args: str) -> list[str]:
    return [PY, '-m', 'crane_ros.cli.main', *args]


def _run_dir(out: Path) -> Path:
    dirs = [d for d in out.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.reliability(
    case='a refused setpoint',
    behaviour='printed "setpoint refused by crane_controller at t=...: <reason> (previous '
              'target kept)", counted as rejected_setpoints / setpoints refused, never as a '
              'fault',
    loss='the refused target (the previous one is kept)')
def test_default_up_takes_ten_setpoints_in_a_row_and_refuses_one(tmp_path, rosenv):
    """Recorder on, afbhsmc (both subscribe /crane/setpoint): none lost, each answered."""
    from crane_ros.bag.reader import read_bag

    env = dict(rosenv, XDG_CACHE_HOME=str(tmp_path / 'cache'))
    log_path = tmp_path / 'up.log'
    with open(log_path, 'w+') as log:
        # the default graph, its live view on a free port (8765 may be taken on this host)
        up = subprocess.Popen(_cli('up', '--out', str(tmp_path / 'runs'), '--progress',
                                   'plain', '--live-port', str(_free_port())),
                              env=env, stdout=log, stderr=subprocess.STDOUT)
        try:
            state = tmp_path / 'cache' / 'crane_ros' / 'current.yaml'
            deadline = time.monotonic() + 90
            while time.monotonic() < deadline and up.poll() is None and not state.exists():
                time.sleep(0.2)
            assert state.exists(), log_path.read_text()
            status = None
            while time.monotonic() < deadline and up.poll() is None:
                status = subprocess.run(_cli('status', '--timeout', '5'), env=env,
                                        capture_output=True, text=True, timeout=60)
                if status.returncode == 0:
                    break
            assert status is not None and status.returncode == 0, log_path.read_text()
            wanted = [0.5 + 0.25 * k for k in range(10)]
            for k, x in enumerate(wanted):
                sp = subprocess.run(_cli('setpoint', '--trolley', f'{x:g}', '--bridge',
                                         f'{0.1 * k:g}', '--timeout', '60'),
                                    env=env, capture_output=True, text=True, timeout=120)
                assert sp.returncode == 0, sp.stdout + sp.stderr + log_path.read_text()[-2000:]
                assert sp.stdout.startswith(f'accepted: trolley_x={x:g}, '), sp.stdout
                assert f'target trolley_x={x:g}, bridge_y={0.1 * k:g}, drum_psi=5' in sp.stdout
            local = subprocess.run(_cli('setpoint', '--trolley', '100', '--timeout', '60'),
                                   env=env, capture_output=True, text=True, timeout=120)
            # the CLI knows the graph (its run directory): the one setpoint rule, not sent
            assert local.returncode == 1, local.stdout + local.stderr
            assert 'outside the workspace [-1, 30] m' in local.stderr
            assert 'not sent' in local.stderr
            # a graph whose controller parameters the CLI cannot read (its run info without
            # them): sent, and the controller refuses it
            entry = yaml.safe_load(state.read_text())['runs'][int(rosenv['ROS_DOMAIN_ID'])]
            info = yaml.safe_load((Path(entry['run_dir']) / 'run_info.yaml').read_text())
            del info['parameters']['crane_controller']
            blind = tmp_path / 'blind'
            blind.mkdir()
            (blind / 'run_info.yaml').write_text(yaml.safe_dump(info))
            bad = subprocess.run(_cli('setpoint', '--trolley', '100', '--timeout', '60',
                                      '--run', str(blind)),
                                 env=env, capture_output=True, text=True, timeout=120)
            assert bad.returncode == 1, bad.stdout + bad.stderr
            assert 'rejected' in bad.stderr and 'outside the workspace' in bad.stderr
            assert up.poll() is None, 'a rejected setpoint must not end the graph'
            up.send_signal(signal.SIGINT)
            assert up.wait(timeout=60) == 0, log_path.read_text()[-3000:]
        finally:
            if up.poll() is None:
                up.kill()
                up.wait()
    text = log_path.read_text()
    # reported by the launcher as a refusal, not as a fault
    assert 'crane-sil: setpoint refused by crane_controller at t=' in text
    assert 'warning: fault' not in text
    run_dir = _run_dir(tmp_path / 'runs')
    assert run_dir.name.startswith('up-afbhsmc-')
    result = yaml.safe_load((run_dir / 'result.yaml').read_text())
    # the rejection is counted as such, not as a recoverable fault of the graph (a loaded
    # machine may add command time-outs there)
    assert result['rejected_setpoints'] == 1
    rejection = [ln for ln in text.splitlines() if 'setpoint refused' in ln]
    assert rejection and all('recoverable' not in ln for ln in rejection), rejection
    data = read_bag(run_dir / 'bag', [names.TOPIC_SETPOINT, names.TOPIC_TARGET,
                                      names.TOPIC_FAULT])
    sps = data[names.TOPIC_SETPOINT]
    x_sp = [float(p[0]) for p in sps.fields['position']]
    assert x_sp == [*wanted, 100.0], 'every setpoint is in the bag'
    tg = data[names.TOPIC_TARGET]
    answered = {int(s): tuple(p) for s, p in zip(tg.stamp, tg.fields['position'])}
    for k, stamp in enumerate(sps.stamp[:10]):
        assert answered[int(stamp)][:2] == pytest.approx((wanted[k], 0.1 * k)), k
    assert int(sps.stamp[10]) not in answered
    assert any('setpoint_rejected' in t and f'(stamp {int(sps.stamp[10])} ns)' in t
               for t in data[names.TOPIC_FAULT].fields['text'])
    # one definition of each count: result.yaml's late and missed commands are analyze's,
    # and the refusal is counted as one, not as a fault
    from crane_ros.metrics import run_metrics
    rm = run_metrics(read_bag(run_dir / 'bag', [names.TOPIC_JOINT_STATES,
                                                names.TOPIC_EFFORT_COMMAND, names.TOPIC_FAULT]))
    rows = {k: v for k, _, v in rm.rows()}
    assert (result['late_commands'], result['missed_commands']) == (
        rows['commands late'], rows['commands missed'])
    assert rows['setpoints refused'] == 1
    assert not [f for f in rm.faults if 'setpoint_rejected' in f]


@pytest.mark.slow
@pytest.mark.integration
def test_lockstep_run_counts_agree_and_targets_are_in_the_bag(tmp_path, rosenv):
    """result.yaml, metadata.yaml, the metrics and the recorder agree; t = 0 target in the bag."""
    from crane_ros.bag.reader import read_bag
    from crane_ros.metrics import run_metrics

    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    scenario = tmp_path / 'short.yaml'
    scenario.write_text(yaml.safe_dump({
        'name': 'short', 'mode': 'lockstep', 'duration': 3.0, 'seed': 1,
        'controller': {'type': 'bhsmc', 'gain_set': 'tuned', 'trajectory': 'scurve'},
        'initial_state': [0, 0, 5.0, 0, 0, 0],
        'setpoints': [{'t': 0.0, 'trolley_x': 0.3}, {'t': 1.0, 'bridge_y': 0.2}]}))
    out = tmp_path / 'runs'
    proc = subprocess.run(_cli('run', str(scenario), '--out', str(out)), env=env,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = _run_dir(out)
    assert run_dir.name.startswith('short-bhsmc-')
    result = yaml.safe_load((run_dir / 'result.yaml').read_text())
    meta = yaml.safe_load((run_dir / 'bag' / 'metadata.yaml').read_text())
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['rosbag2_bagfile_information']['topics_with_message_count']}
    assert result['states'] == result['states_recorded'] == counts[names.TOPIC_JOINT_STATES]
    assert result['states'] == 3001             # 0 .. 3 s: the plant stops at the duration
    for topic in (names.TOPIC_SWING_STATES, names.TOPIC_EFFORT_COMMAND, names.TOPIC_REFERENCE):
        assert counts[topic] == 3001, (topic, counts)   # no topic loses its tail
    assert result['states_lost'] == 0 and 'lost' not in proc.stderr
    data = read_bag(run_dir / 'bag')
    js = data[names.TOPIC_JOINT_STATES]
    # the tail is there: consecutive stamps from 0 to the last state the launcher saw
    assert list(js.stamp) == [k * 1_000_000 for k in range(result['states'])]
    rm = run_metrics(data)
    rows = {k: v for k, _, v in rm.rows()}
    assert rows['states recorded'] == result['states'] and rows['states missing (gaps)'] == 0
    assert 'commands late' not in rows and rm.lockstep
    metrics_md = (run_dir / 'metrics.md').read_text()
    assert f"| states recorded | - | {result['states']} |" in metrics_md
    assert 'recorder receive lag' in metrics_md and 'commands late' not in metrics_md
    # every target is in the bag: the t = 0 one (stamp 0, before the plant started) included
    sp = data[names.TOPIC_SETPOINT]
    assert [int(s) for s in sp.stamp] == [0, 1_000_000_000]
    tg = data[names.TOPIC_TARGET]
    assert int(tg.stamp[0]) == 0 and tuple(tg.fields['position'][0]) == (0.3, 0.0, 5.0)
    assert tuple(tg.fields['position'][-1]) == (0.3, 0.2, 5.0)
    assert rm.target_source == names.TOPIC_TARGET
    assert rm.step['trolley_x'].target == 0.3 and rm.step['trolley_x'].t_start == 0.0
    assert rm.step['bridge_y'].target == 0.2 and rm.step['bridge_y'].t_start == 1.0
    ramp = rm.steps['trolley_x'][0].ramp_end       # the S-curve reference of 0.3 m: < 2 s
    assert 0.5 < ramp < 2.0, rm.steps['trolley_x']


@pytest.mark.slow
@pytest.mark.integration
def test_setpoint_without_a_graph_times_out_with_exit_1(rosenv):
    res = subprocess.run(_cli('setpoint', '--trolley', '1', '--domain', rosenv['ROS_DOMAIN_ID'],
                              '--timeout', '1'), env=rosenv, capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 1, res.stdout + res.stderr
    assert 'no controller answering /crane/setpoint' in res.stderr
    assert f"ROS_DOMAIN_ID {rosenv['ROS_DOMAIN_ID']}" in res.stderr


def _free_port() -> int:
    import socket
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])
