"""The step kernel (crane_ros/control/closed_loop.py), local delivery (crane_ros/nodes/local.py).

Unit tests of the state join and the lambda1 arbitration, then the two integration claims of
local delivery and the merged kernel: a lock-step graph gives the same bag (states and
commands, bit for bit) with local delivery on (one process) and off (main's three-process
layout over DDS), and ``simulate`` gives the same states as that graph, state by state.
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from test_launcher import _scenario_file
import yaml

from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.control.closed_loop import ControlKernel, StampJoin
from crane_ros.control.pipeline import StepOutput
from crane_ros.control.simulate import make_controller
from crane_ros.nodes.local import local_subscriptions, LocalBus, LocalPublisher

MS = 1_000_000
NOMINAL = tuple(TUNED_GAINS.lambda1)


def _lam(*ratios: float) -> tuple[float, ...]:
    """A lambda1 as ratios of the nominal one."""
    return tuple(r * v for r, v in zip(ratios, NOMINAL))
X0 = [0.0, 0.0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _kernel(lockstep: bool = True, publishers: int = 1):
    clock = Clock()
    out: list[tuple[int, StepOutput]] = []
    logs: list[tuple[str, str, str]] = []
    faults: list[tuple[str, str]] = []
    k = ControlKernel(make_controller('afbhsmc'), lockstep=lockstep,
                      emit=lambda s, o: out.append((s, o)),
                      on_fault=lambda c, t: faults.append((c, t)),
                      log=lambda *a: logs.append(a), lambda1_publishers=lambda: publishers,
                      clock=clock)
    return k, out, logs, clock, faults


def _lam_used(kernel: ControlKernel, out, monkeypatch) -> list:
    """Record the lambda1 each Controller.step got."""
    seen = []
    step = kernel.ctl.step

    def spy(t_ns, x, lam=None):
        seen.append(None if lam is None else tuple(lam))
        return step(t_ns, x, lam)
    monkeypatch.setattr(kernel.ctl, 'step', spy)
    return seen


def test_lockstep_state_k_waits_for_lambda1_k_minus_1(monkeypatch):
    k, out, _, _, _ = _kernel()
    seen = _lam_used(k, out, monkeypatch)
    k.add_state(0, X0)                       # the first state: no lambda1 yet, no wait
    assert [s for s, _ in out] == [0] and seen == [None]
    k.add_state(MS, X0)                      # needs lambda1 stamped 0
    assert len(out) == 1 and k.waiting is not None
    k.add_lambda1(0, _lam(1.2, 1.1, 0.9))
    assert [s for s, _ in out] == [0, MS] and seen[-1] == _lam(1.2, 1.1, 0.9)
    k.add_lambda1(MS, _lam(1.3, 1.1, 0.9))    # already there: state 2 computes at once
    k.add_state(2 * MS, X0)
    assert seen[-1] == _lam(1.3, 1.1, 0.9) and k.waiting is None


@pytest.mark.parametrize('bad', [_lam(math.nan, 1, 1), _lam(-1, 1, 1), _lam(21, 1, 1)])
def test_lambda1_out_of_bounds_is_ignored_and_the_nominal_gains_answer(bad, monkeypatch):
    k, out, logs, _, _ = _kernel()
    seen = _lam_used(k, out, monkeypatch)
    k.add_state(0, X0)
    k.add_state(MS, X0)
    k.add_lambda1(0, bad)                    # seen (k-1 arrived) but refused
    assert seen[-1] == NOMINAL and k.n_nominal_fallbacks == 1
    assert any('lambda1 ignored' in t for _, _, t in logs)


def test_lambda1_timeout_falls_back_then_runs_free_until_lambda1_returns(monkeypatch):
    k, out, logs, clock, _ = _kernel()
    seen = _lam_used(k, out, monkeypatch)
    k.add_state(0, X0)
    k.add_state(MS, X0)
    clock.t = 0.01
    k.poll()
    assert k.waiting is not None             # within lambda1_timeout (0.05 s)
    clock.t = 0.2
    k.poll()
    assert k.waiting is None and seen[-1] == NOMINAL
    k.add_state(2 * MS, X0)                  # stalled: no wall-time wait per step
    assert k.waiting is None and seen[-1] == NOMINAL
    k.add_lambda1(2 * MS, _lam(1.2, 1.2, 0.8))
    k.add_state(3 * MS, X0)
    assert seen[-1] == _lam(1.2, 1.2, 0.8)
    assert any('lambda1 is back' in t for _, _, t in logs)


def test_realtime_uses_the_latest_fresh_lambda1_and_never_waits(monkeypatch):
    k, out, _, _, _ = _kernel(lockstep=False)
    seen = _lam_used(k, out, monkeypatch)
    k.add_state(0, X0)
    k.add_state(MS, X0)
    assert seen[-1] == NOMINAL               # nothing yet: nominal, no wait
    k.add_lambda1(MS, _lam(1.2, 1.2, 0.8))
    k.add_state(2 * MS, X0)
    assert seen[-1] == _lam(1.2, 1.2, 0.8)
    k.add_state(200 * MS, X0)                # 199 ms old > lambda1_timeout: nominal
    assert seen[-1] == NOMINAL


def test_tuner_gone_means_nominal_at_full_speed():
    k, out, _, _, _ = _kernel(publishers=0)
    k.add_state(0, X0)
    k.add_lambda1(0, NOMINAL)
    k.add_state(MS, X0)
    k.add_state(2 * MS, X0)                  # no lambda1 1, no publisher: no wait
    assert [s for s, _ in out] == [0, MS, 2 * MS]


@pytest.mark.parametrize('order', [(0, 1), (1, 0)])
def test_state_join_by_stamp_in_either_order(order):
    k, out, _, _, _ = _kernel(lockstep=False)
    halves = {0: ([1.0, 2.0, 5.0], [0.1, 0.2, 0.3]), 1: ([0.01, 0.02, 0.0], [0.0, 0.0, 0.0])}
    for side in order:
        k.add_half(side, 7 * MS, *halves[side])
    assert len(out) == 1 and out[0][0] == 7 * MS
    k.add_half(0, 5 * MS, *halves[0])        # older than the last computed state: dropped
    k.add_half(1, 5 * MS, *halves[1])
    assert len(out) == 1


def test_controller_fault_is_latched():
    k, out, _, _, faults = _kernel(lockstep=False)
    bad = list(X0)
    bad[3] = 2.0                             # swing beyond max_swing
    k.add_state(0, bad)
    k.add_state(MS, X0)
    assert out == [] and faults and faults[0][0] == 'diverged'


def test_stamp_join_restarts_when_a_stream_goes_back():
    j = StampJoin(4)
    assert j.add(0, 5, ((0, 0, 0), (0, 0, 0))) is None
    assert j.add(1, 5, ((1, 1, 1), (1, 1, 1))) is not None
    assert j.add(0, 3, ((0, 0, 0), (0, 0, 0))) is None and j.last == [3, None]


# ----------------------------------------------------------------------------- local bus

def test_bus_delivers_breadth_first_without_recursion():
    bus = LocalBus(['plant', 'controller'])
    seen: list[tuple[str, int]] = []

    def plant(cmd: int) -> None:
        seen.append(('plant', cmd))
        if cmd < 3:
            bus.publish('state', cmd + 1)    # a lock-step plant steps on the command

    def controller(state: int) -> None:
        seen.append(('controller', state))
        bus.publish('command', state)
    bus.subscribe('state', controller)
    bus.subscribe('command', plant)
    bus.publish('state', 0)
    assert seen == [('controller', 0), ('plant', 0), ('controller', 1), ('plant', 1),
                    ('controller', 2), ('plant', 2), ('controller', 3), ('plant', 3)]
    assert bus.pending == 0 and bus.delivered == 8


def test_bus_yields_to_the_executor_when_its_budget_is_spent(monkeypatch):
    from crane_ros.nodes import local
    monkeypatch.setattr(local, 'DRAIN_BUDGET_S', -1.0)   # spent at once
    bus = LocalBus(['plant', 'controller'])
    wakes = []
    bus.wake = lambda: wakes.append(1)
    bus.subscribe('a', lambda v: bus.publish('a', v + 1) if v < 5 else None)
    bus.publish('a', 0)
    assert wakes == [1] and bus.pending == 1
    while bus.pending:
        bus.drain()
    assert bus.delivered == 6


class _Pub:
    def __init__(self, count: int) -> None:
        self.count = count
        self.sent: list[bytes] = []

    def get_subscription_count(self) -> int:
        return self.count

    def publish(self, data: bytes) -> None:
        self.sent.append(data)


@pytest.mark.parametrize('remote', [0, 2])
def test_local_publisher_records_and_skips_unheard_dds_writes(remote):
    bus = LocalBus(['plant', 'recorder'])
    recorded = []
    bus.set_recorder('/crane/joint_states', lambda t, d, ns: recorded.append((t, d)))
    pub = _Pub(remote)
    out = LocalPublisher(pub, bus, '/crane/joint_states')
    out.publish(b'abc')
    assert recorded == [('/crane/joint_states', b'abc')]
    assert pub.sent == ([b'abc'] if remote else []) and out.skipped == (0 if remote else 1)
    plain = LocalPublisher(_Pub(0), None, '/crane/joint_states')
    assert plain.remote()                    # without a bus: always published


def test_local_edges_of_a_layout(monkeypatch):
    topics = ['/crane/joint_states', '/crane/setpoint', '/clock', '/crane/lambda1']
    all_in_one = local_subscriptions(
        ['plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder'], topics)
    assert all_in_one.count('/crane/joint_states') == 4   # controller, tuner, dist., recorder
    assert '/crane/setpoint' not in all_in_one and '/clock' in all_in_one
    assert local_subscriptions(['plant', 'controller'], topics) == [
        '/crane/joint_states', '/crane/swing_states', '/crane/effort_command']
    assert local_subscriptions(['recorder'], topics) == []
    monkeypatch.setenv('CRANE_LOCAL_DELIVERY', '0')
    assert local_subscriptions(['plant', 'controller'], topics) == []


# ----------------------------------------------------------------------------- graph vs study

ALL_IN_ONE = 'plant,controller,fuzzy_tuner,disturbance,recorder'
MAIN_LAYOUT = 'plant,controller;fuzzy_tuner,disturbance;recorder'


def _scenario(tmp_path: Path) -> Path:
    """The short lock-step afbhsmc scenario of test_launcher (setpoints on three axes, a
    trolley pulse), named ``kernel``."""
    return _scenario_file(tmp_path, name='kernel')


def _run(tmp_path: Path, env: dict, name: str, layout: str, local: bool) -> Path:
    out = tmp_path / name
    env = {**env, 'CRANE_LOCAL_DELIVERY': '1' if local else '0'}
    proc = subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', 'run',
                           str(_scenario(tmp_path)), '--layout', layout, '--out', str(out),
                           '--no-analysis'], env=env, capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (run_dir,) = [d for d in out.iterdir() if d.is_dir()]
    return run_dir


def _by_stamp(bag: Path, topic: str) -> dict[int, bytes]:
    from crane_ros.bag.reader import read_raw
    from crane_ros.contract.cdr import stamp_from_cdr
    return {stamp_from_cdr(m.data): m.data for m in read_raw(bag, [topic])}


@pytest.fixture(scope='module')
def two_runs(tmp_path_factory):
    """One lock-step run with local delivery (all nodes in one process), one without (main's
    layout, every edge over DDS); the launcher picks free domains."""
    from rosgraph import ros_env
    tmp = tmp_path_factory.mktemp('kernel')
    env = {k: v for k, v in ros_env(tmp).items() if k != 'ROS_DOMAIN_ID'}
    return _run(tmp, env, 'local', ALL_IN_ONE, True), _run(tmp, env, 'dds', MAIN_LAYOUT, False)


TOPICS = ('/crane/joint_states', '/crane/swing_states', '/crane/effort_command')


@pytest.mark.slow
@pytest.mark.integration
def test_local_delivery_on_and_off_give_the_same_bag(two_runs):
    on, off = (r / 'bag' for r in two_runs)
    for topic in TOPICS:
        a, b = _by_stamp(on, topic), _by_stamp(off, topic)
        common = sorted(set(a) & set(b))
        assert len(common) >= 2900, (topic, len(a), len(b))
        assert [t for t in common if a[t] != b[t]] == [], f'{topic} differs'
    assert len(_by_stamp(on, '/crane/lambda1')) >= 2900
    # (both plants got both edges: the states are equal; a recorder in its own process may
    # miss an edge published before its subscription matched, a VOLATILE topic)
    edges = sorted(_by_stamp(on, '/crane/disturbance'))
    assert edges == [500 * MS, 800 * MS]
    assert set(_by_stamp(off, '/crane/disturbance')) <= set(edges)
    log = next((two_runs[0] / 'logs').glob('*.log')).read_text(errors='replace')
    assert 'nominal gains in force' not in log


def _params(run_dir: Path):
    from crane_ros.control.bhsmc import BhsmcGains, GAIN_SETS
    from crane_ros.control.fuzzy import FuzzyParams
    from crane_ros.control.pipeline import ControllerConfig
    from crane_ros.parameters.fields import from_dict
    from crane_ros.plant.model import CraneParams
    from crane_ros.plant.simulator import PlantConfig

    p = yaml.safe_load((run_dir / 'params.yaml').read_text())

    def build(cls, node, base=None):
        vals = p[node]['ros__parameters']
        names = {f.name for f in dataclasses.fields(cls)}
        # '' / auto = unset (None), except the law's parameters: '' = none, a string
        vals = {k: (None if v in ('', 'auto') and k != 'controller_params' else v)
                for k, v in vals.items() if k in names}
        if base is not None:
            return from_dict(cls, {**dataclasses.asdict(base), **vals})
        return from_dict(cls, vals)
    cfg = build(ControllerConfig, 'crane_controller')
    return (build(CraneParams, 'crane_plant'), build(PlantConfig, 'crane_plant'), cfg,
            build(BhsmcGains, 'crane_controller', GAIN_SETS[cfg.gain_set]),
            build(CraneParams, 'crane_controller'), build(FuzzyParams, 'crane_fuzzy_tuner'))


@pytest.mark.slow
@pytest.mark.integration
def test_simulate_gives_the_lockstep_graphs_states_bit_for_bit(two_runs):
    from crane_ros.contract import names
    from crane_ros.contract.cdr import decode_joint_state
    from crane_ros.control.fuzzy import FuzzyTuner
    from crane_ros.control.pipeline import Controller
    from crane_ros.control.simulate import simulate

    run_dir = two_runs[0]
    bag = run_dir / 'bag'
    crane, plant, cfg, gains, ctl_crane, fuzzy = _params(run_dir)
    setpoints = []
    for stamp, data in sorted(_by_stamp(bag, names.TOPIC_SETPOINT).items()):
        msg = decode_joint_state(data)
        setpoints.append((stamp * 1e-9, {names.ACTUATED_JOINTS.index(n): v
                                         for n, v in zip(msg.name, msg.position)}))
    edges = [(s, decode_joint_state(d).effort)
             for s, d in sorted(_by_stamp(bag, names.TOPIC_DISTURBANCE).items())]
    # the scenario's t = 0 target goes over /crane/setpoint too (docs/contract.md section 9),
    # so three setpoints
    assert len(setpoints) == 3 and setpoints[0][0] == 0.0 and len(edges) == 2
    x0 = [*plant.initial_state, *plant.initial_velocity]
    res = simulate(Controller(cfg, gains, ctl_crane), x0, 3.0, setpoints=setpoints,
                   crane=crane, tuner=FuzzyTuner(fuzzy), disturbance_edges=edges,
                   plant=plant)
    assert res.fault is None
    joints = _by_stamp(bag, names.TOPIC_JOINT_STATES)
    swings = _by_stamp(bag, names.TOPIC_SWING_STATES)
    cmds = _by_stamp(bag, names.TOPIC_EFFORT_COMMAND)
    checked = 0
    for k in range(len(res.t)):
        if k * MS not in joints or k * MS not in swings:
            continue
        j, s = decode_joint_state(joints[k * MS]), decode_joint_state(swings[k * MS])
        graph_x = [*j.position, *s.position, *j.velocity, *s.velocity]
        assert graph_x == res.x[k].tolist(), k
        assert list(decode_joint_state(cmds[k * MS]).effort) == res.u[k].tolist(), k
        checked += 1
    assert checked >= 2900
    assert np.abs(res.x[-1, 0] - 1.0) < 0.2          # it went somewhere: trolley near 1 m


def test_env_switch_reaches_the_children():
    from crane_ros.launcher.graph import local_subscriptions as layout_local
    env_off = {**os.environ, 'CRANE_LOCAL_DELIVERY': '0'}
    code = ('from crane_ros.launcher.graph import local_subscriptions as f;'
            "print(len(f((('plant','controller'),))))")
    out = subprocess.run([sys.executable, '-c', code], env=env_off, capture_output=True,
                         text=True, check=True).stdout
    assert out.strip() == '0'
    assert len(layout_local((('plant', 'controller'),))) == 3


def test_start_gate_expects_no_dds_subscription_on_local_edges():
    from crane_ros.launcher import graph
    from crane_ros.launcher.runner import _expectations
    wanted = {'plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder'}
    params = {'crane_plant': {'ros__parameters': {'mode': 'lockstep'}}}
    one, _ = _expectations(wanted, params, graph.default_layout())
    three, _ = _expectations(wanted, params,
                             graph.parse_layout('plant,controller;fuzzy_tuner;recorder'))
    assert one['/crane/effort_command'] == (1, 0)          # plant, recorder: local
    assert three['/crane/effort_command'] == (1, 1)        # the recorder (the monitor reads
    #                                                        /diagnostics)
    assert one['/crane/lambda1'] == (1, 0) and three['/crane/lambda1'] == (1, 2)
    assert one['/crane/setpoint'][1] == 2                  # controller + recorder: over DDS
    assert one['/crane/recorder/progress'] == (1, 0)


@pytest.mark.parametrize('layout, mode, expected', [
    # all composed: only the faults and the health come over DDS (plant and controller in the
    # same process; /diagnostics from plant, controller and tuner)
    ('plant,controller,fuzzy_tuner,disturbance,recorder,scene', 'realtime',
     ['/crane/fault=2', '/diagnostics=3']),
    # the SIL layout: the controller's topics come from the other process
    ('plant,recorder;controller;scene', 'realtime',
     ['/crane/effort_command=1', '/crane/reference=1', '/crane/controller/surfaces=1',
      '/crane/fault=2', '/crane/scene=1', '/diagnostics=2']),
    # every node alone, lock-step: /clock too; no scene, no disturbance node in the layout
    ('plant;controller;fuzzy_tuner;recorder', 'lockstep',
     ['/crane/swing_states=1', '/crane/payload=1', '/crane/effort_command=1',
      '/crane/reference=1', '/crane/lambda1=1', '/crane/controller/surfaces=1',
      '/crane/fault=2', '/clock=1', '/diagnostics=3']),
    ('plant,controller', 'realtime', []),                     # nothing records
])
def test_the_recorder_expects_the_dds_publishers_of_its_layout(layout, mode, expected,
                                                               monkeypatch):
    """The recorder's ``expected_publishers`` (it takes no state before they matched): the
    recorded topics it takes over DDS, never the held-back states, the latched setpoint and
    target, or what a composed publisher hands it locally."""
    from crane_ros.launcher import graph
    monkeypatch.delenv('CRANE_LOCAL_DELIVERY', raising=False)
    from crane_ros.contract.names import ALL_TOPICS
    params = {'crane_recorder': {'ros__parameters': {'topics': list(ALL_TOPICS)}},
              'crane_plant': {'ros__parameters': {'mode': mode}}}
    assert graph.recorder_publishers(graph.parse_layout(layout), params) == expected
