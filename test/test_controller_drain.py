"""A controller that fell behind answers the newest state (the SIL layout).

Unit tests of :meth:`crane_ros.control.closed_loop.ControlKernel.add_halves` (a batch of queued
state
halves: only the newest complete state is computed, the older ones are counted as skipped,
the two halves of a state are always those of one stamp, only kept halves are decoded), then
the integration claim: a controller in its own process, SIGSTOPped for about 1 s in a
real-time run and resumed, answers the newest states again within a bounded number of
commands instead of working through a backlog of stale ones.
"""

from __future__ import annotations

import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rosgraph import wait_for
import yaml

from crane_ros.control.closed_loop import ControlKernel
from crane_ros.control.simulate import make_controller

MS = 1_000_000


def _kernel(lockstep: bool = False):
    """A bhsmc kernel; returns it, the computed (stamp, x) list and the log list."""
    computed: list[tuple[int, list[float]]] = []
    logs: list[tuple[str, str, str]] = []
    k = ControlKernel(make_controller('bhsmc'), lockstep=lockstep,
                      emit=lambda s, o: None, log=lambda *a: logs.append(a))
    step = k.ctl.step

    def spy(t_ns, x, lam=None):
        computed.append((t_ns, list(x)))
        return step(t_ns, x, lam)
    k.ctl.step = spy   # type: ignore[method-assign]
    return k, computed, logs


def _half(side: int, k: int) -> tuple[list[float], list[float]]:
    """Distinct values per side and stamp index: (pos, vel) of half ``side`` of state k."""
    base = 100.0 * side + k
    if side == 0:   # trolley, bridge, drum (psi within the workspace)
        return [base * 1e-3, base * 2e-3, 5.0 + base * 1e-3], [base * 1e-4] * 3
    return [base * 1e-5, base * 2e-5, base * 1e-6], [base * 1e-6] * 3


def _state(k: int) -> list[float]:
    (jp, jv), (sp, sv) = _half(0, k), _half(1, k)
    return jp + sp + jv + sv


class _Decoder:
    """``decode(side, payload)``: the payload is the stamp index; counts the calls."""

    def __init__(self, bad: set[tuple[int, int]] = frozenset()):  # type: ignore[assignment]
        self.calls: list[tuple[int, int]] = []
        self.bad = bad

    def __call__(self, side: int, k: int):
        self.calls.append((side, k))
        return None if (side, k) in self.bad else _half(side, k)


def _batch(*halves: tuple[int, int]) -> list[tuple[int, int, int]]:
    return [(side, k * MS, k) for side, k in halves]


def test_a_backlog_is_answered_once_with_the_newest_complete_state():
    k, computed, _ = _kernel()
    dec = _Decoder()
    k.add_halves(_batch(*[(s, i) for i in range(5) for s in (0, 1)]), dec)
    assert computed == [(4 * MS, _state(4))]          # joint 4 + swing 4, nothing older
    assert k.n_skipped == 4 and k.last_stamp == 4 * MS
    assert sorted(dec.calls) == [(0, 4), (1, 4)]      # the stale halves are never decoded


def test_halves_of_different_stamps_never_form_a_state():
    k, computed, _ = _kernel()
    k.add_halves(_batch((0, 3), (1, 2)), _Decoder())   # no stamp complete: nothing computed
    assert computed == []
    k.add_halves(_batch((1, 3)), _Decoder())           # swing 3 completes joint 3
    assert computed == [(3 * MS, _state(3))]
    assert k.n_skipped == 1                            # state 2 (a swing half only)


def test_a_newer_half_waits_for_its_partner_and_pending_halves_count():
    k, computed, _ = _kernel()
    k.add_halves(_batch((0, 0), (1, 0), (0, 1)), _Decoder())
    assert computed == [(0, _state(0))]                # joint 1 stays pending
    k.add_halves(_batch((1, 1), (0, 2)), _Decoder())
    assert computed[-1] == (MS, _state(1)) and k.n_skipped == 0
    k.add_halves(_batch((0, 3), (1, 3), (1, 2)), _Decoder())   # out-of-order swing 2
    assert computed[-1] == (3 * MS, _state(3)) and k.n_skipped == 1


def test_an_invalid_newest_half_falls_back_to_the_newest_valid_state():
    k, computed, _ = _kernel()
    k.add_halves(_batch(*[(s, i) for i in range(4) for s in (0, 1)]), _Decoder(bad={(1, 3)}))
    assert computed == [(2 * MS, _state(2))]
    assert k.n_skipped == 2                            # states 0 and 1; 3 was invalid


def test_halves_older_than_the_answered_state_are_dropped_with_a_warning():
    k, computed, logs = _kernel()
    k.add_halves(_batch((0, 5), (1, 5)), _Decoder())
    k.add_halves(_batch((0, 4), (1, 4), (0, 5)), _Decoder())
    assert computed == [(5 * MS, _state(5))]
    assert any('older than the last computed one' in t for _, _, t in logs)


def test_single_halves_still_join_as_before():
    k, computed, _ = _kernel()
    for i in range(3):
        k.add_half(0, i * MS, *_half(0, i))
        k.add_half(1, i * MS, *_half(1, i))
    assert computed == [(i * MS, _state(i)) for i in range(3)] and k.n_skipped == 0


# ----------------------------------------------------------------------------- integration

SIL = 'plant,recorder;controller'
#: "fresh": a command answering a state at most this far behind the newest published [ms]
FRESH_MS = 3.0
#: commands after the resume before a fresh one. A controller working through its queue
#: answers the 10 queued states (KEEP_LAST 10) one by one, 1 ms fresher each (measured: the
#: 11th-12th is the first within 3 ms at load 1.3, the 31st-32nd at load 5); one that drains
#: it answers the newest complete state at once (measured: the 1st-3rd, up to the 9th at
#: load 5 or with two busy loops beside; the first may be the command computed just before
#: the stop, the next from what the middleware had received so far)
MAX_STALE_AFTER_RESUME = 20
#: a run of this many commands answering consecutive stale states is a queue being worked
#: through (measured before the drain: 9-16 after the resume; after it: 0-3, also at load 5
#: and with two busy loops beside)
MAX_WALK = 6


def _longest_walk(stamps: np.ndarray, stale: np.ndarray) -> int:
    """Longest run of commands answering consecutive states (stamps 1 ms apart) while each
    is more than FRESH_MS behind the newest: a controller working through its queue."""
    longest = run = 0
    for k in range(1, len(stamps)):
        run = run + 1 if stamps[k] - stamps[k - 1] == MS and stale[k] > FRESH_MS else 0
        longest = max(longest, run)
    return longest


def _staleness(js, cmd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per command in log order: its log time, its stamp and how far (graph time [ms]) the
    state it answers is behind the newest state the plant had published when it arrived."""
    so = np.argsort(js.log_time, kind='stable')
    s_log, s_stamp = js.log_time[so], np.maximum.accumulate(js.stamp[so])
    co = np.argsort(cmd.log_time, kind='stable')
    c_log, c_stamp = cmd.log_time[co], cmd.stamp[co]
    idx = np.searchsorted(s_log, c_log, side='right') - 1
    newest = s_stamp[np.clip(idx, 0, len(s_stamp) - 1)]
    return c_log, c_stamp, (newest - c_stamp) * 1e-6


def _controller_pid(tmp_path: Path) -> int | None:
    """The controller's process (``crane_controller`` of the layout's process spec)."""
    for params in tmp_path.glob('*/params.yaml'):
        out = subprocess.run(['pgrep', '-f', f'crane_controller --ros-args '
                              f'--params-file {params}'], capture_output=True, text=True).stdout
        if out.split():
            return int(out.split()[0])
    return None


@pytest.mark.slow
@pytest.mark.integration
def test_a_resumed_sil_controller_answers_the_newest_states(tmp_path, rosenv):
    """SIGSTOP the controller's process (the SIL layout, bhsmc) for 1 s of a
    real-time run, then SIGCONT: within MAX_STALE_AFTER_RESUME commands after the resume a
    command answers a state at most FRESH_MS behind the newest one the plant had published
    when the command arrived, no run of MAX_WALK commands answers consecutive stale states
    (a controller working through its queue answers the queued states one after the
    other), over the next second the median staleness is under 30 ms
    (generous: the SIL layout on a loaded 2-core machine is often several ms behind), and
    the controller counts the states it skipped."""
    from crane_ros.runconfig.paths import scenario_file
    scenario = yaml.safe_load(scenario_file('paper_5_1_step').read_text())
    scenario['parameters'] = {'crane_plant': {'command_timeout': 0.05,
                                              'command_loss_timeout': 5.0}}
    # the default (flat) reference, the path a user takes: its bumpless restart costs 7-18
    # ms now (60-90 ms before). (With the s-curve, restarted from the trolley's own speed
    # then, 2 of 6 runs ended ``diverged`` 3.6 s after the restart: test_closed_loop.py,
    # outage (6.0, 7.0).)
    scenario['controller']['type'] = 'bhsmc'   # no tuner: the least CPU a controller takes
    (tmp_path / 'stop.yaml').write_text(yaml.safe_dump(scenario))
    env = dict(rosenv)
    env.pop('ROS_DOMAIN_ID')
    launcher = subprocess.Popen(
        [sys.executable, '-m', 'crane_ros.cli.main', 'run', str(tmp_path / 'stop.yaml'),
         '--mode', 'realtime', '--duration', '7', '--out', str(tmp_path), '--no-analysis',
         '--layout', SIL, '--progress', 'plain', '--keep-going'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert wait_for(lambda: _controller_pid(tmp_path) is not None, 60.0)
        pid = _controller_pid(tmp_path)
        assert pid is not None

        def recorded() -> int:
            return sum(f.stat().st_size for f in tmp_path.glob('*/bag/*.mcap'))
        assert wait_for(lambda: recorded() > 700_000, 60.0), 'the run did not start'
        os.kill(pid, signal.SIGSTOP)
        time.sleep(1.0)
        os.kill(pid, signal.SIGCONT)
        out, _ = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    run_dir = next(tmp_path.glob('*/bag')).parent
    # the summary's graph time is that of the last state it counts (the plant's own count;
    # the monitor's last report, up to 0.2 s older, gave "2.184 s of graph time, 2310 states")
    result = yaml.safe_load((run_dir / 'result.yaml').read_text())
    assert result['graph_time'] == pytest.approx((result['states'] - 1) * 1e-3), result
    assert f"done: {result['graph_time']:.3f} s of graph time, {result['states']} states" in out
    from crane_ros.bag.reader import read_bag
    data = read_bag(run_dir / 'bag', ['/crane/joint_states', '/crane/effort_command'])
    js, cmd = data.get('/crane/joint_states'), data.get('/crane/effort_command')
    assert js is not None and cmd is not None, f'the bag misses states or commands:\n{out}'
    log = next((run_dir / 'logs').glob('controller*.log')).read_text()
    assert 'fault=None' in log, f'the controller stopped commanding:\n{log[-1500:]}'
    c_log, c_stamp, stale = _staleness(js, cmd)
    gaps = np.diff(c_log)
    resume = int(np.argmax(gaps)) + 1
    assert gaps[resume - 1] > 700 * MS, f'no command gap of the stop: {gaps.max() * 1e-6} ms'
    after = stale[resume:]
    t_after = (c_log[resume:] - c_log[resume]) * 1e-9
    assert after.size > 300, f'only {after.size} commands after the resume:\n{out}'
    fresh = np.flatnonzero(after <= FRESH_MS)
    first_fresh = int(fresh[0]) if fresh.size else -1
    assert 0 <= first_fresh <= MAX_STALE_AFTER_RESUME, (
        f'the resumed controller worked through stale states: the first command at most '
        f'{FRESH_MS} ms behind the newest state is number {first_fresh} after the resume '
        f'(allowed {MAX_STALE_AFTER_RESUME}); staleness of the first 20 [ms]: '
        f'{np.round(after[:20], 1).tolist()}')
    walk = _longest_walk(c_stamp[resume:resume + 50], after[:50])
    assert walk < MAX_WALK, (
        f'the resumed controller answered {walk} queued states one after the other '
        f'(consecutive stamps, each at least {FRESH_MS} ms behind the newest)')
    window = after[(t_after >= t_after[first_fresh]) & (t_after < t_after[first_fresh] + 1.0)]
    assert np.median(window) <= 30.0, f'median staleness {np.median(window):.1f} ms'
    counts = re.search(r'\[crane_controller\] commands=(\d+) .*skipped_states=(\d+)', log)
    assert counts is not None, f'no counters in the controller log:\n{log[-1500:]}'
    commands, skipped = int(counts.group(1)), int(counts.group(2))
    # how many of the 1000 states published during the stop reach the resumed controller is
    # the transport's (over UDP what the socket buffer kept: 80-100 states here; over shared
    # memory 100+), and a loaded machine adds skips of its own: the count is checked for
    # being counted and consistent (its arithmetic is unit-tested above)
    assert skipped > 0, 'the controller counted no skipped state across the stop'
    assert skipped + commands <= js.stamp.size, (
        f'{skipped} skipped + {commands} answered states exceed the {js.stamp.size} published')


_EVENTS_SCRIPT = r"""
import json, os, time
import rclpy
from rclpy.duration import Duration
from rclpy.experimental.events_executor import EventsExecutor
from sensor_msgs.msg import JointState
from crane_ros.contract.cdr import joint_state, stamp_from_cdr
from crane_ros.nodes.polling import take_all
from crane_ros.nodes.qos import QOS_DEFAULT

rclpy.init(domain_id=int(os.environ['ROS_DOMAIN_ID']))
node = rclpy.create_node('drain_probe')
calls, seen = [], []
holder = {}

def on_msg(data):
    calls.append(stamp_from_cdr(data))
    seen.append(stamp_from_cdr(data))
    seen.extend(stamp_from_cdr(d) for d, _ in take_all(holder['sub']))

holder['sub'] = node.create_subscription(JointState, '/drain_probe', on_msg, QOS_DEFAULT,
                                         raw=True)
pub = node.create_publisher(JointState, '/drain_probe', QOS_DEFAULT)
ex = EventsExecutor()
ex.add_node(node)
end = time.monotonic() + 20
while pub.get_subscription_count() < 1 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
for k in range(6):                      # six queued messages: six events
    pub.publish(joint_state(k, ['a'], [0.0]))
assert pub.wait_for_all_acked(Duration(seconds=10))  # all delivered before the executor runs
end = time.monotonic() + 5
while len(seen) < 6 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
for _ in range(20):                     # the remaining five events find nothing to take
    ex.spin_once(timeout_sec=0.01)
first = list(calls)
pub.publish(joint_state(6, ['a'], [0.0]))
end = time.monotonic() + 5
while len(seen) < 7 and time.monotonic() < end:
    ex.spin_once(timeout_sec=0.05)
print(json.dumps({'first_calls': first, 'calls': calls, 'seen': seen}))
ex.shutdown()
node.destroy_node()
rclpy.try_shutdown()
"""


@pytest.mark.slow
@pytest.mark.integration
def test_the_events_executor_calls_no_callback_for_a_message_already_taken(tmp_path, rosenv):
    """What the drain relies on (rclpy's EventsExecutor takes one message per event and
    calls the callback only when the take returns one): six queued messages, the first
    callback takes the other five itself; no callback follows for their events, nothing is
    seen twice, and a later message is dispatched as usual."""
    import json
    res = subprocess.run([sys.executable, '-c', _EVENTS_SCRIPT], env=rosenv,
                         capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stdout + res.stderr
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out['seen'] == list(range(7)), out
    assert out['first_calls'] == [0] and out['calls'] == [0, 6], out


def test_the_law_integrates_over_the_time_since_the_state_it_answered_last(monkeypatch):
    """Skipped states: the integrals and the drum observer advance over the real gap (the
    stamps), not one step per answered state; one step is ``dt`` itself (bit for bit)."""
    ctl = make_controller('bhsmc')
    seen: list[float | None] = []
    bhsmc = ctl.runner.law.law          # the Bhsmc inside the built-in BhsmcLaw
    step = bhsmc.step

    def spy(*args, **kw):
        seen.append(kw.get('elapsed'))
        return step(*args, **kw)
    monkeypatch.setattr(bhsmc, 'step', spy)
    x = _state(0)
    for stamp in (0, MS, 2 * MS, 7 * MS, 8 * MS, 500 * MS):   # 500: past resync_gap
        ctl.step(stamp, x)
    dt = bhsmc.dt
    assert seen[0] == dt and seen[1] == dt and seen[2] == dt
    assert seen[3] == pytest.approx(5 * dt) and seen[4] == dt
    assert seen[5] == dt                      # a bumpless restart: integrals re-initialised


def test_an_elapsed_time_scales_the_integrals():
    from crane_ros.control.bhsmc import Bhsmc, TUNED_GAINS
    from crane_ros.plant.model import CraneParams
    x, ref = _state(3), ([0.5, 0.4, 5.2], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    laws = [Bhsmc(TUNED_GAINS, CraneParams()) for _ in range(2)]
    for law in laws:
        law.reset(x, ref[0], ref[1])
    before = list(laws[0].int_z)
    laws[0].step(x, *ref)
    laws[1].step(x, *ref, elapsed=4 * laws[1].dt)
    d0 = np.subtract(laws[0].int_z, before)
    d1 = np.subtract(laws[1].int_z, before)
    assert np.abs(d0).max() > 0
    assert np.allclose(d1, 4 * d0, rtol=1e-9, atol=1e-15)


def test_after_a_control_law_fault_nothing_is_joined_or_counted():
    k, computed, _ = _kernel()
    k.fault_code = 'diverged'
    k.add_halves(_batch(*[(s, i) for i in range(5) for s in (0, 1)]), _Decoder())
    k.add_half(0, 9 * MS, *_half(0, 9))
    assert computed == [] and k.n_skipped == 0 and not k._pending


@pytest.mark.parametrize('layout, subscriptions', [
    ('plant,controller,fuzzy_tuner,disturbance,recorder,scene', 5),
    ('plant;controller;fuzzy_tuner;recorder', 3),            # each over DDS
    ('plant,recorder;controller,fuzzy_tuner', 2),            # the SIL layout: tuner via ctl
    ('plant,disturbance,recorder,scene;controller,fuzzy_tuner', 4),
])
def test_the_start_gate_counts_a_tuner_fed_by_its_controller_out(layout, subscriptions):
    """The plant starts once /crane/joint_states has these subscribers (DDS or its own bus):
    a tuner composed with the controller but not the plant takes no state from the plant."""
    from crane_ros.launcher import graph
    assert graph.state_subscriptions(graph.parse_layout(layout)) == subscriptions


def _every_nth(n: int, delay: int, elapsed: bool, seconds: float = 10.0) -> np.ndarray:
    """Pure closed loop (5.1, bhsmc): the controller answers every nth state, its command
    applies ``delay`` steps later (ZOH); ``elapsed=False``: the law integrates 1 ms per
    answered state as before. Returns the final error of x, y, psi."""
    from crane_ros.control.simulate import paper_initial_state
    from crane_ros.plant.model import CraneParams
    from crane_ros.plant.simulator import PlantConfig, PlantSim
    ctl = make_controller('bhsmc')
    if not elapsed:
        bhsmc = ctl.runner.law.law
        law_step = bhsmc.step
        bhsmc.step = lambda *a, **kw: law_step(*a)   # type: ignore[method-assign]
    x0 = paper_initial_state()
    sim = PlantSim(CraneParams(), PlantConfig(mode='lockstep', initial_state=tuple(
        x0[:6].tolist()), effort_limit=ctl.config.u_max))
    ctl.push_setpoint(0, {0: 10.0, 1: 10.0, 2: 15.0})
    queue: list[tuple[int, tuple[float, float, float]]] = []
    for k in range(int(seconds * 1000)):
        if k % n == 0:
            queue.append((k + delay, ctl.step(sim.stamp_ns, sim.x.tolist()).u))
        while queue and queue[0][0] <= k:
            sim.set_command(sim.stamp_ns, np.array(queue.pop(0)[1]))
        assert sim.advance(command_fresh=True).fault is None
    return sim.x[:3] - np.array([10.0, 10.0, 15.0])


@pytest.mark.slow
def test_a_controller_answering_every_tenth_state_still_settles():
    """What the elapsed time buys a controller that skips states: answering every 10th
    state 5 ms late, it settles as if it answered every one (measured: errors under
    1 cm / 0.01 rad); integrating 1 ms per answered state, the drum ends 2.7 rad off."""
    err = _every_nth(10, 5, elapsed=True)
    assert np.abs(err).max() < 0.03, err
    old = _every_nth(10, 5, elapsed=False)
    assert abs(old[2]) > 0.5, old          # the failure this guards against, reproduced
