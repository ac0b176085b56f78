"""3D scene of the crane as marker specs (no rclpy): rails, bridge, trolley, cable, payload.

Pure geometry for the ``crane_scene`` node (``/crane/scene``, visualization_msgs/MarkerArray)
and for ``crane-sil animate``. Coordinates are the contract's (docs/contract.md section 1): x along
the bridge (trolley travel), y along the rails (bridge travel), z down, the cable's suspension
point at the trolley, z = 0.

Frame: every marker is stamped in frame ``crane`` (:data:`FRAME_ID`), drawn with z up so that a
viewer without a transform tree (Foxglove's 3D panel, RViz with fixed frame ``crane``) shows
the payload hanging below the bridge. Each marker's pose is the rotation from the contract
frame into ``crane`` (180 degrees about x: y and z change sign, :data:`CONTRACT_TO_CRANE`), so
marker points are contract coordinates, the same numbers as ``/crane/payload``.
"""

from __future__ import annotations

from collections.abc import Sequence
import dataclasses
import math
import struct

from crane_ros.bag.arrays import decode_cdr_layout
from crane_ros.parameters.fields import (
    ParameterError,
    require_positive,
    require_range,
    require_vector,
)

__all__ = [
    'CONTRACT_TO_CRANE',
    'CUBE_LIST',
    'FRAME_ID',
    'LINE_LIST',
    'SPHERE_LIST',
    'MarkerSpec',
    'SceneParams',
    'SceneSampler',
    'Segment',
    'crane_segments',
    'encode_marker_array',
    'scene_from_cdr',
    'scene_markers',
    'to_crane_frame',
]

#: Frame id of every marker.
FRAME_ID = 'crane'
#: Quaternion (x, y, z, w) of every marker pose: 180 deg about x (contract z down -> z up).
CONTRACT_TO_CRANE: tuple[float, float, float, float] = (1.0, 0.0, 0.0, 0.0)

#: ``visualization_msgs/Marker`` type constants used here.
LINE_LIST = 5
CUBE_LIST = 6
SPHERE_LIST = 7

Point = tuple[float, float, float]
Color = tuple[float, float, float, float]


def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclasses.dataclass(frozen=True)
class SceneParams:
    """Parameters of ``crane_scene`` (defaults equal ``config/scene.yaml``)."""

    rate: float = dataclasses.field(default=40.0, metadata=_doc(
        'scenes per second of graph time (30-50 Hz in the contract) [Hz]'))
    x_range: tuple[float, float] = dataclasses.field(default=(-1.0, 30.0), metadata=_doc(
        'bridge span: trolley travel drawn [m]'))
    y_range: tuple[float, float] = dataclasses.field(default=(-1.0, 60.0), metadata=_doc(
        'rail length: bridge travel drawn [m]'))
    rail_depth: float = dataclasses.field(default=0.6, metadata=_doc(
        'rails this far below the suspension point (z down) [m]'))
    payload_size: float = dataclasses.field(default=0.8, metadata=_doc(
        'edge of the payload cube [m]'))
    queue_depth: int = dataclasses.field(default=200, metadata=_doc(
        'history of the polled state subscriptions (covers one poll at 5x real time) [-]'))

    def __post_init__(self) -> None:
        require_range('rate', self.rate, 1.0, 200.0)
        for name in ('x_range', 'y_range'):
            v = getattr(self, name)
            require_vector(name, v, 2)
            if not v[0] < v[1]:
                raise ParameterError(f"parameter '{name}' must be [low, high] with low < high, "
                                     f'got {list(v)}')
        require_range('rail_depth', self.rail_depth, 0.0, 100.0)
        require_positive('payload_size', self.payload_size)
        if not 10 <= self.queue_depth <= 10000:
            raise ParameterError("parameter 'queue_depth' must be in [10, 10000], got "
                                 f'{self.queue_depth}')


@dataclasses.dataclass(frozen=True)
class MarkerSpec:
    """One marker: ``ns``/``id`` identify it, ``points`` in contract coordinates."""

    ns: str
    id: int
    type: int
    scale: Point
    color: Color
    points: tuple[Point, ...]


@dataclasses.dataclass(frozen=True)
class Segment:
    """A named line segment of the crane in contract coordinates (for 2D views)."""

    part: str
    a: Point
    b: Point


_STEEL: Color = (0.45, 0.47, 0.5, 1.0)
_BRIDGE: Color = (0.95, 0.65, 0.1, 1.0)
_TROLLEY: Color = (0.2, 0.4, 0.8, 1.0)
_CABLE: Color = (0.1, 0.1, 0.1, 1.0)
_PAYLOAD: Color = (0.8, 0.15, 0.15, 1.0)


def _finite(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = tuple(float(v) for v in values)
    if not all(math.isfinite(v) for v in out):
        raise ValueError(f'{name}: not finite: {list(out)}')
    return out


def crane_segments(x: float, y: float, payload: Sequence[float], p: SceneParams = SceneParams()
                   ) -> list[Segment]:
    """The crane as segments: two rails, the bridge, the cable (trolley -> payload).

    Parameters
    ----------
    x, y
        Trolley and bridge positions [m].
    payload
        Payload position (x_c, y_c, z_c) [m], z down.

    Raises
    ------
    ValueError
        On a non-finite input.
    """
    x, y = _finite('trolley/bridge', (x, y))
    pc = _finite('payload', payload)
    if len(pc) != 3:
        raise ValueError(f'payload: need 3 coordinates, got {len(pc)}')
    (x0, x1), (y0, y1) = p.x_range, p.y_range
    lo, hi = min(x0, x), max(x1, x)
    ylo, yhi = min(y0, y), max(y1, y)
    d = p.rail_depth
    return [
        Segment('rail', (lo, ylo, d), (lo, yhi, d)),
        Segment('rail', (hi, ylo, d), (hi, yhi, d)),
        Segment('bridge', (lo, y, 0.0), (hi, y, 0.0)),
        Segment('cable', (x, y, 0.0), (pc[0], pc[1], pc[2])),
    ]


def scene_markers(x: float, y: float, payload: Sequence[float],
                  p: SceneParams = SceneParams()) -> list[MarkerSpec]:
    """Marker specs of one scene (rails, bridge, trolley, cable, payload).

    Raises
    ------
    ValueError
        On a non-finite input (the node skips such a state).
    """
    seg = crane_segments(x, y, payload, p)
    rails = tuple(pt for s in seg if s.part == 'rail' for pt in (s.a, s.b))
    bridge = next(s for s in seg if s.part == 'bridge')
    cable = next(s for s in seg if s.part == 'cable')
    size = p.payload_size
    return [
        MarkerSpec('rails', 0, LINE_LIST, (0.25, 0.0, 0.0), _STEEL, rails),
        MarkerSpec('bridge', 1, LINE_LIST, (0.5, 0.0, 0.0), _BRIDGE, (bridge.a, bridge.b)),
        MarkerSpec('trolley', 2, CUBE_LIST, (1.0, 1.2, 0.5), _TROLLEY, (cable.a,)),
        MarkerSpec('cable', 3, LINE_LIST, (0.05, 0.0, 0.0), _CABLE, (cable.a, cable.b)),
        MarkerSpec('payload', 4, CUBE_LIST, (size, size, size), _PAYLOAD, (cable.b,)),
    ]


def to_crane_frame(point: Sequence[float]) -> Point:
    """A contract point (z down) in frame ``crane`` (z up): what a viewer draws."""
    return (float(point[0]), -float(point[1]), -float(point[2]))


def scene_from_cdr(joint_states: bytes, payload: bytes) -> tuple[float, float, Point]:
    """``(x, y, payload)`` from the CDR bytes of one ``/crane/joint_states`` and
    ``/crane/payload`` message.

    Raises
    ------
    ValueError
        On a malformed message or one without ``trolley_x``/``bridge_y`` positions.
    """
    from crane_ros.bag.metadata import BagFormatError

    try:
        meta, floats = decode_cdr_layout('sensor_msgs/msg/JointState', joint_states)
        _, pfloats = decode_cdr_layout('geometry_msgs/msg/PointStamped', payload)
    except BagFormatError as exc:
        raise ValueError(str(exc)) from None
    off, count = floats['position']
    joints = list(meta['names'])
    if count != len(joints) or 'trolley_x' not in joints or 'bridge_y' not in joints:
        raise ValueError(f'joint state without trolley_x/bridge_y positions: {joints}')
    e = '<' if joint_states[1] & 1 else '>'
    pos = struct.unpack_from(f'{e}{count}d', joint_states, off)
    poff, _ = pfloats['point']
    pe = '<' if payload[1] & 1 else '>'
    pc = struct.unpack_from(f'{pe}3d', payload, poff)
    return pos[joints.index('trolley_x')], pos[joints.index('bridge_y')], (pc[0], pc[1], pc[2])


class SceneSampler:
    """Picks the states to draw: one per ``period_ns`` of graph time, joined on stamps.

    Feed the stamps (and raw bytes) of every taken ``/crane/joint_states`` and
    ``/crane/payload`` message; :meth:`due` returns the pairs to draw, oldest first, and
    forgets everything up to the newest joined stamp. Only the chosen messages need decoding.

    Parameters
    ----------
    period_ns
        Graph time between two scenes [ns].
    limit
        Messages kept per topic while waiting for their partner (the oldest go first).
    """

    def __init__(self, period_ns: int, limit: int = 2000) -> None:
        if period_ns <= 0:
            raise ValueError(f'period_ns must be > 0, got {period_ns}')
        self.period_ns = int(period_ns)
        self.limit = int(limit)
        self._state: dict[int, bytes] = {}
        self._payload: dict[int, bytes] = {}
        self._next: int | None = None

    def add_state(self, stamp: int, data: bytes) -> None:
        """Remember one joint state."""
        self._add(self._state, stamp, data)

    def add_payload(self, stamp: int, data: bytes) -> None:
        """Remember one payload position."""
        self._add(self._payload, stamp, data)

    def _add(self, store: dict[int, bytes], stamp: int, data: bytes) -> None:
        store[int(stamp)] = data
        if len(store) > self.limit:
            for k in sorted(store)[:len(store) - self.limit]:
                del store[k]

    def due(self) -> list[tuple[int, bytes, bytes]]:
        """``(stamp, joint_state bytes, payload bytes)`` of each scene to draw now."""
        common = sorted(self._state.keys() & self._payload.keys())
        if not common:
            return []
        out = []
        for s in common:
            if self._next is None or s >= self._next or s < self._next - 10 * self.period_ns:
                # (a stamp far behind the schedule: the graph restarted from 0)
                out.append((s, self._state[s], self._payload[s]))
                self._next = s + self.period_ns
        last = common[-1]
        for store in (self._state, self._payload):
            for k in [k for k in store if k <= last]:
                del store[k]
        return out


class _Cdr:
    """Little-endian XCDR1 writer (alignment counted from the end of the 4-byte header)."""

    def __init__(self) -> None:
        self.b = bytearray(b'\x00\x01\x00\x00')

    def align(self, n: int) -> None:
        self.b += b'\0' * ((-(len(self.b) - 4)) % n)

    def pack(self, fmt: str, align: int, *values: float) -> None:
        self.align(align)
        self.b += struct.pack('<' + fmt, *values)

    def string(self, text: str) -> None:
        raw = text.encode('utf-8') + b'\0'
        self.pack('I', 4, len(raw))
        self.b += raw


def encode_marker_array(specs: Sequence[MarkerSpec], stamp_ns: int,
                        frame_id: str = FRAME_ID) -> bytes:
    """CDR bytes of a ``visualization_msgs/MarkerArray`` (Jazzy layout) of ``specs``.

    Each marker: ``header`` (``stamp_ns``, ``frame_id``), ``ns``, ``id``, ``type``, action
    ADD, pose = :data:`CONTRACT_TO_CRANE`, ``scale``, ``color``, no lifetime, ``points``;
    every other field empty. The layout rclpy serialises for the same message (its padding
    bytes are zero here); 3-7 times faster than building and serialising the rclpy message
    (measured side by side on the loaded 2-core machine: 0.3 ms against 0.9-2.4 ms).
    """
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    c = _Cdr()
    c.pack('I', 4, len(specs))
    for m in specs:
        c.pack('iI', 4, sec, nsec)
        c.string(frame_id)
        c.string(m.ns)
        c.pack('iii', 4, m.id, m.type, 0)
        c.pack('7d', 8, 0.0, 0.0, 0.0, *CONTRACT_TO_CRANE)
        c.pack('3d', 8, *m.scale)
        c.pack('4f', 4, *m.color)
        c.pack('iI?', 4, 0, 0, False)          # lifetime 0 (forever), frame_locked
        c.pack('I', 4, len(m.points))
        if m.points:
            c.pack(f'{3 * len(m.points)}d', 8, *(v for pt in m.points for v in pt))
        c.pack('I', 4, 0)                      # colors
        c.string('')                           # texture_resource
        c.pack('iI', 4, 0, 0)                  # texture.header
        c.string('')
        c.string('')                           # texture.format
        c.pack('I', 4, 0)                      # texture.data
        c.pack('I', 4, 0)                      # uv_coordinates
        c.string('')                           # text
        c.string('')                           # mesh_resource
        c.string('')                           # mesh_file.filename
        c.pack('I', 4, 0)                      # mesh_file.data
        c.pack('?', 1, False)                  # mesh_use_embedded_materials
    return bytes(c.b)
