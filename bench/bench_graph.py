#!/usr/bin/env python3
"""Benchmark of the whole node graph (issue 7): real-time and lock-step, recording on.

Real time: ``crane-sil run SCENARIO --mode realtime`` for ``--realtime-seconds`` of graph time;
from the bag (log time = receive time in the recorder, stamps = plant step times): achieved
rate, period p50/p99/max, stamp gaps (skipped plant steps), state-to-command latency p50/p99,
late/missed commands (:func:`crane_ros.metrics.command_timing`) and the plant's own late
counter; from ``/proc`` (sampled every 0.5 s): CPU [% of one core] and RSS per process of the
launcher and its children, over the window of recorded states.

Lock-step, in the same invocation and one after the other (the same load):

* the full graph with recording (``crane-sil run --mode lockstep``);
* (a) a bare rclpy echo graph with the same process layout, topics, types, QoS,
  ``use_sim_time`` and the real ``crane_recorder``, but no maths (constant messages; the
  echo controller waits for lambda1 k-1 like the real one);
* (b) the same plant + controller (+ fuzzy tuner) loop in pure Python without ROS
  (:func:`crane_ros.simulate.simulate`).

Steps/s of both graphs come from the bags (states over the log-time span, the first second
left out). Prints Markdown tables.

    python bench/bench_graph.py [--realtime-seconds 60] [--lockstep-seconds 20]
                                [--skip-realtime] [--skip-lockstep] [--json FILE]
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
import json
import math
import os
from pathlib import Path
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

from _util import isolated_env, table
import numpy as np

ROOT = Path(__file__).resolve().parent.parent

__all__ = [
    'ProcSampler',
    'bag_stats',
    'launcher_children',
    'lockstep_table',
    'main',
    'proc_sample',
    'pure_loop',
    'realtime_table',
    'run_echo',
    'run_graph',
]

TARGETS = {
    'rate_hz': 999.0, 'period_p99_ms': 1.1, 'late_pct': 0.1, 'cpu_cores': 1.2,
    'lockstep_steps_s': 2000.0, 'lockstep_vs_echo': 0.75,
}
SCHED_ENV = 'CRANE_SCHED_PRIORITY'   # = crane_ros.nodes.sched.SCHED_PRIORITY_ENV
_SKIP_S = 1.0          # left out at the start of a window (discovery, JIT of caches, GC)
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


# ----------------------------------------------------------------------------- bags

def bag_stats(bag: Path, *, skip_s: float = _SKIP_S) -> dict[str, Any]:
    """Timing of a recorded run: rate, periods, gaps, latency, late/missed commands.

    All times are the recorder's receive times (log time), stamps the plant's step times.
    The first ``skip_s`` seconds of graph time are left out.
    """
    from crane_ros import names
    from crane_ros.bag.reader import load_bag
    from crane_ros.metrics import command_timing

    data = load_bag(bag, [names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND])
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


def _plant_counters(run_dir: Path) -> dict[str, int]:
    out: dict[str, int] = {}
    for log in (run_dir / 'logs').glob('*.log'):
        m = re.search(r'\[crane_plant\] (.*)', log.read_text(errors='replace'))
        if m:
            for key, val in re.findall(r'(\w+)=(\d+)', m.group(1)):
                out[key] = int(val)
    return out


# ----------------------------------------------------------------------------- full graph

def run_graph(mode: str, seconds: float, tmp: Path, scenario: str = 'paper_5_1_step',
              layout: str | None = None, extra: Sequence[str] = (),
              priority: int = 0, env_extra: dict[str, str] | None = None) -> dict[str, Any]:
    """One ``crane-sil run`` (recording on, no analysis) with /proc sampling; bag statistics.

    ``env_extra`` is added to the launcher's environment (e.g. ``PYTHONPATH`` of another code
    version, ``CRANE_LOCAL_DELIVERY=0``).
    """
    tmp.mkdir(parents=True, exist_ok=True)
    out_dir = tmp / f'graph_{mode}'
    argv = [str(Path(sys.executable).parent / 'crane-sil'), 'run', scenario, '--mode', mode,
            '--duration', str(seconds), '--no-analysis', '--out', str(out_dir),
            '--progress', 'plain', *extra]
    if layout:
        argv += ['--layout', layout]
    env = {k: v for k, v in os.environ.items() if k != 'ROS_DOMAIN_ID'}
    if priority:
        env[SCHED_ENV] = str(priority)
    env.update(env_extra or {})
    log = open(tmp / f'graph_{mode}.log', 'wb')  # noqa: SIM115  (closed after the run)
    t_start = time.time()
    proc = subprocess.Popen(argv, env=env, stdout=log, stderr=subprocess.STDOUT)
    sampler = ProcSampler(lambda: [proc.pid, *launcher_children(proc.pid)]).start()
    try:
        code = proc.wait(timeout=seconds * 20 + 180)
    except subprocess.TimeoutExpired:
        proc.send_signal(signal.SIGINT)
        code = proc.wait(timeout=30)
    finally:
        sampler.stop()
        log.close()
    runs = sorted(out_dir.glob('*/'))
    if not runs or not (runs[-1] / 'bag' / 'metadata.yaml').is_file():
        raise RuntimeError(f'crane-sil run failed ({code}): '
                           + (tmp / f'graph_{mode}.log').read_text(errors='replace')[-2000:])
    stats = bag_stats(runs[-1] / 'bag')
    stats['exit_code'] = code
    stats['procs'] = sampler.window(*stats['window'])
    stats['plant'] = _plant_counters(runs[-1])
    stats['run_dir'] = str(runs[-1])
    stats['total_wall_s'] = time.time() - t_start
    return stats


# ----------------------------------------------------------------------------- echo graph

def _echo_nodes(keys: Sequence[str], steps: int) -> list:
    """Echo node classes: same topics, types and QoS as the real nodes, no maths."""
    from geometry_msgs.msg import PointStamped, Vector3Stamped
    from rclpy.clock import Clock, ClockType
    from rclpy.node import Node
    from rosgraph_msgs.msg import Clock as ClockMsg
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from crane_ros import names
    from crane_ros.nodes.messages import make_joint_state, ns_to_stamp, stamp_to_ns
    from crane_ros.nodes.qos import QOS_DEFAULT

    class EchoPlant(Node):
        sched_boost = 1   # like the real plant

        def __init__(self) -> None:
            super().__init__('echo_plant')
            self.k = 0
            self.exit_code = None
            self.pub_clock = self.create_publisher(ClockMsg, names.TOPIC_CLOCK, QOS_DEFAULT)
            self.pub_joint = self.create_publisher(JointState, names.TOPIC_JOINT_STATES,
                                                   QOS_DEFAULT)
            self.pub_swing = self.create_publisher(JointState, names.TOPIC_SWING_STATES,
                                                   QOS_DEFAULT)
            self.pub_payload = self.create_publisher(PointStamped, names.TOPIC_PAYLOAD,
                                                     QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_EFFORT_COMMAND, self._on_cmd,
                                     QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_DISTURBANCE, lambda m: None,
                                     QOS_DEFAULT)
            self._gate_since: float | None = None
            self._started = False
            self._last = time.monotonic()
            self.create_timer(0.01, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

        def _ready(self) -> bool:
            return (self.pub_joint.get_subscription_count() >= 4      # ctl, tuner, rec, mon
                    and self.pub_swing.get_subscription_count() >= 2
                    and self.count_publishers(names.TOPIC_LAMBDA1) >= 1
                    and self.count_subscribers(names.TOPIC_LAMBDA1) >= 2
                    and self.count_subscribers(names.TOPIC_REFERENCE) >= 2)

        def _on_timer(self) -> None:
            if not self._started:
                self._polls = getattr(self, '_polls', 0) + 1
                if self._polls % 200 == 0:
                    print('echo gate:', self.pub_joint.get_subscription_count(),
                          self.pub_swing.get_subscription_count(),
                          self.count_publishers(names.TOPIC_LAMBDA1),
                          self.count_subscribers(names.TOPIC_LAMBDA1),
                          self.count_subscribers(names.TOPIC_REFERENCE), flush=True)
                if self._ready():
                    self._gate_since = self._gate_since or time.monotonic()
                    if time.monotonic() - self._gate_since > 1.0:
                        self._started = True
                        print('ECHO START', flush=True)
                        self._publish()
                return
            if time.monotonic() - self._last > 1.0:   # a lost message: go on
                self._publish()

        def _publish(self) -> None:
            self._last = time.monotonic()
            stamp = self.k * 1_000_000
            c = ClockMsg()
            c.clock = ns_to_stamp(stamp)
            self.pub_clock.publish(c)
            self.pub_joint.publish(make_joint_state(stamp, names.ACTUATED_JOINTS,
                                                    (1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                                                    (4.0, 5.0, 6.0)))
            self.pub_swing.publish(make_joint_state(stamp, names.SWING_JOINTS,
                                                    (0.01, 0.02, 0.0), (0.0, 0.0, 0.0)))
            pt = PointStamped()
            pt.header.stamp = ns_to_stamp(stamp)
            pt.header.frame_id = 'crane'
            pt.point.x, pt.point.y, pt.point.z = 1.0, 2.0, 10.0
            self.pub_payload.publish(pt)

        def _on_cmd(self, msg: JointState) -> None:
            if self._started and stamp_to_ns(msg.header.stamp) == self.k * 1_000_000:
                self.k += 1
                if self.k >= steps:
                    print(f'ECHO DONE {self.k}', flush=True)
                    self.exit_code = 0
                    return
                self._publish()

    class EchoController(Node):
        def __init__(self) -> None:
            super().__init__('echo_controller')
            self.exit_code = None
            self.pub_cmd = self.create_publisher(JointState, names.TOPIC_EFFORT_COMMAND,
                                                 QOS_DEFAULT)
            self.pub_ref = self.create_publisher(JointState, names.TOPIC_REFERENCE,
                                                 QOS_DEFAULT)
            self.pub_surf = self.create_publisher(Float64MultiArray, names.TOPIC_SURFACES,
                                                  QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_JOINT_STATES,
                                     lambda m: self._half(m, 0), QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_SWING_STATES,
                                     lambda m: self._half(m, 1), QOS_DEFAULT)
            self.create_subscription(Vector3Stamped, names.TOPIC_LAMBDA1, self._on_lam,
                                     QOS_DEFAULT)
            self._halves: dict[int, list] = {}
            self._lam_seen = -1
            self._last = -1
            self._waiting: tuple[int, float] | None = None
            self.create_timer(0.005, self._on_timer, clock=Clock(clock_type=ClockType.STEADY_TIME))

        def _half(self, msg: JointState, side: int) -> None:
            stamp = stamp_to_ns(msg.header.stamp)
            entry = self._halves.setdefault(stamp, [None, None])
            entry[side] = (list(msg.position), list(msg.velocity))
            if entry[0] is not None and entry[1] is not None:
                self._halves.clear()
                if self._last < 0 or self._lam_seen >= self._last:
                    self._answer(stamp)
                else:
                    self._waiting = (stamp, time.monotonic())

        def _on_lam(self, msg: Vector3Stamped) -> None:
            self._lam_seen = max(self._lam_seen, stamp_to_ns(msg.header.stamp))
            if self._waiting is not None and self._lam_seen >= self._last:
                stamp, _ = self._waiting
                self._waiting = None
                self._answer(stamp)

        def _on_timer(self) -> None:
            if self._waiting is not None and time.monotonic() - self._waiting[1] > 1.0:
                stamp, _ = self._waiting
                self._waiting = None
                self._answer(stamp)

        def _answer(self, stamp: int) -> None:
            self._last = stamp
            self.pub_ref.publish(make_joint_state(stamp, names.ACTUATED_JOINTS,
                                                  (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
            self.pub_cmd.publish(make_joint_state(stamp, names.ACTUATED_JOINTS,
                                                  effort=(1.0, 2.0, 3.0)))
            msg = Float64MultiArray()
            msg.layout.dim = [MultiArrayDimension(label='surface', size=3, stride=9),
                              MultiArrayDimension(label='axis', size=3, stride=3)]
            msg.data = [0.0] * 9
            self.pub_surf.publish(msg)

    class EchoTuner(Node):
        def __init__(self) -> None:
            super().__init__('echo_tuner')
            self.exit_code = None
            self.pub = self.create_publisher(Vector3Stamped, names.TOPIC_LAMBDA1, QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_JOINT_STATES,
                                     lambda m: self._in(m, 0), QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_REFERENCE,
                                     lambda m: self._in(m, 1), QOS_DEFAULT)
            self._seen: dict[int, int] = {}

        def _in(self, msg: JointState, side: int) -> None:
            stamp = stamp_to_ns(msg.header.stamp)
            _ = (list(msg.position), list(msg.velocity))
            if self._seen.pop(stamp, None) is not None:
                self._seen.clear()
                out = Vector3Stamped()
                out.header.stamp = msg.header.stamp
                out.vector.x, out.vector.y, out.vector.z = 10.0, 10.0, 10.0
                self.pub.publish(out)
            else:
                self._seen[stamp] = side

    class EchoMonitor(Node):
        """Like the launcher's monitor: raw subscriptions, stamp read from the bytes."""

        def __init__(self) -> None:
            super().__init__('echo_monitor')
            from crane_ros.launcher.monitor import stamp_from_cdr
            self.exit_code = None
            self.n = 0

            def on_raw(data: bytes) -> None:
                stamp_from_cdr(data)
                self.n += 1
            self.create_subscription(JointState, names.TOPIC_JOINT_STATES, on_raw,
                                     QOS_DEFAULT, raw=True)
            self.create_subscription(JointState, names.TOPIC_EFFORT_COMMAND, on_raw,
                                     QOS_DEFAULT, raw=True)

    def recorder() -> Node:
        from crane_ros.nodes.recorder_node import RecorderNode
        return RecorderNode()

    classes = {'plant': EchoPlant, 'controller': EchoController, 'fuzzy_tuner': EchoTuner,
               'monitor': EchoMonitor, 'recorder': recorder}
    return [classes[k] for k in keys]


def _echo_main(keys: Sequence[str], steps: int, ros_args: list[str]) -> int:
    from crane_ros.nodes.spin import run_nodes
    return run_nodes(_echo_nodes(keys, steps), args=['echo', *ros_args])


DEFAULT_LAYOUT = 'plant,controller;fuzzy_tuner;recorder'


def run_echo(seconds: float, tmp: Path, layout: str = DEFAULT_LAYOUT,
             priority: int = 0) -> dict[str, Any]:
    """The bare echo graph in ``layout`` (+ a monitor process like the launcher's), recorded
    by the real crane_recorder (in its group of the layout)."""
    tmp.mkdir(parents=True, exist_ok=True)
    env = isolated_env()
    if priority:
        env[SCHED_ENV] = str(priority)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    steps = int(seconds * 5000) + 5000   # ample: stopped by time
    bag = tmp / 'echo_bag'
    sim = ['--ros-args', '-p', 'use_sim_time:=true', '-p', f'bag_path:={bag}']
    me = [sys.executable, str(Path(__file__).resolve()), '--echo-process']
    groups = [g for g in layout.split(';') if g.strip()] + ['monitor']
    procs: dict[str, subprocess.Popen] = {}
    logs = {}
    main_key = next(g for g in groups if 'plant' in g.split(','))
    for g in groups:
        logs[g] = open(tmp / f'echo_{g.replace(",", "_")}.log', 'wb')  # noqa: SIM115
    # recorder first, plant last (it waits for its subscribers anyway)
    for g in sorted(groups, key=lambda g: ('recorder' not in g, g == main_key)):
        procs[g] = subprocess.Popen([*me, g, '--steps', str(steps),
                                     *(sim if g != 'monitor' else [])],
                                    env=env, stdout=logs[g], stderr=subprocess.STDOUT,
                                    start_new_session=True)
    pids = [p.pid for p in procs.values()]
    sampler = ProcSampler(lambda: pids).start()
    t_start = time.time()
    main_log = tmp / f'echo_{main_key.replace(",", "_")}.log'
    try:
        deadline = time.monotonic() + 90
        while b'ECHO START' not in main_log.read_bytes():
            if time.monotonic() > deadline or procs[main_key].poll() is not None:
                raise RuntimeError('echo graph did not start: '
                                   + main_log.read_text(errors='replace')[-2000:])
            time.sleep(0.1)
        time.sleep(seconds + _SKIP_S)
    finally:
        for g in sorted(groups, key=lambda g: 'recorder' in g):
            p = procs[g]
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()
        sampler.stop()
        for f in logs.values():
            f.close()
    stats = bag_stats(bag)
    stats['procs'] = sampler.window(*stats['window'])
    stats['total_wall_s'] = time.time() - t_start
    return stats


# ----------------------------------------------------------------------------- pure loop

def pure_loop(seconds: float) -> dict[str, Any]:
    """The plant + AFBHSMC controller + fuzzy tuner loop without ROS (steps/s): the step kernel
    (:class:`crane_ros.kernel.ClosedLoop`) that the nodes run, through ``simulate``."""
    from crane_ros.fuzzy import FuzzyParams, FuzzyTuner
    from crane_ros.simulate import make_controller, paper_initial_state, simulate

    sp = [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})]
    out = {}
    for name, kw in (('plant + afbhsmc + tuner', {'tuner': FuzzyTuner(FuzzyParams())}),
                     ('plant + afbhsmc', {})):
        ctl = make_controller('afbhsmc')
        t0 = time.perf_counter()
        res = simulate(ctl, paper_initial_state(), seconds, setpoints=sp, **kw)
        dt = time.perf_counter() - t0
        out[name] = len(res.t) / dt
    return out


# ----------------------------------------------------------------------------- tables

def _ok(value: float, target: float, higher: bool = True) -> str:
    good = value >= target if higher else value <= target
    return 'yes' if good else '**no**'


def realtime_table(rt: dict[str, Any], seconds: float) -> str:
    """Markdown tables of a real-time run."""
    total = sum(p['cpu_pct'] for p in rt['procs'].values())
    graph_only = sum(p['cpu_pct'] for k, p in rt['procs'].items()
                     if not k.startswith('crane-sil'))
    rows = [
        f"| mean rate (states / wall s) | {rt['rate_hz']:.1f} Hz | >= 999 Hz | "
        f"{_ok(rt['rate_hz'], 999.0)} |",
        f"| period p50 / p99 / max | {rt['period_p50_ms']:.3f} / {rt['period_p99_ms']:.3f} / "
        f"{rt['period_max_ms']:.1f} ms | p99 <= 1.1 ms | {_ok(rt['period_p99_ms'], 1.1, False)} |",
        f"| skipped plant steps (stamp gaps) | {rt['steps_skipped']} in {rt['stamp_gaps']} gaps "
        f"of {rt['steps']} | - | - |",
        f"| state-to-command latency p50 / p99 / max | {rt['latency_p50_ms']:.3f} / "
        f"{rt['latency_p99_ms']:.3f} / {rt['latency_max_ms']:.1f} ms | - | - |",
        f"| late commands (bag) | {rt['late']} ({rt['late_pct']:.3f} %) | <= 0.1 % | "
        f"{_ok(rt['late_pct'], 0.1, False)} |",
        f"| missed commands (bag) | {rt['missed']} ({rt['missed_pct']:.3f} %) | - | - |",
        f"| plant's late-command counter | {rt['plant'].get('late_commands', '?')} of "
        f"{rt['plant'].get('steps', '?')} steps | - | - |",
        f"| publish period at the plant p50 / p99 / max | {rt['plant'].get('period_p50_us', '?')}"
        f" / {rt['plant'].get('period_p99_us', '?')} / {rt['plant'].get('period_max_us', '?')} "
        f"us | - | - |",
        f'| total CPU, graph + launcher | {total / 100:.2f} cores | <= 1.2 cores | '
        f'{_ok(total / 100, 1.2, False)} |',
        f'| total CPU, graph only | {graph_only / 100:.2f} cores | - | - |',
    ]
    out = [table([f'real-time graph, recording, {seconds:g} s', 'measured', 'target', 'met'],
                 rows), '']
    prows = [f"| {k} | {p['cpu_pct']:.1f} | {p['rss_first']:.0f} | {p['rss_last']:.0f} | "
             f"{p['rss_max']:.0f} | {p['anon_first']:.0f} / {p['anon_last']:.0f} |"
             for k, p in rt['procs'].items()]
    out.append(table(['process (real time)', 'CPU [% core]', 'RSS first [MiB]',
                      'RSS last [MiB]', 'RSS max [MiB]', 'RssAnon first / last [MiB]'], prows))
    return '\n'.join(out)


def _cpu_per_step(st: dict[str, Any]) -> str:
    """'name CPU% (us/step)' per process."""
    parts = []
    for k, p in st['procs'].items():
        us = p['cpu_pct'] / 100 * 1e6 / st['rate_hz'] if st['rate_hz'] > 0 else math.nan
        parts.append(f"{k.split(' [')[0]} {p['cpu_pct']:.0f} % ({us:.0f} us)")
    return ', '.join(parts)


def _median(values: Sequence[float]) -> float:
    return float(np.median(values)) if len(values) else math.nan


def _span(values: Sequence[float]) -> str:
    if len(values) < 2:
        return ''
    return f' ({min(values):.0f}-{max(values):.0f})'


def lockstep_table(reps: Sequence[dict[str, Any]], seconds: float, layout: str) -> str:
    """Markdown tables of the lock-step comparison: medians over repeats (range in brackets).

    Each repeat ran the full graph, the echo graph and the pure loop one after the other.
    """
    full = [r['full']['rate_hz'] for r in reps]
    echo = [r['echo']['rate_hz'] for r in reps]
    pure_names = list(reps[0]['pure'])
    f_med, e_med = _median(full), _median(echo)
    rows = [
        f'| full graph, recording (crane-sil run --mode lockstep) | {f_med:.0f}{_span(full)} | '
        f'{f_med / 1000:.2f} | >= 2000 | {_ok(f_med, 2000.0)} |',
        f'| (a) bare rclpy echo graph, same layout/topics/recorder, no maths | '
        f'{e_med:.0f}{_span(echo)} | {e_med / 1000:.2f} | - | - |',
    ]
    for name in pure_names:
        vals = [r['pure'][name] for r in reps]
        m = _median(vals)
        rows.append(f'| (b) pure Python loop, no ROS: {name} | {m:.0f}{_span(vals)} | '
                    f'{m / 1000:.2f} | - | - |')
    ratio_e = _median([r['full']['rate_hz'] / r['echo']['rate_hz'] for r in reps])
    rows.append(f'| ratio full / echo (cost of the maths and node logic) | {ratio_e:.2f} | - | '
                f'>= 0.75 | {_ok(ratio_e, 0.75)} |')
    ratio_p = _median([r['full']['rate_hz'] / r['pure'][pure_names[0]] for r in reps])
    rows.append(f'| ratio full / pure ({pure_names[0]}; cost of ROS) | {ratio_p:.3f} | - | - '
                f'| - |')
    text = table([f'lock-step, {seconds:g} s graph time, layout `{layout}`, '
                  f'{len(reps)} repeat(s)', 'steps/s', 'RTF', 'target', 'met'], rows)
    extra = []
    mid = sorted(reps, key=lambda r: r['full']['rate_hz'])[len(reps) // 2]
    for label, st in (('full graph', mid['full']), ('echo graph', mid['echo'])):
        extra.append(f"| {label} | {st['period_p50_ms']:.3f} | {st['period_p99_ms']:.3f} | "
                     f"{st['latency_p50_ms']:.3f} | {st['latency_p99_ms']:.3f} | "
                     f"{st['steps_skipped']} | {_cpu_per_step(st)} |")
    head = ['lock-step detail (median repeat)', 'step p50 [ms]', 'step p99 [ms]',
            'state->cmd p50 [ms]', 'p99 [ms]', 'unrecorded steps',
            'CPU [% core] (CPU per step) per process']
    text += '\n\n' + table(head, extra)
    return text


#: main's layout before local delivery (issue 7): three processes, every edge over DDS.
BEFORE_LAYOUT = 'plant,controller;fuzzy_tuner,disturbance;recorder'


def _cpu_us(st: dict[str, Any]) -> float:
    """CPU per step of all processes (launcher included) [us]."""
    total = sum(p['cpu_pct'] for p in st['procs'].values())
    return total / 100 * 1e6 / st['rate_hz'] if st['rate_hz'] > 0 else math.nan


def compare_runs(args: argparse.Namespace, tmp: Path) -> tuple[dict[str, Any], str]:
    """Before/after in one run: lock-step (pure loop, before, after, echo graph in turn, per
    repeat) and real time (before, after). ``args.base`` is a checkout of the old code (run
    with ``PYTHONPATH``); without it "before" is this code with local delivery off."""
    before_env = ({'PYTHONPATH': str(args.base)} if args.base else
                  {'CRANE_LOCAL_DELIVERY': '0'})
    after = args.after_layout or None
    reps = []
    for i in range(max(args.repeat, 1)):
        pure = pure_loop(min(args.lockstep_seconds, 5.0))['plant + afbhsmc + tuner']
        b = run_graph('lockstep', args.lockstep_seconds, tmp / f'b{i}', args.scenario,
                      layout=BEFORE_LAYOUT, env_extra=before_env)
        a = run_graph('lockstep', args.lockstep_seconds, tmp / f'a{i}', args.scenario,
                      layout=after)
        e = run_echo(args.lockstep_seconds, tmp / f'e{i}', DEFAULT_LAYOUT)
        reps.append({'pure': pure, 'before': b, 'after': a, 'echo': e})
    rt = {}
    if not args.skip_realtime:
        rt['before'] = run_graph('realtime', args.realtime_seconds, tmp / 'rtb', args.scenario,
                                 layout=BEFORE_LAYOUT, env_extra=before_env)
        rt['after'] = run_graph('realtime', args.realtime_seconds, tmp / 'rta', args.scenario,
                                layout=after)
    return {'lockstep': reps, 'realtime': rt}, compare_table(reps, rt, args)


def compare_table(reps: Sequence[dict[str, Any]], rt: dict[str, Any],
                  args: argparse.Namespace) -> str:
    """Markdown before/after tables (medians over repeats, range in brackets)."""
    def col(key: str, f: Callable[[dict[str, Any]], float]) -> list[float]:
        return [f(r[key]) for r in reps]
    def lat(key: str, q: str) -> str:
        return f"{_median(col(key, lambda s: s[f'latency_{q}_ms'])):.3f}"
    pure = [r['pure'] for r in reps]
    rate_b, rate_a = col('before', lambda s: s['rate_hz']), col('after', lambda s: s['rate_hz'])
    echo = col('echo', lambda s: s['rate_hz'])
    ratio_b = [r['before']['rate_hz'] / r['pure'] for r in reps]
    ratio_a = [r['after']['rate_hz'] / r['pure'] for r in reps]
    after_layout = args.after_layout or 'default'
    rows = [
        f'| full graph, recording [steps/s] | {_median(rate_b):.0f}{_span(rate_b)} | '
        f'{_median(rate_a):.0f}{_span(rate_a)} | - |',
        f'| full / pure loop (same repeat) | {_median(ratio_b):.3f} | {_median(ratio_a):.3f} | '
        f'>= 0.35 {_ok(_median(ratio_a), 0.35)} |',
        f"| CPU per step, all processes [us] | {_median(col('before', _cpu_us)):.0f} | "
        f"{_median(col('after', _cpu_us)):.0f} | - |",
        f'| state -> command p50 / p99 [ms] | {lat("before", "p50")} / {lat("before", "p99")} | '
        f'{lat("after", "p50")} / {lat("after", "p99")} | - |',
        f'| (a) echo graph (`{DEFAULT_LAYOUT}`), no maths [steps/s] | '
        f'{_median(echo):.0f}{_span(echo)} | - | - |',
        f'| (b) pure loop: plant + afbhsmc + tuner [steps/s] | {_median(pure):.0f}{_span(pure)} | '
        f'(same) | - |',
    ]
    out = [table([f'lock-step, {args.lockstep_seconds:g} s, {len(reps)} repeat(s)',
                  f'before (`{BEFORE_LAYOUT}`, DDS)', f'after (`{after_layout}`)', 'target'],
                 rows)]
    mid = sorted(reps, key=lambda r: r['after']['rate_hz'])[len(reps) // 2]
    out.append(table(['lock-step CPU (median repeat)', 'per process [% core] (CPU per step)'],
                     [f"| before | {_cpu_per_step(mid['before'])} |",
                      f"| after | {_cpu_per_step(mid['after'])} |"]))
    if rt:
        def cores(st: dict[str, Any]) -> float:
            return sum(p['cpu_pct'] for p in st['procs'].values()) / 100
        b, a = rt['before'], rt['after']
        rrows = [
            f"| rate [Hz] | {b['rate_hz']:.1f} | {a['rate_hz']:.1f} | >= 999 "
            f"{_ok(a['rate_hz'], 999.0)} |",
            f"| period p99 / max [ms] | {b['period_p99_ms']:.3f} / {b['period_max_ms']:.1f} | "
            f"{a['period_p99_ms']:.3f} / {a['period_max_ms']:.1f} | p99 <= 1.1 "
            f"{_ok(a['period_p99_ms'], 1.1, False)} |",
            f"| late commands (bag) | {b['late_pct']:.3f} % | {a['late_pct']:.3f} % | <= 0.1 % "
            f"{_ok(a['late_pct'], 0.1, False)} |",
            f"| state -> command p99 [ms] | {b['latency_p99_ms']:.3f} | "
            f"{a['latency_p99_ms']:.3f} | <= 0.5 {_ok(a['latency_p99_ms'], 0.5, False)} |",
            f"| plant's late-command counter | {b['plant'].get('late_commands', '?')} | "
            f"{a['plant'].get('late_commands', '?')} | - |",
            f'| CPU, graph + launcher [cores] | {cores(b):.2f} | {cores(a):.2f} | <= 1.0 '
            f'{_ok(cores(a), 1.0, False)} |',
        ]
        out.append(table([f'real time, {args.realtime_seconds:g} s, recording', 'before',
                          'after', 'target'], rrows))
        out.append(table(['real-time CPU', 'per process [% core]'],
                         [f'| before | {_cpu_per_step(b)} |', f'| after | {_cpu_per_step(a)} |']))
    return '\n\n'.join(out)


def full_only_table(reps: Sequence[dict[str, Any]]) -> str:
    """One row per lock-step run of the full graph (``--full-only``)."""
    rows = [f"| {i} | {r['full']['rate_hz']:.0f} | {r['full']['period_p50_ms']:.3f} | "
            f"{r['full']['period_p99_ms']:.2f} | {r['full']['steps_skipped']} | "
            f"{_cpu_per_step(r['full'])} |" for i, r in enumerate(reps)]
    return table(['lock-step run', 'steps/s', 'step p50 [ms]', 'step p99 [ms]',
                  'unrecorded steps', 'CPU [% core] (CPU per step) per process'], rows)


def _strip(d: Any) -> Any:
    if isinstance(d, dict):
        return {k: _strip(v) for k, v in d.items()}
    if isinstance(d, tuple):
        return list(d)
    return d


def main(argv: list[str] | None = None) -> int:
    """Run the graph benchmarks and print the tables."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == '--echo-process':
        keys = argv[1].split(',')
        steps = int(argv[argv.index('--steps') + 1])
        ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
        return _echo_main(keys, steps, ros_args)
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--realtime-seconds', type=float, default=60.0)
    ap.add_argument('--lockstep-seconds', type=float, default=20.0)
    ap.add_argument('--repeat', type=int, default=1,
                    help='lock-step repeats (full, echo, pure in turn); medians are reported')
    ap.add_argument('--layout', default=None,
                    help="process layout of both graphs (default: the launcher's for the full "
                    f'graph, {DEFAULT_LAYOUT!r} for the echo graph, which has no local delivery)')
    ap.add_argument('--skip-realtime', action='store_true')
    ap.add_argument('--skip-lockstep', action='store_true')
    ap.add_argument('--full-only', action='store_true',
                    help='lock-step: the full graph only, no echo graph or pure loop (A/B runs)')
    ap.add_argument('--scenario', default='paper_5_1_step')
    ap.add_argument('--priority', type=int, default=0,
                    help=f'{SCHED_ENV} for every node process (SCHED_FIFO; 0 = normal)')
    ap.add_argument('--json', type=Path, help='also write the raw numbers here')
    ap.add_argument('--compare', action='store_true',
                    help='before/after local delivery in one run (lock-step and real time)')
    ap.add_argument('--base', type=Path,
                    help='--compare: checkout of the code before (run with PYTHONPATH); '
                    'default: this code with CRANE_LOCAL_DELIVERY=0')
    ap.add_argument('--after-layout', help='--compare: layout of "after" (default: the '
                    "launcher's default layout)")
    args = ap.parse_args(argv)
    results: dict[str, Any] = {'load_before': machine_load(), 'layout': args.layout,
                               'priority': args.priority}
    texts = []
    with tempfile.TemporaryDirectory(prefix='crane_bench_graph_') as d:
        tmp = Path(d)
        if args.compare:
            results['compare'], text = compare_runs(args, tmp)
            texts.append(text)
        elif not args.skip_realtime:
            rt = run_graph('realtime', args.realtime_seconds, tmp / 'rt', args.scenario,
                           layout=args.layout, priority=args.priority)
            results['realtime'] = rt
            texts.append(realtime_table(rt, args.realtime_seconds))
        if not args.skip_lockstep and not args.compare:
            reps = []
            for i in range(max(args.repeat, 1)):
                sub = tmp / f'ls{i}'
                full = run_graph('lockstep', args.lockstep_seconds, sub, args.scenario,
                                 layout=args.layout, priority=args.priority)
                if args.full_only:
                    reps.append({'full': full})
                    continue
                echo = run_echo(full['wall_s'], sub, args.layout or DEFAULT_LAYOUT,
                                args.priority)
                pure = pure_loop(min(args.lockstep_seconds, 5.0))
                reps.append({'full': full, 'echo': echo, 'pure': pure})
            results['lockstep'] = reps
            texts.append(full_only_table(reps) if args.full_only else
                         lockstep_table(reps, args.lockstep_seconds, args.layout or 'default'))
    results['load_after'] = machine_load()
    la, lb = results['load_before'], results['load_after']
    sched = (f'{SCHED_ENV}={args.priority} (SCHED_FIFO)' if args.priority else
             'normal scheduling')
    print(f'Graph benchmark ({os.cpu_count()} cores; {sched}; load average before '
          f'{la[0]:.2f}, after {lb[0]:.2f})\n')
    print('\n\n'.join(texts))
    if args.json:
        args.json.write_text(json.dumps(_strip(results), indent=1, default=str))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
