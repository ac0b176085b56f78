"""Faults survived by the real graph: processes killed by PID, concurrent isolated graphs.

The kills and concurrent graphs of docs/reliability.md that the launcher, recorder and plant
tests do not cover:

* SIGKILL the controller mid-run: the plant keeps stepping in safe hold (zero trolley and
  bridge force, drum holding torque), says so on ``/crane/fault``, and the bag stays valid
  for both independent readers;
* SIGKILL the fuzzy tuner of an AFBHSMC run: the controller falls back to the nominal gains
  and the loop keeps running to the end of the run;
* three graphs at once on different domains: each bag holds only its own run.

``docs/reliability.md`` lists every failure case and the test that proves it.
"""

from __future__ import annotations

import itertools
import math
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from rosgraph import wait_for
import yaml

from crane_ros.contract import names

pytestmark = [pytest.mark.integration, pytest.mark.slow]

MS = 1_000_000
PY = sys.executable


# ----------------------------------------------------------------------------- helpers

def _cli(*args: str) -> list[str]:
    return [PY, '-m', 'crane_ros.cli.main', *args]


def _mcap(bag: Path) -> Path:
    return next(Path(bag).glob('*.mcap'))


class BagTopics(dict):
    """``{topic: value}`` of a bag; a topic the bag lacks fails the test naming what it has
    (instead of ``KeyError: '/crane/effort_command'``)."""

    def __init__(self, values: dict, bag: Path):
        super().__init__(values)
        self.bag = bag

    def __missing__(self, topic: str):
        have = ', '.join(f'{t} ({len(v) if isinstance(v, list) else v})'
                         for t, v in sorted(self.items()))
        raise AssertionError(f'the bag {self.bag} has no {topic} messages: the run missed '
                             f'them (topics with messages: {have or "none"})')


def _read_bag(bag: Path) -> dict[str, list[tuple[int, bytes]]]:
    """``{topic: [(log_time, cdr), ...]}`` read with the ``mcap`` package."""
    from mcap.reader import make_reader
    out: dict[str, list[tuple[int, bytes]]] = BagTopics({}, bag)
    with open(_mcap(bag), 'rb') as fh:
        for _, channel, msg in make_reader(fh).iter_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((msg.log_time, msg.data))
    return out


def _check_bag_valid(bag: Path) -> dict[str, int]:
    """Finalised, readable by mcap (+ ROS 2 decoder) and rosbags, counts as in metadata.yaml.

    Returns the per-topic message counts.
    """
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count'] if t['message_count']}
    seen: dict[str, int] = {}
    with open(_mcap(bag), 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, _ in reader.iter_decoded_messages():
            seen[channel.topic] = seen.get(channel.topic, 0) + 1
    assert seen == counts, (seen, counts)
    seen = {}
    with AnyReader([bag]) as reader:
        for con, _, raw in reader.messages():
            reader.deserialize(raw, con.msgtype)
            seen[con.topic] = seen.get(con.topic, 0) + 1
    assert seen == counts, (seen, counts)
    return BagTopics(counts, bag)


def _held_span_ms(mcap: Path) -> float:
    """Graph ms from the last command to the newest state in the flushed part of a bag being
    written (0 before both are there)."""
    from crane_ros.bag.scan import scan_mcap

    scan = scan_mcap(mcap, tolerant=True)
    newest: dict[str, int] = {}
    for channel, _, _, _, data in scan.messages():
        topic = scan.channels[channel].topic if channel in scan.channels else ''
        if topic in (names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND):
            newest[topic] = max(newest.get(topic, 0), _js(data).stamp_ns)
    if len(newest) < 2:
        return 0.0
    return (newest[names.TOPIC_JOINT_STATES] - newest[names.TOPIC_EFFORT_COMMAND]) / MS


def _js(data: bytes):
    from crane_ros.contract.cdr import decode_joint_state
    return decode_joint_state(data)


def _fault_text(data: bytes) -> str:
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String
    return deserialize_message(data, String).data


def _scenario(**kw) -> dict:
    data = {'name': 'fault', 'mode': 'realtime', 'duration': 4.0, 'seed': 3,
            'controller': {'type': 'bhsmc', 'gain_set': 'tuned', 'trajectory': 'scurve'},
            'initial_state': [0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
            'setpoints': [{'t': 0.0, 'trolley_x': 2.0, 'bridge_y': 1.0}]}
    data.update(kw)
    return data


def _params_file(tmp_path: Path, scenario: dict, *, min_subscribers: int,
                 bag: Path | None) -> Path:
    """The launcher's merged parameter file for ``scenario`` (shipped config + scenario)."""
    from crane_ros.launcher import graph
    from crane_ros.runconfig.scenario import parse_scenario

    sc = parse_scenario(scenario, 'test')
    params = graph.build_params(sc, min_subscribers=min_subscribers, bag_path=bag)
    # No launcher publishes the t = 0 setpoint here: the controller's own parameter does.
    params['crane_controller']['ros__parameters']['initial_target'] = \
        graph.initial_setpoint(sc)
    return graph.write_params(params, tmp_path / 'params.yaml')


def _exe(name: str, params: Path) -> list[str]:
    from crane_ros.launcher import graph
    return [*graph.executable(name), '--ros-args', '--params-file', str(params)]


def _children(pid: int) -> list[int]:
    out = subprocess.run(['ps', '-o', 'pid=', '--ppid', str(pid)], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


def _child_running(launcher_pid: int, argv: list[str]) -> int:
    """PID of the launcher's child whose command line ends with ``argv`` (a console script
    runs as ``python <script> args``, so its command line is ``argv`` behind the interpreter).
    """
    found = []
    for pid in _children(launcher_pid):
        try:
            cmdline = Path(f'/proc/{pid}/cmdline').read_bytes().decode().split('\0')[:-1]
        except OSError:
            continue
        if cmdline[-len(argv):] == argv:
            found.append(pid)
    assert len(found) == 1, (argv, found)
    return found[0]


def _wait_recording(out: Path, size: int, timeout: float, proc, topic: str | None = None
                    ) -> Path:
    """Wait until the run's bag file has ``size`` bytes (and ``topic`` recorded); return the
    run directory."""
    def grown():
        files = list(out.glob('*/bag/*.mcap')) if out.exists() else []
        return (bool(files) and files[0].stat().st_size >= size
                and (topic is None or topic in _recorded_topics(files[0])))
    assert wait_for(grown, timeout, 0.2), \
        f'the run did not start recording{f" {topic}" if topic else ""}'
    assert proc.poll() is None
    return next(d for d in out.iterdir() if d.is_dir())


def _run_and_kill(tmp_path: Path, rosenv: dict, scenario: dict, process: str, *args: str,
                  size: int = 150_000, timeout: float = 60.0, topic: str | None = None):
    """``crane-sil run`` the scenario, SIGKILL its ``process`` once the bag has ``size``
    bytes (and holds ``topic``: under two busy loops the recorder had not yet matched the
    tuner's lambda1 publisher when the bag reached 150 kB), wait up to ``timeout`` s for the
    launcher to end (SIGINT after that, so the run directory is complete for the asserts).

    Returns ``(exit code or None if it had to be interrupted, launcher output, run
    directory, wall time of the kill [ns])``.
    """
    out = tmp_path / 'runs'
    sc = tmp_path / f'{scenario["name"]}.yaml'
    sc.write_text(yaml.safe_dump(scenario))
    log_path = tmp_path / 'launcher.log'
    code = None
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            _cli('run', str(sc), *args, '--no-analysis', '--progress', 'plain', '--out',
                 str(out)), env=rosenv, stdout=log, stderr=subprocess.STDOUT)
        try:
            run_dir = _wait_recording(out, size, 120.0, proc, topic)
            info = yaml.safe_load((run_dir / 'run_info.yaml').read_text())
            os.kill(_child_running(proc.pid, info['processes'][process]), signal.SIGKILL)
            kill_ns = time.time_ns()
            code = proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            pass
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(15)
    return code, log_path.read_text(), run_dir, kill_ns


def _start_graph(tmp_path: Path, rosenv: dict, procs, scenario: dict):
    """Recorder, controller and plant as three processes; wait until the loop records.

    Returns ``(bag, recorder, controller, plant)``.
    """
    bag = tmp_path / 'bag'
    params = _params_file(tmp_path, scenario, min_subscribers=2, bag=bag)
    rec = procs.start(_exe('crane_recorder', params), rosenv, 'recorder')
    ctl = procs.start(_exe('crane_controller', params), rosenv, 'controller')
    plant = procs.start(_exe('crane_plant', params), rosenv, 'plant')
    # Until the bag holds commands too: the plant starts when its two state subscribers have
    # matched, and on a loaded machine the recorder may match the controller's command
    # publisher seconds later (a lock-step run under two busy loops recorded 2159 states and
    # no command before the kill).
    running = wait_for(lambda: bag.exists() and any(bag.glob('*.mcap'))
                       and _mcap(bag).stat().st_size > 150_000
                       and names.TOPIC_EFFORT_COMMAND in _recorded_topics(_mcap(bag)),
                       90.0, 0.2)
    assert running, plant.output()[-2000:] + ctl.output()[-2000:] + rec.output()[-2000:]
    return bag, rec, ctl, plant


def _recorded_topics(mcap: Path) -> set[str]:
    """Topics with at least one message in the flushed part of a bag being written."""
    from crane_ros.bag.scan import scan_mcap

    scan = scan_mcap(mcap, tolerant=True)
    ids = {m[0] for m in scan.messages()}
    return {scan.channels[i].topic for i in ids if i in scan.channels}


# ----------------------------------------------------------------------------- tests

@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_controller_sigkill_plant_holds_safely_and_bag_stays_valid(
        tmp_path, rosenv, procs, mode):
    """Plant, controller and recorder as three real processes."""
    from crane_ros.plant import model

    bag, rec, ctl, plant = _start_graph(tmp_path, rosenv, procs, _scenario(mode=mode))

    def holds() -> int:
        return plant.output().count('crane_plant: command_timeout')

    before = holds()    # (a start-up hold under load is possible in real time)
    os.kill(ctl.pid, signal.SIGKILL)
    assert ctl.wait(10) == -signal.SIGKILL
    # The hold starts when the plant says so (lock-step: after its 1 s wall wait); waiting
    # for its log line instead of a fixed time keeps the test valid on a starved machine.
    assert wait_for(lambda: holds() > before, 30.0), plant.output()[-2000:]
    # Enough held states in the bag for the checks below (real time: the hold begins at most
    # 120 ms after the last command; lock-step is paced on the recorder).
    wanted_ms = (200 + 150) if mode == 'realtime' else (50 + 20)
    wait_for(lambda: _held_span_ms(_mcap(bag)) >= wanted_ms, 60.0, 0.2)
    assert plant.popen.poll() is None, 'the plant must survive its controller'
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()[-2000:]
    counts = _check_bag_valid(bag)
    assert counts['/crane/effort_command'] > 50

    msgs = _read_bag(bag)
    # The watchdog counts from the arrival of the last command (about its log time in the
    # bag), not from its stamp (real time: commands answer states some ms old).
    last_cmd_log, last_cmd_data = max(msgs['/crane/effort_command'])
    last_cmd = _js(last_cmd_data).stamp_ns
    states = {s.stamp_ns: s for s in (_js(d) for _, d in msgs['/crane/joint_states'])}
    swings = {s.stamp_ns: s for s in (_js(d) for _, d in msgs['/crane/swing_states'])}
    after = [k for k in sorted(states) if k > last_cmd]
    first_hold = next(k for k in after if states[k].effort[:2] == (0.0, 0.0))
    if mode == 'realtime':
        assert first_hold <= last_cmd_log + (20 + 100) * MS, 'safe hold within the time-out'
    else:   # state k+1 applies command k; from k+2 on (after the wall wait) safe hold
        # (later if the recorder missed the dead controller's last commands: a dead
        # publisher takes its unacknowledged samples with it, see docs/reliability.md; one
        # step earlier if the plant missed the last one the recorder got, the same race)
        if first_hold == last_cmd + MS:
            assert list(states[first_hold].effort[:2]) != list(_js(last_cmd_data).effort[:2]), \
                'the plant held although it had the command for the previous state'
        else:
            assert first_hold >= last_cmd + 2 * MS
    held = [k for k in after if k >= first_hold]
    assert len(held) >= (200 if mode == 'realtime' else 50), 'the plant went on stepping'
    p = model.CraneParams()
    for k in held:
        s = states[k]
        assert all(math.isfinite(v) for v in (*s.position, *s.velocity, *s.effort))
        assert s.effort[0] == 0.0 and s.effort[1] == 0.0, (k, s.effort)
        prev = swings.get(k - MS)   # the applied input was computed from the previous state
        if prev is not None and k - MS in states:
            q = (*states[k - MS].position, *prev.position)
            assert s.effort[2] == pytest.approx(model.holding_torque(q, p), rel=1e-9)
    # The plant says so on /crane/fault (its log: the recorder sometimes misses /crane/fault
    # entirely under load, see docs/reliability.md); a recorded fault must be that one.
    said = [float(line.split('[')[2].split(']')[0]) for line in plant.output().splitlines()
            if line.startswith('[ERROR] [') and 'crane_plant: command_timeout' in line]
    # (after the last command: a hold that started before it ended when it arrived)
    assert said and said[-1] >= last_cmd_log * 1e-9 - 0.1, plant.output()[-2000:]
    faults = [_fault_text(d) for _, d in msgs.get('/crane/fault', [])]
    assert all(f.startswith('crane_plant: command_') for f in faults), faults


@pytest.mark.parametrize('mode', ['realtime', 'lockstep'])
def test_tuner_sigkill_controller_falls_back_to_nominal_and_loop_keeps_running(
        tmp_path, rosenv, mode):
    duration = 4.0
    code, text, run_dir, kill_ns = _run_and_kill(
        tmp_path, rosenv, _scenario(
            name='afb', mode=mode, duration=duration,
            controller={'type': 'afbhsmc', 'gain_set': 'tuned', 'trajectory': 'scurve'}),
        'fuzzy_tuner', '--layout', 'plant,controller;fuzzy_tuner;recorder', '--keep-going',
        # lock-step at RTF 0.2 on a loaded CI machine took over 20 s
        timeout=60, topic=names.TOPIC_LAMBDA1)
    assert code == 1, text   # --keep-going: the run goes on, the exit code says what died
    assert 'node died, run goes on: crane_fuzzy_tuner' in text, text
    assert 'SIGKILL' in text
    counts = _check_bag_valid(run_dir / 'bag')
    msgs = _read_bag(run_dir / 'bag')
    lam = msgs.get('/crane/lambda1', [])
    assert lam and all(lt <= kill_ns + 200 * MS for lt, _ in lam), 'lambda1 after the kill?'
    from crane_ros.launcher.monitor import stamp_from_cdr
    last_lam = max(stamp_from_cdr(d) for _, d in lam)
    cmds = [_js(d) for _, d in msgs['/crane/effort_command']]
    after = [c for c in cmds if c.stamp_ns > last_lam]
    # the launcher saw the run reach its end (the bag may miss its last states: known loss
    # of a lagging recorder at shutdown, see docs/reliability.md)
    assert yaml.safe_load((run_dir / 'result.yaml').read_text())['graph_time'] >= duration
    assert after and (after[-1].stamp_ns - last_lam) * 1e-9 > 0.5, 'commands went on'
    assert all(math.isfinite(v) for c in after for v in c.effort)
    assert counts['/crane/effort_command'] > 500
    # the controller said so and stayed on the nominal gains (it may have fallen back
    # already before the kill, under load: it says so once per fallback)
    said = [line for line in (run_dir / 'logs' / 'plant_controller.log').read_text()
            .splitlines() if 'nominal gains in force' in line or 'lambda1 is back' in line]
    assert said and 'nominal gains in force' in said[-1], said


def test_three_graphs_at_once_have_no_cross_talk(tmp_path, rosenv):
    """Distinct initial states and setpoints; each bag holds only its own run."""
    from crane_ros.contract import names
    from crane_ros.launcher.monitor import stamp_from_cdr

    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    runs = {}
    for i, x0 in enumerate((0.0, 4.0, 8.0)):
        sc = tmp_path / f'g{i}.yaml'
        sc.write_text(yaml.safe_dump(_scenario(
            name=f'g{i}', mode='lockstep', duration=1.5,
            initial_state=[x0, 0.0, 5.0, 0.0, 0.0, 0.0],
            setpoints=[{'t': 0.0, 'trolley_x': x0}, {'t': 0.5, 'bridge_y': 1.0 + i}])))
        log = open(tmp_path / f'g{i}.log', 'w')  # noqa: SIM115
        runs[i] = (x0, log, subprocess.Popen(
            _cli('run', str(sc), '--out', str(tmp_path / f'g{i}'), '--no-analysis',
                 '--progress', 'plain'), env=env, stdout=log, stderr=subprocess.STDOUT))
    codes = {}
    for i, (_, log, proc) in runs.items():
        try:
            codes[i] = proc.wait(timeout=240)
        finally:
            if proc.poll() is None:
                proc.kill()
            log.close()
    texts = {i: (tmp_path / f'g{i}.log').read_text() for i in runs}
    assert codes == {0: 0, 1: 0, 2: 0}, texts
    domains = set()
    for i, (x0, _, _) in runs.items():
        run_dir = next((tmp_path / f'g{i}').iterdir())
        domains.add(yaml.safe_load((run_dir / 'run_info.yaml').read_text())['ros_domain_id'])
        bag = run_dir / 'bag'
        _check_bag_valid(bag)
        msgs = _read_bag(bag)
        states = [_js(d) for _, d in msgs[names.TOPIC_JOINT_STATES]]
        stamps = [s.stamp_ns for s in states]
        assert stamps == sorted(set(stamps)), f'graph {i}: duplicate or foreign states'
        assert stamps[0] == 0 and len(stamps) > 100
        # lock-step back-pressure (RecorderPacer): a recorder slowed by the other graphs slows
        # its run, it loses no state
        gaps = [(a, b) for a, b in itertools.pairwise(stamps) if b - a != 1_000_000]
        assert not gaps, f'graph {i}: {len(gaps)} gaps in the states, first {gaps[:3]}'
        # every state is this graph's: the trolley never leaves its own start
        assert max(abs(s.position[0] - x0) for s in states) < 0.5, f'graph {i}: cross-talk'
        sps = [_js(d) for _, d in msgs[names.TOPIC_SETPOINT]]
        # both setpoints, this graph's own: the t = 0 one goes over the topic too,
        # as the full target (the axes it does not name hold the initial state)
        assert list(sps[0].name) == list(names.ACTUATED_JOINTS) and sps[0].position[0] == x0
        assert [(list(s.name), list(s.position)) for s in sps[1:]] == [(['bridge_y'], [1.0 + i])]
        cmd_stamps = [stamp_from_cdr(d) for _, d in msgs[names.TOPIC_EFFORT_COMMAND]]
        assert len(cmd_stamps) == len(set(cmd_stamps)), f'graph {i}: foreign commands'
        result = yaml.safe_load((run_dir / 'result.yaml').read_text())
        assert result['graph_time'] >= 1.5, result
    assert len(domains) == 3


def test_plant_sigkill_controller_reports_stale_states_and_stops(tmp_path, rosenv, procs):
    """Real time: no complete state for ``state_timeout`` -> ``stale_state`` fault."""
    bag, rec, ctl, plant = _start_graph(tmp_path, rosenv, procs, _scenario())
    os.kill(plant.pid, signal.SIGKILL)
    kill_ns = time.time_ns()
    assert plant.wait(10) == -signal.SIGKILL
    assert wait_for(lambda: 'stale_state' in ctl.output(), 10.0), ctl.output()[-2000:]
    assert ctl.popen.poll() is None, 'the controller must survive its plant'
    rec.signal(signal.SIGINT)
    assert rec.wait(20) == 0, rec.output()[-2000:]
    _check_bag_valid(bag)
    msgs = _read_bag(bag)
    said = [float(line.split('[')[2].split(']')[0]) for line in ctl.output().splitlines()
            if line.startswith('[ERROR] [') and 'crane_controller: stale_state: ' in line]
    assert said and min(said) >= kill_ns * 1e-9, ctl.output()[-2000:]
    faults = [_fault_text(d) for _, d in msgs.get('/crane/fault', [])]
    assert all(f.startswith(('crane_controller: stale_state: ',
                             'crane_plant: command_timeout: ')) for f in faults), faults
    last_state = max(_js(d).stamp_ns for _, d in msgs['/crane/joint_states'])
    assert max(_js(d).stamp_ns for _, d in msgs['/crane/effort_command']) <= last_state


def test_model_invalid_fault_ends_the_run_cleanly_with_a_valid_bag(tmp_path, rosenv):
    """The drum pays out at 45 rad/s: braking it at full torque slacks the rope (lock-step,
    deterministic: at t = 3.35 s). A model fault, never NaN."""
    sc = tmp_path / 'slack.yaml'
    sc.write_text(yaml.safe_dump(_scenario(
        name='slack', mode='lockstep', duration=5.0,
        initial_state=[0.0, 0.0, 60.0, 0.0, 0.0, 0.0],
        initial_velocity=[0.0, 0.0, 45.0, 0.0, 0.0, 0.0],
        setpoints=[{'t': 0.0, 'drum_psi': 60.0}])))
    proc = subprocess.run(_cli('run', str(sc), '--out', str(tmp_path / 'runs'),
                               '--no-analysis', '--progress', 'plain'),
                          env=rosenv, capture_output=True, text=True, timeout=180)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 1, text
    assert 'crane_plant reported model_invalid: ' in text, text
    assert 'Traceback' not in text
    run_dir = next((tmp_path / 'runs').iterdir())
    counts = _check_bag_valid(run_dir / 'bag')
    assert counts.get('/crane/joint_states', 0) > 1000, counts
    msgs = _read_bag(run_dir / 'bag')
    # The fault itself is often missing from the bag: the run stops right after it and a
    # lagging recorder loses the tail (docs/reliability.md, known loss at shutdown).
    faults = [_fault_text(d) for _, d in msgs.get('/crane/fault', [])]
    assert all(f.startswith('crane_plant: model_invalid: ') for f in faults), faults
    for topic in ('/crane/joint_states', '/crane/swing_states'):
        for _, d in msgs[topic]:
            s = _js(d)
            assert all(math.isfinite(v) for v in (*s.position, *s.velocity, *s.effort))


@pytest.mark.reliability(
    case='reindex of a killed recording (cut short: no data end, summary, footer or '
         'metadata.yaml)')
def test_recorder_sigkill_in_a_run_then_reindex_recovers_the_bag(tmp_path, rosenv):
    """The launcher names the dead recorder and says how to recover; reindex does."""
    code, text, run_dir, kill_ns = _run_and_kill(
        tmp_path, rosenv, _scenario(name='rec', mode='lockstep', duration=30.0), 'recorder',
        '--layout', 'plant,controller,fuzzy_tuner,disturbance;recorder', size=400_000,
        timeout=30)
    assert code == 1, text
    assert 'node died: crane_recorder' in text and 'SIGKILL' in text, text
    bag = run_dir / 'bag'
    assert f'crane-sil bag reindex {bag}' in text, text
    assert not (bag / 'metadata.yaml').exists()
    killed = _mcap(bag).read_bytes()
    res = subprocess.run(_cli('bag', 'reindex', str(bag)), env=rosenv, capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    fixed = run_dir / 'bag.reindexed'
    assert f'repaired bag: {fixed} (the original is unchanged)' in res.stdout, res.stdout
    assert _mcap(bag).read_bytes() == killed and not (bag / 'metadata.yaml').exists()
    counts = _check_bag_valid(fixed)
    assert counts['/crane/joint_states'] > 100
    last_log = max(lt for msgs in _read_bag(fixed).values() for lt, _ in msgs)
    assert kill_ns - last_log <= 1_000_000_000, (kill_ns - last_log) * 1e-9


def test_a_hung_controller_does_not_pass_as_a_successful_run(tmp_path, rosenv):
    """SIGSTOP (not kill) the controller: the crane holds (command_timeout is recoverable),
    but after command_loss_timeout the plant reports command_lost and the run fails."""
    out = tmp_path / 'runs'
    sc = tmp_path / 'hung.yaml'
    sc.write_text(yaml.safe_dump(_scenario(name='hung', duration=4.0)))
    log_path = tmp_path / 'launcher.log'
    with open(log_path, 'w') as log:
        proc = subprocess.Popen(
            _cli('run', str(sc), '--layout', 'plant;controller;recorder', '--no-analysis',
                 '--progress', 'plain', '--out', str(out)),
            env=rosenv, stdout=log, stderr=subprocess.STDOUT)
        try:
            run_dir = _wait_recording(out, 150_000, 120.0, proc)
            info = yaml.safe_load((run_dir / 'run_info.yaml').read_text())
            ctl = _child_running(proc.pid, info['processes']['controller'])
            os.kill(ctl, signal.SIGSTOP)
            code = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(15)
    text = log_path.read_text()
    assert 'command_timeout' in text, text
    assert code == 1 and 'crane_plant reported command_lost' in text, text


def test_a_setpoint_at_the_workspace_edge_does_not_fault_the_model(tmp_path, rosenv):
    """Every setpoint the launcher and the controller accept must be reachable."""
    from crane_ros.control.pipeline import ControllerConfig
    from crane_ros.plant.model import CraneParams

    psi_min = ControllerConfig().workspace(CraneParams()).psi[0]
    sc = tmp_path / 'edge.yaml'
    sc.write_text(yaml.safe_dump(_scenario(
        name='edge', mode='lockstep', duration=4.0,
        initial_state=[0.0, 0.0, 2.0, 0.0, 0.0, 0.0],
        setpoints=[{'t': 0.0, 'drum_psi': float(psi_min) + 1e-9}])))
    proc = subprocess.run(_cli('run', str(sc), '--out', str(tmp_path / 'runs'),
                               '--no-analysis', '--progress', 'plain'),
                          env=rosenv, capture_output=True, text=True, timeout=180)
    text = proc.stdout + proc.stderr
    assert 'outside the workspace' not in text, text
    assert proc.returncode == 0, text
