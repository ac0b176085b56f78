"""Which faults end a run: recoverable ones (the node recovers by itself) are warnings."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from rosgraph import wait_for
import yaml

from crane_ros.contract.faults import parse_fault

pytestmark = pytest.mark.slow


@pytest.mark.parametrize('raw, recoverable', [
    ('crane_plant: command_timeout: no command, safe hold', True),
    ('crane_controller: stale_state: no state for 0.5 s', True),
    ('crane_plant: model_invalid: cable_too_short: cable 0.09 m', False),
    ('crane_controller: diverged: demand 7e5 on axis 0', False),
    ('crane_controller: non_finite: state', False),
    ('crane_fuzzy_tuner: command_timeout: not a code of the tuner', False),
    ('something odd without structure', False),
])
def test_fault_classification(raw, recoverable):
    assert parse_fault(raw).recoverable is recoverable


@pytest.mark.integration
def test_realtime_run_survives_a_stalled_controller(tmp_path, rosenv):
    """SIGSTOP the controller for 0.5 s: the plant holds safely and reports command_timeout,
    control resumes, and the run still ends with exit 0 and the fault counted.

    Always checked: the plant steps through the stall (it takes no stopped process's pace)
    and holds. The watchdog is 50 ms here (20 ms shipped): a controller starved by
    the machine's load for 20 ms is common here, and more than 20 such holds end a run. The
    0.5 s stop is more than the watchdog at a real-time factor of 0.15, and less than the 1 s
    (graph time) command_loss_timeout at any factor."""
    from crane_ros.runconfig.paths import scenario_file
    scenario = yaml.safe_load(scenario_file('paper_5_1_step').read_text())
    scenario['parameters'] = {'crane_plant': {'command_timeout': 0.05}}
    (tmp_path / 'stall.yaml').write_text(yaml.safe_dump(scenario))
    env = dict(rosenv)
    env.pop('ROS_DOMAIN_ID')  # let the launcher pick a free domain
    launcher = subprocess.Popen(
        [sys.executable, '-m', 'crane_ros.cli.main', 'run', str(tmp_path / 'stall.yaml'),
         '--mode',
         'realtime', '--duration', '6', '--out', str(tmp_path), '--no-analysis',
         '--layout', 'plant;controller;recorder', '--progress', 'plain',
         # under two busy loops the start-up holds of a starved controller alone can pass
         # the 20 tolerated ones (the run then ended at 0.6 s): they stay reported
         '--keep-going'],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        pid = None

        def find_controller() -> bool:
            nonlocal pid
            for params in tmp_path.glob('*/params.yaml'):
                out = subprocess.run(['pgrep', '-f', f'crane_controller --ros-args --params-file '
                                      f'{params}'], capture_output=True, text=True).stdout
                if out.split():
                    pid = int(out.split()[0])
                    return True
            return False

        assert wait_for(find_controller, 60.0)

        def recorded() -> int:   # about 350 kB per second of the run (zstd)
            return sum(f.stat().st_size for f in tmp_path.glob('*/bag/*.mcap'))
        # Well into the run: commands flow (the plant's watchdog is armed by the first
        # command; the start gate may open seconds after the nodes are up on a loaded machine)
        started = wait_for(lambda: recorded() > 350_000 or launcher.poll() is not None, 120.0)
        assert started and launcher.poll() is None, \
            (f'the run did not start or ended early: {recorded()} B recorded, launcher exit '
             f'{launcher.poll()}: {launcher.communicate(timeout=30)[0] if started else ""}')
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.5)
        os.kill(pid, signal.SIGCONT)
        out, _ = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, out
    import numpy as np

    from crane_ros.bag.reader import read_bag
    run_dir = next(tmp_path.glob('*/bag')).parent
    data = read_bag(run_dir / 'bag', ['/crane/joint_states', '/crane/effort_command'])
    js, cmd = data.get('/crane/joint_states'), data.get('/crane/effort_command')
    assert js is not None and cmd is not None, f'the bag misses states or commands: {data}'
    order = np.argsort(cmd.log_time)
    cl = cmd.log_time[order]
    assert np.max(np.diff(cl)) > 400_000_000, 'no command gap: the stall did not happen'
    # The plant's steps while no command answered: the safe hold (zero trolley/bridge force)
    # it applied, state by state, after the first command. A plant standing still while the
    # controller was stopped makes no such states. (Command stamps cannot show it: a resumed
    # controller answers the states queued for it, stamped inside the stall.)
    after = js.stamp > int(cmd.stamp.min())
    effort = js.fields['effort'][after]
    held = (effort[:, 0] == 0.0) & (effort[:, 1] == 0.0)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], held.astype(int), [0]))))
    starts, ends = edges[::2], edges[1::2]           # runs of held states [start, end)
    k = int(np.argmax(ends - starts)) if starts.size else 0
    longest = int(ends[k] - starts[k]) if starts.size else 0
    assert longest >= 60, (f'the longest safe hold is {longest} states: the plant stood still '
                           'while the controller was stopped (or never held)')
    stamps = js.stamp[after][starts[k]:ends[k]]
    assert np.all(np.diff(stamps) == 1_000_000), 'the held states skip steps: states lost'
    assert 'command_timeout' in out and 'recoverable' in out, (longest, out)
    result = yaml.safe_load((run_dir / 'result.yaml').read_text())
    assert result['recoverable_faults'] >= 1
    assert 'commands are back' in (run_dir / 'logs' / 'plant.log').read_text()
