"""Opt-in ``SCHED_FIFO`` for node processes (``CRANE_SCHED_PRIORITY``)."""

from __future__ import annotations

import logging
import os
import sys

__all__ = ['SCHED_PRIORITY_ENV', 'apply_sched_priority']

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
