"""Opt-in ``SCHED_FIFO`` for node processes (``CRANE_SCHED_PRIORITY``), opt-in CPU wake-up
latency request (``CRANE_CPU_DMA_LATENCY``); absolute-deadline sleep."""

from __future__ import annotations

from collections.abc import Iterator
import contextlib
import ctypes
import ctypes.util
import logging
import math
import os
import struct
import sys
import time
from typing import Any

__all__ = ['CPU_DMA_LATENCY_ENV', 'SCHED_PRIORITY_ENV', 'apply_sched_priority',
           'hold_cpu_dma_latency', 'set_timer_slack', 'sleep_until']

SCHED_PRIORITY_ENV = 'CRANE_SCHED_PRIORITY'
"""Environment variable: SCHED_FIFO priority (1-99) of every crane_ros node process."""

CPU_DMA_LATENCY_ENV = 'CRANE_CPU_DMA_LATENCY'
"""Environment variable: CPU wake-up latency [us] the launcher requests during a real-time run
(e.g. ``0``); unset or empty: none."""

CPU_DMA_LATENCY_PATH = '/dev/cpu_dma_latency'
"""The kernel's PM QoS file: a request holds while the file stays open."""


@contextlib.contextmanager
def hold_cpu_dma_latency(value: str | int | None, path: str = CPU_DMA_LATENCY_PATH
                         ) -> Iterator[str]:
    """Hold a PM QoS CPU wake-up latency request of ``value`` us while the block runs.

    What ``cyclictest`` does by default: with a request of a few us the idle CPUs poll instead
    of halting, so a timer wakes a sleeping thread at once. On this project's VM (cpuidle
    ``haltpoll``, ``guest_halt_poll_ns`` 0) a bare thread sleeping to 1 ms deadlines woke p99
    0.70-1.19 ms late without it and 0.09 ms with 0 us (docs/performance.md). The cost: idle
    CPUs spin (power, a VM host's CPU). Needs write access to ``path`` (root).

    Yields
    ------
    str
        What was done, for the launcher's log: the request held, nothing asked, or why it
        was refused (a bad value, no permission: never raised).
    """
    text = '' if value is None else str(value).strip()
    if not text:
        yield ''
        return
    try:
        us = int(text)
        if us < 0:
            raise ValueError
    except ValueError:
        yield f'{CPU_DMA_LATENCY_ENV}={text!r} ignored: must be an integer >= 0 [us]'
        return
    try:
        fd = os.open(path, os.O_WRONLY)
    except OSError as exc:
        yield f'{CPU_DMA_LATENCY_ENV}={us} not applied: {path}: {exc.strerror}'
        return
    try:
        try:
            os.write(fd, struct.pack('i', us))
        except OSError as exc:   # e.g. a value the kernel refuses
            yield f'{CPU_DMA_LATENCY_ENV}={us} not applied: {path}: {exc.strerror}'
            return
        yield f'CPU wake-up latency request of {us} us held ({path}) for the run'
    finally:
        os.close(fd)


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


class _Timespec(ctypes.Structure):
    _fields_ = [('tv_sec', ctypes.c_long), ('tv_nsec', ctypes.c_long)]


_CLOCK_MONOTONIC = 1      # time.monotonic() reads this clock on Linux
_TIMER_ABSTIME = 1
_PR_SET_TIMERSLACK = 29
try:
    _LIBC: Any = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
    _NANOSLEEP: Any = _LIBC.clock_nanosleep
    _NANOSLEEP.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec),
                           ctypes.c_void_p]
except (OSError, AttributeError):   # not glibc: fall back to time.sleep
    _LIBC = None
    _NANOSLEEP = None


def sleep_until(deadline_s: float) -> None:
    """Sleep until ``time.monotonic()`` reaches ``deadline_s`` (absolute, no drift).

    ``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME)`` through ctypes (the GIL is released
    while it sleeps); a deadline in the past returns at once. Without it, ``time.sleep`` of
    the remaining time.
    """
    if _NANOSLEEP is None:
        rest = deadline_s - time.monotonic()
        if rest > 0:
            time.sleep(rest)
        return
    sec = math.floor(deadline_s)
    ts = _Timespec(int(sec), int((deadline_s - sec) * 1e9))
    while _NANOSLEEP(_CLOCK_MONOTONIC, _TIMER_ABSTIME, ctypes.byref(ts), None) == 4:
        pass   # EINTR (a signal): sleep on to the same deadline


def set_timer_slack(ns: int) -> bool:
    """Set the calling thread's timer slack [ns] (Linux default 50 us); True if applied."""
    if _LIBC is None:
        return False
    try:
        return int(_LIBC.prctl(_PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0)) == 0
    except AttributeError:
        return False
