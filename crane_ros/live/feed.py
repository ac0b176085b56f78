"""What the live view takes from the graph: decimated, handed off through a bounded queue.

:meth:`LiveFeed.offer` runs on the thread that produced a message (a real-time plant's step
thread, for the topics a composed publisher hands over: the local delivery's CDR tap, as the
recorder's): it drops a decimated topic's message that comes sooner than one period of wall
time after the last one kept, and appends the rest to a bounded deque (about 1 us, no lock,
no I/O). A thread of its own (:meth:`start`) takes them every :data:`SEND_INTERVAL_S` and
hands them to ``send`` (the WebSocket server, whose per-client queues are bounded too). So
nothing the server or a client does can delay the thread that offered: a full queue drops its
oldest message and counts it.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping
import logging
import threading

__all__ = ['SEND_INTERVAL_S', 'LiveFeed', 'Send']

_LOG = logging.getLogger(__name__)

#: How often the feed's thread hands the queued messages to the server [s].
SEND_INTERVAL_S = 0.005

#: ``send(topic, cdr_bytes, log_time_ns)``
Send = Callable[[str, bytes, int], None]


class LiveFeed:
    """Decimation per topic and a bounded hand-off to ``send``.

    Parameters
    ----------
    send
        Called from the feed's thread (or :meth:`flush`) for each message kept.
    periods_ns
        Decimated topics and the least wall time between two messages kept [ns]; other
        topics are kept whole.
    maxlen
        Messages queued at most (then the oldest is dropped).
    """

    def __init__(self, send: Send, periods_ns: Mapping[str, int], maxlen: int = 1024):
        self._send = send
        self._period = dict(periods_ns)
        self._last: dict[str, int] = {}
        self._queue: deque[tuple[str, bytes, int]] = deque(maxlen=int(maxlen))
        self._maxlen = int(maxlen)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.offered = 0
        self.kept = 0
        self.dropped = 0       # queue full: the oldest went
        self.sent = 0
        self.failed = 0        # send raised

    def offer(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """One message of ``topic`` at wall time ``log_time_ns``: kept or decimated away."""
        self.offered += 1
        period = self._period.get(topic)
        if period is not None:
            last = self._last.get(topic)
            if last is not None and log_time_ns - last < period:
                return
            self._last[topic] = log_time_ns
        queue = self._queue
        if len(queue) >= self._maxlen:
            self.dropped += 1
        queue.append((topic, data, log_time_ns))
        self.kept += 1

    def tap(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """:meth:`offer` with the signature of a local-delivery tap
        (:meth:`crane_ros.nodes.local.LocalBus.set_recorder`)."""
        self.offer(topic, data, log_time_ns)

    @property
    def pending(self) -> int:
        """Messages kept and not sent yet."""
        return len(self._queue)

    def flush(self) -> int:
        """Send what is queued; returns how many were sent."""
        queue, n = self._queue, 0
        while queue:
            try:
                topic, data, log_time = queue.popleft()
            except IndexError:
                break
            try:
                self._send(topic, data, log_time)
                n += 1
            except Exception as exc:   # the server went: count it, never end the feed
                self.failed += 1
                if self.failed == 1 or self.failed % 1000 == 0:
                    _LOG.warning('live view: sending %s failed (%d so far): %r', topic,
                                 self.failed, exc)
        self.sent += n
        return n

    def start(self) -> None:
        """Send from a daemon thread of its own every :data:`SEND_INTERVAL_S`."""
        if self._thread is not None:
            return
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name='crane_live_feed', daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(SEND_INTERVAL_S):
            self.flush()

    def stop(self) -> None:
        """Stop the thread (what is still queued is dropped); idempotent."""
        self._stop.set()
        thread, self._thread = self._thread, None
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout=2.0)
