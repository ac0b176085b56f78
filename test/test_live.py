"""The live view: decimation and hand-off, client setpoints, the WebSocket server with a real
client speaking the Foxglove protocol, and ``crane-sil up`` served live end to end."""

from __future__ import annotations

import math
from pathlib import Path
import signal
import socket
import subprocess
import sys
import time

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest

from crane_ros.contract import cdr, names
from crane_ros.contract.decode import Rejected
from crane_ros.live.client_input import ClientInput, parse_setpoint
from crane_ros.live.config import DECIMATED_TOPICS, is_loopback, LiveParams
from crane_ros.live.feed import LiveFeed
from crane_ros.parameters.fields import ParameterError

sys.path.insert(0, str(Path(__file__).resolve().parent))
import itertools

from foxglove_client import FoxgloveClient

PY = sys.executable
JS = names.TOPIC_JOINT_STATES


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


# ----------------------------------------------------------------------------- parameters

@pytest.mark.parametrize('kw, name', [
    ({'port': 0}, 'port'), ({'port': 70000}, 'port'), ({'rate': 0.0}, 'rate'),
    ({'rate': 2000.0}, 'rate'), ({'rate': math.nan}, 'rate'), ({'host': ' '}, 'host'),
    ({'client_backlog': 0}, 'client_backlog'), ({'queue': 0}, 'queue'),
])
def test_bad_parameters_are_refused_by_name(kw, name):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        LiveParams(**kw)


@pytest.mark.parametrize('host, loopback', [
    ('127.0.0.1', True), ('127.0.1.5', True), ('::1', True), ('localhost', True),
    ('0.0.0.0', False), ('192.168.1.4', False), ('crane.example', False)])
def test_is_loopback(host, loopback):
    assert is_loopback(host) is loopback


def test_shipped_live_yaml_equals_the_defaults():
    import yaml

    from crane_ros.runconfig.paths import config_file
    shipped = yaml.safe_load(config_file('live.yaml').read_text())['crane_live']
    assert LiveParams(**shipped['ros__parameters']) == LiveParams()


# ----------------------------------------------------------------------------- feed

def test_decimated_topics_are_the_1khz_ones():
    assert JS in DECIMATED_TOPICS and names.TOPIC_SCENE not in DECIMATED_TOPICS
    assert names.TOPIC_TARGET not in DECIMATED_TOPICS
    assert names.TOPIC_DIAGNOSTICS not in DECIMATED_TOPICS


@settings(max_examples=60, deadline=None)
@given(gaps=st.lists(st.integers(1, 40_000_000), min_size=1, max_size=300),
       period=st.integers(1_000_000, 30_000_000))
def test_decimation_keeps_one_message_per_period_and_none_due_is_lost(gaps, period):
    sent: list[tuple[str, bytes, int]] = []
    feed = LiveFeed(lambda *m: sent.append(m), {JS: period}, maxlen=10_000)
    t, offered = 0, []
    for g in gaps:
        t += g
        offered.append(t)
        feed.offer(JS, b'x', t)
        feed.offer(names.TOPIC_TARGET, b'y', t)
    feed.flush()
    kept = [m[2] for m in sent if m[0] == JS]
    assert len([m for m in sent if m[0] == names.TOPIC_TARGET]) == len(gaps)   # whole
    assert kept[0] == offered[0]
    assert all(b - a >= period for a, b in itertools.pairwise(kept))
    # every message a period or more after the last one kept was kept
    last = kept[0]
    for t in offered[1:]:
        if t - last >= period:
            assert t in kept
            last = t


def test_a_full_queue_drops_its_oldest_and_a_failing_send_ends_nothing():
    calls: list[bytes] = []

    def send(topic: str, data: bytes, t: int) -> None:
        calls.append(data)
        if data == b'3':
            raise RuntimeError('server gone')
    feed = LiveFeed(send, {}, maxlen=3)
    for i in range(6):
        feed.offer(names.TOPIC_FAULT, str(i).encode(), i)
    assert feed.pending == 3 and feed.dropped == 3
    assert feed.flush() == 2 and calls == [b'3', b'4', b'5'] and feed.failed == 1


def test_the_feed_thread_sends_and_stops():
    sent: list[int] = []
    feed = LiveFeed(lambda topic, data, t: sent.append(t), {})
    feed.start()
    try:
        feed.offer(names.TOPIC_FAULT, b'a', 7)
        deadline = time.monotonic() + 5
        while not sent and time.monotonic() < deadline:
            time.sleep(0.01)
    finally:
        feed.stop()
    assert sent == [7]


# ----------------------------------------------------------------------------- client input

@pytest.mark.parametrize('encoding, data, targets', [
    ('cdr', cdr.joint_state(0, ['trolley_x', 'drum_psi'], [4.0, 9.0]),
     {'trolley_x': 4.0, 'drum_psi': 9.0}),
    ('json', b'{"name": ["bridge"], "position": [3]}', {'bridge_y': 3.0}),
    ('json', b'{"header": {}, "name": ["x", "y"], "position": [1.5, 2.5], "velocity": []}',
     {'trolley_x': 1.5, 'bridge_y': 2.5}),
])
def test_a_setpoint_is_read_in_cdr_or_json(encoding, data, targets):
    assert parse_setpoint(encoding, 'sensor_msgs/msg/JointState', data) == targets


@pytest.mark.parametrize('encoding, schema, data, reason', [
    ('cdr', 'sensor_msgs/msg/JointState', b'\x00\x01\x00\x00garbage', 'not a CDR'),
    ('cdr', 'sensor_msgs/msg/JointState', cdr.joint_state(0, [], []), 'names no joint'),
    ('cdr', 'sensor_msgs/msg/JointState', cdr.joint_state(0, ['hook'], [1.0]), 'unknown'),
    ('cdr', 'sensor_msgs/msg/JointState', cdr.joint_state(0, ['trolley_x'], [math.inf]),
     'finite'),
    ('json', 'sensor_msgs/msg/JointState', b'{"name": ["x", "trolley_x"], "position": [1, 2]}',
     'duplicate'),
    ('json', 'sensor_msgs/msg/JointState', b'{"name": ["x"], "position": [NaN]}', 'finite'),
    ('json', 'sensor_msgs/msg/JointState', b'{"name": ["x"], "position": [1, 2]}', '1 names'),
    ('json', 'sensor_msgs/msg/JointState', b'{"name": ["x"], "position": ["1"]}', 'numbers'),
    ('json', 'sensor_msgs/msg/JointState', b'[1, 2]', 'object'),
    ('json', 'sensor_msgs/msg/JointState', b'\xff{', 'not JSON'),
    ('protobuf', 'sensor_msgs/msg/JointState', b'', 'encoding'),
    ('cdr', 'std_msgs/msg/String', cdr.string('x'), 'schema'),
])
def test_bad_setpoints_are_refused_with_the_reason(encoding, schema, data, reason):
    with pytest.raises(Rejected, match=reason):
        parse_setpoint(encoding, schema, data)


class _Obj:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def test_client_input_takes_setpoints_only_on_an_advertised_setpoint_channel():
    accepted, refused = [], []
    ci = ClientInput(lambda t, c: accepted.append((t, c)), refused.append)
    client = _Obj(id=4)
    ci.on_client_advertise(client, _Obj(id=1, topic=names.TOPIC_SETPOINT, encoding='json',
                                        schema_name='sensor_msgs/msg/JointState'))
    ci.on_client_advertise(client, _Obj(id=2, topic='/crane/effort_command', encoding='json',
                                        schema_name='sensor_msgs/msg/JointState'))
    ci.on_message_data(client, 1, b'{"name": ["drum"], "position": [7]}')
    ci.on_message_data(client, 2, b'{"name": ["drum"], "position": [7]}')
    ci.on_message_data(client, 3, b'{}')
    ci.on_client_unadvertise(client, 1)
    ci.on_message_data(client, 1, b'{"name": ["drum"], "position": [7]}')
    assert accepted == [({'drum_psi': 7.0}, 4)]
    assert ci.accepted == 1 and ci.refused == 4 == len(refused)
    assert all(r.startswith('client 4: ') for r in refused)
    assert 'only /crane/setpoint' in refused[0] and 'did not advertise' in refused[2]


# ----------------------------------------------------------------------------- the server

def test_the_server_advertises_the_bags_schemas_and_refuses_bad_client_messages():
    from crane_ros.bag.msgdefs import message_definition
    from crane_ros.live.server import LiveServer

    accepted, refused = [], []
    params = LiveParams(port=_free_port(), rate=25.0)
    server = LiveServer(params, names.ALL_TOPICS, ClientInput(
        lambda t, c: accepted.append(t), refused.append))
    client = FoxgloveClient(params.url)
    try:
        assert client.pump(lambda: set(client.channels) == set(names.ALL_TOPICS))
        assert client.server_info['capabilities'] == ['clientPublish']
        for topic, ch in client.channels.items():
            msgtype = names.TOPIC_TYPES[topic]
            assert (ch['schemaName'], ch['encoding'], ch['schemaEncoding']) == (
                msgtype, 'cdr', 'ros2msg')
            assert ch['schema'] == message_definition(msgtype)
        assert '25 Hz' in client.channels[JS]['metadata']['decimation']
        assert client.channels[names.TOPIC_SCENE]['metadata']['decimation'].startswith('none')
        client.subscribe([JS])
        data = cdr.joint_state(5_000_000, names.ACTUATED_JOINTS, [1.0, 2.0, 3.0])

        def received() -> bool:
            server.send(JS, data, 42)     # again until the subscription is in place
            return bool(client.messages)
        assert client.pump(received)
        topic, _log_time, payload = client.messages[0]
        assert (topic, payload) == (JS, data)
        client.advertise(9, names.TOPIC_SETPOINT, 'cdr')
        client.send_raw(b'\x07junk')                       # unknown opcode
        client.send_raw('{"op": "nonsense"')               # not JSON
        client.publish(9, b'\x00\x01\x00\x00\x01')          # not a JointState
        client.publish(9, cdr.joint_state(0, ['bridge_y'], [6.0]))
        assert client.pump(lambda: bool(accepted) and len(refused) >= 1)
        assert accepted == [{'bridge_y': 6.0}]
        assert 'setpoint refused: not a CDR' in refused[0]
        assert client.pump(lambda: len(client.statuses) >= 2)   # the SDK refused two frames
    finally:
        client.close()
        server.stop()


# ----------------------------------------------------------------------------- end to end

def _wait_line(proc: subprocess.Popen, text: str, timeout: float, log: list[str]) -> bool:
    """Read the launcher's stderr until a line holds ``text``."""
    import selectors
    sel = selectors.DefaultSelector()
    sel.register(proc.stderr, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if sel.select(timeout=0.5):
            line = proc.stderr.readline()
            if not line:
                return False
            log.append(line)
            if text in line:
                return True
    return False


@pytest.mark.integration
@pytest.mark.slow
def test_up_is_served_live_and_a_client_setpoint_moves_the_crane(tmp_path, rosenv):
    from crane_ros.bag.reader import read_raw
    from crane_ros.contract.cdr import decode_joint_state

    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    port = _free_port()
    out = tmp_path / 'runs'
    proc = subprocess.Popen([PY, '-m', 'crane_ros.cli.main', 'up', '--out', str(out),
                             '--live-port', str(port), '--progress', 'plain'],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    log: list[str] = []
    client = None
    try:
        assert _wait_line(proc, f'live view: ws://127.0.0.1:{port}', 120, log), ''.join(log)
        client = FoxgloveClient(f'ws://127.0.0.1:{port}', timeout=60)
        assert client.pump(lambda: {JS, names.TOPIC_TARGET} <= set(client.channels), 30)
        assert client.channels[JS]['schemaName'] == 'sensor_msgs/msg/JointState'
        client.subscribe([JS, names.TOPIC_TARGET])

        def states() -> list[tuple[int, bytes]]:
            return [(t, p) for topic, t, p in client.messages if topic == JS]
        assert client.pump(lambda: len(states()) >= 20, 90), log
        first = decode_joint_state(states()[0][1])
        assert first.name == list(names.ACTUATED_JOINTS)
        assert first.position[2] == pytest.approx(5.0, abs=0.05)   # up holds psi = 5 rad
        client.advertise(3, names.TOPIC_SETPOINT, 'cdr')
        client.publish(3, b'\x00\x01\x00\x00\xff\xff')               # malformed: refused
        client.publish(3, cdr.joint_state(0, ['trolley_x'], [2.0]))

        def target() -> list[int]:
            return [decode_joint_state(p).stamp_ns for topic, _, p in client.messages
                    if topic == names.TOPIC_TARGET
                    and decode_joint_state(p).position[0] == 2.0]
        assert client.pump(lambda: bool(target()), 30), (client.statuses, log)
        assert any('setpoint refused' in s['message'] for s in client.statuses)
        n = len(states())
        assert client.pump(lambda: len(states()) >= n + 20, 30)       # the graph runs on

        def moved() -> bool:
            return decode_joint_state(states()[-1][1]).position[0] > 0.2
        assert client.pump(moved, 60), decode_joint_state(states()[-1][1])
        live_states = [p for _, p in states()]
    finally:
        if client is not None:
            client.close()
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
    assert rc == 0, ''.join(log) + proc.stderr.read()[-3000:]
    bag = next(out.iterdir()) / 'bag'
    recorded: dict[str, list[bytes]] = {}
    for m in read_raw(bag, [JS, names.TOPIC_SETPOINT, names.TOPIC_TARGET,
                            names.TOPIC_DIAGNOSTICS]):
        recorded.setdefault(m.topic, []).append(m.data)
    # the live view's states are the bag's, byte for byte
    in_bag = set(recorded[JS])
    assert all(p in in_bag for p in live_states)
    stamp = target()[0]
    sent = [decode_joint_state(d) for d in recorded[names.TOPIC_SETPOINT]
            if decode_joint_state(d).stamp_ns == stamp]
    assert [(s.name, s.position) for s in sent] == [(['trolley_x'], (2.0,))]
    assert any(decode_joint_state(d).stamp_ns == stamp for d in recorded[names.TOPIC_TARGET])
    assert recorded.get(names.TOPIC_DIAGNOSTICS)


# ----------------------------------------------------------------------------- layout, CLI

def test_the_layouts_publish_panel_holds_a_setpoint_the_controller_accepts():
    import json

    from crane_ros.cli.launch import UP_SCENARIO
    from crane_ros.cli.live import layout_path
    from crane_ros.plant.workspace import check_target
    from crane_ros.runconfig.scenario import parse_scenario

    layout = json.loads(layout_path().read_text())
    panel = layout['configById']['Publish!setpoint']
    assert panel['topicName'] == names.TOPIC_SETPOINT
    targets = parse_setpoint('json', panel['datatype'], panel['value'].encode())
    assert set(targets) == set(names.ACTUATED_JOINTS)
    workspace = parse_scenario(UP_SCENARIO, 'up').config.workspace
    for joint, value in targets.items():
        check_target(joint, value, workspace)
    health = layout['configById']['DiagnosticSummary!health']
    assert health['topicToRender'] == names.TOPIC_DIAGNOSTICS


def test_crane_sil_layout_prints_the_path_or_writes_a_copy(tmp_path, capsys):
    from crane_ros.cli.live import layout_path
    from crane_ros.cli.main import main

    assert main(['layout']) == 0
    assert capsys.readouterr().out.strip() == str(layout_path())
    assert main(['layout', '--out', str(tmp_path / 'mine.json')]) == 0
    assert (tmp_path / 'mine.json').read_bytes() == layout_path().read_bytes()
    assert main(['layout', '--out', str(tmp_path / 'missing' / 'x.json')]) == 1
    assert 'cannot write' in capsys.readouterr().err


@pytest.mark.parametrize('args, reason', [
    (['--live-port', '0'], "--live-port: parameter 'port'"),
    (['--live-rate', '0'], "--live-rate: parameter 'rate'"),
    (['--live-host', 'no.such.host.invalid'], '--live-host: cannot resolve'),
])
def test_up_refuses_bad_live_options(args, reason, capsys):
    from crane_ros.cli.main import main
    assert main(['up', '--no-record', *args]) == 2
    assert reason in capsys.readouterr().err


def test_up_refuses_a_live_port_in_use(capsys):
    from crane_ros.cli.main import main
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        s.listen()
        port = s.getsockname()[1]
        assert main(['up', '--no-record', '--live-port', str(port)]) == 2
    err = capsys.readouterr().err
    assert f'--live-port: cannot listen on 127.0.0.1:{port}' in err and '--no-live' in err


def test_live_is_on_for_up_and_off_for_run():
    import argparse

    from crane_ros.cli.live import add_live_options, live_params
    p = argparse.ArgumentParser()
    add_live_options(p)
    port = ['--live-port', str(_free_port())]
    assert live_params(p.parse_args(port), default=True) == LiveParams(port=int(port[1]))
    assert live_params(p.parse_args([]), default=False) is None
    assert live_params(p.parse_args(['--no-live']), default=True) is None
    assert live_params(p.parse_args(['--live', *port]), default=False) is not None


def test_a_client_that_stops_reading_never_blocks_the_sender():
    """A subscribed client that reads nothing (its socket buffers fill, as a SIGSTOPped app's
    would): 20 000 messages of 10 kB still go through ``send`` (the SDK drops the stalled
    client's oldest), and a second client is still served."""
    import threading

    from crane_ros.live.server import LiveServer

    params = LiveParams(port=_free_port(), client_backlog=16)
    server = LiveServer(params, [names.TOPIC_SCENE, JS], ClientInput(
        lambda t, c: None, lambda text: None))
    stalled = FoxgloveClient(params.url)
    try:
        assert stalled.pump(lambda: names.TOPIC_SCENE in stalled.channels)
        stalled.subscribe([names.TOPIC_SCENE, JS])
        big = bytes(10_000)
        done = threading.Event()

        def flood() -> None:
            for _ in range(20_000):
                server.send(names.TOPIC_SCENE, big, 1)
            done.set()
        sender = threading.Thread(target=flood, daemon=True)
        sender.start()
        sender.join(timeout=120)
        assert done.is_set(), 'send blocked on a client that does not read'
        fresh = FoxgloveClient(params.url)
        try:
            assert fresh.pump(lambda: JS in fresh.channels)
            fresh.subscribe([JS])
            data = cdr.joint_state(1, names.ACTUATED_JOINTS, [1.0, 2.0, 3.0])

            def received() -> bool:
                server.send(JS, data, 2)
                return any(m[2] == data for m in fresh.messages)
            assert fresh.pump(received)
        finally:
            fresh.close()
    finally:
        stalled.close()
        server.stop()
