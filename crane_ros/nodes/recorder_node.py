"""ROS 2 node ``crane_recorder``: records contract topics into a rosbag2-compatible MCAP bag.

Raw (serialized) subscriptions with the contract types, no discovery needed; each message's
CDR bytes go unchanged into the bag with log time = receive time and publish time = header
stamp. ``close()`` (called by :func:`crane_ros.nodes.spin.run_nodes` on SIGINT / SIGTERM)
writes the summary and ``metadata.yaml``. After a SIGKILL,
``crane-sil bag reindex`` recovers everything up to the last flush (at most ``flush_interval``
s lost).

The recorder also accounts for the states it wrote
(:class:`crane_ros.bag.recording.StateProgress`): on the first and every 50 states it
publishes the latest stamp on ``/crane/recorder/progress`` (the plant paces a lock-step run on
it, so nothing is lost there; also whenever it has caught up, so the launcher's stop knows the
last state is in the bag), and on close it reports states missing from the bag (real
time: lost when the recorder lagged by more than the publishers' history).

Start: with ``expected_publishers`` (``'topic=N'``, set by crane-sil from its layout) the
recorder subscribes to ``/crane/joint_states`` only once each listed subscription matched N
publishers, or after ``match_timeout`` naming what did not match. The plant starts once every
taker of its states subscribed, so in a layout of several processes no subscription of the
recorder matches its publisher after the first state (a volatile reader gets nothing from
before its match; seen with two busy loops: the first 0.1-0.9 s of commands and lambda1
missing from the bag). This is the recorder's side of each match; the publisher's side
normally follows at once, and is not waited for.

Polled: the subscriptions belong to a second node (``crane_recorder_poll``) that no executor
spins; a ``poll_interval`` timer drains them with ``take_message`` (about 3 us a message,
where an executor dispatch cost about 25 us, the recorder's largest cost at 8-10 k messages/s,
``bench/bench_recorder.py``). Log time is the middleware's receive time of each message; a
batch is written in log-time order. Composed with a real-time plant, the drain runs on the
plant's step thread between steps instead (no contention with a step for the interpreter
lock; :meth:`crane_ros.nodes.edges.Edges.between_steps`), and the chunk close and
compression on the executor's 20 ms check. ``close()`` drains once more, so what arrived before the
signal is in the bag. (An earlier take-drain lost up to 17 % of a lock-step graph's messages;
that was before the 1 kHz publishers kept 1000 samples and the plant was paced on the
recorder. Now a lock-step bag is complete: test_faults.py, test_recorder_node.py.)

Trust (:mod:`crane_ros.contract.sources`): over DDS the token topics (states, payload, commands,
references, lambda1) are recorded only from the run's own publishers (the run token in
``header.frame_id``, else each topic's first source); the rest is not written, counted per
topic (``foreign <topic>`` in ``crane_recorder: bag`` on ``/diagnostics``, 5 Hz) and named
in the closing lines.
"""

from __future__ import annotations

import importlib
import logging
import os
from pathlib import Path
import sys
import threading
import time
from typing import Any

import rclpy
from rclpy.clock import Clock
from rclpy.clock_type import ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock as ClockMsg

from crane_ros.bag.backlog import PackedMessages
from crane_ros.bag.recording import (
    contract_qos,
    default_bag_path,
    load_run_info,
    own_run_info,
    RecorderParams,
    StateProgress,
    SUBSCRIPTION_DEPTH,
)
from crane_ros.bag.writer import BagExistsError, BagWriter
from crane_ros.contract import names
from crane_ros.contract.cdr import encode_clock, stamp_from_cdr
from crane_ros.contract.diagnostics import RECORDER_SOURCES, recorder_status, Status
from crane_ros.contract.sources import run_token, TopicSources
from crane_ros.nodes.diag import DiagnosticsPublisher
from crane_ros.nodes.edges import CraneNode, Edges
from crane_ros.nodes.parameters import declare_dataclass, set_sim_time
from crane_ros.nodes.polling import create_polled_subscription, take_all
from crane_ros.nodes.qos import QOS_LATCHED
from crane_ros.nodes.spin import node_main
from crane_ros.parameters.fields import ParameterError, to_dict

__all__ = ['RecorderNode', 'main', 'msg_class', 'subscription_qos']

_LOG = logging.getLogger(__name__)

#: Messages received this recently wait for the next drain (log-time order of the file) [ns].
_HOLD_BACK_NS = 2_000_000
_FLUSH_CHECK_S = 0.02      # [s] how often the executor checks for a full or old chunk
_DRIVEN_S = 0.1            # [s] the step thread drained this recently: the timer stands by




def msg_class(msgtype: str) -> type:
    """Import the Python class of ``pkg/msg/Type``."""
    pkg, _, name = msgtype.split('/')
    cls: type = getattr(importlib.import_module(f'{pkg}.msg'), name)
    return cls


def subscription_qos(topic: str) -> QoSProfile:
    """The recorder's subscription QoS: the contract's, with a deep history.

    Deep for the latched topics too (``/crane/setpoint``, ``/crane/target``): a recorder that
    lags by seconds on a loaded machine would otherwise keep only the last of several
    setpoints (measured: 2 of 4 recorded with depth 1).
    """
    spec = contract_qos(topic)
    durable = spec.durability == 'transient_local'
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=SUBSCRIPTION_DEPTH,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE)


class RecorderNode(CraneNode):
    """``crane_recorder``: one raw subscription per recorded topic, one bag."""

    def __init__(self, edges: Edges) -> None:
        super().__init__('crane_recorder')
        self.edges = edges
        self.params: RecorderParams = declare_dataclass(self, RecorderParams)
        p = self.params
        bag_path = p.bag_path or default_bag_path()
        run_info = load_run_info(p.run_info_file, p)
        if not p.run_info_file:   # started by hand: its own facts, not a launcher's run's
            run_info.update(own_run_info(os.environ, sys.argv))
        run_info['recorder'] = dict(to_dict(p), bag_path=bag_path)
        try:
            self.writer = BagWriter(Path(bag_path), compression=p.compression,
                                    chunk_size=p.chunk_size, flush_interval=p.flush_interval,
                                    run_info=run_info, auto_flush=False)
        except BagExistsError as exc:
            raise ParameterError(f"parameter 'bag_path': {exc}") from None
        except OSError as exc:
            raise ParameterError(f"parameter 'bag_path': cannot create {bag_path}: {exc}") \
                from None
        self._subs: list[tuple[str, Any]] = []
        # Taken, not written yet: handed over by composed publishers (_backlog) and held back
        # by the last drain (_carry), packed flat so that a backlog leaves no memory behind
        # (crane_ros.bag.backlog; a 2 s one as tuples kept the process 4.5 MiB larger).
        self._backlog = PackedMessages(p.topics)
        self._carry = PackedMessages(p.topics)
        # A plant stepping in its own thread hands composed messages over here:
        # drain and flush synchronise on this lock only, so a chunk compression never holds
        # the process's step lock (crane_ros.nodes.spin.guard_callbacks).
        self._held_lock = threading.Lock()
        # Drain, flush and close write the bag, each under this lock. Drain: the executor's
        # timer, or a real-time plant's step thread between steps (the timer then stands by;
        # the step thread skips a drain while a flush holds the lock). Flush (chunk
        # compression): always the executor's timer, never the step thread.
        self._write_lock = threading.Lock()
        self._between = 0                  # calls from the step thread
        self._between_at = -1.0            # monotonic time of the last one
        self.progress = StateProgress()
        # the token topics over DDS: only the run token's (else each one's first source's)
        self._sources = TopicSources(run_token(os.environ), RECORDER_SOURCES)
        self.diagnostics = DiagnosticsPublisher(self, self.health)   # /diagnostics, 5 Hz
        self._reported: int | None = None          # stamp of the last progress report
        self._report: int | None = None            # a report due in the drain under way
        self._pub_progress = self.create_publisher(ClockMsg, names.TOPIC_RECORDER_PROGRESS,
                                                   QOS_LATCHED)
        self._poll: Node | None = rclpy.create_node(f'{self.get_name()}_poll',
                                                    context=self.context)
        set_sim_time(self._poll, False)   # never spun: a /clock subscription would fill a queue
        self._send_progress = edges.sender(names.TOPIC_RECORDER_PROGRESS)
        self.local_topics: list[str] = []
        # The plant starts once every taker of its states subscribed (min_subscribers): the
        # state subscription waits until the other subscriptions matched their publishers.
        self._expected = p.publisher_counts()
        self._held_back: str | None = None
        self._held_since = time.monotonic()
        self._add_topics(p.topics)
        self.writer.flush()
        self._pub_progress.publish(encode_clock(0))   # recording, nothing written yet
        # Steady clock: with use_sim_time a sim-time timer would stop when /clock stops.
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._drain_timer = self.create_timer(p.poll_interval, self._on_drain_timer,
                                              clock=steady)
        # the writer closes a chunk only here (auto_flush off): check size and age often
        period = min(p.flush_interval / 2 if p.flush_interval > 0 else 0.5, _FLUSH_CHECK_S)
        self._timer = self.create_timer(period, self._tick, clock=steady)
        self._drain_every = max(1, round(p.poll_interval / 1e-3))   # in steps (1 ms)
        edges.between_steps(self._between_steps)
        edges.lock_free(self._on_drain_timer, self._tick)   # _held_lock, _write_lock only
        self.get_logger().info(
            f'recording {len(p.topics)} topics into {self.writer.bag_dir} '
            f'({p.compression}, chunk {p.chunk_size} B, flush {p.flush_interval} s)')

    def _add_topics(self, topics: tuple[str, ...]) -> None:
        """Add each topic to the bag and subscribe to it (the joint states: held back while
        ``expected_publishers`` are not matched)."""
        for topic in topics:
            msgtype = names.TOPIC_TYPES[topic]
            try:
                msg_class(msgtype)
            except (ImportError, AttributeError):
                # e.g. /crane/scene without visualization_msgs: record the rest
                self.get_logger().warning(
                    f'not recording {topic}: its message type {msgtype} is not installed')
                continue
            self.writer.add_topic(topic, msgtype, contract_qos(topic))
            if topic == names.TOPIC_JOINT_STATES and self._expected:
                self._held_back = topic      # subscribed once the others matched
                continue
            self._subscribe(topic)

    def _subscribe(self, topic: str) -> None:
        """Record ``topic``: from its composed publisher's bus, or a polled subscription."""
        if self.edges.tap(topic, self._record_local):
            # composed publisher: its bytes come straight from its LocalPublisher
            self.local_topics.append(topic)
            return
        if self._poll is None:
            raise RuntimeError(f'crane_recorder: subscribing to {topic} after close()')
        self._subs.append((topic, create_polled_subscription(
            self._poll, msg_class(names.TOPIC_TYPES[topic]), topic, subscription_qos(topic))))

    def _unmatched(self) -> tuple[list[str], int]:
        """``expected_publishers`` of the subscribed topics not matched yet, as ``'topic (k
        of N)'``, and the number of publishers expected on them (call under _write_lock)."""
        out, expected = [], 0
        for topic, sub in self._subs:
            n = self._expected.get(topic, 0)
            if not n:
                continue
            expected += n
            k = sub.get_publisher_count()
            if k < n:
                out.append(f'{topic} ({k} of {n})')
        return out, expected

    def _release_states(self) -> None:
        """Subscribe to the held-back states once the expected publishers matched (or at
        ``match_timeout``, naming what did not): only then can the plant start."""
        topic = self._held_back
        if topic is None or self._poll is None:
            return
        missing, expected = self._unmatched()
        waited = time.monotonic() - self._held_since
        if missing and waited <= self.params.match_timeout:
            return
        if missing:
            self.get_logger().warning(
                f'recording {topic} although not every expected publisher matched within '
                f'match_timeout {self.params.match_timeout} s: ' + ', '.join(missing)
                + ' (their first messages may be missing from the bag)')
        else:
            self.get_logger().info(
                f'recording {topic}: the {expected} expected publishers '
                f'of the other topics matched ({waited:.2f} s)')
        self._held_back = None
        self._subscribe(topic)

    def _record_local(self, topic: str, data: bytes, log_time_ns: int) -> None:
        """A message of a composed publisher: written by the next :meth:`drain`."""
        with self._held_lock:
            self._backlog.add(topic, data, log_time_ns)

    def _between_steps(self) -> None:
        """A real-time plant's step thread, after each step: drain every poll_interval.

        Skipped while a flush (a chunk's compression, on the executor thread) holds the
        writer: the messages wait for the next one.
        """
        self._between += 1
        self._between_at = time.monotonic()
        if self._between % self._drain_every == 0 and self._write_lock.acquire(blocking=False):
            try:
                self._drain(False)
            finally:
                self._write_lock.release()

    def _on_drain_timer(self) -> None:
        if time.monotonic() - self._between_at > _DRIVEN_S:   # no step thread drains
            self.drain()

    def drain(self, final: bool = False) -> int:
        """Write the messages that arrived since the last drain, in receive-time order.

        Messages received in the last ``_HOLD_BACK_NS`` are kept for the next drain (one of
        another topic received just before them may not be takeable yet), so the file stays
        in log-time order; ``final`` writes everything. Returns the number written.
        """
        with self._write_lock:
            return self._drain(final)

    def _drain(self, final: bool) -> int:
        if self.writer.closed:
            return 0
        cutoff = time.time_ns() - _HOLD_BACK_NS
        with self._held_lock:
            batch = self._backlog.take()
        batch.extend(self._carry)
        ours = self._sources.admit
        for topic, sub in self._subs:
            for data, recv in take_all(sub):
                if ours(topic, data):
                    batch.add(topic, data, recv)
        if not len(batch):
            return 0
        idx, self._carry = batch.split(None if final else cutoff)
        self._report = None
        try:
            batch.write(idx, self._write)
        except OSError as exc:
            self._fail(exc)
        report, last = self._report, self.progress.last_ns
        if (report is None and not len(self._carry) and not len(self._backlog)
                and last is not None and last != self._reported):
            # caught up (nothing held back): report the latest state too, so the launcher's
            # stop sees when the last state of a run is in the bag (not only every 50 states)
            report = last
        if report is not None:
            self._reported = report
            self._pub_progress.publish(encode_clock(report))
            self._send_progress(report)
        return len(idx)

    def _write(self, topic: str, data: bytes, recv: int) -> None:
        """Write one message of a drain; account for the states (progress reports due)."""
        self.writer.write(topic, data, recv)
        if topic == names.TOPIC_JOINT_STATES:
            stamp = stamp_from_cdr(data)
            if stamp is not None and self.progress.observe(stamp):
                self._report = stamp

    def _fail(self, exc: OSError) -> None:
        if self.exit_code is None:
            self.get_logger().error(
                f'cannot write the bag: {exc}')
        self.exit_code = 1

    def health(self) -> list[Status]:
        """The recorder's /diagnostics status (the foreign counts per topic)."""
        return [recorder_status(written=self.writer.message_count,
                                failed=self.exit_code is not None,
                                foreign=self._sources.foreign())]

    def _tick(self) -> None:
        """Flush on the steady clock even when no message arrives."""
        with self._write_lock:
            if self.writer.closed:
                return
            self._release_states()
            try:
                self.writer.tick()
            except OSError as exc:
                self._fail(exc)

    def close(self) -> None:
        """Take what has arrived, finalise the bag (summary + metadata.yaml); idempotent."""
        if getattr(self, 'writer', None) is None or self.writer.closed:
            return
        try:
            self.drain(final=True)
        except Exception as exc:
            _LOG.warning('last drain failed: %s', exc)
        if self._poll is not None:
            try:
                self._poll.destroy_node()
            except Exception:
                pass
            self._poll = None
        with self._write_lock:
            path = self.writer.close()
        counts = {t.name: t.message_count for t in self.writer.topics}
        _LOG.info('bag %s closed: %s', path, counts)
        print(f'crane_recorder: wrote {path} ({sum(counts.values())} messages)', flush=True)
        for topic, source in self._sources.bindings.items():
            if source.foreign:
                print(f'crane_recorder: warning: {source.foreign} messages on {topic} from '
                      f"another source than the run's (first frame_id {source.first_foreign}, "
                      f'believed {source.bound!r}) were not recorded', flush=True)
        if self.progress.missing:
            print(f'crane_recorder: warning: the bag misses {self.progress.missing} states '
                  f'of {names.TOPIC_JOINT_STATES} in {self.progress.gaps} gap(s) (lost before '
                  'the recorder took them: it fell behind)', flush=True)


def main(args: Any = None) -> int:
    """Console entry point ``crane_recorder``."""
    return node_main(RecorderNode)(args)


if __name__ == '__main__':
    main()
