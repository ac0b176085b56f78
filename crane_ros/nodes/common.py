"""Shared ROS 2 plumbing of the crane_ros nodes: names, QoS, stamps, parameters, spinning.

Everything node-specific lives in the node modules; everything ROS-free lives in the core.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
import dataclasses
import gc
import logging
import os
import signal
import struct
import sys
import time
import typing
from typing import Any, NamedTuple, TypeVar

from builtin_interfaces.msg import Time as TimeMsg
from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterUninitializedException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from crane_ros import names
from crane_ros.params import from_dict, ParameterError

__all__ = [
    'QOS_DEFAULT',
    'QOS_LATCHED',
    'QOS_PUBLISH_DEEP',
    'QOS_SETPOINT',
    'QOS_TARGET',
    'SCHED_PRIORITY_ENV',
    'JointStateData',
    'JointStateEncoder',
    'ParameterError',
    'apply_sched_priority',
    'create_polled_subscription',
    'declare_dataclass',
    'decode_joint_state',
    'decode_vector3_stamped',
    'encode_clock',
    'encode_float64_multi_array',
    'encode_joint_state',
    'encode_point_stamped',
    'make_joint_state',
    'names',
    'node_main',
    'ns_to_stamp',
    'run_nodes',
    'stamp_to_ns',
    'take_all',
]

T = TypeVar('T')

QOS_DEFAULT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
"""Contract default: RELIABLE, VOLATILE, KEEP_LAST 10."""

QOS_SETPOINT = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                          reliability=ReliabilityPolicy.RELIABLE,
                          durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""`/crane/setpoint` and `/crane/target` (:data:`crane_ros.names.LATCHED_TOPICS`):
TRANSIENT_LOCAL depth 1, so a late-joining controller (or CLI, or recorder) gets the last one."""

QOS_TARGET = QOS_SETPOINT
"""`/crane/target`: the setpoint's profile (DESIGN.md section 4)."""

QOS_LATCHED = QOS_SETPOINT
"""Latest-value topics (``/crane/recorder/progress``): the setpoint's profile, a late
subscriber gets the last one."""

QOS_PUBLISH_DEEP = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=names.DEEP_PUBLISHER_DEPTH,
                              reliability=ReliabilityPolicy.RELIABLE,
                              durability=DurabilityPolicy.VOLATILE)
"""For *publishers* of 1 kHz topics: QOS_DEFAULT with a 1 s resend history (compatible with every
contract subscriber). With depth 10, a subscriber process stalled for more than 10 ms (CPU
contention, a chunk flush) loses samples for good: measured, a 0.3 s stall of crane_recorder
lost 46 of 3000 messages at depth 10 and none at depth 1000 (reliable repair needs the samples
still in the writer's history)."""


def _never_called(_msg: bytes) -> None:
    raise AssertionError('a polled subscription was spun by an executor')


def create_polled_subscription(poll_node: Node, msg_type: type, topic: str,
                               qos: QoSProfile) -> Any:
    """A raw subscription that is *taken* (:func:`take_all`), never dispatched.

    ``poll_node`` must be a node no executor spins: its subscriptions then cost no executor
    dispatch per message (about 25 us), only about 3 us a message when taken in a batch. Used
    for the 1 kHz topics by the recorder and the launcher's monitor.
    """
    return poll_node.create_subscription(msg_type, topic, _never_called, qos, raw=True)


def take_all(sub: Any) -> list[tuple[bytes, int]]:
    """Every message waiting in ``sub`` as ``(CDR bytes, middleware receive time [ns])``.

    The receive time falls back to ``time.time_ns()`` where the middleware gives none.
    """
    out = []
    handle = sub.handle
    with handle:
        while True:
            taken = handle.take_message(sub.msg_type, True)
            if taken is None:
                return out
            data, info = taken
            out.append((data, info.get('received_timestamp') or time.time_ns()))


def ns_to_stamp(ns: int) -> TimeMsg:
    """Convert integer nanoseconds to a ``builtin_interfaces/Time``."""
    msg = TimeMsg()
    msg.sec, msg.nanosec = divmod(int(ns), 1_000_000_000)
    return msg


def stamp_to_ns(stamp: TimeMsg) -> int:
    """Convert a ``builtin_interfaces/Time`` to integer nanoseconds."""
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def make_joint_state(stamp_ns: int, joint_names: Sequence[str],
                     position: Iterable[float] | None = None,
                     velocity: Iterable[float] | None = None,
                     effort: Iterable[float] | None = None) -> JointState:
    """Build a ``sensor_msgs/JointState`` (fields left empty where ``None``)."""
    msg = JointState()
    msg.header.stamp = ns_to_stamp(stamp_ns)
    msg.name = list(joint_names)
    if position is not None:
        msg.position = [float(v) for v in position]
    if velocity is not None:
        msg.velocity = [float(v) for v in velocity]
    if effort is not None:
        msg.effort = [float(v) for v in effort]
    return msg


# ----------------------------------------------------------------------------- raw CDR
# Publishing bytes (``Publisher.publish(bytes)``) and raw subscriptions skip rclpy's Python
# message objects and their C conversion: building + publishing a JointState costs about 20 us,
# packing its CDR with one precompiled ``struct`` and publishing the bytes about 3 us;
# deserialising one costs about 23 us, parsing it here about 3 us. The layout is XCDR1 little
# endian as rmw_fastrtps writes it (4-byte encapsulation header ``00 01 00 00``, alignment
# relative to its end, strings with a length that counts the NUL, zero padding); the tests
# check byte equality with ``rclpy.serialization.serialize_message``.

_ENCAP = b'\x00\x01\x00\x00'


class _Layout:
    """Accumulates a ``struct`` format of constant chunks and float64 runs with alignment."""

    def __init__(self) -> None:
        self.fmt = ['<4s']
        self.args: list[Any] = [_ENCAP]   # constant arguments, None where a value goes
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
        # argument index of each value run: stamp (2), position, velocity, effort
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


_JS_CACHE: dict[tuple, JointStateEncoder] = {}


def encode_joint_state(stamp_ns: int, joint_names: Sequence[str],
                       position: Sequence[float] | None = None,
                       velocity: Sequence[float] | None = None,
                       effort: Sequence[float] | None = None, frame_id: str = '') -> bytes:
    """CDR bytes of the ``sensor_msgs/JointState`` :func:`make_joint_state` would build."""
    pos = () if position is None else [float(v) for v in position]
    vel = () if velocity is None else [float(v) for v in velocity]
    eff = () if effort is None else [float(v) for v in effort]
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
    return st.pack(_ENCAP, sec, nsec, frame, x, y, z)


_CLOCK = struct.Struct('<4siI')


def encode_clock(stamp_ns: int) -> bytes:
    """CDR bytes of a ``rosgraph_msgs/Clock``."""
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    return _CLOCK.pack(_ENCAP, sec, nsec)


_FMA_CACHE: dict[tuple, tuple[struct.Struct, list[Any], int]] = {}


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


_V3 = struct.Struct('<3d')


def decode_vector3_stamped(data: bytes) -> tuple[int, float, float, float]:
    """(stamp [ns], x, y, z) of the CDR bytes of a ``geometry_msgs/Vector3Stamped`` (or
    PointStamped).

    Raises
    ------
    ValueError
        If the bytes are malformed.
    """
    if len(data) < 4 or data[1] != 1:
        from geometry_msgs.msg import Vector3Stamped
        from rclpy.serialization import deserialize_message
        try:
            msg = deserialize_message(data, Vector3Stamped)
        except Exception as exc:
            raise ValueError(f'malformed Vector3Stamped: {exc}') from None
        v = msg.vector
        return stamp_to_ns(msg.header.stamp), v.x, v.y, v.z
    try:
        sec, nsec = _STAMP.unpack_from(data, 4)
        (n,) = _U32.unpack_from(data, 12)
        off = 16 + n
        off += (-(off - 4)) % 8
        if n < 1 or off + 24 > len(data):
            raise ValueError('out of bounds')
        x, y, z = _V3.unpack_from(data, off)
    except struct.error as exc:
        raise ValueError(f'malformed Vector3Stamped: {exc}') from None
    return sec * 1_000_000_000 + nsec, x, y, z


class JointStateData(NamedTuple):
    """The fields of a parsed ``sensor_msgs/JointState``."""

    stamp_ns: int
    frame_id: str
    name: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


_U32 = struct.Struct('<I')
_STAMP = struct.Struct('<iI')


def decode_joint_state(data: bytes) -> JointStateData:
    """Parse the CDR bytes of a ``sensor_msgs/JointState`` (raw subscription).

    Big-endian payloads go through ``rclpy.serialization.deserialize_message``.

    Raises
    ------
    ValueError
        If the bytes are not a well-formed JointState.
    """
    if len(data) < 4 or data[1] != 1:
        return _decode_slow(data)
    u32 = _U32.unpack_from
    try:
        sec, nsec = _STAMP.unpack_from(data, 4)
        off = 12

        def string(off: int) -> tuple[str, int]:
            off += (-(off - 4)) % 4
            (n,) = u32(data, off)
            end = off + 4 + n
            if n < 1 or end > len(data):
                raise ValueError('string out of bounds')
            return data[off + 4:end - 1].decode('utf-8'), end

        frame_id, off = string(off)
        off += (-(off - 4)) % 4
        (count,) = u32(data, off)
        off += 4
        if count > len(data):
            raise ValueError('name count out of bounds')
        names_out = []
        for _ in range(count):
            name, off = string(off)
            names_out.append(name)
        arrays = []
        for _ in range(3):
            off += (-(off - 4)) % 4
            (n,) = u32(data, off)
            off += 4
            if n:
                off += (-(off - 4)) % 8
                if off + 8 * n > len(data):
                    raise ValueError('array out of bounds')
                arrays.append(struct.unpack_from(f'<{n}d', data, off))
                off += 8 * n
            else:
                arrays.append(())
    except (struct.error, UnicodeDecodeError) as exc:
        raise ValueError(f'malformed JointState: {exc}') from None
    return JointStateData(sec * 1_000_000_000 + nsec, frame_id, names_out, *arrays)


def _decode_slow(data: bytes) -> JointStateData:
    from rclpy.serialization import deserialize_message
    try:
        msg = deserialize_message(data, JointState)
    except Exception as exc:
        raise ValueError(f'malformed JointState: {exc}') from None
    return JointStateData(stamp_to_ns(msg.header.stamp), msg.header.frame_id, list(msg.name),
                          tuple(msg.position), tuple(msg.velocity), tuple(msg.effort))


def _ros_default(value: Any) -> Any:
    if value is None:
        return ''
    if isinstance(value, tuple):
        return [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
    return value


def _array_type(hint: Any) -> Parameter.Type:
    args = typing.get_args(hint)
    item = args[0] if args else float
    return {float: Parameter.Type.DOUBLE_ARRAY, int: Parameter.Type.INTEGER_ARRAY,
            str: Parameter.Type.STRING_ARRAY, bool: Parameter.Type.BOOL_ARRAY}.get(
                item, Parameter.Type.DOUBLE_ARRAY)


def declare_dataclass(node: Node, cls: type[T], prefix: str = '',
                      defaults: T | None = None) -> T:
    """Declare one ROS parameter per field of the parameter dataclass ``cls`` and build it.

    Parameters are declared with ``dynamic_typing`` so that YAML integers are accepted for
    float fields; ``from_dict`` coerces and validates. A field whose default is ``None`` is
    declared as the empty string, which maps back to ``None`` (e.g. ``static_stretch: ''`` or
    ``auto``).

    Raises
    ------
    ParameterError
        Naming the parameter, if a value is refused.
    """
    base = defaults if defaults is not None else cls()
    hints = typing.get_type_hints(cls)
    values: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        if not f.init:
            continue
        pname = prefix + f.name
        desc = ParameterDescriptor(description=str(f.metadata.get('doc', '')),
                                   dynamic_typing=True)
        hint = hints[f.name]
        default = _ros_default(getattr(base, f.name))
        try:
            if default == []:
                # An empty list has no ROS type: declare the type from the annotation (a
                # typed declaration cannot be dynamically typed).
                desc.dynamic_typing = False
                node.declare_parameter(pname, _array_type(hint), desc)
                try:
                    value = node.get_parameter(pname).value
                except ParameterUninitializedException:
                    value = None  # no override, or an empty list in YAML
                value = () if value is None else value
            else:
                node.declare_parameter(pname, default, desc)
                value = node.get_parameter(pname).value
        except Exception as exc:  # rclpy raises several types for a bad override
            raise ParameterError(f"parameter '{pname}': {exc}") from None
        optional = type(None) in typing.get_args(hint)
        if optional and value in ('', 'auto', 'none', 'None'):
            value = None
        values[f.name] = value
    return from_dict(cls, values, prefix=prefix)


def use_sim_time(node: Node) -> bool:
    """Return the node's ``use_sim_time`` parameter (declared by rclpy itself)."""
    if not node.has_parameter('use_sim_time'):
        return False
    return bool(node.get_parameter('use_sim_time').value)


def set_sim_time(node: Node, enabled: bool) -> None:
    """Set ``use_sim_time`` on a node (used by the single-process container)."""
    node.set_parameters([Parameter('use_sim_time', Parameter.Type.BOOL, enabled)])


SCHED_PRIORITY_ENV = 'CRANE_SCHED_PRIORITY'
"""Environment variable: SCHED_FIFO priority (1-99) of every crane_ros node process."""


def apply_sched_priority(value: str | int) -> int:
    """Run every thread of this process under ``SCHED_FIFO`` with priority ``value``.

    An empty value or 0 leaves the scheduling alone. Real-time priority lets the 1 kHz loop
    preempt ordinary processes on a loaded machine (measured: lock-step 437-516 -> 944-1156
    steps/s with 8-10 runnable processes on 2 cores); the kernel's RT throttling
    (``sched_rt_runtime_us``, 95 %) still leaves time to everything else. Threads created
    later inherit the setting from their creator.

    Returns
    -------
    int
        The priority applied (0 if none). A bad value or a refusal (no ``CAP_SYS_NICE``) is
        logged as a warning, never raised.
    """
    log = logging.getLogger('crane_ros')
    text = str(value).strip()
    if not text or text == '0':
        return 0
    try:
        prio = int(text)
        if not 1 <= prio <= 99:
            raise ValueError('not in 1..99')
    except ValueError as exc:
        log.warning('%s=%r ignored: %s', SCHED_PRIORITY_ENV, text, exc)
        return 0
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError:
        tids = [0]
    try:
        for tid in tids:
            try:
                os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(prio))
            except ProcessLookupError:
                pass   # the thread ended meanwhile
    except (OSError, AttributeError) as exc:
        log.warning('%s=%d not applied: %s', SCHED_PRIORITY_ENV, prio, exc)
        print(f'warning: {SCHED_PRIORITY_ENV}={prio} not applied: {exc}', file=sys.stderr,
              flush=True)
        return 0
    return prio


def run_nodes(factories: Sequence[Callable[[], Node]], args: list[str] | None = None) -> int:
    """Create the nodes, spin them in one EventsExecutor until shutdown, clean up.

    ``EventsExecutor.spin()`` does not return on SIGINT/SIGTERM in the pip wheels, so the
    executor is driven by a ``spin_once`` loop that checks :func:`rclpy.ok`. Nodes may define
    ``close()``; it is called before the node is destroyed (the recorder finalises its bag
    there).

    Hot-path settings (issue 7): once the nodes exist, the objects allocated so far are moved
    out of the cyclic garbage collector's reach (``gc.freeze()``: a full collection of a node
    process costs about 15 ms, a missed step at 1 kHz; afterwards well under 1 ms). With the
    environment variable ``CRANE_SCHED_PRIORITY=N`` (1-99) every thread of the process runs
    under ``SCHED_FIFO`` priority N (see :func:`apply_sched_priority`), plus the largest
    ``sched_boost`` attribute of its nodes (the plant has 1: a FIFO thread is never preempted
    by one of equal priority, so a recorder's chunk flush must not hold the 1 kHz loop).

    Returns
    -------
    int
        Process exit code: 0 on a clean shutdown, 2 if a parameter was refused, 1 on a crash.
    """
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions

    # Our own SIGINT/SIGTERM handlers only set a flag: rclpy's would shut the context down
    # (or raise KeyboardInterrupt) in the middle of a callback, which then fails publishing
    # into a dead context. The spin loop below sees the flag within 0.1 s, the nodes close
    # while the context is alive, and a second signal ends the process at once.
    stop = _StopFlag()
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop.install()
    nodes: list[Node] = []
    code = 0
    try:
        for factory in factories:
            nodes.append(factory())
    except ParameterError as exc:
        logging.getLogger('crane_ros').error('refused parameters: %s', exc)
        print(f'error: {exc}', file=sys.stderr, flush=True)
        _close(nodes)
        rclpy.try_shutdown()
        return 2
    prio = os.environ.get(SCHED_PRIORITY_ENV, '').strip()
    boost = max((int(getattr(n, 'sched_boost', 0)) for n in nodes), default=0)
    if boost and prio.isdigit() and int(prio) > 0:
        prio = str(min(int(prio) + boost, 99))
    apply_sched_priority(prio)
    gc.collect()
    gc.freeze()
    executor = EventsExecutor()   # its threads inherit the main thread's scheduling
    for node in nodes:
        executor.add_node(node)
    try:
        while rclpy.ok() and not stop.requested:
            executor.spin_once(timeout_sec=0.1)
            if any(getattr(n, 'exit_code', None) is not None for n in nodes):
                code = max(int(getattr(n, 'exit_code', 0) or 0) for n in nodes)
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception as exc:
        if rclpy.ok():
            logging.getLogger('crane_ros').exception('node crashed: %s', exc)
            code = 1
    finally:
        try:
            executor.shutdown(timeout_sec=1.0)
        except Exception:
            pass
        _close(nodes)
        rclpy.try_shutdown()
    return code


class _StopFlag:
    """SIGINT/SIGTERM -> ``requested``; the second signal restores the default behaviour."""

    def __init__(self) -> None:
        self.requested = False

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handler)

    def _handler(self, signum: int, frame: Any) -> None:
        if self.requested:
            signal.signal(signum, signal.SIG_DFL)
            raise KeyboardInterrupt
        self.requested = True


def _close(nodes: Sequence[Node]) -> None:
    for node in reversed(nodes):
        closer = getattr(node, 'close', None)
        try:
            if callable(closer):
                closer()
        except Exception as exc:
            print(f'error closing {node.get_name()}: {exc}', file=sys.stderr, flush=True)
        try:
            node.destroy_node()
        except Exception:
            pass


def node_main(factory: Callable[[], Node]) -> Callable[[list[str] | None], int]:
    """Return a console-script ``main(args=None)`` that runs one node."""
    def main(args: list[str] | None = None) -> int:
        code = run_nodes([factory], args=args if args is not None else sys.argv)
        sys.exit(code)
    return main
