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
@pytest.mark.parametrize('rule,expected', [
    ('mode:=lockstep', 'mode=lockstep'),
    ('crane_plant:mode:=lockstep', 'mode=lockstep'),
    (None, 'mode=realtime'),            # without -p the file's node entry holds
])
def test_a_p_on_the_command_line_beats_the_nodes_entry_in_the_file(tmp_path, procs, rosenv,
                                                                   rule, expected):
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'crane_plant': {'ros__parameters': {
        'mode': 'realtime', 'min_subscribers': 5}}}))
    cmd = [*graph.executable('crane_plant'), '--ros-args', '--params-file', str(params)]
    if rule is not None:
        cmd += ['-p', rule]
    plant = procs.start(cmd, rosenv, name='plant')
    out = _wait_for(tmp_path / 'plant.log', 'waiting for')
    assert f'{expected},' in out, out
    plant.stop()
