"""What a run did, said honestly: the outcome of a run and its exit code, result.yaml written
atomically, the cause of a failure in the launcher's last line, one run per domain, the state
file of several live runs, input limits, unusable output paths, one definition of each count.

Unit tests use the launcher's pure parts; the integration tests run real graphs: a second
graph on a domain, two live ``up`` graphs for ``status``, and a run on a full filesystem (a
small tmpfs, mounted for the test).
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

from bag_synth import write_synthetic_bag
import pytest
import yaml

from crane_ros.contract import cdr, names
from crane_ros.launcher.options import EXIT_FAILED, EXIT_OK, EXIT_SIGINT, RunOptions, RunResult
from crane_ros.launcher.outcome import failure_cause, judge, partial_bag, write_result
from crane_ros.launcher.process import ChildExit, ProcessSpec
from crane_ros.launcher.report import bag_timing, final_line
from crane_ros.runconfig.input_files import MAX_INPUT_BYTES
from crane_ros.runconfig.scenario import parse_scenario

PY = sys.executable
SCENARIO = {'name': 's', 'mode': 'lockstep', 'duration': 2.0,
            'controller': {'type': 'bhsmc'}, 'initial_state': [0, 0, 5.0, 0, 0, 0]}


def _cli(*args: str) -> list[str]:
    return [PY, '-m', 'crane_ros.cli.main', *args]


def _options(open_ended: bool = False) -> RunOptions:
    return RunOptions(scenario=parse_scenario(SCENARIO, 't'), open_ended=open_ended)


def _finalised_bag(tmp_path: Path, states: int = 5) -> Path:
    bag = tmp_path / 'bag'
    bag.mkdir()
    (bag / 'metadata.yaml').write_text('x')
    return bag


# ----------------------------------------------------------------------------- outcome
@pytest.mark.parametrize('case, exit_in, want_exit, held', [
    # states recorded, duration reached, no fault, bag finalised: the one success
    ('ok', EXIT_OK, EXIT_OK, {}),
    # a second graph's clock reached the duration, this plant published nothing
    ('no_states', EXIT_OK, EXIT_FAILED, {'states_recorded': False}),
    ('short', EXIT_OK, EXIT_FAILED, {'duration_reached': False}),
    ('fault', EXIT_FAILED, EXIT_FAILED, {'no_fatal_fault': False}),
    ('unfinalised', EXIT_OK, EXIT_FAILED, {'bag_finalised': False}),
    ('interrupted', EXIT_SIGINT, EXIT_SIGINT, {'duration_reached': False}),
])
@pytest.mark.reliability(
    case='a run that recorded no state, ended before its duration, had a fatal fault or an '
         'unfinalised bag',
    behaviour='exit 1 (never 0), outcome: in result.yaml names the condition that did not hold',
    loss='nothing more than the fault itself cost')
def test_a_run_exits_0_only_when_it_did_what_was_asked(tmp_path, case, exit_in, want_exit,
                                                       held):
    bag = tmp_path / 'bag'
    bag.mkdir()
    if case != 'unfinalised':
        (bag / 'metadata.yaml').write_text('x')
    result = RunResult(exit_in, bag=bag, states=2001, states_recorded=2001, graph_time=2.0,
                       duration_reached=True)
    if case == 'no_states':
        result.states = result.states_recorded = 0
    if case in ('short', 'interrupted'):
        result.graph_time, result.duration_reached = 1.2, False
    if case == 'fault':
        result.fault = result.reason = 'crane_plant reported model_invalid: slack'
    if case == 'interrupted':
        result.reason = 'interrupted by SIGINT'
    outcome = judge(_options(), result)
    assert result.exit_code == want_exit, (case, outcome)
    assert outcome.ok == (case == 'ok')
    expected = {'states_recorded': True, 'duration_reached': True, 'no_fatal_fault': True,
                'bag_finalised': True, **held}
    assert {k: getattr(outcome, k) for k in expected} == expected
    if want_exit != EXIT_OK:
        assert outcome.reason and result.reason


@pytest.mark.reliability(
    case='a run that recorded no state, ended before its duration, had a fatal fault or an '
         'unfinalised bag')
def test_up_asks_for_no_duration_but_for_states(tmp_path):
    bag = _finalised_bag(tmp_path)
    ok = RunResult(EXIT_OK, bag=bag, states=10, states_recorded=10)
    assert judge(_options(open_ended=True), ok).duration_reached is None
    assert ok.exit_code == EXIT_OK
    empty = RunResult(EXIT_OK, bag=bag, states=0, states_recorded=0)
    outcome = judge(_options(open_ended=True), empty)
    assert empty.exit_code == EXIT_FAILED and outcome.reason == 'no state was recorded'
    unrecorded = RunResult(EXIT_OK, bag=None, states=0)
    assert judge(_options(), unrecorded).reason.startswith('the plant published no state')


@pytest.mark.reliability(
    case='result.yaml interrupted while written (full disk, rename fails)',
    behaviour='written to a temporary file in the run directory, fsynced, renamed: complete or '
              'absent, never empty; the old file kept, no temporary file left',
    loss='the new summary (on the console)')
def test_result_yaml_is_written_atomically_and_never_empty(tmp_path, monkeypatch):
    path = write_result(tmp_path, {'exit_code': 0, 'outcome': {'ok': True}})
    assert yaml.safe_load(path.read_text()) == {'exit_code': 0, 'outcome': {'ok': True}}

    def no_rename(src, dst):
        raise OSError(28, 'No space left on device')
    monkeypatch.setattr(os, 'replace', no_rename)
    with pytest.raises(OSError, match='No space left'):
        write_result(tmp_path, {'exit_code': 1})
    # the old file is intact and no temporary file is left
    assert yaml.safe_load(path.read_text())['exit_code'] == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ['result.yaml']


@pytest.mark.reliability(
    case='full filesystem under the run directory (a 2 MB tmpfs, lock-step run of 60 s)')
def test_the_last_line_names_the_cause_and_the_partial_bag(tmp_path):
    run_dir = tmp_path / 'run'
    (run_dir / 'logs').mkdir(parents=True)
    (run_dir / 'bag').mkdir()
    (run_dir / 'bag' / 'bag_0.mcap').write_bytes(b'\x89MCAP0\r\n')
    (run_dir / 'logs' / 'plant.log').write_text(
        '[ERROR] [1.0] [crane_recorder]: cannot write the bag: [Errno 28] No space left on '
        'device\n[crane_plant] steps=1 published=2 fault=None\n')
    result = RunResult(EXIT_FAILED, run_dir=run_dir, bag=run_dir / 'bag',
                       reason='node died: crane_recorder, crashed (exit code 1)')
    assert failure_cause(result) == '', 'only the log of a crashed child names a cause'
    spec = ProcessSpec('plant', ('x',), ('crane_plant', 'crane_recorder'))
    result.exits.append(ChildExit(spec, 42, 1, False, '[crane_plant] steps=1 fault=None'))
    result.cause = failure_cause(result)
    assert result.cause == 'No space left on device'
    assert partial_bag(result) == run_dir / 'bag'
    line = final_line(result)
    assert line.startswith('crane-sil: FAILED (1): node died: crane_recorder')
    assert '; cause: No space left on device; partial bag: ' in line
    assert line.endswith(f'crane-sil bag reindex {run_dir / "bag"})')


# ----------------------------------------------------------------------------- one count
@pytest.mark.reliability(
    case='late commands counted twice, differently (2 in result.yaml, 1 in analyze)',
    behaviour="result.yaml's late_commands / missed_commands and analyze use one function "
              "(metrics.run.bag_command_timing); the plant's counter is stale_command_steps "
              '("stale steps" in the progress)',
    loss='nothing')
@pytest.mark.reliability(case='a refused setpoint')
def test_result_yaml_and_analyze_count_late_and_missed_commands_alike(tmp_path):
    from crane_ros.bag.reader import read_bag
    from crane_ros.metrics import run_metrics

    bag = tmp_path / 'bag'
    w = write_synthetic_bag(bag, seconds=1.0, late=[10, 20, 30], missed=[40, 50],
                            run_info={'mode': 'realtime'}, close=False)
    w.write(names.TOPIC_FAULT, cdr.string(
        'crane_controller: setpoint_rejected: target 100.0 for trolley_x outside the '
        'workspace [-1, 30] m (stamp 5 ns)'), None)
    w.close()
    result = RunResult(EXIT_OK, bag=bag, states_recorded=1000)
    bag_timing(result, lockstep=False)
    rm = run_metrics(read_bag(bag))
    rows = {k: v for k, _, v in rm.rows()}
    assert (result.late_commands, result.missed_commands) == (3, 2)
    assert (rows['commands late'], rows['commands missed']) == (3, 2)
    # a refused setpoint is an answer, not a fault: counted on its own
    assert rows['faults'] == 1 and rows['setpoints refused'] == 1
    assert rm.faults == ['crane_plant: test: synthetic fault']


@pytest.mark.reliability(case='crane-sil status on a real-time graph')
def test_status_shows_graph_time_as_the_progress_does():
    from crane_ros.cli.graph_client import graph_time_line
    t0 = 1_798_000_000_000_000_000                       # a real-time stamp: wall clock
    assert graph_time_line(t0 + 12_345_000_000, t0) == \
        f'graph time: 12.345 s (state stamp {t0 + 12_345_000_000} ns)'
    assert graph_time_line(7, None).startswith('graph time: unknown')


# ----------------------------------------------------------------------------- input limits
@pytest.mark.reliability(
    case='scenario, parameter file or sweep spec above 1 MB (input_files.MAX_INPUT_BYTES)',
    behaviour='refused before it is parsed, exit 2 ("refused: the file has N bytes, more than '
              'the limit of 1000000 bytes (1 MB) for an input file"), so a huge file is neither '
              'loaded for minutes nor copied into run_info.yaml and the bag',
    loss='nothing')
def test_a_scenario_above_the_limit_is_refused_before_parsing(tmp_path, capsys, monkeypatch):
    from crane_ros.cli.main import main
    import crane_ros.runconfig.scenario as scenario_module

    big = tmp_path / 'big.yaml'
    text = yaml.safe_dump(SCENARIO)
    big.write_text(text + '#' * (MAX_INPUT_BYTES + 1 - len(text)) + '\n')

    def never(*_a, **_k):
        raise AssertionError('parsed')
    monkeypatch.setattr(scenario_module.yaml, 'safe_load', never)
    assert main(['run', str(big), '--out', str(tmp_path / 'runs')]) == 2
    err = capsys.readouterr().err
    assert f'{big}: <top level>: refused: the file has {MAX_INPUT_BYTES + 2} bytes, more ' \
        'than the limit' in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / 'runs').exists()


@pytest.mark.reliability(
    case='scenario, parameter file or sweep spec above 1 MB (input_files.MAX_INPUT_BYTES)')
def test_a_file_at_the_limit_is_read(tmp_path):
    from crane_ros.runconfig.scenario import load_scenario
    path = tmp_path / 'edge.yaml'
    text = yaml.safe_dump(SCENARIO)
    path.write_text(text + '#' * (MAX_INPUT_BYTES - 1 - len(text)) + '\n')
    assert path.stat().st_size == MAX_INPUT_BYTES
    assert load_scenario(path).duration == 2.0


@pytest.mark.parametrize('kind', ['parameter', 'sweep'])
@pytest.mark.reliability(
    case='scenario, parameter file or sweep spec above 1 MB (input_files.MAX_INPUT_BYTES)')
def test_parameter_files_and_sweep_specs_above_the_limit_are_refused(tmp_path, kind):
    from crane_ros.runconfig import load_param_files
    from crane_ros.sweep.spec import load_spec, SweepError
    path = tmp_path / 'big.yaml'
    path.write_text('#' * (MAX_INPUT_BYTES + 1))
    if kind == 'parameter':
        with pytest.raises(ValueError, match='refused: the file has 1000001 bytes'):
            load_param_files([path])
    else:
        with pytest.raises(SweepError, match='refused: the file has 1000001 bytes'):
            load_spec(path)


# ----------------------------------------------------------------------------- output path
@pytest.mark.parametrize('make, reason', [
    (lambda p: p.symlink_to(p), 'Symlink loop'),
    (lambda p: p.write_text('x'), 'File exists'),
    (lambda p: (p.parent / 'file').write_text('x') or None, 'Not a directory'),
])
@pytest.mark.reliability(
    case='--out a symlink loop, a file, a path below a file, on a read-only filesystem',
    behaviour='one line crane-sil: error: --out DIR: cannot create a run directory there: '
              '<reason> (e.g. Symlink loop from ..., Read-only file system: ...), exit 2, no '
              'traceback',
    loss='nothing')
def test_an_unusable_out_is_a_one_line_refusal(tmp_path, capsys, make, reason):
    from crane_ros.cli.main import main
    out = tmp_path / 'out'
    make(out)
    target = tmp_path / 'file' / 'runs' if reason == 'Not a directory' else out
    assert main(['run', 'paper_5_1_step', '--no-record', '--out', str(target)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert 'Traceback' not in err and len(lines) == 1, err
    assert lines[0].startswith(f'crane-sil: error: --out {target}: cannot create a run '
                               'directory there: ') and reason in lines[0], lines[0]


@pytest.mark.reliability(
    case='--out a symlink loop, a file, a path below a file, on a read-only filesystem')
def test_an_out_on_a_read_only_filesystem_is_a_one_line_refusal(tmp_path, capsys):
    from crane_ros.cli.main import main
    ro = tmp_path / 'ro'
    ro.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'ro,size=1m', 'tmpfs', str(ro)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {done.stderr.strip()}')
    try:
        assert main(['run', 'paper_5_1_step', '--no-record', '--out', str(ro / 'runs')]) == 2
    finally:
        subprocess.run(['umount', '-l', str(ro)], check=False)
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].endswith(
        f'cannot create a run directory there: Read-only file system: {ro / "runs"}'), lines


# ----------------------------------------------------------------------------- domain
def _bound_domain():
    """A domain whose first discovery port this test binds (as a participant would)."""
    from crane_ros.launcher.domain import domain_port_in_use
    for domain in range(150, 232):
        if domain_port_in_use(domain):
            continue
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:   # the third participant's port: the first two have left
            sock.bind(('0.0.0.0', 7400 + 250 * domain + 10 + 2 * 2))
        except OSError:
            sock.close()
            continue
        return domain, sock
    raise AssertionError('no free domain')


@pytest.mark.reliability(
    case='a second graph on a domain ($ROS_DOMAIN_ID / --domain with DDS participants on this '
         "host: one of the first 8 participants' unicast discovery ports bound, or held by "
         'another crane-sil run)',
    behaviour='refused before anything starts, exit 2: "ROS_DOMAIN_ID N (...) is in use: ...; '
              'Pick another with --domain ID (or unset ROS_DOMAIN_ID ...), or join it on '
              'purpose with --join-domain"; --join-domain runs there with a warning',
    loss='nothing (no run directory)')
def test_a_domain_in_use_is_refused_unless_joined_on_purpose(tmp_path, monkeypatch):
    from crane_ros.launcher.options import RefusedInput
    from crane_ros.launcher.runner import _domain

    domain, sock = _bound_domain()
    said: list[str] = []
    try:
        opts = _options()
        opts.domain_id = domain
        with pytest.raises(RefusedInput) as exc:
            _domain(opts, said.append)
        text = str(exc.value)
        assert text.startswith(f'ROS_DOMAIN_ID {domain} (--domain) is in use: DDS '
                               'participants are already on it')
        assert 'Pick another with --domain ID' in text and '--join-domain' in text
        monkeypatch.setenv('ROS_DOMAIN_ID', str(domain))
        opts.domain_id = None
        with pytest.raises(RefusedInput, match=r'\(\$ROS_DOMAIN_ID\) is in use'):
            _domain(opts, said.append)
        opts.join_domain = True
        lock = _domain(opts, said.append)
        assert lock.domain_id == domain
        lock.release()
        assert said and said[-1].startswith(f'warning: joining ROS_DOMAIN_ID {domain} on '
                                            'purpose (--join-domain)')
    finally:
        sock.close()


# ----------------------------------------------------------------------------- state file
def _sleeper() -> subprocess.Popen:
    return subprocess.Popen([PY, '-c', 'import time; time.sleep(60)'])


@pytest.mark.reliability(
    case='several live up/run of one user',
    behaviour='the state file has one entry per live run (by domain, pruned by pid); '
              "setpoint/status take --domain/--run, else the run of this terminal's "
              '$ROS_DOMAIN_ID, else the only live run, else refuse (exit 2) naming every live '
              'run',
    loss='nothing')
def test_the_state_file_keeps_one_entry_per_live_run(tmp_path, monkeypatch):
    from crane_ros.cli.graph_client import choose_run
    from crane_ros.launcher import rundir

    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    a, b = _sleeper(), _sleeper()
    try:
        path = rundir.write_state({'domain_id': 11, 'pid': a.pid, 'run_dir': 'A',
                                   'scenario': 'up'})
        rundir.write_state({'domain_id': 12, 'pid': b.pid, 'run_dir': 'B', 'scenario': 'up'})
        rundir.write_state({'domain_id': 13, 'pid': os.getpid(), 'run_dir': 'C'})
        assert [r['domain_id'] for r in rundir.live_runs()] == [11, 12, 13]
        rundir.remove_state(path, 13)                 # this process's run ends
        runs = rundir.live_runs()
        assert [r['run_dir'] for r in runs] == ['A', 'B']
        assert choose_run(runs, 12)['run_dir'] == 'B'   # this terminal's domain
        with pytest.raises(LookupError) as exc:
            choose_run(runs, None)
        text = str(exc.value)
        assert text.startswith('2 graphs are running: ROS_DOMAIN_ID 11 (up, pid ')
        assert 'ROS_DOMAIN_ID 12' in text and '--domain ID or --run DIR' in text
        with pytest.raises(LookupError, match="none on this terminal's ROS_DOMAIN_ID 99"):
            choose_run(runs, 99)
        a.kill()
        a.wait()
        # a dead launcher's entry is pruned: the only live run is meant
        assert choose_run(rundir.live_runs(), None)['run_dir'] == 'B'
        rundir.write_state({'domain_id': 14, 'pid': os.getpid()})
        assert 11 not in yaml.safe_load(path.read_text())['runs']
    finally:
        for p in (a, b):
            p.kill()
            p.wait()


@pytest.mark.reliability(case='several live up/run of one user')
def test_status_and_setpoint_refuse_to_guess_between_live_runs(tmp_path, monkeypatch, capsys):
    from crane_ros.cli.main import main
    from crane_ros.launcher import rundir

    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path))
    monkeypatch.delenv('ROS_DOMAIN_ID', raising=False)
    a, b = _sleeper(), _sleeper()
    try:
        rundir.write_state({'domain_id': 21, 'pid': a.pid, 'run_dir': 'A'})
        rundir.write_state({'domain_id': 22, 'pid': b.pid, 'run_dir': 'B'})
        for argv in (['status'], ['setpoint', '--trolley', '1']):
            assert main(argv) == 2
            err = capsys.readouterr().err
            assert err.startswith('crane-sil: error: 2 graphs are running: ROS_DOMAIN_ID 21')
    finally:
        for p in (a, b):
            p.kill()
            p.wait()


# ----------------------------------------------------------------------------- integration
def _wait(predicate, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.2)
    return bool(predicate())


def _up(tmp_path: Path, env: dict[str, str], name: str) -> tuple[subprocess.Popen, Path]:
    log = tmp_path / f'{name}.log'
    with open(log, 'w') as fh:
        proc = subprocess.Popen(_cli('up', '--controller', 'bhsmc', '--no-record', '--no-live',
                                     '--out',
                                     str(tmp_path / name), '--progress', 'plain'),
                                env=env, stdout=fh, stderr=subprocess.STDOUT)
    return proc, log


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.reliability(
    case='a second graph on a domain ($ROS_DOMAIN_ID / --domain with DDS participants on this '
         "host: one of the first 8 participants' unicast discovery ports bound, or held by "
         'another crane-sil run)')
@pytest.mark.reliability(case='several live up/run of one user')
def test_a_second_graph_on_a_domain_is_refused_and_clients_pick_their_run(tmp_path, rosenv):
    env = dict(rosenv, XDG_CACHE_HOME=str(tmp_path / 'cache'))
    free = {k: v for k, v in env.items() if k != 'ROS_DOMAIN_ID'}
    domain = int(env['ROS_DOMAIN_ID'])
    first, first_log = _up(tmp_path, env, 'first')
    other, other_log = _up(tmp_path, free, 'other')
    state = tmp_path / 'cache' / 'crane_ros' / 'current.yaml'
    try:
        def both_live() -> bool:
            runs = yaml.safe_load(state.read_text())['runs'] if state.exists() else {}
            return len(runs or {}) == 2
        assert _wait(both_live, 90), first_log.read_text() + other_log.read_text()
        runs = yaml.safe_load(state.read_text())['runs']
        assert domain in runs and runs[domain]['pid'] == first.pid
        # the first graph's plant is up: its domain has participants
        ok = _wait(lambda: subprocess.run(_cli('status', '--timeout', '5'), env=env,
                                          capture_output=True).returncode == 0, 90)
        assert ok, first_log.read_text()
        second = subprocess.run(_cli('run', '--no-record', '--duration', '1', '--out',
                                     str(tmp_path / 'second')), env=env,
                                capture_output=True, text=True, timeout=120)
        assert second.returncode == 2, second.stderr
        assert second.stderr.strip().splitlines()[-1].startswith(
            f'crane-sil: error: ROS_DOMAIN_ID {domain} ($ROS_DOMAIN_ID) is in use: ')
        assert '--domain ID' in second.stderr and '--join-domain' in second.stderr
        assert not (tmp_path / 'second').exists(), 'nothing created for a refused run'
        # status without a domain: two live runs, none on this terminal's: refused, named
        guess = subprocess.run(_cli('status'), env=free, capture_output=True, text=True,
                               timeout=60)
        assert guess.returncode == 2 and '2 graphs are running' in guess.stderr, guess.stderr
        assert f'ROS_DOMAIN_ID {domain}' in guess.stderr
        # this terminal's domain picks its run, and shows graph time
        mine = subprocess.run(_cli('status', '--timeout', '10'), env=env,
                              capture_output=True, text=True, timeout=60)
        assert mine.returncode == 0, mine.stderr
        assert f'graph: ROS_DOMAIN_ID {domain}, run {tmp_path / "first"}' in mine.stdout
        assert 'graph time: ' in mine.stdout and 'state stamp' in mine.stdout
    finally:
        for proc in (first, other):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        codes = [proc.wait(timeout=60) for proc in (first, other)]
    assert codes == [0, 0], first_log.read_text()[-2000:] + other_log.read_text()[-2000:]
    assert not state.exists(), 'each run removed its own entry, the last one the file'


@pytest.fixture
def small_tmpfs(tmp_path):
    """A 2 MB tmpfs (the test runs as root on this machine; else it cannot be mounted)."""
    mnt = tmp_path / 'full'
    mnt.mkdir()
    done = subprocess.run(['mount', '-t', 'tmpfs', '-o', 'size=2m', 'tmpfs', str(mnt)],
                          capture_output=True, text=True)
    if done.returncode != 0:
        pytest.skip(f'cannot mount a tmpfs here: {done.stderr.strip()}')
    yield mnt
    subprocess.run(['umount', '-l', str(mnt)], check=False)


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.reliability(
    case='full filesystem under the run directory (a 2 MB tmpfs, lock-step run of 60 s)')
def test_a_full_filesystem_is_named_in_the_last_line_with_the_partial_bag(small_tmpfs,
                                                                           rosenv):
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    proc = subprocess.run(_cli('run', 'paper_5_1_step', '--mode', 'lockstep', '--duration',
                               '60', '--out', str(small_tmpfs), '--progress', 'plain'),
                          env=env, capture_output=True, text=True, timeout=400)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert 'Traceback' not in proc.stderr
    run_dir = next(small_tmpfs.iterdir())
    bag = run_dir / 'bag'
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith('crane-sil: FAILED (1): '), last
    assert 'No space left on device' in last, last
    assert f'partial bag: {bag} (recover it with: crane-sil bag reindex {bag})' in last, last
    # result.yaml: complete, or (no space for it) absent and said so; never empty
    result = run_dir / 'result.yaml'
    if result.exists():
        data = yaml.safe_load(result.read_text())
        assert data['outcome']['ok'] is False and data['exit_code'] == 1
    else:
        assert f'cannot write {result}: No space left on device' in proc.stderr
    assert not list(run_dir.glob('.result.*')), 'no temporary file left behind'
