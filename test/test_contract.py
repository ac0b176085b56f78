"""``docs/contract.md`` against the code, so that the two cannot drift.

* The endpoint table (section 5): a real graph started by ``crane-sil up`` (one node per
  process, local delivery off, so every edge is a DDS endpoint) is queried from a probe node
  (topics, types, nodes, reliability, durability of every publisher and subscription) and
  must create exactly the endpoints the table lists for that run, no more, no fewer. rmw
  reports no history depth for discovered endpoints, so a census process builds the same
  nodes from the run's own parameter file and reads the depths from the endpoints
  themselves (``contract_census.py``); that list must equal the table too.
* The JointState layouts (section 4) against ``crane_ros.contract.names`` and the messages the
  running graph publishes; the ``/diagnostics`` keys (section 11) against
  ``crane_ros.contract.diagnostics``; the topic summary against the endpoint table.
"""

from __future__ import annotations

from dataclasses import dataclass
import json
from pathlib import Path
import re
import signal
import subprocess
import sys

import pytest
from rosgraph import GraphProbe, ros_env, wait_for
import yaml

from crane_ros.contract import diagnostics, names

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / 'docs' / 'contract.md'
CENSUS = Path(__file__).with_name('contract_census.py')

#: Conditions of the endpoint table's ``when`` column (docs/contract.md section 5).
CONDITIONS = frozenset({'lockstep', 'realtime', 'afbhsmc', 'pulses', 'recording', 'launcher',
                        'live', 'startup', 'internal'})
#: Endpoints every ROS node has; not part of the contract.
INFRASTRUCTURE = frozenset({'/rosout', '/parameter_events'})
PROBE = 'contract_probe'


def tables(text: str) -> list[list[list[str]]]:
    """Every markdown table of ``text`` as rows of cells (header first, separator dropped),
    backticks removed."""
    out: list[list[list[str]]] = []
    rows: list[list[str]] = []
    for line in [*text.splitlines(), '']:
        if line.startswith('|'):
            cells = [c.strip().replace('`', '') for c in line.strip().strip('|').split('|')]
            if not all(re.fullmatch(r'-+', c) for c in cells):
                rows.append(cells)
        elif rows:
            out.append(rows)
            rows = []
    return out


def table(header: list[str], text: str | None = None) -> list[dict[str, str]]:
    """The one table of the contract whose header is ``header``, as dicts."""
    found = [t for t in tables(DOC.read_text() if text is None else text) if t[0] == header]
    assert len(found) == 1, f'docs/contract.md: {len(found)} tables with header {header}'
    for row in found[0][1:]:
        assert len(row) == len(header), f'docs/contract.md: malformed row {row}'
    return [dict(zip(header, row)) for row in found[0][1:]]


ENDPOINT_HEADER = ['topic', 'type', 'node', 'endpoint', 'reliability', 'durability', 'history',
                   'when']


@dataclass(frozen=True)
class Row:
    """One endpoint of the contract's table: its key without the history depth, the history
    (``keep_last N``) and the conditions of its ``when`` cell."""

    key: tuple[str, str, str, str, str, str]
    history: str
    when: frozenset[str]


def endpoint_rows(text: str | None = None) -> list[Row]:
    out = []
    for r in table(ENDPOINT_HEADER, text):
        when = frozenset(w.strip() for w in r['when'].split(',') if w.strip())
        out.append(Row((r['topic'], r['type'], r['node'], r['endpoint'], r['reliability'],
                        r['durability']), r['history'], when))
    return out


def expected(rows: list[Row], conds: set[str]) -> tuple[set, set]:
    """``(required, allowed)`` endpoint keys for a run with the conditions ``conds``: a
    ``startup`` row is allowed but not required unless ``conds`` holds ``startup``."""
    required, allowed = set(), set()
    for row in rows:
        if row.when - {'startup'} <= conds:
            allowed.add(row.key)
            if 'startup' not in row.when or 'startup' in conds:
                required.add(row.key)
    return required, allowed


def mismatch(observed: set, required: set, allowed: set) -> str:
    """'' when ``required <= observed <= allowed``, else what is missing and what is extra."""
    missing, extra = sorted(required - observed), sorted(observed - allowed)
    return ''.join([f'\nin docs/contract.md, not created: {m}' for m in missing]
                   + [f'\ncreated, not in docs/contract.md as created: {e}' for e in extra])


# ----------------------------------------------------------------------------- the document

def test_the_endpoint_table_is_well_formed():
    rows = endpoint_rows()
    assert len(rows) > 40
    keys = [r.key for r in rows]
    assert len(set(keys)) == len(keys), 'an endpoint is listed twice'
    for r in rows:
        assert r.when <= CONDITIONS, f'unknown condition in {r}'
        assert not {'lockstep', 'realtime'} <= r.when, r
        assert r.key[3] in ('pub', 'sub'), r
        assert r.key[4] in ('reliable', 'best_effort'), r
        assert r.key[5] in ('volatile', 'transient_local'), r
        assert re.fullmatch(r'keep_last [1-9]\d*', r.history), r


def test_topics_and_types_are_those_of_names():
    known = dict(names.TOPIC_TYPES)
    known[names.TOPIC_DIAGNOSTICS] = 'diagnostic_msgs/msg/DiagnosticArray'
    known[names.TOPIC_RECORDER_PROGRESS] = names.RECORDER_PROGRESS_TYPE
    known[names.TOPIC_RESET] = 'std_msgs/msg/String'      # not recorded: a request
    documented = {r.key[0]: r.key[1] for r in endpoint_rows()}
    for r in endpoint_rows():
        assert documented[r.key[0]] == r.key[1], f'{r.key[0]}: two types in the table'
    assert documented == known
    summary = table(['topic', 'type', 'rate', 'from -> to'])
    assert {r['topic']: r['type'] for r in summary} == known


def test_joint_state_layouts_match_names():
    rows = {r['topic']: (tuple(n.strip() for n in r['name'].split(',')), int(r['position']),
                         int(r['velocity']), int(r['effort']))
            for r in table(['topic', 'name', 'position', 'velocity', 'effort'])}
    assert rows[names.TOPIC_JOINT_STATES] == names.LAYOUT_JOINT_STATES
    assert rows[names.TOPIC_SWING_STATES] == names.LAYOUT_SWING_STATES
    assert rows[names.TOPIC_EFFORT_COMMAND] == names.LAYOUT_EFFORT_COMMAND
    assert rows[names.TOPIC_REFERENCE] == names.LAYOUT_REFERENCE
    assert rows[names.TOPIC_TARGET] == (names.ACTUATED_JOINTS, 3, 0, 0)
    assert rows[names.TOPIC_DISTURBANCE] == (names.ACTUATED_JOINTS, 0, 0, 3)
    assert set(rows) == {t for t, ty in names.TOPIC_TYPES.items()
                         if ty == 'sensor_msgs/msg/JointState'} - {names.TOPIC_SETPOINT}


def test_diagnostics_keys_match_the_status_builders():
    health = diagnostics.PlantHealth(
        mode='lockstep', started=True, steps=1, rate=1.0, commands=1, late_commands=0,
        rejected_commands=0, holds=0, holding=False, fault=None, recorder_waits=0,
        late_disturbances=0, period_max_ms=1.0)
    built = [diagnostics.plant_status(health),
             diagnostics.controller_status(commands=1, nominal_fallbacks=0, rejected_setpoints=0,
                                           resyncs=0, fault=None, adaptive=True),
             diagnostics.tuner_status(published=1, rejected=0, unmatched=0),
             diagnostics.recorder_status(written=1, failed=False),
             diagnostics.scene_status(published=1, skipped=0),
             diagnostics.disturbance_status(published=1, total=2),
             diagnostics.live_status(served=1)]
    documented = [(r['status'], r['key']) for r in table(['status', 'key', 'value'])]
    assert documented == [(s.name, k) for s in built for k, _ in s.values]


def test_a_changed_entry_is_a_mismatch():
    """The comparison itself can fail: one changed depth, one dropped row, one extra."""
    text = DOC.read_text()
    row = ('| `/crane/target` | `sensor_msgs/msg/JointState` | `crane_controller` | pub | '
           'reliable | transient_local | keep_last 1 | |')
    assert row in text
    changed = endpoint_rows(text.replace(row, row.replace('transient_local', 'volatile')))
    required, allowed = expected(endpoint_rows(), {'lockstep'})
    observed = {r.key for r in changed if not r.when - {'lockstep'}}
    report = mismatch(observed, required, allowed)
    assert "not created: ('/crane/target'" in report
    assert "not in docs/contract.md as created: ('/crane/target'" in report


# ----------------------------------------------------------------------------- the graph

ONE_PER_PROCESS = 'plant;controller;fuzzy_tuner;disturbance;recorder;scene'
#: What the run of the graph test is: afbhsmc with pulses, recording, started by crane-sil,
#: with its live view.
RUN_CONDITIONS = {'afbhsmc', 'pulses', 'recording', 'launcher', 'internal', 'live'}


def _graph_endpoints(node) -> set:
    out = set()
    for topic, _types in node.get_topic_names_and_types():
        if topic in INFRASTRUCTURE:
            continue
        for kind, info in (('pub', node.get_publishers_info_by_topic),
                           ('sub', node.get_subscriptions_info_by_topic)):
            for e in info(topic):
                if e.node_name == PROBE:
                    continue
                q = e.qos_profile
                out.add((topic, e.topic_type, e.node_name, kind, q.reliability.name.lower(),
                         q.durability.name.lower()))
    return out


def _plant_started(diags) -> bool:
    for msg in diags[-5:]:
        for st in msg.status:
            if st.name == diagnostics.PLANT_STATUS_NAME and any(
                    kv.key == 'started' and kv.value == 'true' for kv in st.values):
                return True
    return False


def _layout(msg) -> tuple:
    return (tuple(msg.name), len(msg.position), len(msg.velocity), len(msg.effort))


def _census(params: Path, tmp_path: Path, mode: str) -> list[dict[str, str]]:
    """The census of the run's nodes, built from the run's parameter file on a domain of its
    own (its recorder writes a bag of its own and subscribes to everything at once)."""
    data = yaml.safe_load(params.read_text())
    rec = data['crane_recorder']['ros__parameters']
    rec['bag_path'] = str(tmp_path / 'census_bag')
    rec['expected_publishers'] = []
    census_params = tmp_path / 'census_params.yaml'
    census_params.write_text(yaml.safe_dump(data))
    env = ros_env(tmp_path / 'census')
    env['PYTHONPATH'] = str(ROOT)
    out = subprocess.run(
        [sys.executable, str(CENSUS), str(census_params),
         'plant,controller,fuzzy_tuner,disturbance,recorder,scene,live', '--launcher', mode],
        env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    return [json.loads(line) for line in out.stdout.splitlines() if line.startswith('{')]


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.parametrize('mode', ['lockstep', 'realtime'])
def test_the_graph_creates_the_documented_endpoints(mode, tmp_path, rosenv, procs):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState

    # the launcher picks a free domain (no other graph's endpoints in the query)
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    env['CRANE_LOCAL_DELIVERY'] = '0'
    runs = tmp_path / 'runs'
    up = procs.start([sys.executable, '-m', 'crane_ros.cli.main', 'up', 'paper_5_3_disturbed',
                      '--mode', mode, '--layout', ONE_PER_PROCESS, '--out', str(runs),
                      '--progress', 'plain'], env, 'up')
    domain: list[str] = []

    def announced() -> bool:
        domain.extend(re.findall(r'ROS_DOMAIN_ID=(\d+)', up.output())[:1])
        return bool(domain)
    assert wait_for(announced, 60.0), up.output()
    env['ROS_DOMAIN_ID'] = domain[0]
    conds = RUN_CONDITIONS | {mode}
    required, allowed = expected(endpoint_rows(), conds)
    with GraphProbe(env, name=PROBE) as probe:
        diags = probe.collect(DiagnosticArray, names.TOPIC_DIAGNOSTICS)
        assert probe.wait_until(lambda: _plant_started(diags), 120.0), up.output()
        latched = QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL)
        msgs = {t: probe.collect(JointState, t, latched if t == names.TOPIC_TARGET else None)
                for t in (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES,
                          names.TOPIC_EFFORT_COMMAND, names.TOPIC_REFERENCE,
                          names.TOPIC_TARGET)}
        seen = ['not queried']

        def matches() -> bool:
            seen[0] = mismatch(_graph_endpoints(probe.node), required, allowed)
            return not seen[0]
        if not probe.wait_until(matches, 30.0):
            pytest.fail(f'{mode}:{seen[0]}\n{up.output()}')
        assert probe.wait_until(lambda: all(len(m) >= 3 or (t == names.TOPIC_TARGET and m)
                                            for t, m in msgs.items()), 30.0), \
            {t: len(m) for t, m in msgs.items()}
        layouts = {r['topic']: (tuple(n.strip() for n in r['name'].split(',')),
                                int(r['position']), int(r['velocity']), int(r['effort']))
                   for r in table(['topic', 'name', 'position', 'velocity', 'effort'])}
        for topic, received in msgs.items():
            for msg in received[:3]:
                assert _layout(msg) == layouts[topic], topic
    up.signal(signal.SIGINT)
    assert up.wait(timeout=60) == 0, up.output()

    run_dir = next(d for d in runs.iterdir() if d.is_dir())
    census = {(e['topic'], e['type'], e['node'], e['endpoint'], e['reliability'],
               e['durability'], e['history'])
              for e in _census(run_dir / 'params.yaml', tmp_path, mode)
              if e['topic'] not in INFRASTRUCTURE}
    rows = [r for r in endpoint_rows() if r.when <= conds | {'startup'}]
    documented = {(*r.key, r.history) for r in rows}
    report = mismatch(census, documented, documented)
    assert not report, f'{mode} (depths):{report}'
