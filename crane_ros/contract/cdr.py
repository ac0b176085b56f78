"""The one CDR codec of crane_ros (no rclpy): hot-path encoders/decoders, the bag reader's walker.

Nodes publish bytes (``Publisher.publish(bytes)``) and take raw subscriptions, which skips
rclpy's Python message objects and their C conversion: building + publishing a JointState
costs about 20 us, packing its CDR with one precompiled ``struct`` and publishing the bytes
about 3 us; deserialising one costs about 23 us, parsing it here about 3 us. The bag reader
(:mod:`crane_ros.bag.arrays`) walks the same layout with :class:`Cursor` to find the float64
runs of a whole topic at once, and synthetic bags (tests, benchmarks) use the padded builders
(:func:`joint_state`, ...).

The layout is XCDR1 as rmw_fastrtps writes it: a 4-byte encapsulation header (``00 01 00 00``
little endian; byte 1 = 0: big endian), alignment relative to the end of that header, strings
with a length that counts the NUL, zero padding. The tests check the encoders against
``rclpy.serialization``.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
import struct
from typing import Any, NamedTuple

__all__ = [
    'CdrError',
    'Cursor',
    'JointStateData',
    'JointStateDecoder',
    'JointStateEncoder',
    'clock',
    'decode_joint_state',
    'decode_vector3_stamped',
    'encode_clock',
    'encode_float64_multi_array',
    'encode_joint_state',
    'encode_point_stamped',
    'float64_multi_array',
    'joint_state',
    'pad4',
    'point_stamped',
    'stamp_from_cdr',
    'string',
    'vector3_stamped',
]

ENCAP = b'\x00\x01\x00\x00'
_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')
_U32 = struct.Struct('<I')


class CdrError(ValueError):
    """A payload that is not a well-formed message of the expected type."""


def stamp_from_cdr(data: bytes) -> int | None:
    """Return the leading ``builtin_interfaces/Time`` of a CDR payload in ns (None if short).

    That is the header stamp of every stamped contract message, and the time of a
    ``rosgraph_msgs/Clock``.
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return int(sec * 1_000_000_000 + nsec)


# ----------------------------------------------------------------------------- encoders
class _Layout:
    """Accumulates a ``struct`` format of constant chunks and float64 runs with alignment."""

    def __init__(self) -> None:
        self.fmt = ['<4s']
        self.args: list[Any] = [ENCAP]    # constant arguments, None where a value goes
        self.pos = 0                      # offset after the encapsulation header

    def _pad(self, n: int) -> None:
        pad = (-self.pos) % n
        if pad:
            self.fmt.append(f'{pad}x')
            self.pos += pad

    def const(self, data: bytes, align: int = 4) -> None:
        self._pad(align)
        self.fmt.append(f'{len(data)}s')
        self.args.append(data)
        self.pos += len(data)

    def stamp(self) -> None:
        self._pad(4)
        self.fmt.append('iI')
        self.args += [None, None]
        self.pos += 8

    def string(self, text: str) -> None:
        raw = text.encode('utf-8') + b'\0'
        self.const(struct.pack('<I', len(raw)) + raw)

    def doubles(self, n: int, counted: bool = True) -> None:
        if counted:
            self.const(struct.pack('<I', n))
        if n:
            self._pad(8)
            self.fmt.append(f'{n}d')
            self.args += [None] * n
            self.pos += 8 * n

    def compile(self) -> tuple[struct.Struct, list[Any]]:
        return struct.Struct(''.join(self.fmt)), self.args


def _value_runs(args: Sequence[Any]) -> list[tuple[int, int]]:
    """``(start, end)`` argument index ranges of the value slots (None) of a layout."""
    runs, i = [], 0
    while i < len(args):
        if args[i] is None:
            j = i
            while j < len(args) and args[j] is None:
                j += 1
            runs.append((i, j))
            i = j
        else:
            i += 1
    return runs


class JointStateEncoder:
    """CDR bytes of ``sensor_msgs/JointState`` for fixed names and array lengths.

    Parameters
    ----------
    joint_names
        The ``name`` field.
    n_position, n_velocity, n_effort
        Lengths of the three arrays (0: empty).
    frame_id
        ``header.frame_id``.
    """

    def __init__(self, joint_names: Sequence[str], n_position: int, n_velocity: int,
                 n_effort: int, frame_id: str = ''):
        lay = _Layout()
        lay.stamp()
        lay.string(frame_id)
        lay.const(struct.pack('<I', len(joint_names)))
        for name in joint_names:
            lay.string(name)
        for n in (n_position, n_velocity, n_effort):
            lay.doubles(n)
        self._struct, args = lay.compile()
        self.sizes = (int(n_position), int(n_velocity), int(n_effort))
        self._template = args
        runs = _value_runs(args)      # stamp (2 slots), then position, velocity, effort
        self._stamp_at = runs[0][0]
        self._runs = runs[1:]
        self._arrays = [k for k, n in enumerate(self.sizes) if n]
        self._pack = self._struct.pack

    def encode(self, stamp_ns: int, position: Sequence[float] = (),
               velocity: Sequence[float] = (), effort: Sequence[float] = ()) -> bytes:
        """Serialize one message (the arrays must have the lengths given at construction).

        Raises
        ------
        struct.error
            If a length differs or a value is not a number.
        """
        values = (position, velocity, effort)
        if (len(position), len(velocity), len(effort)) != self.sizes:
            raise struct.error(f'array lengths {tuple(len(v) for v in values)}, layout '
                               f'{self.sizes}')
        args = self._template[:]
        i = self._stamp_at
        args[i], args[i + 1] = divmod(int(stamp_ns), 1_000_000_000)
        for (a, b), k in zip(self._runs, self._arrays):
            args[a:b] = values[k]
        return self._pack(*args)


class JointStateDecoder:
    """Fast path of :func:`decode_joint_state` for the layout a :class:`JointStateEncoder`
    with the same arguments writes (little-endian; names in this order, these array lengths).

    :meth:`decode` compares every byte but the stamp and the values with that layout and
    unpacks the values with one precompiled ``struct`` per array; bytes of any other layout
    (other names, order, lengths, frame, byte order) give None: parse them with
    :func:`decode_joint_state`. The values are not checked (finiteness is the caller's).

    Attributes
    ----------
    joint_names
        The names of the layout, in order.
    """

    def __init__(self, joint_names: Sequence[str], n_position: int, n_velocity: int,
                 n_effort: int, frame_id: str = ''):
        sizes = (int(n_position), int(n_velocity), int(n_effort))
        ref = JointStateEncoder(joint_names, *sizes, frame_id).encode(
            0, *([0.0] * n for n in sizes))
        off = 12 + 4 + len(frame_id.encode('utf-8')) + 1          # header, stamp, frame_id
        off += (-(off - 4)) % 4 + 4                               # name count
        for name in joint_names:
            off += (-(off - 4)) % 4 + 4 + len(name.encode('utf-8')) + 1
        const: list[tuple[int, int, bytes]] = []
        arrays: list[tuple[Callable[[bytes, int], tuple[float, ...]] | None, int]] = []
        start = 12
        for n in sizes:
            off += (-(off - 4)) % 4 + 4                           # the array's length
            if n:
                off += (-(off - 4)) % 8
                const.append((start, off, ref[start:off]))
                arrays.append((struct.Struct(f'<{n}d').unpack_from, off))
                start = off = off + 8 * n
            else:
                arrays.append((None, off))
        const.append((start, len(ref), ref[start:]))
        self.joint_names = tuple(joint_names)
        self._head, self._size = ref[:4], len(ref)
        self._const, self._arrays = tuple(const), tuple(arrays)

    def decode(self, data: bytes) -> tuple[int, tuple[tuple[float, ...], ...]] | None:
        """``(stamp_ns, (position, velocity, effort))``, or None for another layout."""
        if len(data) != self._size or data[:4] != self._head:
            return None
        for a, b, expect in self._const:
            if data[a:b] != expect:
                return None
        sec, nsec = _STAMP_LE.unpack_from(data, 4)
        return (sec * 1_000_000_000 + nsec,
                tuple(() if unpack is None else unpack(data, at) for unpack, at in self._arrays))


_JS_CACHE: dict[tuple[Any, ...], JointStateEncoder] = {}


def encode_joint_state(stamp_ns: int, joint_names: Sequence[str],
                       position: Sequence[float] | None = None,
                       velocity: Sequence[float] | None = None,
                       effort: Sequence[float] | None = None, frame_id: str = '') -> bytes:
    """CDR bytes of a ``sensor_msgs/JointState`` (fields left empty where ``None``)."""
    pos = [] if position is None else [float(v) for v in position]
    vel = [] if velocity is None else [float(v) for v in velocity]
    eff = [] if effort is None else [float(v) for v in effort]
    key = (tuple(joint_names), len(pos), len(vel), len(eff), frame_id)
    enc = _JS_CACHE.get(key)
    if enc is None:
        if len(_JS_CACHE) > 256:
            _JS_CACHE.clear()
        enc = _JS_CACHE[key] = JointStateEncoder(*key)
    return enc.encode(stamp_ns, pos, vel, eff)


_POINT_CACHE: dict[str, tuple[struct.Struct, bytes]] = {}


def encode_point_stamped(stamp_ns: int, x: float, y: float, z: float,
                         frame_id: str = '') -> bytes:
    """CDR bytes of a ``geometry_msgs/PointStamped`` (also the layout of Vector3Stamped)."""
    cached = _POINT_CACHE.get(frame_id)
    if cached is None:
        lay = _Layout()
        lay.stamp()
        lay.string(frame_id)
        lay.doubles(3, counted=False)
        st, args = lay.compile()
        cached = _POINT_CACHE[frame_id] = (st, args[3])
    st, frame = cached
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return st.pack(ENCAP, sec, nsec, frame, x, y, z)


_CLOCK = struct.Struct('<4siI')


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a ``rosgraph_msgs/Clock``."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _CLOCK.pack(ENCAP, sec, nsec)


_FMA_CACHE: dict[tuple[Any, ...], tuple[struct.Struct, list[Any], int]] = {}


def encode_float64_multi_array(dims: Sequence[tuple[str, int, int]], data: Sequence[float],
                               data_offset: int = 0) -> bytes:
    """CDR bytes of a ``std_msgs/Float64MultiArray``; ``dims`` are (label, size, stride)."""
    key = (tuple(dims), len(data), int(data_offset))
    cached = _FMA_CACHE.get(key)
    if cached is None:
        lay = _Layout()
        lay.const(struct.pack('<I', len(dims)))
        for label, size, stride in dims:
            lay.string(label)
            lay.const(struct.pack('<II', size, stride))
        lay.const(struct.pack('<I', data_offset))
        lay.doubles(len(data))
        st, args = lay.compile()
        if len(_FMA_CACHE) > 64:
            _FMA_CACHE.clear()
        cached = _FMA_CACHE[key] = (st, args, args.index(None) if None in args else len(args))
    st, args, first = cached
    return st.pack(*args[:first], *data)


def encode_string(text: str) -> bytes:
    """CDR bytes of a ``std_msgs/String``."""
    raw = text.encode('utf-8') + b'\0'
    return ENCAP + _U32.pack(len(raw)) + raw


# ----------------------------------------------------------------------------- padded builders
def pad4(data: bytes) -> bytes:
    """Pad to a multiple of 4 bytes, as DDS delivers serialized payloads."""
    return data + b'\0' * (-len(data) % 4)


def joint_state(stamp_ns: int, names: Iterable[str], position: Sequence[float] = (),
                velocity: Sequence[float] = (), effort: Sequence[float] = (),
                frame_id: str = '') -> bytes:
    """``sensor_msgs/msg/JointState``, padded (synthetic bags)."""
    return pad4(encode_joint_state(stamp_ns, list(names), position, velocity, effort,
                                   frame_id))


def point_stamped(stamp_ns: int, xyz: Sequence[float], frame_id: str = '') -> bytes:
    """``geometry_msgs/msg/PointStamped``, padded."""
    x, y, z = (float(v) for v in xyz)
    return pad4(encode_point_stamped(stamp_ns, x, y, z, frame_id))


def vector3_stamped(stamp_ns: int, xyz: Sequence[float], frame_id: str = '') -> bytes:
    """``geometry_msgs/msg/Vector3Stamped``, padded (the layout of PointStamped)."""
    return point_stamped(stamp_ns, xyz, frame_id)


def float64_multi_array(data: Sequence[float], dims: Sequence[tuple[str, int, int]] = (),
                        data_offset: int = 0) -> bytes:
    """``std_msgs/msg/Float64MultiArray`` with ``(label, size, stride)`` dimensions, padded."""
    return pad4(encode_float64_multi_array(dims, [float(v) for v in data], data_offset))


def string(text: str) -> bytes:
    """``std_msgs/msg/String``, padded."""
    return pad4(encode_string(text))


def clock(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/msg/Clock``."""
    return encode_clock(stamp_ns)


# ----------------------------------------------------------------------------- decoding
class Cursor:
    """CDR (XCDR1) walker of either byte order that records where fields live.

    Raises
    ------
    CdrError
        From the constructor and every read past the payload.
    """

    def __init__(self, buf: bytes) -> None:
        if len(buf) < 4:
            raise CdrError('CDR payload shorter than its encapsulation header')
        self.buf = buf
        self.e = '<' if buf[1] & 1 else '>'
        self._u32 = struct.Struct(self.e + 'I').unpack_from
        self._i32 = struct.Struct(self.e + 'i').unpack_from
        self.o = 4

    def align(self, n: int) -> None:
        self.o += (-(self.o - 4)) % n

    def _need(self, n: int) -> None:
        if self.o + n > len(self.buf):
            raise CdrError('CDR payload too short')

    def u8(self) -> int:
        self._need(1)
        v = self.buf[self.o]
        self.o += 1
        return int(v)

    def u32(self) -> int:
        self.align(4)
        self._need(4)
        (v,) = self._u32(self.buf, self.o)
        self.o += 4
        return int(v)

    def i32(self) -> int:
        self.align(4)
        self._need(4)
        (v,) = self._i32(self.buf, self.o)
        self.o += 4
        return int(v)

    def string(self, strict: bool = False) -> str:
        """A string; ``strict``: a zero length or bad UTF-8 is an error (else replaced)."""
        n = self.u32()
        if strict and n < 1:
            raise CdrError('CDR string without its NUL')
        if self.o + n > len(self.buf):
            raise CdrError('CDR string overruns the payload')
        s = self.buf[self.o:self.o + max(n - 1, 0)]
        self.o += n
        try:
            return s.decode('utf-8', errors='strict' if strict else 'replace')
        except UnicodeDecodeError as exc:
            raise CdrError(f'CDR string is not UTF-8: {exc}') from None

    def stamp(self) -> int:
        sec = self.i32()
        nsec = self.u32()
        return sec * 1_000_000_000 + nsec

    def f64s(self, n: int) -> tuple[int, int]:
        """``(offset, n)`` of ``n`` float64 values at the cursor (skipped)."""
        if n:
            self.align(8)
        start = self.o
        if self.o + 8 * n > len(self.buf):
            raise CdrError('CDR float64 array overruns the payload')
        self.o += 8 * n
        return start, n

    def f64seq(self) -> tuple[int, int]:
        return self.f64s(self.u32())

    def values(self, run: tuple[int, int]) -> tuple[float, ...]:
        """The float64 values of a run returned by :meth:`f64s`."""
        off, n = run
        return struct.unpack_from(f'{self.e}{n}d', self.buf, off) if n else ()


class JointStateData(NamedTuple):
    """The fields of a parsed ``sensor_msgs/JointState``."""

    stamp_ns: int
    frame_id: str
    name: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


def _decode_joint_state_slow(data: bytes) -> JointStateData:
    c = Cursor(data)
    stamp = c.stamp()
    frame = c.string(strict=True)
    count = c.u32()
    if count > len(data):
        raise CdrError('name count out of bounds')
    names_out = [c.string(strict=True) for _ in range(count)]
    pos, vel, eff = (c.values(c.f64seq()) for _ in range(3))
    return JointStateData(stamp, frame, names_out, pos, vel, eff)


def decode_joint_state(data: bytes) -> JointStateData:
    """Parse the CDR bytes of a ``sensor_msgs/JointState`` (either byte order).

    Raises
    ------
    ValueError
        (:class:`CdrError`) if the bytes are not a well-formed JointState.
    """
    if len(data) < 4 or data[1] != 1:
        try:
            return _decode_joint_state_slow(data)
        except (CdrError, struct.error) as exc:
            raise CdrError(f'malformed JointState: {exc}') from None
    u32 = _U32.unpack_from
    try:
        sec, nsec = _STAMP_LE.unpack_from(data, 4)
        off = 12

        def text(off: int) -> tuple[str, int]:
            off += (-(off - 4)) % 4
            (n,) = u32(data, off)
            end = off + 4 + n
            if n < 1 or end > len(data):
                raise CdrError('string out of bounds')
            return data[off + 4:end - 1].decode('utf-8'), end

        frame_id, off = text(off)
        off += (-(off - 4)) % 4
        (count,) = u32(data, off)
        off += 4
        if count > len(data):
            raise CdrError('name count out of bounds')
        names_out = []
        for _ in range(count):
            name, off = text(off)
            names_out.append(name)
        arrays: list[tuple[float, ...]] = []
        for _ in range(3):
            off += (-(off - 4)) % 4
            (n,) = u32(data, off)
            off += 4
            if n:
                off += (-(off - 4)) % 8
                if off + 8 * n > len(data):
                    raise CdrError('array out of bounds')
                arrays.append(struct.unpack_from(f'<{n}d', data, off))
                off += 8 * n
            else:
                arrays.append(())
    except (struct.error, UnicodeDecodeError) as exc:
        raise CdrError(f'malformed JointState: {exc}') from None
    return JointStateData(sec * 1_000_000_000 + nsec, frame_id, names_out, *arrays)


_V3 = struct.Struct('<3d')


def decode_vector3_stamped(data: bytes) -> tuple[int, float, float, float]:
    """(stamp [ns], x, y, z) of a ``geometry_msgs/Vector3Stamped`` (or PointStamped).

    Raises
    ------
    ValueError
        (:class:`CdrError`) if the bytes are malformed.
    """
    try:
        if len(data) < 4 or data[1] != 1:
            c = Cursor(data)
            stamp = c.stamp()
            c.string(strict=True)
            x, y, z = c.values(c.f64s(3))
            return stamp, x, y, z
        sec, nsec = _STAMP_LE.unpack_from(data, 4)
        (n,) = _U32.unpack_from(data, 12)
        off = 16 + n
        off += (-(off - 4)) % 8
        if n < 1 or off + 24 > len(data):
            raise CdrError('out of bounds')
        x, y, z = _V3.unpack_from(data, off)
    except (struct.error, CdrError) as exc:
        raise CdrError(f'malformed Vector3Stamped: {exc}') from None
    return sec * 1_000_000_000 + nsec, x, y, z


def decode_layout(msgtype: str, buf: bytes
                  ) -> tuple[dict[str, Any], dict[str, tuple[int, int]]]:
    """Walk one message of a contract type without converting its float64 runs.

    Returns
    -------
    tuple
        ``(meta, floats)``: ``meta`` holds non-numeric content (``names``, ``labels``,
        ``sizes``, ``text``, ``frame_id``, ``stamp``); ``floats`` maps a field name to
        ``(byte offset, count)`` of its float64 values in ``buf``.

    Raises
    ------
    CdrError
        For an unsupported type or a malformed payload.
    """
    c = Cursor(buf)
    meta: dict[str, Any] = {}
    floats: dict[str, tuple[int, int]] = {}
    if msgtype == 'rosgraph_msgs/msg/Clock':
        meta['stamp'] = c.stamp()
    elif msgtype == 'std_msgs/msg/String':
        meta['text'] = c.string()
    elif msgtype == 'std_msgs/msg/Float64MultiArray':
        labels, sizes = [], []
        for _ in range(c.u32()):
            labels.append(c.string())
            sizes.append(c.u32())
            c.u32()
        meta['labels'] = tuple(labels)
        meta['sizes'] = tuple(sizes)
        meta['data_offset'] = c.u32()
        floats['data'] = c.f64seq()
    else:
        meta['stamp'] = c.stamp()
        meta['frame_id'] = c.string()
        if msgtype == 'sensor_msgs/msg/JointState':
            meta['names'] = tuple(c.string() for _ in range(c.u32()))
            for f in ('position', 'velocity', 'effort'):
                floats[f] = c.f64seq()
        elif msgtype == 'geometry_msgs/msg/PointStamped':
            floats['point'] = c.f64s(3)
        elif msgtype == 'geometry_msgs/msg/Vector3Stamped':
            floats['vector'] = c.f64s(3)
        elif msgtype != 'std_msgs/msg/Header':
            raise CdrError(f'unsupported message type {msgtype!r} for arrays')
    return meta, floats
