"""The tuner's rate: which states it answers and which lambda1 applies at a step (no rclpy).

With ``decimation`` N the fuzzy tuner answers only the states whose step index
``stamp // 1 ms`` is a multiple of N (a *tick*); N = 1 is every state (1 kHz). In lock-step
the controller applies, at step k, the lambda1 of the latest tick at least one tick old
(DESIGN.md section 5): the tick ``(k // N - 1) * N``. For N = 1 that is the state k-1 (the
contract's rule); for N > 1 the tuner has N steps to answer a tick before any command waits
for it, so it stays off the critical path. Both nodes use these two functions, so they agree
on every step.
"""

from __future__ import annotations

__all__ = ['DT_NS', 'is_tick', 'lambda1_tick']

#: Plant step [ns] (DESIGN.md section 2).
DT_NS = 1_000_000


def is_tick(stamp_ns: int, decimation: int) -> bool:
    """True when the tuner answers the state stamped ``stamp_ns``."""
    return (int(stamp_ns) // DT_NS) % int(decimation) == 0


def lambda1_tick(stamp_ns: int, decimation: int) -> int | None:
    """Stamp of the tick whose lambda1 applies to the state stamped ``stamp_ns``.

    The latest tick at least one tick (``decimation`` steps) old; None while there is none
    (the first ``decimation`` steps: nominal gains).

    Examples
    --------
    >>> lambda1_tick(5_000_000, 1)
    4000000
    >>> [lambda1_tick(k * 1_000_000, 10) for k in (9, 10, 19, 20, 25)]
    [None, 0, 0, 10000000, 10000000]
    """
    n = int(decimation)
    k = int(stamp_ns) // DT_NS
    tick = (k // n - 1) * n
    if tick < 0:
        return None
    return int(stamp_ns) - (k - tick) * DT_NS
