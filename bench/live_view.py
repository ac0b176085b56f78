#!/usr/bin/env python3
"""What the live view costs the loop: ``crane-sil up`` watched by 0, 1, 3 and a stalled client.

Starts one real-time ``crane-sil up`` (live view on a free port, recording) and, in that one
run, phases of ``--phase`` seconds each: no client, one client, three clients, no client
again, one client SIGSTOPped for 5 s (the window measured is the 5 s it is stopped), then
``--stall`` seconds with one client stopped the whole time while the RSS of the graph's
process is sampled every 5 s. A client is a process of its own speaking the Foxglove protocol
(``websockets``): it subscribes to every channel and reads as fast as it can. Afterwards the
bag gives, per phase window (wall time): the loop's rate and period p99 (from the states' log
times, taken at publish by the local tap), and the late commands (a command logged after the
next state, :func:`crane_ros.metrics.command_timing`). Prints Markdown tables.

    python bench/live_view.py [--phase 20] [--stall 120] [--json FILE]
    python bench/live_view.py --client ws://127.0.0.1:PORT     # (one client, used inside)
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from typing import Any

from _util import table
from graph_measure import launcher_children, proc_sample
import numpy as np

__all__ = ['main', 'run_client', 'window_stats']


def run_client(url: str) -> int:
    """One client: subscribe to every advertised channel, read until killed."""
    from websockets.sync.client import connect

    with connect(url, subprotocols=['foxglove.sdk.v1'], max_size=None) as ws:
        next_id = 1
        while True:
            frame = ws.recv()
            if isinstance(frame, str):
                msg = json.loads(frame)
                if msg.get('op') == 'advertise':
                    subs = []
                    for ch in msg['channels']:
                        subs.append({'id': next_id, 'channelId': ch['id']})
                        next_id += 1
                    ws.send(json.dumps({'op': 'subscribe', 'subscriptions': subs}))


def window_stats(bag: Path, windows: dict[str, tuple[int, int]]) -> list[dict[str, Any]]:
    """Rate, period p99 and late commands of each ``(start, end)`` wall-time window [ns]."""
    from crane_ros.bag.reader import read_bag
    from crane_ros.contract import names
    from crane_ros.metrics import command_timing

    data = read_bag(bag, [names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND])
    js, cmd = data[names.TOPIC_JOINT_STATES], data[names.TOPIC_EFFORT_COMMAND]
    st, lt = js.stamp.astype(np.int64), js.log_time.astype(np.int64)
    cs, cl = cmd.stamp.astype(np.int64), cmd.log_time.astype(np.int64)
    out = []
    for name, (a, b) in windows.items():
        k = (lt >= a) & (lt < b)
        if k.sum() < 10:
            out.append({'phase': name, 'states': int(k.sum())})
            continue
        s, t = st[k], lt[k]
        ck = (cs >= s[0]) & (cs <= s[-1])
        timing = command_timing(s, t, cs[ck], cl[ck])
        period = np.diff(t) * 1e-6
        out.append({'phase': name, 'states': int(k.sum()),
                    'rate_hz': (len(t) - 1) / ((t[-1] - t[0]) * 1e-9),
                    'period_p99_ms': float(np.percentile(period, 99)),
                    'period_max_ms': float(period.max()),
                    'late': timing.late, 'missed': timing.missed,
                    'late_pct': 100.0 * timing.late / max(timing.states - 1, 1)})
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return int(s.getsockname()[1])


def _graph_pid(launcher: int) -> int | None:
    for pid in launcher_children(launcher):
        try:
            if b'crane_graph' in Path(f'/proc/{pid}/cmdline').read_bytes():
                return pid
        except OSError:
            continue
    return None


class _Run:
    """The ``crane-sil up`` under test and its clients."""

    def __init__(self, out: Path, port: int, live: bool = True):
        self.url = f'ws://127.0.0.1:{port}'
        out.mkdir(parents=True, exist_ok=True)
        self.log = open(out / 'up.log', 'w')   # noqa: SIM115 (closed by stop())
        live_args = ['--live-port', str(port)] if live else ['--no-live']
        self.proc = subprocess.Popen(
            [sys.executable, '-m', 'crane_ros.cli.main', 'up', '--out', str(out), *live_args,
             '--progress', 'plain'],
            stdout=self.log, stderr=subprocess.STDOUT)
        self.clients: list[subprocess.Popen[bytes]] = []

    def wait_running(self, timeout: float = 180.0) -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            text = Path(self.log.name).read_text()
            if re.search(r'progress: t=\s*[1-9]', text):
                return
            if self.proc.poll() is not None:
                raise SystemExit(f'crane-sil up ended:\n{text[-2000:]}')
            time.sleep(0.5)
        raise SystemExit('crane-sil up did not start')

    def client(self) -> subprocess.Popen[bytes]:
        c = subprocess.Popen([sys.executable, __file__, '--client', self.url])
        self.clients.append(c)
        return c

    def drop_clients(self) -> None:
        for c in self.clients:
            c.send_signal(signal.SIGCONT)
            c.kill()
            c.wait()
        self.clients = []

    def stop(self) -> Path:
        self.drop_clients()
        self.proc.send_signal(signal.SIGINT)
        self.proc.wait(timeout=60)
        self.log.close()
        return next(p for p in Path(self.log.name).parent.iterdir() if p.is_dir()) / 'bag'



def _phases(run: _Run, phase: float, stall: float
            ) -> tuple[dict[str, tuple[int, int]], list[tuple[float, float, float]]]:
    windows: dict[str, tuple[int, int]] = {}

    def window(name: str, seconds: float) -> None:
        t0 = time.time_ns()
        time.sleep(seconds)
        windows[name] = (t0, time.time_ns())

    window('0 clients', phase)
    run.client()
    time.sleep(2.0)                      # connected, subscribed
    window('1 client', phase)
    run.client()
    run.client()
    time.sleep(2.0)
    window('3 clients', phase)
    run.drop_clients()
    time.sleep(1.0)
    window('0 clients (again)', phase)
    c = run.client()
    time.sleep(3.0)
    c.send_signal(signal.SIGSTOP)
    window('1 client SIGSTOPped 5 s', 5.0)
    c.send_signal(signal.SIGCONT)
    window('after SIGCONT', 5.0)
    run.drop_clients()
    rss: list[tuple[float, float, float]] = []
    c = run.client()
    time.sleep(3.0)
    c.send_signal(signal.SIGSTOP)
    pid = _graph_pid(run.proc.pid)
    t0 = time.monotonic()
    start = time.time_ns()
    while time.monotonic() - t0 < stall:
        sample = proc_sample(pid) if pid is not None else None
        if sample is not None:
            rss.append((time.monotonic() - t0, sample[1], sample[2]))
        time.sleep(5.0)
    windows[f'1 client stopped {stall:g} s'] = (start, time.time_ns())
    return windows, rss


def main(argv: list[str] | None = None) -> int:
    """Run the phases, print the tables."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--client', metavar='URL', help=argparse.SUPPRESS)
    ap.add_argument('--phase', type=float, default=20.0, help='seconds per phase')
    ap.add_argument('--stall', type=float, default=120.0,
                    help='seconds with a stopped client while the RSS is sampled')
    ap.add_argument('--json', type=Path, help='also write the figures here')
    ap.add_argument('--baseline', action=argparse.BooleanOptionalAction, default=True,
                    help='first one phase of a "crane-sil up --no-live" (no live node at all)')
    args = ap.parse_args(argv)
    if args.client:
        try:
            return run_client(args.client)
        except Exception:
            return 0
    out = Path(tempfile.mkdtemp(prefix='live_view_'))
    os.environ.pop('ROS_DOMAIN_ID', None)
    stats = []
    try:
        if args.baseline:
            base = _Run(out / 'baseline', _free_port(), live=False)
            try:
                base.wait_running()
                t0 = time.time_ns()
                time.sleep(args.phase)
                window = {'no live node (--no-live, another run)': (t0, time.time_ns())}
            finally:
                bag = base.stop()
            stats += window_stats(bag, window)
        run = _Run(out / 'live', _free_port())
        try:
            run.wait_running()
            windows, rss = _phases(run, args.phase, args.stall)
        finally:
            bag = run.stop()
        stats += window_stats(bag, windows)
    finally:
        shutil.rmtree(out, ignore_errors=True)
    rows = [f"| {s['phase']} | {s['states']} | {s.get('rate_hz', float('nan')):.1f} | "
            f"{s.get('period_p99_ms', float('nan')):.2f} | "
            f"{s.get('period_max_ms', float('nan')):.1f} | {s.get('late', 0)} "
            f"({s.get('late_pct', float('nan')):.2f} %) | {s.get('missed', 0)} |"
            for s in stats]
    print(table(['phase', 'states', 'rate [Hz]', 'period p99 [ms]', 'period max [ms]',
                 'late commands', 'missed'], rows))
    if rss:
        for name, i in (('RSS', 1), ('RssAnon', 2)):
            first, last = rss[0][i], rss[-1][i]
            print(f'\n{name} of the graph process with one client stopped: {first:.1f} MiB at '
                  f'{rss[0][0]:.0f} s, {last:.1f} MiB at {rss[-1][0]:.0f} s, max '
                  f'{max(r[i] for r in rss):.1f} MiB ({100 * (last - first) / first:+.2f} %)')
        print('samples (s: RSS / RssAnon MiB): ' + ', '.join(
            f'{t:.0f}: {r:.1f} / {a:.1f}' for t, r, a in rss))
    print(f'load average at the end: {os.getloadavg()[0]:.1f} (1 min)')
    if args.json:
        args.json.write_text(json.dumps({'phases': stats, 'rss': rss}, indent=2))
    return 0


if __name__ == '__main__':
    sys.exit(main())
