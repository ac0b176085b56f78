"""``bag reindex`` on damaged bags: bit flips, zeroed ranges and truncations, fuzzed and tabled.

Invariants, for every damage of a closed bag written by the project's own writer:

* the input file (and its directory) is byte-identical afterwards;
* the repaired bag holds every message whose chunk is intact (and whose channel definition
  survives, in an intact chunk or a summary whose CRC matches), in file order, nothing twice
  and nothing that was never written;
* it holds every message a plain read of the input (the ``mcap`` library's reader, the
  project's strict reader, up to the first error) returns;
* exit code 0 (``full``) only when it holds every message written: a closed bag claims its
  counts (``metadata.yaml``, summary), so any loss is named.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
from pathlib import Path
import shutil
import subprocess
import sys
import tempfile

from hypothesis import given, HealthCheck, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Message
from mcap.stream_reader import StreamReader
import pytest

from crane_ros.bag.metadata import BagFormatError
from crane_ros.bag.reader import read_raw
from crane_ros.bag.recording import contract_qos
from crane_ros.bag.reindex import reindex
from crane_ros.bag.scan import McapScan
from crane_ros.bag.writer import BagWriter
from crane_ros.contract import cdr, names

#: a message by what identifies it in these bags: (log time, bytes)
Key = tuple[int, bytes]


@dataclasses.dataclass
class Pristine:
    """A closed bag and where each message sits in its file."""

    data: bytes
    meta: bytes
    chunks: list[tuple[int, int, list[Key], set[int]]]   # offset, length, messages, channels
    channel_of: dict[Key, int]
    summary_start: int
    order: list[Key]


def _write_pristine(root: Path, compression: str) -> Pristine:
    bag = root / f'pristine-{compression}'
    w = BagWriter(bag, compression=compression, chunk_size=2048, flush_interval=0.0,
                  run_info={'scenario': {'name': 'fuzz'}})
    for t in (names.TOPIC_JOINT_STATES, names.TOPIC_FAULT):
        w.add_topic(t, names.TOPIC_TYPES[t], contract_qos(t))
    for k in range(600):
        w.write(names.TOPIC_JOINT_STATES, cdr.joint_state(
            k * 1_000_000, names.ACTUATED_JOINTS, [k, 0.5 * k, 0], [0, 0, 0]), 10**18 + k)
        if k % 50 == 0:
            w.write(names.TOPIC_FAULT, cdr.string(f'crane_plant: test: {k}'), 10**18 + k)
    w.close()
    data = w.path.read_bytes()
    summary = make_reader(io.BytesIO(data)).get_summary()
    assert summary is not None
    chunks, channel_of, order = [], {}, []
    for ci in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
        off, n = ci.chunk_start_offset, ci.chunk_length
        keys, defined = [], set()
        try:
            for rec in StreamReader(io.BytesIO(data[off:off + n]), skip_magic=True).records:
                if isinstance(rec, Message):
                    key = (rec.log_time, rec.data)
                    keys.append(key)
                    channel_of[key] = rec.channel_id
                elif isinstance(rec, Channel):
                    defined.add(rec.id)
        except McapError:       # the end of the slice
            pass
        chunks.append((off, n, keys, defined))
        order += keys
    footer_start = len(data) - 8 - 29
    summary_start = int.from_bytes(data[footer_start + 9:footer_start + 17], 'little')
    assert len(chunks) > 10 and len(order) == 612
    return Pristine(data, (bag / 'metadata.yaml').read_bytes(), chunks, channel_of,
                    summary_start, order)


@pytest.fixture(scope='module')
def pristine(tmp_path_factory):
    root = tmp_path_factory.mktemp('pristine')
    return {c: _write_pristine(root, c) for c in ('zstd', 'none')}


# ---------------------------------------------------------------------------- damage
@dataclasses.dataclass(frozen=True)
class Damage:
    """Bit flips ``(offset, bit)``, zeroed ``(offset, length)`` ranges, then a truncation."""

    flips: tuple[tuple[int, int], ...] = ()
    zeros: tuple[tuple[int, int], ...] = ()
    cut: int | None = None

    def apply(self, data: bytes) -> tuple[bytes, set[int]]:
        """The damaged bytes and the offsets touched (every offset >= a cut)."""
        buf = bytearray(data)
        touched: set[int] = set()
        for off, bit in self.flips:
            buf[off] ^= 1 << bit
            touched.add(off)
        for off, n in self.zeros:
            buf[off:off + n] = bytes(len(buf[off:off + n]))
            touched.update(range(off, min(off + n, len(data))))
        if self.cut is not None:
            del buf[self.cut:]
            touched.update(range(self.cut, len(data)))
        return bytes(buf), touched


def _expected(p: Pristine, touched: set[int]) -> list[Key]:
    """Messages of intact chunks whose channel is defined in an intact chunk or summary."""
    summary_ok = not any(o >= p.summary_start for o in touched)
    intact = [c for c in p.chunks if not any(c[0] <= o < c[0] + c[1] for o in touched)]
    defined = set().union(*(c[3] for c in intact)) if intact else set()
    out = []
    for _, _, keys, _ in intact:
        out += [k for k in keys if summary_ok or p.channel_of[k] in defined]
    return out


def _plain_reads(mcap: Path) -> list[list[Key]]:
    """What the mcap library's reader and the project's strict reader return up to their
    first error (a message only with its channel: a record without a topic is not a read)."""
    lib: list[Key] = []
    seen: set[int] = set()
    try:
        with open(mcap, 'rb') as f:
            for rec in StreamReader(f, validate_crcs=True).records:
                if isinstance(rec, Channel):
                    seen.add(rec.id)
                elif isinstance(rec, Message) and rec.channel_id in seen:
                    lib.append((rec.log_time, rec.data))
    except Exception:   # any complaint ends a plain read
        pass
    ours: list[Key] = []
    scan = McapScan(mcap)
    try:
        for cid, _, lt, _, d in scan.messages():
            if cid in scan.channels:
                ours.append((lt, d))
    except BagFormatError:
        pass
    return [lib, ours]


def _digest(bag: Path) -> dict[str, str]:
    return {q.name: hashlib.sha256(q.read_bytes()).hexdigest() for q in sorted(bag.iterdir())}


def _check(p: Pristine, damage: Damage, root: Path) -> tuple[int | None, list[Key]]:
    """Reindex the damaged bag in ``root``, check every invariant; return (exit code or
    None if refused, messages recovered)."""
    bad, touched = damage.apply(p.data)
    bag = root / 'damaged'
    bag.mkdir()
    (bag / 'damaged_0.mcap').write_bytes(bad)
    (bag / 'metadata.yaml').write_bytes(p.meta)
    before = _digest(bag)
    plain = _plain_reads(bag / 'damaged_0.mcap')
    try:
        report = reindex(bag)
    except BagFormatError as exc:
        assert _digest(bag) == before
        assert 'not an MCAP file' in str(exc) or 'empty file' in str(exc), exc
        assert any(o < 8 for o in touched), (damage, exc)       # only a damaged magic
        assert sorted(q.name for q in root.iterdir()) == ['damaged']
        return None, []
    assert _digest(bag) == before, damage                       # the input is only read
    assert not [q for q in root.iterdir() if q.name.endswith('.partial')]
    if report.out is None:
        assert report.message_count == 0 and not report.full
        got: list[Key] = []
    else:
        got = [(m.log_time, m.data) for m in read_raw(report.out)]
    written = set(p.order)
    assert len(set(got)) == len(got), damage                    # nothing twice
    assert set(got) <= written, damage                          # nothing invented
    rank = {k: i for i, k in enumerate(p.order)}
    assert [rank[k] for k in got] == sorted(rank[k] for k in got), damage   # file order
    expected = _expected(p, touched)
    missing = set(expected) - set(got)
    assert not missing, (damage, len(missing), report.summary())
    for read in plain:
        lost = {k for k in read if k in written} - set(got)
        assert not lost, (damage, len(lost), report.summary())
    if report.full:
        assert set(got) == written, (damage, report.summary())  # exit 0: nothing lost
    if set(got) != written:
        assert report.exit_code == 1, (damage, report.summary())
    assert report.message_count == len(got)
    return report.exit_code, got


# ---------------------------------------------------------------------------- fuzzed
def _damages(size: int) -> st.SearchStrategy[Damage]:
    offset = st.integers(0, size - 1)
    flips = st.lists(st.tuples(offset, st.integers(0, 7)), max_size=4).map(tuple)
    zeros = st.lists(st.tuples(offset, st.integers(1, 4096)), max_size=1).map(tuple)
    cut = st.none() | offset
    return st.builds(Damage, flips, zeros, cut).filter(
        lambda d: bool(d.flips or d.zeros or d.cut is not None))


@pytest.mark.slow
@pytest.mark.parametrize('compression', ['zstd', 'none'])
@settings(max_examples=60, deadline=None, suppress_health_check=[
    HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(data=st.data())
@pytest.mark.reliability(
    case='reindex of a bag with flipped bits, a zeroed range, a corrupt chunk or cut short (a '
         'closed bag)',
    behaviour='the input is only read (its hash unchanged); the copy beside it holds every '
              'message of every intact chunk (a corrupt chunk is skipped up to the next '
              'CRC-valid one; a chunk whose record length or own size fields are damaged is '
              'read the way its CRC confirms), never a message twice or one that was not '
              'written, at least what a plain read returns; the report names each skipped byte '
              'range and each topic short of its claims; exit 1 for any loss or skip, 0 only '
              'for a full recovery',
    loss='the messages of the damaged chunks, and messages whose channel was defined only in a '
         'damaged chunk when the summary is damaged too')
def test_fuzzed_damage_never_loses_what_is_readable(pristine, compression, data):
    p = pristine[compression]
    damage = data.draw(_damages(len(p.data)), label='damage')
    with tempfile.TemporaryDirectory() as root:
        _check(p, damage, Path(root))


# ---------------------------------------------------------------------------- tabled
def _offsets(p: Pristine) -> dict[str, Damage]:
    """Damages placed by the file's layout (what a fuzzer finds only by luck)."""
    c0, mid, last = p.chunks[0], p.chunks[len(p.chunks) // 2], p.chunks[-1]
    index_after_mid = mid[0] + mid[1]       # the message index records after a chunk
    size = len(p.data)
    return {
        'flip-first-chunk': Damage(flips=((c0[0] + c0[1] // 2, 3),)),
        'flip-middle-chunk': Damage(flips=((mid[0] + mid[1] // 2, 0),)),
        'flip-chunk-length': Damage(flips=((mid[0] + 2, 4),)),
        'flip-chunk-opcode': Damage(flips=((mid[0], 1),)),
        'flip-message-index-length': Damage(flips=((index_after_mid + 1, 3),)),
        'flip-last-chunk': Damage(flips=((last[0] + last[1] - 3, 6),)),
        'flip-two-chunks': Damage(flips=((c0[0] + 40, 2), (mid[0] + 40, 5))),
        'flip-summary': Damage(flips=((p.summary_start + 30, 1),)),
        'flip-first-chunk-and-summary': Damage(flips=((c0[0] + 40, 2),
                                                      (p.summary_start + 30, 1))),
        'zero-4k-middle': Damage(zeros=((mid[0] - 1000, 4096),)),
        'cut-mid-chunk': Damage(cut=mid[0] + mid[1] // 2),
        'cut-at-chunk-boundary': Damage(cut=mid[0]),
        'cut-in-summary': Damage(cut=p.summary_start + 10),
        'cut-footer': Damage(cut=size - 4),
        'flip-magic': Damage(flips=((3, 0),)),
        'zero-magic-and-header': Damage(zeros=((0, c0[0]),)),
        'zero-magic-and-first-chunk': Damage(zeros=((0, c0[0] + c0[1]),)),
        'flip-header-profile': Damage(flips=((21, 0),)),    # 'ros2' -> 'sos2'
        'flip-header-utf8': Damage(flips=((21, 7),)),       # 'r' -> 0xf2: not UTF-8
        'flip-header-opcode': Damage(flips=((8, 7),)),      # 0x01 -> 0x81: unknown
    }


#: case: (exit code, recovered everything); None: refused (exit 2)
TABLE = {
    'flip-first-chunk': (1, False),
    'flip-middle-chunk': (1, False),
    'flip-chunk-length': (0, True),             # read by the chunk's own fields
    'flip-chunk-opcode': (1, False),
    'flip-message-index-length': (1, True),     # the index is rebuilt: nothing lost, but
                                                # bytes were skipped
    'flip-last-chunk': (1, False),
    'flip-two-chunks': (1, False),
    'flip-summary': (0, True),                  # summary not believed, rebuilt
    'flip-first-chunk-and-summary': (1, False),
    'zero-4k-middle': (1, False),
    'cut-mid-chunk': (1, False),
    'cut-at-chunk-boundary': (1, False),
    'cut-in-summary': (0, True),
    'cut-footer': (0, True),
    'flip-magic': (1, True),                    # the magic skipped, every chunk read
    'zero-magic-and-header': (1, True),         # channels from the summary
    'zero-magic-and-first-chunk': (1, False),
    'flip-header-profile': (0, True),           # every channel cdr: a ros2 bag, noted
    'flip-header-utf8': (1, True),              # the header record alone skipped
    'flip-header-opcode': (1, True),
}


@pytest.mark.parametrize('compression', ['zstd', 'none'])
@pytest.mark.parametrize('case', sorted(TABLE))
@pytest.mark.reliability(
    case='reindex of a bag with flipped bits, a zeroed range, a corrupt chunk or cut short (a '
         'closed bag)')
def test_damage_table(pristine, tmp_path, compression, case):
    p = pristine[compression]
    code, got = _check(p, _offsets(p)[case], tmp_path)
    want = TABLE[case]
    if want is None:
        assert code is None
        return
    assert code == want[0]
    assert (set(got) == set(p.order)) is want[1], (len(got), len(p.order))


@pytest.mark.reliability(
    case='reindex of a bag with flipped bits, a zeroed range, a corrupt chunk or cut short (a '
         'closed bag)')
def test_a_corrupt_chunk_is_skipped_and_named(pristine, tmp_path):
    """The report names the skipped range by byte offsets; three readers read the copy."""
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    p = pristine['zstd']
    mid = p.chunks[len(p.chunks) // 2]
    bad, _ = Damage(flips=((mid[0] + mid[1] // 2, 0),)).apply(p.data)
    bag = tmp_path / 'b'
    bag.mkdir()
    (bag / 'b_0.mcap').write_bytes(bad)
    (bag / 'metadata.yaml').write_bytes(p.meta)
    report = reindex(bag)
    assert len(report.skipped) == 1
    skip = report.skipped[0]
    assert skip.start == mid[0] and skip.end == p.chunks[len(p.chunks) // 2 + 1][0]
    text = report.summary()
    assert f'skipped bytes {mid[0]}-{skip.end}' in text and 'PARTIAL recovery' in text
    lost = len(mid[2])
    assert report.message_count == len(p.order) - lost
    assert f'{names.TOPIC_JOINT_STATES}: ' in text
    with open(report.out / 'b_0.mcap', 'rb') as f:
        n_lib = sum(1 for _ in make_reader(f, decoder_factories=[DecoderFactory()])
                    .iter_decoded_messages())
    with AnyReader([report.out]) as reader:
        n_rosbags = sum(1 for c, _, raw in reader.messages()
                        if reader.deserialize(raw, c.msgtype) is not None)
    assert n_lib == n_rosbags == report.message_count


@pytest.mark.reliability(
    case='reindex of a bag with flipped bits, a zeroed range, a corrupt chunk or cut short (a '
         'closed bag)')
def test_the_console_script_repairs_a_damaged_bag_beside_it(pristine, tmp_path):
    """The installed ``crane-sil`` on a bit-flipped bag: exit 1, input unchanged, copy
    beside it."""
    script = Path(sys.executable).parent / 'crane-sil'
    assert script.is_file(), script
    p = pristine['zstd']
    bad, _ = Damage(flips=((p.chunks[2][0] + 100, 4),)).apply(p.data)
    bag = tmp_path / 'run' / 'bag'
    bag.mkdir(parents=True)
    (bag / 'bag_0.mcap').write_bytes(bad)
    (bag / 'metadata.yaml').write_bytes(p.meta)
    before = _digest(bag)
    res = subprocess.run([str(script), 'bag', 'reindex', str(bag)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 1, res.stdout + res.stderr
    assert _digest(bag) == before and (bag / 'bag_0.mcap').stat().st_size == len(bad)
    out = tmp_path / 'run' / 'bag.reindexed'
    assert f'skipped bytes {p.chunks[2][0]}-' in res.stdout, res.stdout
    assert f'repaired bag: {out} (the original is unchanged)' in res.stdout
    assert 'PARTIAL recovery' in res.stdout
    got = [(m.log_time, m.data) for m in read_raw(out)]
    assert len(got) == len(p.order) - len(p.chunks[2][2])
    res = subprocess.run([str(script), 'bag', 'info', str(out)], capture_output=True,
                         text=True, timeout=120)
    assert res.returncode == 0 and 'check:     ok' in res.stdout, res.stdout + res.stderr
    shutil.rmtree(out)
