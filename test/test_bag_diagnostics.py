"""``/diagnostics`` in the bag of a run: decoded by crane_ros, rosbags and mcap alike, and
summarised by ``crane-sil analyze`` (worst level per status, its message and time)."""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest

from crane_ros.contract import diagnostics as dg
from crane_ros.contract.cdr import CdrError

PY = sys.executable


def _status(level: int, name: str = 'crane_plant: simulation', message: str = 'ok',
            values: tuple[tuple[str, str], ...] = (('steps', '12'),)) -> dg.Status:
    return dg.Status(level, name, message, dg.HARDWARE_ID, values)


def _cdr(statuses: list[dg.Status], stamp_ns: int = 0) -> bytes:
    from rclpy.serialization import serialize_message

    from crane_ros.nodes.diag import to_message
    return bytes(serialize_message(to_message(statuses, stamp_ns)))


@pytest.mark.parametrize('statuses', [
    [],
    [_status(dg.OK)],
    [_status(dg.WARN, message='safe hold', values=()),
     _status(dg.ERROR, 'crane_controller: control', 'fault: x', (('a', ''), ('', 'b')))],
    [_status(dg.STALE, 'ünïcode: name', 'm' * 300, tuple((str(i), 'v' * i) for i in range(9)))],
])
def test_decode_equals_what_rclpy_serialised(statuses):
    stamp, got = dg.decode_diagnostic_array(_cdr(statuses, 1_234_567_891_011))
    assert stamp == 1_234_567_891_011
    assert got == statuses


@pytest.mark.parametrize('cut', [0, 3, 8, 20, -1])
def test_a_truncated_array_is_refused(cut):
    data = _cdr([_status(dg.WARN)])
    with pytest.raises(CdrError):
        dg.decode_diagnostic_array(data[:cut] if cut >= 0 else data[:-9])


def test_worst_statuses_keep_the_first_report_at_the_worst_level():
    msgs = [(1_000_000_000, _cdr([_status(dg.OK, message='a')])),
            (1_500_000_000, _cdr([_status(dg.WARN, message='hold 1'),
                                  _status(dg.OK, 'crane_controller: control', 'c')])),
            (2_000_000_000, _cdr([_status(dg.WARN, message='hold 2')])),
            (2_100_000_000, b'\x00\x01\x00'),
            (2_500_000_000, _cdr([_status(dg.OK, message='b')]))]
    worst, bad = dg.worst_statuses(msgs, 500_000_000)
    assert bad == 1
    assert worst == [dg.WorstStatus('crane_controller: control', dg.OK, 'c', 1.0, 1, 'c'),
                     dg.WorstStatus('crane_plant: simulation', dg.WARN, 'hold 1', 1.0, 4, 'b')]
    table = dg.format_health(worst, bad)
    assert '| crane_plant: simulation | WARN | 1.00 | hold 1 | 4 | b |' in table
    assert '1 /diagnostics message(s) could not be decoded' in table


def _statuses_by_reader(bag: Path) -> dict[str, list[list[tuple[int, str, str]]]]:
    """``/diagnostics`` as (level, name, message) per message, read three ways."""
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    from crane_ros.bag.reader import read_raw

    out: dict[str, list[list[tuple[int, str, str]]]] = {'crane_ros': [], 'mcap': [],
                                                        'rosbags': []}
    for m in read_raw(bag, ['/diagnostics']):
        out['crane_ros'].append([(s.level, s.name, s.message)
                                 for s in dg.decode_diagnostic_array(m.data)[1]])
    with open(next(bag.glob('*.mcap')), 'rb') as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=['/diagnostics']):
            out['mcap'].append([(s.level if isinstance(s.level, int) else s.level[0],
                                 s.name, s.message) for s in msg.status])
    with AnyReader([bag]) as reader:
        cons = [c for c in reader.connections if c.topic == '/diagnostics']
        for con, _, raw in reader.messages(connections=cons):
            msg = reader.deserialize(raw, con.msgtype)
            out['rosbags'].append([(int(s.level), s.name, s.message) for s in msg.status])
    return out


@pytest.mark.integration
@pytest.mark.slow
def test_a_run_records_diagnostics_that_every_reader_reads_alike(tmp_path, rosenv):
    env = {k: v for k, v in rosenv.items() if k != 'ROS_DOMAIN_ID'}
    out = tmp_path / 'runs'
    proc = subprocess.run([PY, '-m', 'crane_ros.cli.main', 'run', 'paper_5_1_step',
                           '--mode', 'lockstep', '--duration', '1.5', '--out', str(out)],
                          env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    bag = next(out.iterdir()) / 'bag'
    by = _statuses_by_reader(bag)
    assert len(by['crane_ros']) >= 3, by
    assert by['crane_ros'] == by['mcap'] == by['rosbags']
    names = {s[1] for msg in by['crane_ros'] for s in msg}
    assert {'crane_plant: simulation', 'crane_controller: control',
            'crane_fuzzy_tuner: lambda1'} <= names
    assert 'node health (/diagnostics' in proc.stdout
    assert '| crane_plant: simulation | OK |' in proc.stdout
