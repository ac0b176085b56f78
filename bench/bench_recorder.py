"""Benchmark: crane_recorder CPU at 1 kHz on every contract topic; drops.

Starts the recorder and a publisher process (``test/bag_publisher.py``) that publishes every
contract topic at ``--rate`` (setpoint a few times), measures the recorder's CPU time (user +
system from /proc) over the publishing window, stops the recorder with SIGINT and counts what
is in the bag. Prints a Markdown table.

    python bench/bench_recorder.py [--seconds 10] [--rate 1000] [--compression zstd]
                                   [--depth 10 1000]
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
import pickle
import signal
import subprocess
import sys
import tempfile
import time

from _util import load_test_helper

from crane_ros.bag.reader import read_raw
from crane_ros.contract import names

ROOT = Path(__file__).resolve().parent.parent
_rosgraph = load_test_helper('rosgraph')
ros_env, wait_for = _rosgraph.ros_env, _rosgraph.wait_for


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process [s]."""
    with open(f'/proc/{pid}/stat') as f:
        fields = f.read().rsplit(')', 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')


def run(seconds: float, rate: float, compression: str, depth: int, tmp: Path) -> dict:
    env = ros_env(tmp)
    bag = tmp / f'bench_{compression}'
    with open(tmp / 'rec.log', 'wb') as rec_log:
        rec = subprocess.Popen([sys.executable, '-m', 'crane_ros.nodes.recorder_node',
                                '--ros-args', '-p', f'bag_path:={bag}',
                                '-p', f'compression:={compression}'],
                               env=env, stdout=rec_log, stderr=subprocess.STDOUT)
    if not wait_for(lambda: b'recording' in (tmp / 'rec.log').read_bytes(), 30):
        rec.kill()
        raise RuntimeError('recorder did not start: ' + (tmp / 'rec.log').read_text())
    count = int(seconds * rate)
    dump = tmp / 'sent.pickle'
    with open(tmp / 'pub.log', 'wb') as pub_log:
        pub = subprocess.Popen([sys.executable, str(ROOT / 'test' / 'bag_publisher.py'),
                                '--count', str(count), '--rate', str(rate), '--dump', str(dump),
                                '--linger', '0.5', '--depth', str(depth)], env=env,
                               stdout=pub_log, stderr=subprocess.STDOUT)
    wait_for(lambda: b'START' in (tmp / 'pub.log').read_bytes(), 60)
    c0, w0 = cpu_seconds(rec.pid), time.monotonic()
    pc0 = cpu_seconds(pub.pid)
    wait_for(lambda: b'DONE' in (tmp / 'pub.log').read_bytes(), seconds * 5 + 30)
    c1, w1 = cpu_seconds(rec.pid), time.monotonic()
    pc1 = cpu_seconds(pub.pid) if pub.poll() is None else pc0
    pub.wait(30)
    time.sleep(0.5)
    rec.send_signal(signal.SIGINT)
    rec.wait(30)
    with open(dump, 'rb') as f:
        sent = pickle.load(f)
    got: dict[str, int] = {}
    for m in read_raw(bag):
        got[m.topic] = got.get(m.topic, 0) + 1
    sent_n = sum(len(v) for k, v in sent.items() if k != names.TOPIC_SETPOINT)
    got_n = sum(v for k, v in got.items() if k != names.TOPIC_SETPOINT)
    return {
        'compression': compression, 'depth': depth, 'window_s': w1 - w0,
        'msgs_per_s': sent_n / (w1 - w0),
        'cpu_pct': 100 * (c1 - c0) / (w1 - w0), 'pub_cpu_pct': 100 * (pc1 - pc0) / (w1 - w0),
        'sent': sent_n, 'recorded': got_n, 'dropped': sent_n - got_n,
        'bag_mb': sum(p.stat().st_size for p in bag.iterdir()) / 1e6,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--seconds', type=float, default=10.0)
    ap.add_argument('--rate', type=float, default=1000.0)
    ap.add_argument('--compression', nargs='*', default=['zstd'])
    ap.add_argument('--depth', type=int, nargs='*', default=[10],
                    help='publisher history depth(s): 10 = contract, 1000 = QOS_PUBLISH_DEEP')
    args = ap.parse_args()
    rows = []
    for comp in args.compression:
        for depth in args.depth:
            with tempfile.TemporaryDirectory() as d:
                rows.append(run(args.seconds, args.rate, comp, depth, Path(d)))
    print(f'Recorder at {args.rate:.0f} Hz per topic, {len(names.ALL_TOPICS) - 1} topics '
          f'(+ setpoint), {args.seconds:.0f} s (target: <= 15 % of one core, no drops)\n')
    print(f'load average at the end: {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores\n')
    print('| compression | publisher depth | window [s] | msgs/s | recorder CPU [% core] | '
          'publisher CPU [% core] | sent | recorded | dropped | bag [MB] |')
    print('|---|---|---|---|---|---|---|---|---|---|')
    for r in rows:
        print(f"| {r['compression']} | {r['depth']} | {r['window_s']:.1f} | "
              f"{r['msgs_per_s']:.0f} | {r['cpu_pct']:.1f} | {r['pub_cpu_pct']:.1f} | "
              f"{r['sent']} | {r['recorded']} | {r['dropped']} | {r['bag_mb']:.1f} |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
