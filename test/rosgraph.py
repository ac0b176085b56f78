"""Helpers for integration tests that start real ROS 2 processes (imported by conftest)."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from collections.abc import Sequence as _SequenceABC
import itertools
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import threading
import time

_DOMAIN_COUNTER = itertools.count()


def ros_env(tmp_path: Path, domain_id: int | None = None) -> dict[str, str]:
    """Environment for an isolated graph: own domain, localhost discovery, logs in tmp."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_STATIC_PEERS')}
    if domain_id is None:
        # Spread over 1..232 by PID and a counter so parallel sessions rarely collide; a
        # domain with a participant on this host is skipped (crane-sil refuses it).
        from crane_ros.launcher.domain import domain_port_in_use
        for _ in range(232):
            domain_id = 1 + (os.getpid() * 7 + next(_DOMAIN_COUNTER) * 13) % 232
            if not domain_port_in_use(domain_id):
                break
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    log_dir = tmp_path / 'ros_log'
    log_dir.mkdir(parents=True, exist_ok=True)
    env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    return env


class Proc:
    """A child process started by a test; killed (whole group) at teardown."""

    def __init__(self, cmd: Sequence[str], env: dict[str, str], log: Path):
        self.cmd = list(cmd)
        self.log_path = log
        # The child writes to its own copy of the descriptor; the parent's is closed at once.
        with open(log, 'wb') as fh:
            self.popen = subprocess.Popen(self.cmd, env=env, stdout=fh,
                                          stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        return self.log_path.read_text(errors='replace')

    def signal(self, sig: int) -> None:
        """Signal the Python process itself (not a shell wrapper)."""
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGINT, then SIGKILL the process group after ``timeout`` seconds."""
        if self.popen.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.popen.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.popen.wait(timeout=5)
        return self.popen.returncode


def python_cmd(module: str, *args: str) -> list[str]:
    """Command that runs ``python -m module args`` in this interpreter."""
    return [sys.executable, '-m', module, *args]


def wait_for(predicate, timeout: float, interval: float = 0.05) -> bool:
    """Poll ``predicate`` until true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


class ProgressReader:
    """Reads the ``progress: t=...`` lines of a launcher (``--progress plain``) in a thread:
    (wall time, graph time) samples, and every line."""

    def __init__(self, proc: subprocess.Popen):
        self.samples: list[tuple[float, float]] = []
        self.lines: list[str] = []
        self._t = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._t.start()

    def _read(self, proc: subprocess.Popen) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self.lines.append(line)
            m = re.search(r't= *([0-9.]+)', line)
            if line.startswith('progress:') and m:
                self.samples.append((time.monotonic(), float(m.group(1))))

    def join(self, timeout: float) -> None:
        """Wait until the launcher's output has been read to its end."""
        self._t.join(timeout)

    def graph(self, at: float) -> float:
        """Graph time last reported at or before wall time ``at`` (0 before any)."""
        out = 0.0
        for w, g in list(self.samples):
            if w > at:
                break
            out = g
        return out

    def longest_standstill(self, t0: float, t1: float) -> float:
        """Longest wall time in [t0, t1] over which the reported graph time did not move."""
        pts = [(w, g) for w, g in list(self.samples) if t0 <= w <= t1]
        worst, since, last = 0.0, t0, None
        for w, g in pts:
            if last is None or g > last:
                since, last = w, g
            worst = max(worst, w - since)
        return worst


def iter_procs(procs: Sequence[Proc]) -> Iterator[Proc]:
    yield from procs


#: The probe's reader queue [messages]: a lock-step graph in a fast hour makes 3600 states/s
#: on each of five or six topics, more than this process's callbacks take at times; with
#: 1000 (0.28 s of one topic) the reader overwrote samples and a probe window had gaps of
#: 187-231 ms (test_step_converges_in_the_real_graph, twice in CI runs today).
PROBE_DEPTH = 20_000


class Collected(_SequenceABC):
    """Messages of one topic as received: raw CDR bytes, decoded on first access.

    Storing bytes keeps the probe's callback to one list append, so a probe in the test
    process keeps up with a lock-step graph stepping thousands of times a second.
    """

    def __init__(self, msg_type):
        self._type = msg_type
        self.raw: list[bytes] = []
        self._decoded: list = []
        self.subscription = None      # set by GraphProbe.collect

    def append(self, data: bytes) -> None:
        self.raw.append(data)

    def _decode_upto(self, n: int) -> None:
        from rclpy.serialization import deserialize_message
        for data in self.raw[len(self._decoded):n]:
            self._decoded.append(deserialize_message(data, self._type))

    def __len__(self) -> int:
        return len(self.raw)

    def __getitem__(self, index):
        n = len(self.raw)   # a snapshot: the spin thread may append meanwhile
        if isinstance(index, slice):
            self._decode_upto(n)
            return self._decoded[:n][index]
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(index)
        self._decode_upto(index + 1)
        return self._decoded[index]

    def __iter__(self):
        return iter(self[:])


class GraphProbe:
    """An rclpy node inside the test process, on the domain of ``env``, spun in a thread.

    It spins an ``EventsExecutor`` and subscribes raw, so it keeps up with the graph's 1 kHz
    topics (a ``SingleThreadedExecutor`` deserialising every message dropped most of the
    states of a lock-step run on a loaded 2-core machine). Use as a context manager::

        with GraphProbe(rosenv) as probe:
            msgs = probe.collect(JointState, '/crane/joint_states')
            pub = probe.node.create_publisher(...)
            probe.wait_until(lambda: len(msgs) > 10, 5.0)
    """

    def __init__(self, env: dict[str, str], name: str = 'test_probe'):
        self.env = env
        self.name = name
        self._saved: dict[str, str | None] = {}

    def __enter__(self) -> GraphProbe:
        import threading

        import rclpy
        from rclpy.experimental import EventsExecutor

        for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOG_DIR', 'ROS_DOMAIN_ID'):
            self._saved[key] = os.environ.get(key)
            os.environ[key] = self.env[key]
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(self.env['ROS_DOMAIN_ID']))
        self.node = rclpy.create_node(self.name, context=self.context)
        self.executor = EventsExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()
        return self

    def _spin(self) -> None:
        try:
            while self.context.ok():
                self.executor.spin_once(timeout_sec=0.05)
        except Exception:
            pass

    def collect(self, msg_type, topic: str, qos=None) -> Collected:
        """Subscribe and return the sequence the received messages are appended to."""
        from rclpy.qos import QoSProfile
        out = Collected(msg_type)
        out.subscription = self.node.create_subscription(
            msg_type, topic, out.append, qos if qos is not None else QoSProfile(depth=PROBE_DEPTH),
            raw=True)
        return out

    def collect_states_once_matched(self, *wanted: Collected, timeout: float = 60.0):
        """Subscribe to ``/crane/joint_states`` (a plant waiting for this subscriber then
        starts) only once each of ``wanted`` matched a publisher: a volatile reader that
        matches after the first message gets nothing from before (the recorder's start
        match, done by the probe). Returns the states' collection, None on time-out."""
        from sensor_msgs.msg import JointState
        if not wait_for(lambda: all(c.subscription.get_publisher_count() > 0 for c in wanted),
                        timeout):
            return None
        return self.collect(JointState, '/crane/joint_states')

    def wait_until(self, predicate, timeout: float) -> bool:
        return wait_for(predicate, timeout)

    def __exit__(self, *exc) -> None:
        import rclpy
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)
        try:
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
        except Exception:
            pass
        for key, val in self._saved.items():
            if val is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = val
