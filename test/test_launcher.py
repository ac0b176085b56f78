"""The launcher: process manager (stand-in children), graph planning, and end-to-end runs.

Unit tests use stand-in children (``python -c ...``) only for the process manager; the
integration tests run the real nodes through ``crane-sil``.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import pytest
from rosgraph import wait_for
import yaml

from crane_ros.launcher import graph
from crane_ros.launcher.domain import acquire_domain, domain_port_in_use
from crane_ros.launcher.process import describe_exit, ProcessManager, ProcessSpec
from crane_ros.launcher.progress import format_bar, Progress
from crane_ros.runconfig import paths
from crane_ros.runconfig.scenario import load_scenario, parse_scenario, ScenarioError

PY = sys.executable


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        with open(f'/proc/{pid}/stat') as fh:
            return fh.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False


def _spec(name, code, order=0, critical=True):
    return ProcessSpec(name=name, argv=(PY, '-c', code), nodes=(f'crane_{name}',),
                       stop_order=order, critical=critical)


SLEEPER = 'import time\nwhile True: time.sleep(0.05)'
# Ends on SIGINT after writing a marker (like the recorder finalising its bag).
GRACEFUL = ('import signal, sys, time, pathlib\n'
            'def h(*a):\n'
            '    pathlib.Path(sys.argv[1]).write_text(str(time.monotonic()))\n'
            '    sys.exit(0)\n'
            'signal.signal(signal.SIGINT, h)\n'
            'print("ready", flush=True)\n'
            'while True: time.sleep(0.01)')
STUBBORN = ('import signal, time\nsignal.signal(signal.SIGINT, signal.SIG_IGN)\n'
            'signal.signal(signal.SIGTERM, signal.SIG_IGN)\nprint("ready", flush=True)\n'
            'while True: time.sleep(0.05)')
# Starts a grandchild in its own process group's... same group (the default), then sleeps.
FORKER = ('import subprocess, sys, time\n'
          'p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])\n'
          'print(p.pid, flush=True)\n'
          'while True: time.sleep(0.05)')


def _wait_log(child, text, timeout=10.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in child.log_path.read_text(errors='replace'):
            return True
        time.sleep(0.02)
    return False


# ----------------------------------------------------------------------------- process manager

@pytest.mark.parametrize('code,expected', [
    ('import sys; sys.exit(0)', 0),
    ('import sys; sys.exit(2)', 2),
    ('raise SystemExit(1)', 1),
    ('import os, signal; os.kill(os.getpid(), signal.SIGKILL)', -signal.SIGKILL),
])
def test_child_exit_is_reported_once_with_its_code(tmp_path, code, expected):
    with ProcessManager(os.environ, tmp_path) as pm:
        child = pm.start(_spec('c', code))
        assert child.wait(20.0) == expected
        exits = pm.poll()
        assert [(e.pid, e.returncode, e.expected) for e in exits] == [
            (child.pid, expected, False)]
        assert pm.poll() == []
        assert exits[0].spec.nodes == ('crane_c',)


@pytest.mark.parametrize('code,text', [
    (0, 'exited cleanly'), (1, 'crashed'), (2, 'refused its parameters'), (7, 'code 7'),
    (-9, 'SIGKILL'), (-2, 'SIGINT'), (-15, 'SIGTERM'),
])
def test_describe_exit(code, text):
    assert text in describe_exit(code)


def test_log_of_each_child_goes_to_its_file(tmp_path):
    with ProcessManager(os.environ, tmp_path / 'logs') as pm:
        a = pm.start(_spec('a', 'print("hello from a")'))
        b = pm.start(_spec('b', 'import sys; print("oops", file=sys.stderr); sys.exit(1)'))
        a.wait(20.0)
        b.wait(20.0)
        assert 'hello from a' in (tmp_path / 'logs' / 'a.log').read_text()
        assert 'oops' in (tmp_path / 'logs' / 'b.log').read_text()
        exits = {e.spec.name: e for e in pm.poll()}
        assert 'oops' in exits['b'].log_tail


def test_duplicate_names_are_refused(tmp_path):
    with ProcessManager(os.environ, tmp_path) as pm:
        pm.start(_spec('a', 'pass'))
        with pytest.raises(ValueError, match='already'):
            pm.start(_spec('a', 'pass'))


@pytest.mark.slow
def test_children_run_in_their_own_process_group(tmp_path):
    with ProcessManager(os.environ, tmp_path) as pm:
        child = pm.start(_spec('a', SLEEPER))
        assert os.getpgid(child.pid) == child.pid != os.getpgid(0)


def test_stop_is_ordered_and_graceful(tmp_path):
    """Order 0 gets SIGINT first; the 'recorder' (order 1) only after order 0 has ended."""
    m0, m1 = tmp_path / 'm0', tmp_path / 'm1'
    pm = ProcessManager(os.environ, tmp_path)
    graph_proc = pm.start(ProcessSpec('graph', (PY, '-c', GRACEFUL, str(m0)), stop_order=0))
    rec = pm.start(ProcessSpec('recorder', (PY, '-c', GRACEFUL, str(m1)), stop_order=1))
    assert _wait_log(graph_proc, 'ready') and _wait_log(rec, 'ready')
    t0 = time.monotonic()
    exits = pm.stop(5.0)
    assert time.monotonic() - t0 < 5.0
    assert {e.spec.name: e.returncode for e in exits} == {'graph': 0, 'recorder': 0}
    assert all(e.expected for e in exits)
    assert float(m0.read_text()) < float(m1.read_text())
    assert not _alive(graph_proc.pid) and not _alive(rec.pid)


@pytest.mark.slow
def test_stop_kills_a_stubborn_child_within_the_budget(tmp_path):
    pm = ProcessManager(os.environ, tmp_path)
    stubborn = pm.start(ProcessSpec('stubborn', (PY, '-c', STUBBORN), stop_order=0))
    last = pm.start(ProcessSpec('last', (PY, '-c', STUBBORN), stop_order=1))
    assert _wait_log(stubborn, 'ready') and _wait_log(last, 'ready')
    t0 = time.monotonic()
    exits = pm.stop(2.0)
    elapsed = time.monotonic() - t0
    assert elapsed < 2.5
    assert {e.returncode for e in exits} == {-signal.SIGKILL}
    assert not _alive(stubborn.pid) and not _alive(last.pid)


@pytest.mark.slow
def test_no_orphans_grandchildren_die_with_the_group(tmp_path):
    pm = ProcessManager(os.environ, tmp_path)
    child = pm.start(_spec('forker', FORKER))
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not child.log_path.read_text().strip():
        time.sleep(0.02)
    grandchild = int(child.log_path.read_text().split()[0])
    assert _alive(grandchild)
    pm.stop(3.0)
    deadline = time.monotonic() + 3
    while time.monotonic() < deadline and _alive(grandchild):
        time.sleep(0.02)
    assert not _alive(grandchild)


def test_a_crashed_childs_group_is_cleaned_up(tmp_path):
    """The child dies by itself; its grandchild must not outlive it (killpg on exit)."""
    code = FORKER.replace('while True: time.sleep(0.05)', 'time.sleep(0.3)\nraise SystemExit(1)')
    with ProcessManager(os.environ, tmp_path) as pm:
        child = pm.start(_spec('forker', code))
        assert child.wait(20.0) == 1
        grandchild = int(child.log_path.read_text().split()[0])
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline and _alive(grandchild):
            time.sleep(0.02)
        assert not _alive(grandchild)


def test_children_die_when_the_launcher_is_killed(tmp_path):
    """PR_SET_PDEATHSIG: SIGKILL of the managing process still ends its children."""
    script = (
        'import os, sys, time\n'
        'from crane_ros.launcher.process import ProcessManager, ProcessSpec\n'
        'pm = ProcessManager(os.environ, sys.argv[1])\n'
        'c = pm.start(ProcessSpec("s", (sys.executable, "-c", "import time; time.sleep(60)")))\n'
        'print(c.pid, flush=True)\n'
        'time.sleep(60)\n')
    mgr = subprocess.Popen([PY, '-c', script, str(tmp_path)], stdout=subprocess.PIPE,
                           text=True)
    try:
        child_pid = int(mgr.stdout.readline())
        assert _alive(child_pid)
        mgr.kill()
        mgr.wait(5)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and _alive(child_pid):
            time.sleep(0.02)
        assert not _alive(child_pid)
    finally:
        mgr.kill()
        mgr.wait(5)


# ----------------------------------------------------------------------------- planning

def test_default_layout_and_parse_round_trip():
    layout = graph.default_layout()
    assert layout == (('plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder', 'scene',
                       'live'),)
    assert graph.parse_layout(graph.format_layout(layout)) == layout


@pytest.mark.parametrize('text,reason', [
    ('plant', 'controller'), ('controller', 'plant'), ('plant,controller;camera', 'unknown'),
    ('plant,controller;plant', 'twice'),
])
def test_bad_layouts(text, reason):
    with pytest.raises(ValueError, match=reason):
        graph.parse_layout(text)


def test_filter_layout_drops_empty_groups():
    main = graph.parse_layout('plant,controller;fuzzy_tuner,disturbance;recorder')
    layout = graph.filter_layout(main, {'plant', 'controller', 'recorder'})
    assert layout == (('plant', 'controller'), ('recorder',))
    assert graph.filter_layout(graph.default_layout(), {'plant', 'controller'}) == (
        ('plant', 'controller'),)


def test_process_specs(tmp_path):
    main = graph.parse_layout('plant,controller;fuzzy_tuner,disturbance;recorder')
    specs = graph.process_specs(main, tmp_path / 'params.yaml')
    by = {s.name: s for s in specs}
    assert set(by) == {'plant_controller', 'fuzzy_tuner_disturbance', 'recorder'}
    pc = by['plant_controller']
    assert pc.argv[-5:] == ('plant', 'controller', '--ros-args', '--params-file',
                            str(tmp_path / 'params.yaml'))
    assert 'crane_graph' in ' '.join(pc.argv)
    assert 'crane_recorder' in ' '.join(by['recorder'].argv)
    assert by['recorder'].stop_order > pc.stop_order
    assert pc.critical and by['recorder'].critical
    assert not by['fuzzy_tuner_disturbance'].critical
    assert pc.nodes == ('crane_plant', 'crane_controller')


def _shipped(gain_set='tuned'):
    return graph.load_param_files(graph.shipped_param_files(paths.config_dir(), gain_set))


def test_the_summary_takes_states_and_graph_time_from_the_plants_own_count(tmp_path):
    # the monitor's last /diagnostics report (5 Hz) lags the plant's end by up to 0.2 s:
    # the run's summary took the states from the plant's log and the graph time from that
    # report ("2.184 s of graph time, 2310 states"); both come from the plant's count now
    from crane_ros.launcher.options import RunResult
    from crane_ros.launcher.runner import _count_states
    (tmp_path / 'plant.log').write_text(
        '[crane_plant] steps=2309 published=2310 late_commands=7 rejected_commands=0\n')
    result = RunResult(exit_code=0, graph_time=2.184, states=2185)
    _count_states(result, tmp_path, None, lambda text: None)
    assert result.states == 2310 and result.graph_time == pytest.approx(2.309)
    assert result.stale_steps == 7     # the plant's final counter, not its last report's
    stale = RunResult(exit_code=0, graph_time=2.184, states=2185)
    _count_states(stale, tmp_path / 'no-logs', None, lambda text: None)
    assert (stale.states, stale.graph_time) == (2185, 2.184)   # no count: the report's


def test_build_params_writes_the_typed_configuration():
    """The parameter file is the scenario's RunConfig, nothing re-validated or re-merged."""
    from crane_ros.runconfig import ros_parameters
    sc = load_scenario(paths.scenario_file('paper_5_1_step'))
    params = graph.build_params(sc, min_subscribers=0)
    # lock-step: the launcher sets hold_gap 0 (test_the_controller_re_anchors_after_...)
    lockstep = dataclasses.replace(sc.config.controller, hold_gap=0.0)
    assert params == ros_parameters(dataclasses.replace(sc.config, controller=lockstep),
                                    use_sim_time=True)
    assert 'import_module' not in Path(graph.__file__).read_text()   # no string imports


@pytest.mark.parametrize('mode, stop_at_end, end', [
    ('lockstep', True, 20.0), ('lockstep', False, 0.0), ('realtime', True, 0.0)])
def test_build_params_sets_lockstep_end_on_the_typed_configuration(mode, stop_at_end, end):
    # lock-step, not open-ended: the plant stops at the scenario's duration; the value is
    # the typed PlantConfig's (serialised as every other), not patched into the file
    from crane_ros.runconfig import ros_parameters
    sc = load_scenario(paths.scenario_file('paper_5_1_step')).with_overrides(mode=mode)
    params = graph.build_params(sc, min_subscribers=0, stop_at_end=stop_at_end)
    assert params['crane_plant']['ros__parameters']['lockstep_end'] == end
    plant = dataclasses.replace(sc.config.plant, lockstep_end=end)
    ctl = dataclasses.replace(sc.config.controller, hold_gap=0.0 if mode == 'lockstep'
                              else sc.config.plant.command_timeout)
    assert params == ros_parameters(dataclasses.replace(sc.config, plant=plant, controller=ctl),
                                    use_sim_time=mode == 'lockstep')


@pytest.mark.parametrize('mode, timeout, hold_gap', [
    ('realtime', 0.05, 0.05), ('realtime', 0.2, 0.2), ('lockstep', 0.05, 0.0)])
def test_the_controller_re_anchors_after_the_plants_command_timeout(mode, timeout, hold_gap):
    # the gap beyond which the plant holds is the controller's hold_gap: in real time the
    # plant's command_timeout, in lock-step 0 (a plant stepping without the command, on its
    # wall time-out, holds at once); set by the launcher, a scenario may not set it
    sc = parse_scenario({'name': 'h', 'duration': 5.0, 'mode': mode, 'parameters': {
        'crane_plant': {'command_timeout': timeout}}})
    params = graph.build_params(sc, min_subscribers=2)
    assert params['crane_controller']['ros__parameters']['hold_gap'] == hold_gap
    assert params['crane_plant']['ros__parameters']['command_timeout'] == timeout


def test_build_params_for_the_paper_5_3_scenario(tmp_path):
    sc = load_scenario(paths.scenario_file('paper_5_3_disturbed'))
    params = graph.build_params(sc, min_subscribers=5,
                                bag_path=tmp_path / 'bag', run_info_file=tmp_path / 'ri.yaml')
    assert params['/**'] == {'ros__parameters': {'use_sim_time': True}}
    plant = params['crane_plant']['ros__parameters']
    assert plant['mode'] == 'lockstep' and plant['min_subscribers'] == 5
    assert plant['initial_state'] == [0.0, 0.0, 0.0, 0.0, 0.0, 0.01]
    assert plant['m_c'] == 5000.0   # the model's parameters (shared /** in config/)
    ctl = params['crane_controller']['ros__parameters']
    assert ctl['controller_type'] == 'afbhsmc' and ctl['trajectory'] == 'flat'
    # the t = 0 setpoint goes over /crane/setpoint (an empty list is left out of the file)
    assert ctl.get('initial_target', []) in ([], '')
    assert graph.initial_setpoint(sc) == [10.0, 5.0, 15.0]
    assert ctl['lambda1_timeout'] == graph.LOCKSTEP_LAMBDA1_WAIT   # lock-step: wait for it
    dist = params['crane_disturbance']['ros__parameters']
    assert dist['pulse_joint'] == [p.joint for p in sc.disturbance.pulses]
    assert dist['pulse_amplitude'][0] == 1000.0 and dist['seed'] == 3
    rec = params['crane_recorder']['ros__parameters']
    assert rec['bag_path'] == str(tmp_path / 'bag')
    assert rec['run_info_file'] == str(tmp_path / 'ri.yaml')
    path = graph.write_params(params, tmp_path / 'params.yaml')
    assert yaml.safe_load(path.read_text()) == params
    assert '&id' not in path.read_text() and '*id' not in path.read_text(), 'rcl: no aliases'


def test_build_params_partial_initial_target_holds_the_other_joints():
    sc = load_scenario(paths.scenario_file('operator_cycle'))
    assert graph.initial_setpoint(sc) == [4.0, 3.0, 5.0]   # drum stays at the initial 5 rad
    params = graph.build_params(sc, min_subscribers=3)
    assert 'pulse_joint' not in params['crane_disturbance']['ros__parameters']  # empty lists


def test_scenario_overrides_win_and_unknown_ones_are_refused():
    base = {'name': 'o', 'duration': 5.0, 'parameters': {'crane_plant': {'substeps': 3},
                                                         '/**': {'m_c': 4000.0}}}
    sc = parse_scenario(base)
    params = graph.build_params(sc, min_subscribers=2)
    assert params['crane_plant']['ros__parameters']['substeps'] == 3
    assert params['crane_plant']['ros__parameters']['m_c'] == 4000.0
    assert params['crane_controller']['ros__parameters']['m_c'] == 4000.0
    assert 'm_c' not in params['crane_recorder']['ros__parameters']   # not its parameter
    with pytest.raises(ScenarioError) as info:
        parse_scenario({**base, 'parameters': {'crane_plant': {'substepz': 3}}}, 'x.yaml')
    assert info.value.key == 'parameters.crane_plant.substepz'
    assert 'unknown parameter' in info.value.reason and info.value.file == 'x.yaml'


def test_realtime_scenario_has_no_sim_time():
    sc = parse_scenario({'name': 'r', 'duration': 5.0, 'mode': 'realtime'})
    params = graph.build_params(sc, min_subscribers=2)
    assert params['/**']['ros__parameters']['use_sim_time'] is False
    assert params['crane_plant']['ros__parameters']['mode'] == 'realtime'
    shipped = _shipped()['crane_controller']['lambda1_timeout']
    assert params['crane_controller']['ros__parameters']['lambda1_timeout'] == shipped


def test_tests_never_write_the_users_state_file():
    """conftest points XDG_CACHE_HOME elsewhere: a test's run cannot replace (and then remove)
    the state file of a user's ``crane-sil up``."""
    from crane_ros.launcher.rundir import state_file

    assert not state_file().is_relative_to(Path.home() / '.cache'), state_file()


def test_child_env(tmp_path):
    base = {'ROS_STATIC_PEERS': '1.2.3.4', '_ROS_WHEELS_BOOTSTRAP_COMPLETE': '1',
            'LD_LIBRARY_PATH': '/x', 'HOME': '/root'}
    env = graph.child_env(base, 17, tmp_path)
    assert env['ROS_DOMAIN_ID'] == '17'
    assert env['ROS_LOG_DIR'] == str(tmp_path) and 'ROS_STATIC_PEERS' not in env
    assert env['_ROS_WHEELS_BOOTSTRAP_COMPLETE'] == '1'
    # LOCALHOST: UDP on the loopback interface through the shipped profile; rmw_fastrtps
    # keeps a profile's transports only outside LOCALHOST/SUBNET
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    profile = Path(env['FASTRTPS_DEFAULT_PROFILES_FILE'])
    assert profile.name == 'fastdds_localhost_udp.xml' and profile.is_file()
    assert 'RMW_FASTRTPS_PUBLICATION_MODE' not in env   # lock-step: rmw's default
    rt = graph.child_env(base, 1, tmp_path, asynchronous=True)   # real time over UDP
    assert 'RMW_FASTRTPS_PUBLICATION_MODE' not in rt      # a UDP write never waits: sync
    shm = graph.child_env({**base, 'CRANE_DDS_TRANSPORT': 'shm'}, 1, tmp_path,
                          asynchronous=True)
    assert shm['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in shm
    assert shm['RMW_FASTRTPS_PUBLICATION_MODE'] == 'ASYNCHRONOUS'   # shared memory, real time
    mine = graph.child_env({**base, 'CRANE_DDS_TRANSPORT': 'shm',
                            'RMW_FASTRTPS_PUBLICATION_MODE': 'SYNCHRONOUS'}, 1,
                           tmp_path, asynchronous=True)
    assert mine['RMW_FASTRTPS_PUBLICATION_MODE'] == 'SYNCHRONOUS'   # the user's setting wins
    own = graph.child_env({**base, 'FASTRTPS_DEFAULT_PROFILES_FILE': '/my.xml'}, 1, tmp_path)
    assert own['FASTRTPS_DEFAULT_PROFILES_FILE'] == '/my.xml'        # the user's profile wins
    assert own['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    with pytest.raises(ValueError, match='CRANE_DDS_TRANSPORT'):
        graph.child_env({**base, 'CRANE_DDS_TRANSPORT': 'tcp'}, 1, tmp_path)
    # the launcher's own environment after a run holds the shipped profile: still UDP; and
    # an shm run after it drops it; an empty profile variable is no profile
    again = graph.child_env({**base, **{k: env[k] for k in ('FASTRTPS_DEFAULT_PROFILES_FILE',
                                                          'ROS_AUTOMATIC_DISCOVERY_RANGE')}},
                            1, tmp_path, asynchronous=True)
    assert again['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SYSTEM_DEFAULT'
    assert 'RMW_FASTRTPS_PUBLICATION_MODE' not in again
    left = graph.child_env({**base, 'CRANE_DDS_TRANSPORT': 'shm',
                            'FASTRTPS_DEFAULT_PROFILES_FILE': str(profile)}, 1, tmp_path)
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in left
    empty = graph.child_env({**base, 'FASTRTPS_DEFAULT_PROFILES_FILE': ''}, 1, tmp_path)
    assert empty['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(profile)
    # rcl lets ROS_LOCALHOST_ONLY override the discovery range (and so rmw's transports)
    assert 'ROS_LOCALHOST_ONLY' not in graph.child_env({**base, 'ROS_LOCALHOST_ONLY': '1'}, 1,
                                                       tmp_path)
    other = graph.child_env(base, 3, tmp_path, same_venv=False, discovery_range='SUBNET',
                            static_peers='10.0.0.2')
    assert '_ROS_WHEELS_BOOTSTRAP_COMPLETE' not in other and 'LD_LIBRARY_PATH' not in other
    assert other['ROS_STATIC_PEERS'] == '10.0.0.2'
    assert other['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in other
    peers = graph.child_env(base, 3, tmp_path, static_peers='10.0.0.2')   # LOCALHOST + peers
    assert peers['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in peers


def test_acquire_domain_gives_distinct_ids_while_held():
    locks = [acquire_domain() for _ in range(5)]
    try:
        ids = [lk.domain_id for lk in locks]
        assert len(set(ids)) == 5 and all(1 <= d <= 232 for d in ids)
    finally:
        for lk in locks:
            lk.release()
    with acquire_domain(42) as lk:
        assert lk.domain_id == 42
    with pytest.raises(ValueError):
        acquire_domain(233)


def test_domain_port_probe_sees_a_bound_port():
    import socket
    free = next(d for d in range(150, 232) if not domain_port_in_use(d))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(('127.0.0.1', 7400 + 250 * free + 10))
    try:
        assert domain_port_in_use(free)
    finally:
        s.close()


def test_progress_plain_and_bar():
    out = io.StringIO()
    p = Progress(20.0, stream=out, tty=False, interval=1.0)
    p.update(0.0, 0, 0, 0, now=0.0)
    p.update(2.0, 2000, 2000, 4, now=1.0)
    snap = p.update(4.0, 4000, 4000, 4, now=2.0)
    assert snap.rtf == pytest.approx(2.0) and snap.rate == pytest.approx(2000.0)
    assert snap.late_percent == pytest.approx(0.1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 3 and all(ln.startswith('progress: t=') for ln in lines)
    assert 'RTF  2.00' in lines[-1] and 'stale steps 4' in lines[-1]
    bar = io.StringIO()
    q = Progress(10.0, stream=bar, tty=True)
    q.update(5.0, 10, 10, 0, now=0.0)
    q.finish()
    assert '\r' in bar.getvalue() and format_bar(0.5) in bar.getvalue()
    assert format_bar(2.0, 4) == '[####]' and format_bar(-1, 4) == '[----]'
    ls = Progress(10.0, stream=io.StringIO(), tty=False, lockstep=True)
    assert 'stale steps n/a' in ls.line()


# ----------------------------------------------------------------------------- CLI, no ROS

@pytest.mark.parametrize('body,key,reason', [
    ('name: x\nduration: 5\nbogus: 1\n', 'bogus', 'unknown key'),
    ('name: x\nduration: -5\n', 'duration', '(0,'),
    ('name: x\nduration: 5\nsetpoints: [{t: 1, trolley: .nan}]\n', 'setpoints[0].trolley',
     'finite'),
    ('name: x\nduration: 5\ninitial_state: [0, 0, 0, 2, 0, 0]\n', 'initial_state[3]', 'pi/2'),
    ('name: x\nduration: 5\nparameters: {crane_plant: {substepz: 2}}\n',
     'parameters.crane_plant.substepz', 'unknown parameter'),
    ('name: [x\n', '<top level>', 'not valid YAML'),
    ('name: x\nduration: 5\nparameters: {crane_plant: {substeps: 0}}\n',
     'parameters.crane_plant.substeps', 'must be in [1, 100]'),
    ('name: x\nduration: 5\nparameters: {/**: {m_c: -1.0}}\n', 'parameters./**.m_c',
     'must be > 0'),
    ('name: x\nduration: 5\nsetpoints: [{t: 0, trolley: 100}]\n', 'setpoints[0].trolley_x',
     'workspace'),
    ('name: x\nduration: 5\nsetpoints: [{t: 0, drum: -0.4}]\n', 'setpoints[0].drum_psi',
     'workspace'),
    ('name: x\nduration: 5\ninitial_state: [0, 0, 200, 0, 0, 0]\n', 'initial_state[2]',
     'max_cable_length'),
])
def test_cli_refuses_bad_scenario_files(tmp_path, capsys, body, key, reason):
    from crane_ros.cli.main import main
    path = tmp_path / 'bad.yaml'
    path.write_text(body)
    code = main(['run', str(path), '--out', str(tmp_path / 'runs'), '--no-record'])
    err = capsys.readouterr().err
    assert code == 2
    assert f'{path}: {key}: ' in err and reason in err, err
    assert not list((tmp_path / 'runs').glob('*')), 'no run directory for a refused scenario'


def test_cli_refuses_bad_options(tmp_path, capsys):
    from crane_ros.cli.main import main
    assert main(['run', 'no_such_scenario', '--out', str(tmp_path)]) == 2
    assert 'no_such_scenario' in capsys.readouterr().err
    assert main(['run', '--layout', 'plant;camera', '--out', str(tmp_path)]) == 2
    assert 'camera' in capsys.readouterr().err
    assert main(['run', '--domain', '300', '--out', str(tmp_path), '--no-record']) == 1
    assert '0..232' in capsys.readouterr().err
    assert not list(tmp_path.glob('*-*')), 'no run directory for a refused domain'
    assert main(['setpoint', '--domain', '5']) == 2
    assert 'at least one target' in capsys.readouterr().err
    assert main(['setpoint', '--drum', 'nan', '--domain', '5']) == 2
    assert '--drum: non-finite target nan for drum_psi' in capsys.readouterr().err
    # with the graph's run directory, its workspace (the one setpoint rule): not sent
    sc = load_scenario(paths.scenario_file('paper_5_1_step'))
    run = tmp_path / 'graph'
    run.mkdir()
    (run / 'run_info.yaml').write_text(graph.dump_yaml({
        'ros_domain_id': 5, 'parameters': graph.build_params(sc, min_subscribers=0)}))
    assert main(['setpoint', '--drum', '-3', '--run', str(run)]) == 1
    err = capsys.readouterr().err
    assert 'rejected: target -3.0 for drum_psi outside the workspace [0.4403, 95.6] rad' in err
    assert 'not sent' in err


# ----------------------------------------------------------------------------- integration

def _cli(*args: str) -> list[str]:
    return [PY, '-m', 'crane_ros.cli.main', *args]


@pytest.fixture
def freeenv(rosenv):
    """rosenv without ROS_DOMAIN_ID: the launcher picks a free domain (robust against other
    graphs on this host that happen to use the fixture's domain)."""
    return {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}


def _run_dir(out: Path) -> Path:
    dirs = [d for d in out.iterdir() if d.is_dir()]
    assert len(dirs) == 1, dirs
    return dirs[0]


def _bag_summary(bag: Path):
    from mcap.reader import make_reader
    mcap_file = next(bag.glob('*.mcap'))
    with open(mcap_file, 'rb') as fh:
        summary = make_reader(fh).get_summary()
    channels = {c.id: c.topic for c in summary.channels.values()}
    counts = {channels[cid]: n for cid, n in summary.statistics.channel_message_counts.items()}
    return set(channels.values()), counts


def _raw(bag: Path, topic: str) -> list[bytes]:
    from mcap.reader import make_reader
    mcap_file = next(bag.glob('*.mcap'))
    with open(mcap_file, 'rb') as fh:
        return [m.data for _, _, m in make_reader(fh).iter_messages(topics=[topic])]


def _scenario_file(tmp_path: Path, **extra) -> Path:
    data = {
        'name': 'short', 'mode': 'lockstep', 'duration': 3.0, 'seed': 5,
        'controller': {'type': 'afbhsmc', 'gain_set': 'tuned', 'trajectory': 'scurve'},
        'initial_state': [0, 0, 5.0, 0, 0, 0],
        'setpoints': [{'t': 0.0, 'trolley_x': 1.0}, {'t': 1.0, 'bridge_y': 1.0},
                      {'t': 2.0, 'drum_psi': 6.0}],
        'disturbance': {'pulses': [{'joint': 'trolley_x', 'start': 0.5, 'width': 0.3,
                                    'amplitude': 500.0}]},
    }
    data.update(extra)
    path = tmp_path / f'{data["name"]}.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
@pytest.mark.integration
def test_end_to_end_paper_5_1_lockstep(tmp_path, freeenv):
    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import JointState

    from crane_ros.contract.names import ALL_TOPICS

    out = tmp_path / 'runs'
    proc = subprocess.run(_cli('run', 'paper_5_1_step.yaml', '--mode', 'lockstep',
                               '--duration', '10', '--out', str(out)),
                          env=freeenv, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    run_dir = _run_dir(out)
    for name in ('params.yaml', 'run_info.yaml', 'logs', 'bag/metadata.yaml'):
        assert (run_dir / name).exists(), name
    logs = {p.name for p in (run_dir / 'logs').glob('*.log')}
    assert [n for n in logs if n.startswith('plant_controller') and 'recorder' in n], \
        logs   # the default layout: one process
    info = yaml.safe_load((run_dir / 'run_info.yaml').read_text())
    assert 1 <= info['ros_domain_id'] <= 232
    assert info['scenario']['name'] == 'paper_5_1_step' and info['seed'] == 1
    bag = run_dir / 'bag'
    topics, counts = _bag_summary(bag)
    assert topics >= set(ALL_TOPICS)
    # >= 10 s at 1 kHz were run; completeness of the bag is the recorder's own test (on a
    # loaded 2-core machine bursts were seen missing, reported), here: most of it is there.
    for topic in ('/crane/joint_states', '/crane/swing_states', '/crane/payload',
                  '/crane/effort_command', '/crane/reference', '/clock'):
        assert counts.get(topic, 0) >= 8000, (topic, counts)
    assert counts.get('/crane/lambda1', 0) > 0   # afbhsmc: the tuner ran
    states = _raw(bag, '/crane/joint_states')
    target = (10.0, 10.0, 15.0)
    err = [[abs(a - b) for a, b in zip(deserialize_message(states[i], JointState).position,
                                       target)] for i in (len(states) - 2001, -1)]
    # Converging: the remaining error is small against the step and still shrinking.
    for axis, (e8, e10) in enumerate(zip(*err)):
        assert e10 < 0.15 * target[axis], (axis, e8, e10)
        assert e10 <= e8 or e10 < 0.01 * target[axis], (axis, e8, e10)
    swing = deserialize_message(_raw(bag, '/crane/swing_states')[-1], JointState)
    assert max(abs(v) for v in swing.position[:2]) < 0.05, swing
    if (run_dir / 'metrics.md').exists():
        assert '|' in (run_dir / 'metrics.md').read_text()
        assert '|' in proc.stdout


@pytest.mark.slow
@pytest.mark.integration
def test_two_runs_at_once_are_isolated_and_identical(tmp_path, freeenv):
    """Same scenario and seed, concurrently, on free domains picked by the launcher.

    Deterministic, never skipped: the controller waits for each lambda1 up to 20 s (wall) and
    the plant for each command up to 30 s, so the two graphs starving each other (and
    whatever else loads the machine) slow the runs down but cannot make a controller fall
    back to the nominal gains (lock-step waits are wall-time limits, docs/reliability.md)."""
    scenario = _scenario_file(tmp_path, parameters={
        'crane_controller': {'lambda1_timeout': 20.0},
        'crane_plant': {'lockstep_wall_timeout': 30.0}})
    env = freeenv
    runs = []
    for name in ('a', 'b'):
        runs.append(subprocess.Popen(
            _cli('run', str(scenario), '--out', str(tmp_path / name), '--no-analysis'),
            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True))
    outputs = [p.communicate(timeout=240)[0] for p in runs]
    assert [p.returncode for p in runs] == [0, 0], outputs
    for out in outputs:
        done = re.search(r'done: ([0-9.]+) s of graph time', out)
        assert done and float(done.group(1)) >= 3.0, out
    dirs = [_run_dir(tmp_path / n) for n in ('a', 'b')]
    domains = [yaml.safe_load((d / 'run_info.yaml').read_text())['ros_domain_id']
               for d in dirs]
    assert domains[0] != domains[1]
    from crane_ros.launcher.monitor import stamp_from_cdr
    states = []
    for d in dirs:
        raw = _raw(d / 'bag', '/crane/joint_states')
        stamps = [stamp_from_cdr(m) for m in raw]
        assert stamps == sorted(set(stamps)), 'duplicate or foreign states: cross-talk'
        # Beginning and bulk of the run; not its last states: two lock-step graphs on two
        # cores can starve a recorder past its publishers' history at the end of a run
        # (docs/reliability.md, "Known loss"). The launcher's own view checks the end above.
        assert stamps[0] == 0 and len(stamps) >= 1500
        swing = _raw(d / 'bag', '/crane/swing_states')
        states.append(({stamp_from_cdr(m): m for m in raw},
                       {stamp_from_cdr(m): m for m in swing}))
        assert len(_raw(d / 'bag', '/crane/setpoint')) == 3   # t = 0, 1 and 2 s, sent by us
        assert len(_raw(d / 'bag', '/crane/disturbance')) == 2   # one pulse: two edges
    fallbacks = [d for d in dirs
                 if 'nominal gains in force' in (next((d / 'logs').glob('plant_controller*.log'))
                                                 .read_text(errors='replace'))]
    assert not fallbacks, f'a controller fell back to nominal lambda1 in {fallbacks}'
    for topic, name in enumerate(('/crane/joint_states', '/crane/swing_states')):
        # identical bytes (stamp, names, values) for every common stamp
        a, b = states[0][topic], states[1][topic]
        common = [t for t in set(a) & set(b) if t <= 3_000_000_000]
        assert len(common) >= 1000, f'{name}: only {len(common)} common stamps up to 3 s'
        differ = [t for t in sorted(common) if a[t] != b[t]]
        assert differ == [], (f'lock-step runs differ on {name}: {len(differ)} of '
                              f'{len(common)} common states, the first at '
                              f'{differ[0] * 1e-9:.3f} s (setpoints of run a: '
                              f"{_raw(dirs[0] / 'bag', '/crane/setpoint')!r:.300})")


def _all_dead(pids: list[int], timeout: float) -> float:
    """Seconds until every pid has ended (``timeout`` if some are still alive then)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if not [p for p in pids if _alive(p)]:
            return time.monotonic() - t0
        time.sleep(0.02)
    return timeout


def _stopped(pid: int) -> bool:
    """Whether ``pid`` is stopped by a signal (state T in /proc/<pid>/stat)."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
    except OSError:
        return False
    return stat.rsplit(')', 1)[1].split()[0] == 'T'


def _children(pid: int) -> list[int]:
    out = subprocess.run(['ps', '-o', 'pid=', '--ppid', str(pid)], capture_output=True,
                         text=True).stdout
    return [int(p) for p in out.split()]


def _start_and_wait(tmp_path, env, args, until_t=1.0, timeout=120.0):
    """Start crane-sil; return once its progress shows graph time >= ``until_t``."""
    log = open(tmp_path / 'launcher.log', 'w+')  # noqa: SIM115 (returned, closed by caller)
    proc = subprocess.Popen(_cli(*args, '--progress', 'plain', '--progress-interval', '0.2'),
                            env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.1)
        times = [float(ln.split('t=')[1].split('/')[0].split()[0])
                 for ln in (tmp_path / 'launcher.log').read_text().splitlines()
                 if ln.startswith('progress: t=')]
        if times and times[-1] >= until_t:
            break
    return proc, log


@pytest.mark.slow
@pytest.mark.integration
def test_sigint_mid_run_stops_everything_within_5_s(tmp_path, freeenv):
    proc, _log = _start_and_wait(tmp_path, freeenv, [
        'run', 'paper_5_2_trapezoid', '--mode', 'lockstep', '--out', str(tmp_path / 'runs')])
    assert proc.poll() is None, (tmp_path / 'launcher.log').read_text()
    children = _children(proc.pid)
    assert children   # one process in the default layout
    proc.send_signal(signal.SIGINT)
    elapsed = _all_dead(children, 10.0)
    code = proc.wait(timeout=30)
    text = (tmp_path / 'launcher.log').read_text()
    assert code == 130, text
    assert elapsed < 5.0, f'children ended {elapsed:.2f} s after SIGINT'
    assert not [p for p in children if _alive(p)], 'orphans left'
    run_dir = _run_dir(tmp_path / 'runs')
    assert (run_dir / 'bag' / 'metadata.yaml').is_file(), 'bag not finalised'
    _, counts = _bag_summary(run_dir / 'bag')
    assert counts['/crane/joint_states'] > 100
    assert 'SIGINT' in text


@pytest.mark.slow
@pytest.mark.integration
def test_a_node_that_dies_ends_the_run_naming_it(tmp_path, freeenv):
    """SIGKILL the controller (its own process here): exit 1, the message names it."""
    proc, _log = _start_and_wait(tmp_path, freeenv, [
        'run', 'paper_5_1_step', '--controller', 'bhsmc', '--mode', 'lockstep',
        '--layout', 'plant;controller;recorder', '--out', str(tmp_path / 'runs')])
    assert proc.poll() is None, (tmp_path / 'launcher.log').read_text()
    run_dir = _run_dir(tmp_path / 'runs')
    argv = yaml.safe_load((run_dir / 'run_info.yaml').read_text())['processes']['controller']
    ctl = [p for p in _children(proc.pid)
           if Path(f'/proc/{p}/cmdline').read_text().split('\0')[:len(argv)] == argv
           or 'crane_controller' in Path(f'/proc/{p}/cmdline').read_text()]
    assert len(ctl) == 1
    children = _children(proc.pid)
    os.kill(ctl[0], signal.SIGKILL)
    code = proc.wait(timeout=30)
    text = (tmp_path / 'launcher.log').read_text()
    assert code == 1, text
    assert 'crane_controller' in text and 'SIGKILL' in text, text
    assert not [p for p in children if _alive(p)]
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()


@pytest.mark.integration
def test_refused_node_parameters_stop_the_run_before_any_process_starts(tmp_path, freeenv):
    """A value the node would refuse (the tuner's ``warn_period``): the typed run
    configuration holds every node's parameter class, so the launcher refuses it before any
    process starts (exit 2, file and key path named) instead of a node exiting 2 mid-start."""
    scenario = _scenario_file(tmp_path, name='refused',
                              parameters={'crane_fuzzy_tuner': {'warn_period': -1.0}})
    proc = subprocess.run(_cli('run', str(scenario), '--out', str(tmp_path / 'runs'),
                               '--no-record'),
                          env=freeenv, capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 2, text
    assert 'refused.yaml: parameters.crane_fuzzy_tuner.warn_period: must be > 0' in text, text
    assert not (tmp_path / 'runs').exists() or not any((tmp_path / 'runs').iterdir()), \
        'a run directory was made for a refused scenario'


@pytest.mark.slow
@pytest.mark.integration
def test_a_fault_ends_the_run_naming_node_and_reason(tmp_path, freeenv):
    """The paper's printed gains diverge on the consistent model: an explicit fault."""
    proc = subprocess.run(_cli('run', 'paper_5_1_step', '--gain-set', 'paper', '--controller',
                               'bhsmc', '--trajectory', 'step', '--duration', '3', '--out',
                               str(tmp_path / 'runs')),
                          env=freeenv, capture_output=True, text=True, timeout=120)
    text = proc.stdout + proc.stderr
    assert proc.returncode == 1, text
    assert 'fault at t=' in text and 'crane_controller reported' in text, text
    run_dir = _run_dir(tmp_path / 'runs')
    assert (run_dir / 'bag' / 'metadata.yaml').is_file(), 'bag finalised after a fault'
    assert yaml.safe_load((run_dir / 'result.yaml').read_text())['exit_code'] == 1


@pytest.mark.slow
@pytest.mark.integration
@pytest.mark.reliability(
    case='crane-sil status on a real-time graph',
    behaviour="shows graph time (stamp minus the plant's state 0), as the progress does, not "
              'the wall-clock stamp',
    loss='nothing')
def test_up_setpoint_status_and_ctrl_c(tmp_path, rosenv):
    env = dict(rosenv, XDG_CACHE_HOME=str(tmp_path / 'cache'))
    log = open(tmp_path / 'up.log', 'w+')  # noqa: SIM115 (closed in finally)
    up = subprocess.Popen(_cli('up', '--controller', 'bhsmc', '--no-record', '--out',
                               str(tmp_path / 'runs'), '--progress', 'plain', '--no-live'),
                          env=env, stdout=log, stderr=subprocess.STDOUT, text=True)
    try:
        state = tmp_path / 'cache' / 'crane_ros' / 'current.yaml'
        deadline = time.monotonic() + 60
        status = None
        while time.monotonic() < deadline and up.poll() is None:
            if state.exists():
                status = subprocess.run(_cli('status', '--timeout', '2'), env=env,
                                        capture_output=True, text=True, timeout=60)
                if status.returncode == 0:
                    break
            time.sleep(0.5)
        assert status is not None and status.returncode == 0, (tmp_path / 'up.log').read_text()
        assert 'trolley_x' in status.stdout and 'cable_delta' in status.stdout
        runs = yaml.safe_load(state.read_text())['runs']    # one entry per live run
        assert list(runs) == [int(rosenv['ROS_DOMAIN_ID'])]
        assert runs[int(rosenv['ROS_DOMAIN_ID'])]['pid'] == up.pid
        assert re.search(r'^graph time: \d+\.\d{3} s \(state stamp \d+ ns\)$', status.stdout,
                         re.MULTILINE), status.stdout   # graph time, as the progress shows
        sp = subprocess.run(_cli('setpoint', '--trolley', '0.5', '-y', '0.2'), env=env,
                            capture_output=True, text=True, timeout=60)
        assert sp.returncode == 0, sp.stdout + sp.stderr
        assert 'trolley_x=0.5' in sp.stdout

        def trolley() -> float:
            # (a fresh process each time: discovery takes seconds on a loaded machine)
            out = subprocess.run(_cli('status', '--timeout', '10'), env=env,
                                 capture_output=True, text=True, timeout=60).stdout
            row = [ln for ln in out.splitlines() if ln.startswith('| trolley_x')]
            return float(row[0].split('|')[2]) if row else float('nan')
        deadline = time.monotonic() + 60
        moved = float('nan')
        while time.monotonic() < deadline:
            moved = trolley()
            if moved > 0.05:
                break
            time.sleep(0.5)
        assert moved > 0.05, 'the setpoint did not move the trolley'
        children = _children(up.pid)
        up.send_signal(signal.SIGINT)
        assert _all_dead(children, 10.0) < 5.0, 'children still alive 5 s after SIGINT'
        assert up.wait(timeout=30) == 0, (tmp_path / 'up.log').read_text()
        assert not state.exists(), 'the state file is removed at the end'
    finally:
        if up.poll() is None:
            up.kill()
            up.wait()
        log.close()


@pytest.mark.parametrize('code,log,expected', [
    (2, "[INFO] error_scale=[1.0]\nerror: parameter 'substeps' must be in [1, 100], got 0",
     "refused its parameters (exit code 2): error: parameter 'substeps' must be in [1, 100], "
     'got 0'),
    (1, 'Traceback (most recent call last):\n  File "x"\nRuntimeError: boom',
     'crashed (exit code 1): RuntimeError: boom'),
    (-9, '[ERROR] something earlier', 'killed by SIGKILL'),
    (1, '[INFO] error_scale=[1.0]', 'crashed (exit code 1)'),
    # a full disk: the OS error, not the closing counters (whose 'fault=None' looked like a
    # hint and was shown instead)
    (1, '[ERROR] [1.5] [crane_recorder]: cannot write the bag: [Errno 28] No space left on '
        'device\nerror closing crane_recorder: [Errno 28] No space left on device\n'
        '[crane_plant] steps=6569 published=6570 late_commands=0 fault=None',
     'crashed (exit code 1): error closing crane_recorder: [Errno 28] No space left on device'),
    (1, '[crane_plant] steps=1 published=2 fault=None', 'crashed (exit code 1)'),
])
@pytest.mark.reliability(
    case='full filesystem under the run directory (a 2 MB tmpfs, lock-step run of 60 s)',
    behaviour='the recorder fails ("cannot write the bag: [Errno 28] No space left on device"), '
              'its process exits 1; the last line: crane-sil: FAILED (1): node died: ... No '
              'space left on device; partial bag: <bag> (recover it with: crane-sil bag reindex '
              "<bag>); the cause comes from the node's log, else from a filesystem with no "
              'space left',
    loss='the states after the disk filled; result.yaml when there is no room for it (said on '
         'the console)')
def test_exit_messages_name_node_process_and_reason(code, log, expected):
    from crane_ros.launcher.process import ChildExit
    from crane_ros.launcher.report import describe as _describe
    spec = ProcessSpec('plant_controller', ('x',), ('crane_plant', 'crane_controller'))
    text = _describe(ChildExit(spec, 42, code, False, log))
    assert text.startswith('crane_plant + crane_controller (process plant_controller), pid 42, ')
    assert text.endswith(expected), text


def test_freeze_stops_producers_before_the_recorder_is_stopped(tmp_path):
    """SIGSTOP the producers; they resume only to handle their SIGINT; all within budget."""
    counter = ('import itertools, signal, sys, time, pathlib\n'
               'p = pathlib.Path(sys.argv[1])\n'
               'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n'
               'for i in itertools.count():\n'
               '    p.write_text(str(i)); time.sleep(0.005)\n')
    pm = ProcessManager(os.environ, tmp_path)
    prod = pm.start(ProcessSpec('producer', (PY, '-c', counter, str(tmp_path / 'n')),
                                stop_order=0))
    rec = pm.start(ProcessSpec('recorder', (PY, '-c', GRACEFUL, str(tmp_path / 'm')),
                               stop_order=1))
    assert _wait_log(rec, 'ready')
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline and not (tmp_path / 'n').exists():
        time.sleep(0.02)
    import threading
    result = {}
    t0 = time.monotonic()
    stopper = threading.Thread(target=lambda: result.update(exits=pm.stop(5.0, freeze=0.8)))
    stopper.start()
    assert wait_for(lambda: _stopped(prod.pid), 5.0), 'the producer was not frozen'
    n1 = (tmp_path / 'n').read_text()
    time.sleep(0.3)
    n2 = (tmp_path / 'n').read_text()
    stopper.join(10)
    assert n1 == n2, 'the producer kept running during the freeze'
    assert time.monotonic() - t0 < 5.0
    codes = {e.spec.name: e.returncode for e in result['exits']}
    assert codes == {'producer': 0, 'recorder': 0}
    assert not _alive(prod.pid) and not _alive(rec.pid)


@pytest.mark.parametrize('name', ['paper_5_1_step', 'paper_5_2_trapezoid', 'paper_5_3_disturbed',
                                  'operator_cycle', None])
def test_shipped_scenarios_pass_the_pre_start_checks(name):
    from crane_ros.cli.launch import UP_SCENARIO
    sc = (load_scenario(paths.scenario_file(name)) if name
          else parse_scenario(UP_SCENARIO))
    params = graph.build_params(sc, min_subscribers=0)
    assert set(params) >= {'crane_plant', 'crane_controller', 'crane_disturbance'}


@pytest.mark.slow
@pytest.mark.integration
def test_realtime_run_holds_the_cpu_latency_request_and_releases_it(tmp_path, freeenv):
    """``CRANE_CPU_DMA_LATENCY=0``: the launcher holds the PM QoS request for the real-time
    run (root) or says why not; the machine's value is back afterwards."""
    import struct
    dev = Path('/dev/cpu_dma_latency')

    def current() -> int | None:
        try:
            return struct.unpack('i', dev.read_bytes()[:4])[0]
        except OSError:
            return None

    before = current()
    env = {**freeenv, 'CRANE_CPU_DMA_LATENCY': '0'}
    out = subprocess.run(_cli('run', 'paper_5_1_step', '--mode', 'realtime', '--duration', '1',
                              '--no-analysis', '--progress', 'plain', '--out',
                              str(tmp_path / 'runs')),
                         env=env, capture_output=True, text=True, timeout=120)
    text = out.stdout + out.stderr
    assert out.returncode == 0, text
    writable = os.access(dev, os.W_OK)
    assert ('CPU wake-up latency request of 0 us held' if writable else
            'CRANE_CPU_DMA_LATENCY=0 not applied') in text, text
    assert current() == before   # released with the run
    lock = subprocess.run(_cli('run', 'paper_5_1_step', '--mode', 'lockstep', '--duration',
                               '0.2', '--no-analysis', '--no-record', '--progress', 'plain',
                               '--out', str(tmp_path / 'ls')),
                          env=env, capture_output=True, text=True, timeout=120)
    assert lock.returncode == 0 and 'wake-up latency' not in lock.stdout + lock.stderr, \
        lock.stdout + lock.stderr   # lock-step: not asked


@pytest.mark.slow
@pytest.mark.integration
def test_a_plant_slower_than_real_time_keeps_reporting(tmp_path, freeenv):
    """A real-time plant whose step costs more than 1 ms (100 RK4 sub-steps: 2.5 ms for the
    integration alone here, 0.5 ms with 20)
    cannot keep pace: it resynchronises and says so, while its executor keeps publishing
    /diagnostics (the launcher's progress moves at least every 2 s) and the run ends
    normally. Before: a command answering the latest state started the next catch-up step
    at once, on whichever thread delivered it, without end; the executor's timers waited
    for seconds (diagnostics gaps of 1-2 s in a layout whose DDS writes cost the plant 1 ms a
    step, on a quiet machine) and the launcher ended the run: 'the graph stalled: no state
    for 10 s'."""
    from rosgraph import ProgressReader

    from crane_ros.runconfig.paths import scenario_file
    scenario = yaml.safe_load(scenario_file('paper_5_1_step').read_text())
    scenario['parameters'] = {'crane_plant': {'substeps': 100}}
    (tmp_path / 'slow.yaml').write_text(yaml.safe_dump(scenario))
    proc = subprocess.Popen(_cli('run', str(tmp_path / 'slow.yaml'), '--mode', 'realtime',
                                 '--duration', '3', '--no-analysis', '--progress', 'plain',
                                 '--progress-interval', '0.1', '--out', str(tmp_path / 'runs')),
                            # the reference step: the compiled one keeps pace with 100 substeps
                            env=dict(freeenv, CRANE_JIT='0'), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    progress = ProgressReader(proc)
    try:
        code = proc.wait(180)
    finally:
        if proc.poll() is None:
            proc.kill()
    progress.join(10)
    tail = ''.join(progress.lines[-30:])
    assert code == 0, tail
    moving = [w for w, g in progress.samples if g > 0.0]
    assert moving, tail
    longest = progress.longest_standstill(moving[0], math.inf)
    assert longest < 2.0, f'the progress stood still {longest:.2f} s:\n' + tail
    log = '\n'.join(p.read_text() for p in _run_dir(tmp_path / 'runs').glob('logs/*.log'))
    assert 'steps behind wall time; resynchronising' in log, 'the plant kept pace: no test'
