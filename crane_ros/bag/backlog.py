"""Messages a recorder has taken but not written yet, packed flat (no rclpy).

The recorder's backlog grows when its writing falls behind the publishers: a composed plant
stepping in its own thread keeps handing over messages while the executor thread that writes
them is starved (a loaded machine, a long chunk compression). Kept as one Python tuple, two
ints and a ``bytes`` per message, as before, a 2 s backlog (13.7k messages) left the
``crane_graph`` process 4.5 MiB larger for the rest of the run: CPython's small-object
allocator returns an arena to the OS only when every object in it is gone, and the long-lived
objects allocated beside the backlog keep the arenas alive (the soak's +6.9 % step).

:class:`PackedMessages` holds the backlog in a few flat buffers instead (``array`` columns of
log time and topic, one ``bytearray`` of the CDR bytes): adding a message creates no object
that outlives the call, a drained batch is dropped as a handful of large blocks that go back
to the OS, and :meth:`PackedMessages.split` and :meth:`PackedMessages.write` write them in
log-time order with one short-lived ``bytes`` per message.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable, Sequence

import numpy as np

__all__ = ['SMALL', 'WRITE_SLICE', 'Indexes', 'PackedMessages', 'WriteFn']

#: ``write(topic, cdr_bytes, log_time_ns)``
WriteFn = Callable[[str, bytes, int], None]
#: Message indexes: a list for a small batch, an integer array for a large one.
Indexes = list[int] | np.ndarray

SMALL = 512
"""Batches up to this many messages are ordered in Python: a drain's usual batch (5 ms of a
1 kHz graph, about 35 messages) costs 15 us less than with numpy; larger ones (a backlog) in
numpy, without a Python int per message."""

WRITE_SLICE = 1024
"""Indexes turned into Python ints at a time by :meth:`PackedMessages.write`."""


class PackedMessages:
    """A batch of ``(topic, CDR bytes, log time)`` in flat buffers.

    Parameters
    ----------
    topics
        The topics a message may have; each message stores its topic's index. The batches
        :meth:`take` and :meth:`split` return share the tuple.

    Notes
    -----
    Not thread-safe: the recorder adds and takes under its hand-over lock. The buffers must not
    be viewed (``numpy.frombuffer``) while another thread adds: the methods that view them
    (:meth:`split`, :meth:`write`, :meth:`extend` of its argument) run on batches that
    :meth:`take` handed out.
    """

    def __init__(self, topics: Sequence[str]):
        self.topics: tuple[str, ...] = tuple(topics)
        self._index = {t: i for i, t in enumerate(self.topics)}
        if len(self._index) != len(self.topics):
            raise ValueError(f'topics listed twice: {list(self.topics)}')
        self._times = array('q')      # log time [ns]
        self._topic = array('H')      # index into topics
        self._ends = array('Q')       # end offset of each message in _data
        self._data = bytearray()

    def __len__(self) -> int:
        return len(self._times)

    @property
    def nbytes(self) -> int:
        """CDR bytes held."""
        return len(self._data)

    def add(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """Append one message (its bytes are copied).

        Raises
        ------
        KeyError
            If ``topic`` is not one of :attr:`topics`.
        """
        self._topic.append(self._index[topic])
        self._times.append(log_time_ns)
        self._data += data
        self._ends.append(len(self._data))

    def _like(self) -> PackedMessages:
        out = PackedMessages.__new__(PackedMessages)
        out.topics, out._index = self.topics, self._index
        out._times, out._topic, out._ends = array('q'), array('H'), array('Q')
        out._data = bytearray()
        return out

    def take(self) -> PackedMessages:
        """Everything held, as a batch of its own; this one is empty (and small) afterwards."""
        out = self._like()
        out._times, self._times = self._times, out._times
        out._topic, self._topic = self._topic, out._topic
        out._ends, self._ends = self._ends, out._ends
        out._data, self._data = self._data, out._data
        return out

    def extend(self, other: PackedMessages) -> None:
        """Append the messages of ``other`` (a batch with the same :attr:`topics`)."""
        if other.topics != self.topics:
            raise ValueError('extend: batches of different topics')
        if not len(other):
            return
        base = len(self._data)
        self._times.extend(other._times)
        self._topic.extend(other._topic)
        if len(other) <= SMALL:
            self._ends.extend([e + base for e in other._ends])
        else:
            ends = np.frombuffer(other._ends, np.uint64) + np.uint64(base)
            self._ends.frombytes(ends.tobytes())
        self._data += other._data

    def split(self, cutoff_ns: int | None = None) -> tuple[Indexes, PackedMessages]:
        """The messages up to ``cutoff_ns`` in log-time order, and the rest.

        Parameters
        ----------
        cutoff_ns
            Messages logged after this time are held back; None holds back none.

        Returns
        -------
        list of int or numpy.ndarray
            Indexes of the messages logged at or before ``cutoff_ns``, in log-time order
            (ties keep the order of arrival), for :meth:`write`.
        PackedMessages
            A new batch of the messages held back (in log-time order).
        """
        times = self._times
        m = len(times)
        order: Indexes
        if m <= SMALL:      # a drain's usual batch: Python is faster than numpy's set-up
            order = sorted(range(m), key=times.__getitem__)
            n = m
            if cutoff_ns is not None:
                while n and times[order[n - 1]] > cutoff_ns:
                    n -= 1
        else:
            t = np.frombuffer(times, np.int64)
            order = np.argsort(t, kind='stable')
            n = m if cutoff_ns is None else int(
                np.searchsorted(t[order], cutoff_ns, side='right'))
        return order[:n], self._subset(order[n:])

    def write(self, idx: Indexes, write: WriteFn) -> None:
        """Call ``write(topic, data, log_time_ns)`` for the messages at ``idx``, in that order.

        Each call gets a ``bytes`` of its own; an exception from ``write`` propagates.
        """
        view = memoryview(self._data)
        topics, topic, ends, times = self.topics, self._topic, self._ends, self._times
        try:
            for s in range(0, len(idx), WRITE_SLICE):
                part = idx[s:s + WRITE_SLICE]
                for k in (part.tolist() if isinstance(part, np.ndarray) else part):
                    start = ends[k - 1] if k else 0
                    write(topics[topic[k]], view[start:ends[k]].tobytes(), times[k])
        finally:
            view.release()

    def _subset(self, idx: Indexes) -> PackedMessages:
        out = self._like()
        if len(idx) == 0:
            return out
        view = memoryview(self._data)
        try:
            if len(idx) <= SMALL:
                ends = self._ends
                for k in (idx.tolist() if isinstance(idx, np.ndarray) else idx):
                    out._times.append(self._times[k])
                    out._topic.append(self._topic[k])
                    out._data += view[ends[k - 1] if k else 0:ends[k]]
                    out._ends.append(len(out._data))
                return out
            stops = np.frombuffer(self._ends, np.uint64).astype(np.int64)
            starts = np.concatenate(([0], stops[:-1]))[idx]
            stops = stops[idx]
            out._times.frombytes(np.frombuffer(self._times, np.int64)[idx].tobytes())
            out._topic.frombytes(np.frombuffer(self._topic, np.uint16)[idx].tobytes())
            out._ends.frombytes(np.cumsum(stops - starts).astype(np.uint64).tobytes())
            out._data = bytearray().join(view[a:b] for a, b in zip(starts.tolist(),
                                                                   stops.tolist()))
        finally:
            view.release()
        return out
