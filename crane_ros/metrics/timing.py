"""Command timing from the log times: late and missed commands, states lost in the recorder."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

__all__ = ['CommandTiming', 'command_timing', 'missing_samples']


@dataclasses.dataclass(frozen=True)
class CommandTiming:
    """Commands versus states: ``late`` answered after the next state, ``missed`` never."""

    states: int
    commands: int
    answered: int
    late: int
    missed: int
    max_latency_ms: float
    p99_latency_ms: float


def command_timing(state_stamp: np.ndarray, state_log: np.ndarray, cmd_stamp: np.ndarray,
                   cmd_log: np.ndarray) -> CommandTiming:
    """Count late and missed commands.

    A command answers state k if it carries k's stamp. It is late if its log time is after the
    log time of state k+1; state k is missed if no command answers it. The last state is not
    judged (the run ended before its answer could be due).
    """
    ss = np.asarray(state_stamp, dtype=np.int64)
    sl = np.asarray(state_log, dtype=np.int64)
    cs = np.asarray(cmd_stamp, dtype=np.int64)
    cl = np.asarray(cmd_log, dtype=np.int64)
    n = len(ss)
    if n < 2:
        return CommandTiming(n, len(cs), 0, 0, 0, math.nan, math.nan)
    order = np.argsort(ss, kind='stable')
    ss, sl = ss[order], sl[order]
    _, first = np.unique(ss, return_index=True)
    ss, sl = ss[first], sl[first]
    judged_stamp, judged_log, next_log = ss[:-1], sl[:-1], sl[1:]
    # first command for each stamp (in log order)
    corder = np.lexsort((cl, cs))
    cs_s, cl_s = cs[corder], cl[corder]
    ucs, cfirst = np.unique(cs_s, return_index=True)
    ucl = cl_s[cfirst]
    pos = np.searchsorted(ucs, judged_stamp)
    pos_c = np.clip(pos, 0, max(len(ucs) - 1, 0))
    found = (pos < len(ucs)) & (ucs[pos_c] == judged_stamp) if len(ucs) else \
        np.zeros(len(judged_stamp), bool)
    ans_log = np.where(found, ucl[pos_c] if len(ucs) else 0, 0)
    late = found & (ans_log > next_log)
    lat = (ans_log[found] - judged_log[found]) * 1e-6
    return CommandTiming(
        states=n, commands=len(cs), answered=int(found.sum()), late=int(late.sum()),
        missed=int((~found).sum()),
        max_latency_ms=float(lat.max()) if lat.size else math.nan,
        p99_latency_ms=float(np.percentile(lat, 99)) if lat.size else math.nan)


def missing_samples(stamp: np.ndarray, period_ns: int = 1_000_000) -> tuple[int, int]:
    """Samples missing from a stream stamped every ``period_ns``: ``(missing, gaps)``.

    The plant stamps consecutive states exactly one period apart in both time modes, so a jump
    of ``n`` periods between neighbours in stamp order is ``n - 1`` lost states (a lagging
    recorder); duplicates count nothing.

    Parameters
    ----------
    stamp
        Header stamps [ns], any order.
    period_ns
        Nominal spacing [ns].
    """
    st = np.unique(np.asarray(stamp, dtype=np.int64))
    if st.size < 2:
        return 0, 0
    steps = np.rint(np.diff(st) / period_ns).astype(np.int64)
    jumps = steps[steps > 1]
    return int((jumps - 1).sum()), int(jumps.size)
