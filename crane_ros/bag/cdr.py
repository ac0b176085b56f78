"""Encode the contract message types as ROS 2 CDR (little endian) without rclpy.

For synthetic bags in tests and benchmarks; padding bytes are zero. The layout is XCDR1 as
rmw_fastrtps writes it: a 4-byte encapsulation header ``00 01 00 00``, alignment relative to
the end of that header, strings with a length that counts the terminating NUL.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
import struct

__all__ = [
    'clock',
    'float64_multi_array',
    'joint_state',
    'pad4',
    'point_stamped',
    'stamp_from_cdr',
    'string',
    'vector3_stamped',
]

_HEADER = b'\x00\x01\x00\x00'
_STAMP_LE = struct.Struct('<iI')
_STAMP_BE = struct.Struct('>iI')


def stamp_from_cdr(data: bytes) -> int | None:
    """Return the leading ``builtin_interfaces/Time`` of a CDR payload in ns (None if short).

    That is the header stamp of every stamped contract message, and the time of a
    ``rosgraph_msgs/Clock``. The payload starts with a 4-byte encapsulation header (byte 1:
    0 big, 1 little endian), then ``int32 sec, uint32 nanosec``.
    """
    if len(data) < 12:
        return None
    sec, nsec = (_STAMP_LE if data[1] & 1 else _STAMP_BE).unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


class _Buf:
    def __init__(self) -> None:
        self.b = bytearray(_HEADER)

    def align(self, n: int) -> None:
        self.b += b'\0' * ((-(len(self.b) - 4)) % n)

    def u32(self, v: int) -> None:
        self.align(4)
        self.b += struct.pack('<I', v)

    def stamp(self, ns: int) -> None:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        self.align(4)
        self.b += struct.pack('<iI', sec, nsec)

    def string(self, s: str) -> None:
        raw = s.encode('utf-8') + b'\0'
        self.u32(len(raw))
        self.b += raw

    def f64s(self, vals: Sequence[float]) -> None:
        if len(vals):
            self.align(8)
            self.b += struct.pack(f'<{len(vals)}d', *vals)

    def f64seq(self, vals: Sequence[float]) -> None:
        self.u32(len(vals))
        self.f64s(vals)

    def out(self) -> bytes:
        return pad4(bytes(self.b))


def pad4(data: bytes) -> bytes:
    """Pad to a multiple of 4 bytes, as DDS delivers serialized payloads."""
    return data + b'\0' * (-len(data) % 4)


def joint_state(stamp_ns: int, names: Iterable[str], position: Sequence[float] = (),
                velocity: Sequence[float] = (), effort: Sequence[float] = (),
                frame_id: str = '') -> bytes:
    """``sensor_msgs/msg/JointState``."""
    b = _Buf()
    b.stamp(stamp_ns)
    b.string(frame_id)
    names = list(names)
    b.u32(len(names))
    for n in names:
        b.string(n)
    for vals in (position, velocity, effort):
        b.f64seq(list(vals))
    return b.out()


def _stamped3(stamp_ns: int, xyz: Sequence[float], frame_id: str) -> bytes:
    b = _Buf()
    b.stamp(stamp_ns)
    b.string(frame_id)
    b.f64s(list(xyz))
    return b.out()


def point_stamped(stamp_ns: int, xyz: Sequence[float], frame_id: str = '') -> bytes:
    """``geometry_msgs/msg/PointStamped``."""
    return _stamped3(stamp_ns, xyz, frame_id)


def vector3_stamped(stamp_ns: int, xyz: Sequence[float], frame_id: str = '') -> bytes:
    """``geometry_msgs/msg/Vector3Stamped``."""
    return _stamped3(stamp_ns, xyz, frame_id)


def float64_multi_array(data: Sequence[float],
                        dims: Sequence[tuple[str, int, int]] = (),
                        data_offset: int = 0) -> bytes:
    """``std_msgs/msg/Float64MultiArray`` with ``(label, size, stride)`` dimensions."""
    b = _Buf()
    b.u32(len(dims))
    for label, size, stride in dims:
        b.string(label)
        b.u32(size)
        b.u32(stride)
    b.u32(data_offset)
    b.f64seq(list(data))
    return b.out()


def string(text: str) -> bytes:
    """``std_msgs/msg/String``."""
    b = _Buf()
    b.string(text)
    return b.out()


def clock(stamp_ns: int) -> bytes:
    """``rosgraph_msgs/msg/Clock``."""
    b = _Buf()
    b.stamp(stamp_ns)
    return b.out()
