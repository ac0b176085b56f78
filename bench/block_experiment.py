"""Does a SIGSTOPped subscriber block a 1 kHz reliable publisher?

Starts a publisher (this process: 1 kHz, KEEP_LAST 1000, RELIABLE, pre-serialised
JointState bytes) and a subscriber process (plain rclpy, default QoS), waits until they match,
publishes for ``--before`` s, SIGSTOPs the subscriber for ``--stop`` s, SIGCONTs it and
publishes ``--after`` s more. Prints the max and p99 of ``publish()`` durations and the max
period in each phase, and how many of the wanted ticks the publisher made during the stop.

Run with and without a Fast DDS profile to compare::

    python bench/block_experiment.py
    ROS_AUTOMATIC_DISCOVERY_RANGE=SYSTEM_DEFAULT \
    FASTRTPS_DEFAULT_PROFILES_FILE=config/fastdds_localhost_udp.xml \
    python bench/block_experiment.py
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

SUB = r"""
import rclpy, sys, time
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
rclpy.init()
n = rclpy.create_node('block_sub')
SLOW = sys.argv[1] == 'slow'
def work(_m):
    if SLOW:
        t = time.perf_counter() + 1e-3
        while time.perf_counter() < t:
            pass
for t in sys.argv[2:]:
    n.create_subscription(JointState, t, work, QoSProfile(depth=10))
print('ready', flush=True)
rclpy.spin(n)
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--before', type=float, default=1.0)
    ap.add_argument('--stop', type=float, default=3.0)
    ap.add_argument('--after', type=float, default=2.0)
    ap.add_argument('--topics', type=int, default=3)
    ap.add_argument('--depth', type=int, default=1000)
    ap.add_argument('--slow', action='store_true',
                    help='the subscriber works 1 ms per message (too slow to keep up)')
    a = ap.parse_args()

    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    topics = [f'/blk/t{i}' for i in range(a.topics)]
    sub = subprocess.Popen([sys.executable, '-c', SUB, 'slow' if a.slow else 'fast', *topics],
                           stdout=subprocess.PIPE, text=True)
    rclpy.init()
    node = rclpy.create_node('block_pub')
    qos = QoSProfile(depth=a.depth, reliability=ReliabilityPolicy.RELIABLE)
    pubs = [node.create_publisher(JointState, t, qos) for t in topics]
    msg = JointState()
    msg.name = ['a', 'b', 'c']
    msg.position = [1.0, 2.0, 3.0]
    msg.velocity = [1.0, 2.0, 3.0]
    msg.effort = [1.0, 2.0, 3.0]
    data = serialize_message(msg)
    assert sub.stdout is not None
    sub.stdout.readline()
    t_end = time.monotonic() + 10
    while any(p.get_subscription_count() < 1 for p in pubs) and time.monotonic() < t_end:
        time.sleep(0.01)

    phases = [('before', a.before), ('stopped', a.stop), ('after', a.after)]
    try:
        for name, length in phases:
            if name == 'stopped':
                os.kill(sub.pid, signal.SIGSTOP)
            elif name == 'after':
                os.kill(sub.pid, signal.SIGCONT)
            durs: list[float] = []
            periods: list[float] = []
            t0 = time.monotonic()
            nxt = t0
            last = t0
            ticks = 0
            cpu0 = time.process_time()
            while (now := time.monotonic()) < t0 + length:
                if now < nxt:
                    time.sleep(max(0.0, nxt - now - 2e-4))
                    continue
                nxt += 1e-3
                for p in pubs:
                    s = time.perf_counter()
                    p.publish(data)
                    durs.append(time.perf_counter() - s)
                periods.append(now - last)
                last = now
                ticks += 1
            cpu = (time.process_time() - cpu0) / max(ticks, 1) * 1e6
            durs.sort()
            periods.sort()
            print(f'{name:8s}: ticks {ticks}/{round(length * 1000)}  publish max '
                  f'{durs[-1] * 1e3:7.2f} ms  p99 {durs[int(0.99 * len(durs))] * 1e3:6.3f} ms'
                  f'  period max {periods[-1] * 1e3:7.2f} ms  publishes > 50 ms: '
                  f'{sum(d > 0.05 for d in durs)}  CPU/tick {cpu:5.0f} us', flush=True)
    finally:
        os.kill(sub.pid, signal.SIGCONT)
        sub.terminate()
        sub.wait(5)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    main()
