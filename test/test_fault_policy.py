"""Which faults end a run: recoverable ones (the node recovers by itself) are warnings."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
import yaml

from crane_ros.launcher.monitor import parse_fault
from rosgraph import wait_for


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
    """SIGSTOP the controller for 0.2 s: the plant holds safely and reports command_timeout,
    control resumes, and the run still ends with exit 0 and the fault counted."""
    env = dict(rosenv)
    env.pop('ROS_DOMAIN_ID')  # let the launcher pick a free domain
    launcher = subprocess.Popen(
        [sys.executable, '-m', 'crane_ros.cli.main', 'run', 'paper_5_1_step', '--mode',
         'realtime', '--duration', '6', '--out', str(tmp_path), '--no-analysis',
         '--layout', 'plant;controller;recorder', '--progress', 'plain'],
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
        results = list(tmp_path.glob('*/logs'))
        assert wait_for(lambda: any('crane_plant' in p.read_text(errors='replace') and
                                    'mode=realtime' in p.read_text(errors='replace')
                                    for d in results for p in d.glob('*.log')), 60.0)
        time.sleep(2.0)   # well into the run
        os.kill(pid, signal.SIGSTOP)
        time.sleep(0.2)
        os.kill(pid, signal.SIGCONT)
        out, _ = launcher.communicate(timeout=120)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 0, out
    assert 'command_timeout' in out and 'recoverable' in out
    result = yaml.safe_load(next(tmp_path.glob('*/result.yaml')).read_text())
    assert result['recoverable_faults'] >= 1
    plant_log = next(tmp_path.glob('*/logs/plant.log')).read_text()
    assert 'commands are back' in plant_log
