"""A stopped consumer in another process never stalls the plant.

Real time (and lock-step with the foreign subscriber: the recorder is waited for there by
design), the default layout, recording: once the run is well under way one consumer is
SIGSTOPped for 3 s, a foreign plain ``rclpy`` subscriber to joint_states, swing_states and
effort_command (``ros2 topic echo`` suspended with Ctrl-Z) or the recorder. The plant's graph
time, read from its own ``/diagnostics`` through the launcher's progress lines, must go on
through the stop. A writer blocked on the stopped reader would stand it still for the whole
3 s (each write waiting up to the 100 ms max_blocking_time caps it near 1 % of real time).
Lock-step: no standstill of 2 s and some graph time gained (the pace there is the recorder's
and the load's). Each run prints its figures (``pytest -s``).

Real time since the plant steps from a thread of its own: measured on this
machine at load 5-6 with a foreign subscriber stopped, the longest gap between two states in
the stop window was 7.6-15.9 ms against 10-14 ms outside it (the load's own noise), and the
graph made 3295-3543 steps in the 3.5 s window. So the real-time bound is at least 0.3 of the
pace before the stop and a standstill under 1.5 s.

The recorder in its own process: over Fast DDS's shared memory, a listener stopped while it
held its port's lock blocked every writer to it, and the plant process's DDS output
(diagnostics included) stood still 1-10 s (3 s stops failed 1-3 of 5 quiet runs). The graph
now talks UDP on the loopback interface (config/fastdds_localhost_udp.xml, set by the
launcher): 3 s stops of the recorder passed 8 of 8 with standstills of 0-0.31 s (2026-12-19
late; with CRANE_DDS_TRANSPORT=shm 1 of 3 failed again). The recorder must also take up
recording again after the stop.
"""

from __future__ import annotations

import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from rosgraph import ProgressReader, wait_for

pytestmark = pytest.mark.slow

HERE = Path(__file__).parent
STOP = 3.0
MAX_STANDSTILL_RT = 1.5   # s of wall time without graph time progress (real time)
PACE_TOLERANCE = 0.3      # graph time during the stop >= this x the 3 s before it


def _pid_of(pattern: str) -> int | None:
    out = subprocess.run(['pgrep', '-f', pattern], capture_output=True, text=True).stdout
    return int(out.split()[0]) if out.split() else None


@pytest.mark.integration
@pytest.mark.parametrize('mode, victim', [
    ('realtime', 'foreign_subscriber'),
    ('realtime', 'recorder'),
    # lock-step: only the recorder's pacing may wait (as designed), a foreign reader never
    ('lockstep', 'foreign_subscriber'),
])
def test_a_stopped_consumer_does_not_stall_the_plant(tmp_path, rosenv, mode, victim):
    env = dict(rosenv)
    launcher = subprocess.Popen(
        [sys.executable, '-m', 'crane_ros.cli.main', 'run', 'paper_5_1_step', '--mode',
         mode, '--duration', '14' if mode == 'realtime' else '9', '--out', str(tmp_path),
         '--no-analysis', '--progress', 'plain', '--progress-interval', '0.1',
         '--join-domain',    # a foreign subscriber victim may be on the domain first
         # the default layout composes the recorder with the plant: stop it in its own process
         *(['--layout', 'plant,controller,fuzzy_tuner,disturbance,scene;recorder']
           if victim == 'recorder' else [])],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    progress = ProgressReader(launcher)
    sub = None
    pid = None
    try:
        if victim == 'foreign_subscriber':
            sub = subprocess.Popen(
                [sys.executable, str(HERE / 'plain_subscriber.py'), '/crane/joint_states',
                 '/crane/swing_states', '/crane/effort_command'],
                env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
            assert sub.stdout is not None and sub.stdout.readline().strip() == 'ready'
            pid = sub.pid
        assert wait_for(lambda: progress.graph(time.monotonic()) >= 4.0, 150.0), \
            'the run did not reach 4 s of graph time:\n' + ''.join(progress.lines[-20:])
        if victim == 'recorder':
            pid = _pid_of(f'crane_recorder --ros-args --params-file {tmp_path}')
            assert pid is not None, 'no recorder process found'
        t_stop = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(STOP)
        finally:
            os.kill(pid, signal.SIGCONT)
        t_cont = time.monotonic()
        out_rest = launcher.communicate(timeout=300)[0]
    finally:
        for p in (launcher, sub):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait(10)
    text = ''.join(progress.lines) + (out_rest or '')
    assert launcher.returncode == 0, text[-3000:]
    before = progress.graph(t_stop) - progress.graph(t_stop - STOP)
    during = progress.graph(t_cont) - progress.graph(t_stop)
    still = progress.longest_standstill(t_stop, t_cont)
    report = (f'{mode}: {victim} stopped {STOP:g} s: plant graph time {during:.2f} s during '
              f'the stop, {before:.2f} s in the {STOP:g} s before it, longest standstill '
              f'{still:.2f} s')
    print(report)
    assert before > 0.0, f'the graph did not run before the stop: {report}'
    if mode == 'realtime':
        # The plant steps from its own thread: the stop costs it at most a few
        # progress intervals (0.1 s each) of standstill, and graph time keeps pace within
        # the tolerance of a loaded machine (the same 3 s before the stop as reference).
        assert still < MAX_STANDSTILL_RT, report
        assert during >= PACE_TOLERANCE * before, report
    else:
        assert still < 2.0, report
        assert during >= 0.05, report
    if victim == 'recorder':
        # the recorder took up recording again: states of the last seconds after the resume
        from crane_ros.bag import load_bag
        bags = sorted(tmp_path.glob('*/bag'))
        assert bags, f'no bag under {tmp_path}'
        t = load_bag(bags[0], topics=['/crane/joint_states']).t
        resumed = progress.graph(t_cont)
        after = int(((t > resumed + 0.5) & (t <= resumed + 2.5)).sum())
        assert after >= 1800, (f'the recorder kept {after} of the 2000 states 0.5-2.5 s after '
                               f'the resume (graph time {resumed:.2f} s; {report})')
