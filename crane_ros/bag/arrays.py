"""A bag's topics as NumPy arrays: :class:`TopicData`, :class:`BagData` and the CDR -> array step.

:func:`topics_to_arrays` turns the recorded CDR payloads of each topic into arrays (vectorised
extraction when all messages of a topic share one layout, which is the case at 1 kHz, else one
message at a time) and gives the topics without a header the stamp of the latest joint state;
:func:`join_on_stamp` and :func:`hold` align topics on the header stamps. The reading itself is
:func:`crane_ros.bag.reader.read_bag`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
import logging
from pathlib import Path
import struct
from typing import Any, TYPE_CHECKING

import numpy as np

from crane_ros.bag.metadata import BagFormatError
from crane_ros.contract.cdr import CdrError, decode_layout

if TYPE_CHECKING:
    from crane_ros.bag.reader import BagInfo

__all__ = [
    'ARRAY_TYPES',
    'BagData',
    'TopicData',
    'decode_cdr_layout',
    'hold',
    'join_on_stamp',
    'topics_to_arrays',
]

_LOG = logging.getLogger(__name__)

#: ``topic -> (msgtype, log times, publish times, CDR payloads)`` as read from a bag.
Buckets = Mapping[str, tuple[str, list[int], list[int], list[bytes]]]


def decode_cdr_layout(msgtype: str, buf: bytes
                      ) -> tuple[dict[str, Any], dict[str, tuple[int, int]]]:
    """:func:`crane_ros.contract.cdr.decode_layout` for the bag reader: the same ``(meta,
    floats)``, a :class:`BagFormatError` (not ``CdrError``) for an unsupported type or a malformed
    payload."""
    try:
        return decode_layout(msgtype, buf)
    except (CdrError, struct.error) as exc:
        raise BagFormatError(f'malformed {msgtype} payload: {exc}') from None


@dataclasses.dataclass
class TopicData:
    """One topic as arrays.

    Attributes
    ----------
    topic, msgtype
        Names.
    log_time, stamp
        int64 [ns]: receive time and header stamp (log time for types without one).
    names
        JointState column names (union in order of appearance), Float64MultiArray labels.
    fields
        ``position``/``velocity``/``effort`` (n, len(names)) with NaN where a message lacks a
        value; ``point``/``vector`` (n, 3); ``data`` (n, m); ``text`` (list of str).
    """

    topic: str
    msgtype: str
    log_time: np.ndarray
    stamp: np.ndarray
    names: tuple[str, ...] = ()
    fields: dict[str, Any] = dataclasses.field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.log_time.shape[0])

    def column(self, field: str, name: str) -> np.ndarray:
        """Return the column of joint/label ``name`` of ``field`` (KeyError if absent)."""
        if name not in self.names:
            raise KeyError(f'{self.topic}: no column {name!r} (have {list(self.names)})')
        out: np.ndarray = self.fields[field][:, self.names.index(name)]
        return out


@dataclasses.dataclass
class BagData:
    """A bag loaded into arrays: ``topics[name] -> TopicData``; times relative to ``t0_ns``."""

    path: Path
    topics: dict[str, TopicData]
    t0_ns: int
    run_info: dict[str, Any]
    info: BagInfo | None = None

    def __getitem__(self, topic: str) -> TopicData:
        return self.topics[topic]

    def get(self, topic: str) -> TopicData | None:
        """The topic's data, or None if it has no messages."""
        td = self.topics.get(topic)
        return td if td is not None and len(td) else None

    def t(self, topic: str, which: str = 'stamp') -> np.ndarray:
        """Seconds since ``t0_ns`` of the topic's stamps (or ``which='log_time'``)."""
        td = self.topics[topic]
        out: np.ndarray = (getattr(td, which) - self.t0_ns) * 1e-9
        return out


def _empty(topic: str, msgtype: str) -> TopicData:
    z = np.zeros(0, dtype=np.int64)
    return TopicData(topic, msgtype, z, z.copy())


def _to_arrays(topic: str, msgtype: str, logs: list[int], pubs: list[int],
               datas: list[bytes]) -> TopicData:
    n = len(datas)
    if n == 0:
        return _empty(topic, msgtype)
    log_time = np.asarray(logs, dtype=np.int64)
    stamp = np.asarray(pubs, dtype=np.int64)
    if msgtype == 'std_msgs/msg/String':
        texts = [decode_cdr_layout(msgtype, d)[0]['text'] for d in datas]
        return TopicData(topic, msgtype, log_time, stamp, (), {'text': texts})
    if msgtype not in ARRAY_TYPES:
        raise BagFormatError(f'{topic}: unsupported message type {msgtype!r}')
    lengths = np.fromiter((len(d) for d in datas), dtype=np.int64, count=n)
    meta0, floats0 = decode_cdr_layout(msgtype, datas[0])
    uniform = bool((lengths == lengths[0]).all()) and datas[0][1] & 1
    if uniform:
        length = int(lengths[0])
        mat = np.frombuffer(b''.join(datas), dtype=np.uint8).reshape(n, length)
        mask = np.ones(length, dtype=bool)
        if 'stamp' in meta0:
            mask[4:12] = False
        for off, cnt in floats0.values():
            mask[off:off + 8 * cnt] = False
        uniform = bool((mat[:, mask] == mat[0, mask]).all())
    names: tuple[str, ...] = tuple(meta0.get('names', meta0.get('labels', ())))
    fields: dict[str, Any] = {}
    if uniform:
        for f, (off, cnt) in floats0.items():
            fields[f] = np.ascontiguousarray(mat[:, off:off + 8 * cnt]).view('<f8').reshape(n, cnt)
        if 'stamp' in meta0:
            sec = np.ascontiguousarray(mat[:, 4:8]).view('<i4').reshape(n).astype(np.int64)
            nsec = np.ascontiguousarray(mat[:, 8:12]).view('<u4').reshape(n).astype(np.int64)
            stamp_hdr = sec * 1_000_000_000 + nsec
        else:
            stamp_hdr = None
    else:
        stamp_hdr, fields, names = _slow_arrays(msgtype, datas)
    if msgtype == 'rosgraph_msgs/msg/Clock' and stamp_hdr is not None:
        fields['clock'] = stamp_hdr
    if stamp_hdr is not None:
        stamp = stamp_hdr
    if msgtype == 'sensor_msgs/msg/JointState' and uniform:
        for f in ('position', 'velocity', 'effort'):
            if fields[f].shape[1] != len(names):
                fields[f] = np.full((n, len(names)), np.nan)
    return TopicData(topic, msgtype, log_time, stamp, names, fields)


def _slow_arrays(msgtype: str, datas: Sequence[bytes]
                 ) -> tuple[np.ndarray | None, dict[str, Any], tuple[str, ...]]:
    metas, floats = [], []
    for d in datas:
        m, fl = decode_cdr_layout(msgtype, d)
        e = '<' if d[1] & 1 else '>'
        vals = {f: np.frombuffer(d, dtype=e + 'f8', count=cnt, offset=off) if cnt else
                np.zeros(0) for f, (off, cnt) in fl.items()}
        metas.append(m)
        floats.append(vals)
    n = len(datas)
    stamp = (np.asarray([m['stamp'] for m in metas], dtype=np.int64)
             if 'stamp' in metas[0] else None)
    fields: dict[str, Any] = {}
    names: list[str] = []
    if msgtype == 'sensor_msgs/msg/JointState':
        for m in metas:
            for nm in m['names']:
                if nm not in names:
                    names.append(nm)
        col = {nm: i for i, nm in enumerate(names)}
        for f in ('position', 'velocity', 'effort'):
            arr = np.full((n, len(names)), np.nan)
            for i, (m, v) in enumerate(zip(metas, floats)):
                got = v[f]
                if len(got) == len(m['names']):
                    arr[i, [col[nm] for nm in m['names']]] = got
            fields[f] = arr
    elif msgtype == 'std_msgs/msg/Float64MultiArray':
        width = max(len(v['data']) for v in floats)
        arr = np.full((n, width), np.nan)
        for i, v in enumerate(floats):
            arr[i, :len(v['data'])] = v['data']
        fields['data'] = arr
        names = list(metas[0]['labels'])
    else:
        for f in floats[0]:
            fields[f] = np.vstack([v[f] for v in floats])
    return stamp, fields, tuple(names)


#: Message types with an array form.
ARRAY_TYPES = frozenset({
    'sensor_msgs/msg/JointState', 'geometry_msgs/msg/PointStamped',
    'geometry_msgs/msg/Vector3Stamped', 'std_msgs/msg/Float64MultiArray',
    'rosgraph_msgs/msg/Clock', 'std_msgs/msg/String', 'std_msgs/msg/Header',
})



def topics_to_arrays(path: Path, buckets: Buckets, run_info: dict[str, Any],
                     info: BagInfo | None = None, *, strict_types: bool = False) -> BagData:
    """Turn the payloads of each topic into a :class:`TopicData`; see
    :func:`crane_ros.bag.reader.read_bag` for ``t0_ns`` and the stamps of unstamped topics.

    Raises
    ------
    BagFormatError
        On a malformed payload, or (``strict_types``) a type without an array form (skipped
        with a warning otherwise).
    """
    out: dict[str, TopicData] = {}
    for name, (msgtype, logs, pubs, datas) in buckets.items():
        if msgtype and msgtype not in ARRAY_TYPES:
            if strict_types:
                raise BagFormatError(f'{name}: unsupported message type {msgtype!r}')
            _LOG.warning('skipping %s: no array form for %s', name, msgtype)
            continue
        out[name] = _to_arrays(name, msgtype, logs, pubs, datas)
    t0 = 0
    js = out.get('/crane/joint_states')
    if js is not None and len(js):
        t0 = int(js.stamp[0])
        for td in out.values():
            if len(td) and td.msgtype in _UNSTAMPED:
                td.stamp = _stamp_from_states(td.log_time, js)
    else:
        firsts = [int(td.stamp[0]) for td in out.values() if len(td)]
        t0 = min(firsts) if firsts else 0
    return BagData(path, out, t0, run_info, info)


_UNSTAMPED = frozenset({'std_msgs/msg/Float64MultiArray', 'std_msgs/msg/String'})


def _stamp_from_states(log_time: np.ndarray, js: TopicData) -> np.ndarray:
    """Stamp domain for messages without a header: the stamp of the latest joint state
    received at or before each message (the state a controller output answers); before the
    first state, the first stamp shifted by the log-time difference."""
    order = np.argsort(js.log_time, kind='stable')
    logs, stamps = js.log_time[order], js.stamp[order]
    idx = np.searchsorted(logs, log_time, side='right') - 1
    early = stamps[0] - (logs[0] - log_time)
    return np.where(idx >= 0, stamps[np.clip(idx, 0, None)], early).astype(np.int64)


def join_on_stamp(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices ``(ia, ib)`` of equal stamps in ``a`` and ``b`` (first occurrence of each)."""
    _, ia, ib = np.intersect1d(np.asarray(a), np.asarray(b), assume_unique=False,
                               return_indices=True)
    return ia, ib


def hold(stamps: np.ndarray, values: np.ndarray, at: np.ndarray,
         initial: float | np.ndarray = np.nan) -> np.ndarray:
    """Zero-order hold: the last value whose stamp is <= each of ``at`` (``initial`` before).

    ``values`` has one row per stamp; NaN entries keep the previous value per column (a
    setpoint that names only some joints leaves the others in force).
    """
    stamps = np.asarray(stamps)
    vals = np.asarray(values, dtype=float)
    at = np.asarray(at)
    if vals.ndim == 1:
        vals = vals[:, None]
        squeeze = True
    else:
        squeeze = False
    order = np.argsort(stamps, kind='stable')
    stamps, vals = stamps[order], vals[order].copy()
    init = np.broadcast_to(np.asarray(initial, dtype=float), (vals.shape[1],)).copy()
    for i in range(len(vals)):
        prev = vals[i - 1] if i else init
        bad = np.isnan(vals[i])
        vals[i, bad] = prev[bad]
    idx = np.searchsorted(stamps, at, side='right') - 1
    out = np.empty((len(at), vals.shape[1]))
    out[:] = init
    ok = idx >= 0
    out[ok] = vals[idx[ok]]
    return out[:, 0] if squeeze else out
