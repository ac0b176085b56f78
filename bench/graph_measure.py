"""Measurements of a graph run (bench_graph.py): /proc sampling, bag timing, a busy core.

``ProcSampler`` samples CPU time and RSS of the launcher and its children; ``bag_stats``
reads the recorder's log times (receive times) and the plant's stamps; ``busy_core`` runs a
``while True`` loop process at normal priority (the target table's "one core busy" column).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import math
import os
from pathlib import Path
import re
import subprocess
import sys
import threading
import time
from typing import Any

import numpy as np

__all__ = [
    'SKIP_S',
    'ProcSampler',
    'bag_stats',
    'bare_wake',
    'busy_core',
    'launcher_children',
    'machine_load',
    'plant_counters',
    'proc_label',
    'proc_sample',
]

SKIP_S = 1.0           # left out at the start of a window (discovery, JIT of caches, GC)
_TCK = os.sysconf('SC_CLK_TCK')


# ----------------------------------------------------------------------------- /proc

def proc_sample(pid: int) -> tuple[float, float, float] | None:
    """(CPU seconds user + system, RSS [MiB], RssAnon [MiB]) of a process, None if it is gone.

    RSS counts the shared-memory pages of the middleware's transport as they are touched;
    RssAnon (private memory) is what a leak would grow.
    """
    try:
        with open(f'/proc/{pid}/stat') as f:
            fields = f.read().rsplit(')', 1)[1].split()
        rss = anon = math.nan
        with open(f'/proc/{pid}/status') as f:
            for line in f:
                if line.startswith('VmRSS:'):
                    rss = int(line.split()[1]) / 1024
                elif line.startswith('RssAnon:'):
                    anon = int(line.split()[1]) / 1024
    except (OSError, IndexError, ValueError):
        return None
    return (int(fields[11]) + int(fields[12])) / _TCK, rss, anon


def proc_label(pid: int) -> str:
    """Short name of a graph process from its command line (``crane_graph plant controller``)."""
    try:
        argv = Path(f'/proc/{pid}/cmdline').read_bytes().split(b'\0')
    except OSError:
        return str(pid)
    words = [a.decode(errors='replace') for a in argv if a]
    if '--ros-args' in words:
        words = words[:words.index('--ros-args')]
    out = []
    for w in words:
        if w.endswith('python') or re.search(r'python3(\.\d+)?$', w) or w in ('-m', '-c'):
            continue
        out.append(Path(w).name if '/' in w else w)
    return ' '.join(out[:4]) or str(pid)


def launcher_children(pid: int) -> list[int]:
    """Direct children of ``pid`` (all threads' ``children`` lists)."""
    kids: list[int] = []
    try:
        for task in os.listdir(f'/proc/{pid}/task'):
            try:
                text = Path(f'/proc/{pid}/task/{task}/children').read_text()
            except OSError:
                continue
            kids.extend(int(c) for c in text.split())
    except OSError:
        pass
    return sorted(set(kids))


class ProcSampler:
    """Samples CPU time and RSS of a root process and its children every ``period`` s."""

    def __init__(self, roots: Callable[[], Sequence[int]], period: float = 0.5):
        self.roots = roots
        self.period = period
        self.samples: list[tuple[float, dict[int, tuple[float, float]]]] = []
        self.labels: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def start(self) -> ProcSampler:
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)

    def _loop(self) -> None:
        while not self._stop.is_set():
            now = time.time()
            snap = {}
            for pid in self.roots():
                s = proc_sample(pid)
                if s is not None:
                    snap[pid] = s
                    if pid not in self.labels:
                        self.labels[pid] = proc_label(pid)
            self.samples.append((now, snap))
            self._stop.wait(self.period)

    def window(self, t0: float, t1: float) -> dict[str, dict[str, float]]:
        """Per process over [t0, t1] (wall, s): CPU [% core], RSS first/last/max [MiB]."""
        inside = [(t, s) for t, s in self.samples if t0 <= t <= t1]
        if len(inside) < 2:
            inside = self.samples[-2:] if len(self.samples) >= 2 else []
        out: dict[str, dict[str, float]] = {}
        if len(inside) < 2:
            return out
        (ta, sa), (tb, sb) = inside[0], inside[-1]
        for pid in sorted(set(sa) & set(sb)):
            rss = [s[pid][1] for _, s in inside if pid in s]
            anon = [s[pid][2] for _, s in inside if pid in s]
            label = self.labels.get(pid, str(pid))
            out[f'{label} [{pid}]'] = {
                'cpu_pct': 100.0 * (sb[pid][0] - sa[pid][0]) / (tb - ta),
                'rss_first': rss[0], 'rss_last': rss[-1], 'rss_max': max(rss),
                'anon_first': anon[0], 'anon_last': anon[-1], 'seconds': tb - ta}
        return out


def machine_load() -> tuple[float, float, float]:
    """The 1, 5 and 15 min load averages."""
    return os.getloadavg()


def bare_wake(seconds: float = 5.0, work_s: float = 3e-4) -> dict[str, float]:
    """Wake-up lateness of a bare Python thread sleeping to 1 ms absolute deadlines.

    No ROS: the plant step thread's own sleep (``crane_ros.nodes.sched.sleep_until``, timer
    slack 1 us) with ``work_s`` of busy work per period. Beside the graph's period it tells
    the machine's timer tail (a VM's idle vCPU wakes late in some hours) from the graph's.

    Returns
    -------
    dict
        ``p50_ms``, ``p99_ms``, ``max_ms`` of (wake time - deadline).
    """
    from crane_ros.nodes.sched import set_timer_slack, sleep_until

    late: list[float] = []

    def run() -> None:
        set_timer_slack(1000)
        t0 = time.monotonic() + 0.01
        for k in range(int(seconds * 1000)):
            deadline = t0 + k * 1e-3
            sleep_until(deadline)
            late.append(time.monotonic() - deadline)
            end = time.monotonic() + work_s
            while time.monotonic() < end:
                pass

    thread = threading.Thread(target=run, name='bare_wake')
    thread.start()
    thread.join()
    arr = np.asarray(late) * 1e3
    return {'p50_ms': float(np.percentile(arr, 50)), 'p99_ms': float(np.percentile(arr, 99)),
            'max_ms': float(arr.max())}


# ----------------------------------------------------------------------------- bags

def bag_stats(bag: Path, *, skip_s: float = SKIP_S) -> dict[str, Any]:
    """Timing of a recorded run: rate, periods, gaps, latency, late/missed commands.

    All times are the recorder's receive times (log time), stamps the plant's step times.
    The first ``skip_s`` seconds of graph time are left out.
    """
    from crane_ros.bag.reader import read_bag
    from crane_ros.contract import names
    from crane_ros.metrics import command_timing

    data = read_bag(bag, [names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND])
    js = data[names.TOPIC_JOINT_STATES]
    cmd = data[names.TOPIC_EFFORT_COMMAND]
    if len(js) < 10:
        raise RuntimeError(f'{bag}: only {len(js)} states recorded')
    st, lt = js.stamp.astype(np.int64), js.log_time.astype(np.int64)
    keep = st >= st[0] + int(skip_s * 1e9)
    st, lt = st[keep], lt[keep]
    span = (lt[-1] - lt[0]) * 1e-9
    steps = (st[-1] - st[0]) // 1_000_000
    period = np.diff(lt) * 1e-6
    gaps = np.diff(st) // 1_000_000 - 1
    cs, cl = cmd.stamp.astype(np.int64), cmd.log_time.astype(np.int64)
    ck = (cs >= st[0]) & (cs <= st[-1])
    cs, cl = cs[ck], cl[ck]
    timing = command_timing(st, lt, cs, cl)
    # latency: first command per stamp minus its state's log time
    order = np.lexsort((cl, cs))
    ucs, first = np.unique(cs[order], return_index=True)
    ucl = cl[order][first]
    pos = np.searchsorted(st, ucs)
    ok = (pos < len(st)) & (st[np.clip(pos, 0, len(st) - 1)] == ucs)
    lat = (ucl[ok] - lt[pos[ok]]) * 1e-6
    return {
        'states': len(st), 'steps': int(steps), 'wall_s': float(span),
        'rate_hz': float((len(st) - 1) / span), 'graph_rate_hz': float(steps / span),
        'period_p50_ms': float(np.percentile(period, 50)),
        'period_p99_ms': float(np.percentile(period, 99)),
        'period_max_ms': float(period.max()),
        'stamp_gaps': int((gaps > 0).sum()), 'steps_skipped': int(gaps[gaps > 0].sum()),
        'latency_p50_ms': float(np.percentile(lat, 50)) if lat.size else math.nan,
        'latency_p99_ms': float(np.percentile(lat, 99)) if lat.size else math.nan,
        'latency_max_ms': float(lat.max()) if lat.size else math.nan,
        'late': timing.late, 'missed': timing.missed, 'judged': timing.states - 1,
        'late_pct': 100.0 * timing.late / max(timing.states - 1, 1),
        'missed_pct': 100.0 * timing.missed / max(timing.states - 1, 1),
        'window': (lt[0] * 1e-9, lt[-1] * 1e-9),
    }


def plant_counters(run_dir: Path) -> dict[str, int]:
    out: dict[str, int] = {}
    for log in (run_dir / 'logs').glob('*.log'):
        m = re.search(r'\[crane_plant\] (.*)', log.read_text(errors='replace'))
        if m:
            for key, val in re.findall(r'(\w+)=(\d+)', m.group(1)):
                out[key] = int(val)
    return out



# ----------------------------------------------------------------------------- load

@contextlib.contextmanager
def busy_core(n: int = 1) -> Iterator[list[int]]:
    """Run ``n`` ``while True: pass`` processes at normal priority while the block runs."""
    procs = [subprocess.Popen([sys.executable, '-c', 'while True: pass'],
                              stdin=subprocess.DEVNULL) for _ in range(n)]
    try:
        time.sleep(0.5)   # scheduled and spinning before the measurement starts
        yield [p.pid for p in procs]
    finally:
        for p in procs:
            p.kill()
        for p in procs:
            p.wait()
