"""Bad input of every kind, one table: each case gets a clear error or a logged rejection.

docs/reliability.md section 2 (bad input). Every row calls the real code a node or the CLI
calls on that input: the message validators of :mod:`crane_ros.contract.decode` with the bounds the
nodes use, the raw CDR decoder of the plant's command subscription, the scenario loader with
the launcher's checks before start-up (``crane-sil run``), the bag reader and reindexer, and
for node parameters the real executables (exit code 2, parameter named, no traceback). A row
passes only if the input is refused with the documented exception and a reason that names the
offending field; a validator that accepted bad input, or any other exception, fails it.
``test/test_validation.py``, ``test_scenario.py`` and ``test_bag_reader.py`` hold further cases
of the same validators.
"""

from __future__ import annotations

from collections.abc import Callable
import math
from pathlib import Path
import shutil
import struct
import subprocess
from typing import Any, NamedTuple

import pytest

from crane_ros.bag import BagFormatError, load_bag, read_raw
from crane_ros.bag.reindex import reindex
from crane_ros.contract import names
from crane_ros.contract.decode import joint_vector, lambda1_vector, Rejected, stamp_ns
from crane_ros.control.bhsmc import GAIN_SETS
from crane_ros.control.pipeline import ControllerConfig
from crane_ros.plant.model import CraneParams
from crane_ros.plant.workspace import setpoint_targets
from crane_ros.runconfig.scenario import load_scenario, ScenarioError

NAN, INF = math.nan, math.inf
ACT = list(names.ACTUATED_JOINTS)
WORKSPACE = ControllerConfig().workspace(CraneParams())
LAM_LO, LAM_HI = ControllerConfig().lambda1_bounds(GAIN_SETS['tuned'].lambda1)
GOOD_SCENARIO = 'name: bad\nduration: 5\n'


class NodeRefused(Exception):
    """A node executable refused its parameters: exit code 2, no traceback."""


class Case(NamedTuple):
    call: Callable[[Path], Any]
    error: type[BaseException]
    match: str


# ----------------------------------------------------------------------------- callers

def setpoint(n, v):
    """The controller's setpoint handler validation (its real workspace)."""
    return lambda tmp: setpoint_targets(n, v, names.ACTUATED_JOINTS, WORKSPACE)


def _plant_command(data: bytes):
    """What the plant's command handler calls (its fast path for the controller's layout)."""
    from crane_ros.contract.cdr import JointStateDecoder
    from crane_ros.contract.decode import decode_effort

    fast = JointStateDecoder(*names.LAYOUT_EFFORT_COMMAND)
    return decode_effort(data, names.ACTUATED_JOINTS, fast)[1]


def command(n, v):
    """The plant's command handler: raw CDR bytes -> decode_effort (fast path or general)."""
    from crane_ros.contract.cdr import encode_joint_state

    return lambda tmp: _plant_command(encode_joint_state(7 * 10**6, n, effort=v))


def raw_command(data: bytes):
    return lambda tmp: _plant_command(data)


def lambda1(v):
    """The controller's lambda1 handler validation (bounds of the tuned gain set)."""
    return lambda tmp: lambda1_vector(v, LAM_LO, LAM_HI)


def disturbance(n, v):
    """The plant's disturbance handler validation."""
    return lambda tmp: joint_vector(n, v, names.ACTUATED_JOINTS)


def stamp(sec, nsec):
    return lambda tmp: stamp_ns(sec, nsec)


def scenario(text: str):
    """``crane-sil run``'s checks before anything starts: the loader builds the typed run
    configuration (overrides, node parameters, the setpoint rule) once."""
    def call(tmp):
        path = tmp / 'scenario.yaml'
        path.write_text(text)
        return load_scenario(path)
    return call


def node(executable: str, *params: str):
    """Start the real executable with ``-p`` overrides; raise NodeRefused on a clean exit 2."""
    def call(tmp):
        from rosgraph import ros_env

        from crane_ros.launcher import graph
        argv = [*graph.executable(executable), '--ros-args']
        for p in params:
            argv += ['-p', p]
        proc = subprocess.run(argv, env=ros_env(tmp), capture_output=True, text=True,
                              timeout=60)
        out = proc.stdout + proc.stderr
        if proc.returncode == 2 and 'Traceback' not in out:
            raise NodeRefused(out)
        return proc.returncode, out
    return call


def _bag(tmp: Path) -> Path:
    from bag_synth import write_synthetic_bag
    bag = tmp / 'good'
    write_synthetic_bag(bag, seconds=0.2)
    return bag


def broken_bag(how: str, reader: Callable[[Path], Any] = load_bag):
    def call(tmp):
        bag = _bag(tmp)
        mcap = next(bag.glob('*.mcap'))
        meta = bag / 'metadata.yaml'
        if how == 'missing':
            shutil.rmtree(bag)
        elif how == 'mcap is a directory':      # unreadable as a file, also for root
            mcap.unlink()
            mcap.mkdir()
        elif how == 'garbage metadata':
            meta.write_text('rosbag2_bagfile_information: [unclosed\n')
        elif how == 'magic overwritten':
            data = bytearray(mcap.read_bytes())
            data[0:8] = b'GARBAGE!'
            mcap.write_bytes(bytes(data))
        elif how == 'tail cut':
            data = mcap.read_bytes()
            mcap.write_bytes(data[:len(data) - 40])
        elif how == 'a plain file':
            shutil.rmtree(bag)
            bag.write_text('not a bag')
        return list(reader(bag)) if reader is not load_bag else reader(bag)
    return call


def _js_cdr_with_name_count(count: int) -> bytes:
    """CDR of a JointState whose name sequence claims ``count`` entries but holds none."""
    return b'\x00\x01\x00\x00' + struct.pack('<iI', 0, 0) + struct.pack('<I', 1) + b'\0' \
        + b'\0' * 3 + struct.pack('<I', count)


# ----------------------------------------------------------------------------- the table

CASES: dict[str, Case] = {
    # setpoints (crane_controller /crane/setpoint)
    'setpoint-nan': Case(setpoint(['drum_psi'], [NAN]), Rejected, 'non-finite.*drum_psi'),
    'setpoint-minus-inf': Case(setpoint(['bridge_y'], [-INF]), Rejected, 'non-finite.*bridge_y'),
    'setpoint-huge': Case(setpoint(['trolley_x'], [1e300]), Rejected, 'trolley_x outside'),
    'setpoint-unknown-name': Case(setpoint(['hoist'], [1.0]), Rejected, "unknown.*'hoist'"),
    'setpoint-length-mismatch': Case(setpoint(['trolley_x', 'bridge_y'], [1.0]), Rejected,
                                     '2 names but 1 positions'),
    'setpoint-empty': Case(setpoint([], []), Rejected, 'no joint'),
    'setpoint-one-bad-of-two': Case(setpoint(['trolley_x', 'bridge_y'], [1.0, NAN]), Rejected,
                                    'non-finite.*bridge_y'),
    # effort commands (crane_plant /crane/effort_command, raw CDR)
    'command-nan': Case(command(ACT, [0.0, NAN, 0.0]), Rejected, 'non-finite effort.*bridge_y'),
    'command-inf': Case(command(ACT, [INF, 0.0, 0.0]), Rejected, 'non-finite.*trolley_x'),
    'command-missing-joint': Case(command(ACT[:2], [0.0, 0.0]), Rejected, 'missing.*drum_psi'),
    'command-unknown-joint': Case(command([*ACT[:2], 'swing_x'], [0.0, 0.0, 0.0]), Rejected,
                                  "unknown.*'swing_x'"),
    'command-length-mismatch': Case(command(ACT, [1.0, 2.0]), Rejected,
                                    '3 names but 2 effort'),
    'command-empty': Case(command([], []), Rejected, 'missing'),
    'command-cdr-truncated': Case(raw_command(b'\x00\x01\x00\x00\x05'), ValueError,
                                  'malformed JointState'),
    'command-cdr-name-count-lies': Case(raw_command(_js_cdr_with_name_count(10**6)),
                                        ValueError, 'out of bounds|malformed'),
    'command-stamp-negative': Case(stamp(-1, 0), Rejected, 'invalid stamp'),
    # lambda1 (crane_controller /crane/lambda1, afbhsmc)
    'lambda1-nan': Case(lambda1([NAN, 10.0, 10.0]), Rejected, 'non-finite lambda1 a'),
    'lambda1-negative': Case(lambda1([10.0, -1.0, 10.0]), Rejected, 'lambda1 b .* > 0'),
    'lambda1-zero': Case(lambda1([10.0, 10.0, 0.0]), Rejected, 'lambda1 c .* > 0'),
    'lambda1-huge': Case(lambda1([10.0, 1e12, 10.0]), Rejected, 'lambda1 b .*outside'),
    'lambda1-too-few': Case(lambda1([10.0]), Rejected, '3 values'),
    # disturbance (crane_plant /crane/disturbance)
    'disturbance-nan': Case(disturbance(ACT, [NAN, 0.0, 0.0]), Rejected, 'non-finite'),
    'disturbance-inf': Case(disturbance(ACT, [0.0, 0.0, -INF]), Rejected, 'drum_psi'),
    'disturbance-unknown-joint': Case(disturbance(['wind', *ACT[1:]], [1.0, 0.0, 0.0]),
                                      Rejected, "unknown.*'wind'"),
    'disturbance-duplicate-joint': Case(disturbance(['trolley_x'] * 3, [1.0, 1.0, 1.0]),
                                        Rejected, 'duplicate'),
    # scenario files (crane-sil run)
    'scenario-tab-indent': Case(scenario('name: x\n\tduration: 5\n'), ScenarioError,
                                'not valid YAML \\(line 2'),
    'scenario-two-documents': Case(scenario(GOOD_SCENARIO + '---\nname: y\n'), ScenarioError,
                                   'not valid YAML'),
    'scenario-unknown-nested-key': Case(scenario(GOOD_SCENARIO + 'controller: {speed: 2}\n'),
                                        ScenarioError, 'controller.speed: unknown key'),
    'scenario-wrong-type': Case(scenario('name: x\nduration: [1, 2]\n'), ScenarioError,
                                'duration: .*number'),
    'scenario-impossible-cable': Case(
        scenario(GOOD_SCENARIO + 'initial_state: [0, 0, 200.0, 0, 0, 0]\n'), ScenarioError,
        r'initial_state\[2\]: cable length 62.16.* > max_cable_length'),
    'scenario-setpoint-outside-workspace': Case(
        scenario(GOOD_SCENARIO + 'setpoints: [{t: 1, trolley_x: 100.0}]\n'), ScenarioError,
        r'setpoints\[0\].trolley_x: .*workspace'),
    'scenario-override-negative-mass': Case(
        scenario(GOOD_SCENARIO + 'parameters: {crane_plant: {m_c: -5.0}}\n'), ScenarioError,
        r'parameters.crane_plant.m_c: .*> 0'),
    'scenario-setpoint-infinite': Case(
        scenario(GOOD_SCENARIO + 'setpoints: [{t: 1, bridge_y: .inf}]\n'), ScenarioError,
        r'setpoints\[0\].bridge_y: .*finite'),
    # bag paths (crane-sil analyze / bag info / bag reindex)
    'bag-missing': Case(broken_bag('missing'), BagFormatError, 'no such bag'),
    'bag-plain-file': Case(broken_bag('a plain file'), BagFormatError, 'not an MCAP|mcap'),
    'bag-mcap-unreadable': Case(broken_bag('mcap is a directory'), BagFormatError,
                                'good_0.mcap'),
    'bag-metadata-garbage': Case(broken_bag('garbage metadata'), BagFormatError,
                                 'metadata.yaml'),
    'bag-magic-overwritten': Case(broken_bag('magic overwritten', read_raw), BagFormatError,
                                  'not an MCAP'),
    'bag-tail-cut': Case(broken_bag('tail cut', read_raw), BagFormatError,
                         'closing magic|truncated'),
    'bag-reindex-missing': Case(broken_bag('missing', reindex), BagFormatError,
                                'no such bag'),
    # node parameters (the real executables)
    'param-plant-negative-mass': Case(node('crane_plant', 'm_c:=-5.0'), NodeRefused,
                                      "'m_c'"),
    'param-plant-zero-radius': Case(node('crane_plant', 'r:=0.0'), NodeRefused, "'r'"),
    'param-plant-wrong-type': Case(node('crane_plant', 'substeps:=fast'), NodeRefused,
                                   "'substeps'"),
    'param-controller-wrong-type': Case(node('crane_controller', 'm_t:=heavy'), NodeRefused,
                                        "'m_t'"),
    'param-controller-unknown-gain-set': Case(node('crane_controller', 'gain_set:=fast'),
                                              NodeRefused, "'gain_set'"),
    'param-controller-initial-target-outside-the-workspace': Case(
        node('crane_controller', 'initial_target:=[100.0, 0.0, 5.0]'), NodeRefused,
        r"'initial_target\[0\]'.*outside the workspace"),
    'param-recorder-bag-below-a-file': Case(
        node('crane_recorder', f'bag_path:={Path(__file__)}/bag'), NodeRefused, 'bag_path'),
}

_NODE_CASES = {k for k in CASES if k.startswith('param-')}

#: Bugs found by this table in other modules (strict: remove the entry once fixed).
def _marks(key: str) -> list:
    # the node cases start a real executable each: integration, and slow
    return [pytest.mark.integration, pytest.mark.slow] if key in _NODE_CASES else []


@pytest.mark.parametrize('case', [
    pytest.param(k, marks=_marks(k)) for k in CASES])
def test_bad_input_is_refused_with_a_clear_reason(case, tmp_path):
    call, error, match = CASES[case]
    with pytest.raises(error, match=match) as info:
        got = call(tmp_path)
        # accepted: must not happen; show what came back (and that it is at least finite)
        pytest.fail(f'accepted bad input {case}: {got!r}')
    text = str(info.value)
    assert text.strip(), 'an empty reason is not a clear error'
    assert 'Traceback' not in text
    if error is NodeRefused:
        assert 'refused parameters' in text or 'error:' in text, text
