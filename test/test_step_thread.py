"""The real-time plant's step thread: absolute-deadline sleep, the step lock."""

from __future__ import annotations

import threading
import time

import pytest

from crane_ros.nodes.sched import sleep_until
from crane_ros.nodes.spin import guard_callbacks


class _Entity:
    def __init__(self, callback):
        self.callback = callback


class _FakeNode:
    """What guard_callbacks reads of an rclpy node: its entities' ``callback``."""

    def __init__(self, lock, n_subs=2, n_timers=1, n_services=1, free=False):
        self.seen: list[tuple[str, bool]] = []
        self.subscriptions = [_Entity(self._make(f'sub{i}', lock)) for i in range(n_subs)]
        self.timers = [_Entity(self._make(f'timer{i}', lock)) for i in range(n_timers)]
        self.services = [_Entity(self._make(f'srv{i}', lock)) for i in range(n_services)]
        self.lock_free_callbacks = tuple(e.callback for e in self.timers[:1 if free else 0])

    def _make(self, name, lock):
        def callback(*args):
            self.seen.append((name, lock._is_owned()))
            return args
        return callback

    def call_all(self, *args):
        return [e.callback(*args) for e in
                (*self.subscriptions, *self.timers, *self.services)]


@pytest.mark.parametrize('deadline_offset', [-1.0, -1e-3, 0.0, 2e-3, 5e-3])
def test_sleep_until_never_returns_before_its_deadline(deadline_offset):
    deadline = time.monotonic() + deadline_offset
    sleep_until(deadline)
    assert time.monotonic() >= deadline


def test_guarded_callbacks_run_under_the_lock_and_keep_their_arguments():
    lock = threading.RLock()
    node = _FakeNode(lock)
    assert guard_callbacks([node], lock) == 4
    assert node.call_all(1, 'x') == [(1, 'x')] * 4
    assert node.seen and all(owned for _, owned in node.seen), node.seen
    assert not lock._is_owned()   # released after each callback


def test_lock_free_callbacks_are_left_alone_and_nothing_is_wrapped_twice():
    lock = threading.RLock()
    node = _FakeNode(lock, free=True)
    assert guard_callbacks([node], lock, node.lock_free_callbacks) == 3
    assert guard_callbacks([node], lock, node.lock_free_callbacks) == 0   # already guarded
    node.call_all()
    assert dict(node.seen) == {'sub0': True, 'sub1': True, 'timer0': False, 'srv0': True}


def test_a_guarded_callback_waits_while_the_step_holds_the_lock():
    lock = threading.RLock()
    node = _FakeNode(lock, n_subs=1, n_timers=0, n_services=0)
    guard_callbacks([node], lock)
    entered = threading.Event()
    with lock:
        t = threading.Thread(target=lambda: (node.call_all(), entered.set()))
        t.start()
        assert not entered.wait(0.05)    # blocked while "the step" runs
        assert node.seen == []
    assert entered.wait(5.0)
    t.join(5.0)
    assert node.seen == [('sub0', True)]


def test_cpu_latency_request_is_written_in_the_kernels_format_and_held_while_open(tmp_path):
    """The PM QoS request: one native int [us] written once, the file open for the block."""
    import os
    import struct

    from crane_ros.nodes.sched import hold_cpu_dma_latency
    dev = tmp_path / 'cpu_dma_latency'
    dev.write_bytes(b'')
    before = len(os.listdir('/proc/self/fd'))
    with hold_cpu_dma_latency('0', str(dev)) as held:
        assert '0 us held' in held
        assert len(os.listdir('/proc/self/fd')) == before + 1   # the request holds while open
        assert dev.read_bytes() == struct.pack('i', 0)
    assert len(os.listdir('/proc/self/fd')) == before          # released with the block
    with hold_cpu_dma_latency(25, str(dev)) as held:
        assert dev.read_bytes() == struct.pack('i', 25)


@pytest.mark.parametrize('value, says', [
    (None, ''), ('', ''), ('  ', ''),                       # not asked: nothing done
    ('-1', 'ignored'), ('fast', 'ignored'), ('1.5', 'ignored'),
])
def test_cpu_latency_request_refuses_bad_values_without_raising(tmp_path, value, says):
    dev = tmp_path / 'cpu_dma_latency'
    dev.write_bytes(b'')
    from crane_ros.nodes.sched import hold_cpu_dma_latency
    with hold_cpu_dma_latency(value, str(dev)) as held:
        assert (says in held) if says else held == ''
    assert dev.read_bytes() == b''


def test_cpu_latency_request_without_permission_is_reported_not_raised(tmp_path):
    from crane_ros.nodes.sched import hold_cpu_dma_latency
    with hold_cpu_dma_latency('0', str(tmp_path / 'missing' / 'cpu_dma_latency')) as held:
        assert 'not applied' in held
