#!/usr/bin/env python3
"""The bare rclpy echo graph of bench_graph.py: the real graph's topics, types, QoS and
layout, constant messages, no maths (what the middleware and executor cost on their own).

The echo controller waits for lambda1 k-1 like the real one; the real ``crane_recorder``
records it. ``run_echo`` starts one process per layout group (this file with ``GROUP
--steps N [--ros-args ...]``) plus a monitor like the launcher's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

from _util import isolated_env
from graph_measure import bag_stats, ProcSampler, SKIP_S

__all__ = ['DEFAULT_LAYOUT', 'echo_nodes', 'run_echo']

DEFAULT_LAYOUT = 'plant,controller;fuzzy_tuner;recorder'
SCHED_ENV = 'CRANE_SCHED_PRIORITY'   # = crane_ros.nodes.sched.SCHED_PRIORITY_ENV


def _steady() -> Any:
    from rclpy.clock import Clock, ClockType
    return Clock(clock_type=ClockType.STEADY_TIME)


def _state_messages(stamp: int) -> tuple[Any, Any, Any, Any]:
    """Clock, joint state, swing state and payload of the echo plant, stamped ``stamp``."""
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock as ClockMsg

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state, ns_to_stamp
    c = ClockMsg()
    c.clock = ns_to_stamp(stamp)
    joint = make_joint_state(stamp, names.ACTUATED_JOINTS, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                             (4.0, 5.0, 6.0))
    swing = make_joint_state(stamp, names.SWING_JOINTS, (0.01, 0.02, 0.0), (0.0, 0.0, 0.0))
    pt = PointStamped()
    pt.header.stamp = ns_to_stamp(stamp)
    pt.header.frame_id = 'crane'
    pt.point.x, pt.point.y, pt.point.z = 1.0, 2.0, 10.0
    return c, joint, swing, pt


def _plant_class(steps: int) -> type:
    """The echo plant: publishes state k when the command for k-1 arrives (lock-step)."""
    from geometry_msgs.msg import PointStamped
    from rosgraph_msgs.msg import Clock as ClockMsg
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.edges import CraneNode, Edges
    from crane_ros.nodes.messages import stamp_to_ns
    from crane_ros.nodes.qos import QOS_DEFAULT

    class EchoPlant(CraneNode):
        def __init__(self, edges: Edges) -> None:
            super().__init__('echo_plant')
            edges.sched_boost(1)   # like the real plant
            self.k = 0
            self.exit_code: int | None = None
            self.pubs = [self.create_publisher(t, topic, QOS_DEFAULT) for t, topic in (
                (ClockMsg, names.TOPIC_CLOCK), (JointState, names.TOPIC_JOINT_STATES),
                (JointState, names.TOPIC_SWING_STATES), (PointStamped, names.TOPIC_PAYLOAD))]
            self.create_subscription(JointState, names.TOPIC_EFFORT_COMMAND, self._on_cmd,
                                     QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_DISTURBANCE, lambda m: None,
                                     QOS_DEFAULT)
            self._gate_since: float | None = None
            self._started = False
            self._last = time.monotonic()
            self.create_timer(0.01, self._on_timer, clock=_steady())

        def _ready(self) -> bool:
            return (self.pubs[1].get_subscription_count() >= 4      # ctl, tuner, rec, mon
                    and self.pubs[2].get_subscription_count() >= 2
                    and self.count_publishers(names.TOPIC_LAMBDA1) >= 1
                    and self.count_subscribers(names.TOPIC_LAMBDA1) >= 2
                    and self.count_subscribers(names.TOPIC_REFERENCE) >= 2)

        def _on_timer(self) -> None:
            if self._started:
                if time.monotonic() - self._last > 1.0:   # a lost message: go on
                    self._publish()
                return
            if self._ready():
                self._gate_since = self._gate_since or time.monotonic()
                if time.monotonic() - self._gate_since > 1.0:
                    self._started = True
                    print('ECHO START', flush=True)
                    self._publish()

        def _publish(self) -> None:
            self._last = time.monotonic()
            for pub, msg in zip(self.pubs, _state_messages(self.k * 1_000_000)):
                pub.publish(msg)

        def _on_cmd(self, msg: JointState) -> None:
            if self._started and stamp_to_ns(msg.header.stamp) == self.k * 1_000_000:
                self.k += 1
                if self.k >= steps:
                    print(f'ECHO DONE {self.k}', flush=True)
                    self.exit_code = 0
                    return
                self._publish()
    return EchoPlant


def _answer_messages(stamp: int) -> tuple[Any, Any, Any]:
    """Reference, command and sliding surfaces of the echo controller."""
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    ref = make_joint_state(stamp, names.ACTUATED_JOINTS, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0))
    cmd = make_joint_state(stamp, names.ACTUATED_JOINTS, effort=(1.0, 2.0, 3.0))
    surf = Float64MultiArray()
    surf.layout.dim = [MultiArrayDimension(label='surface', size=3, stride=9),
                       MultiArrayDimension(label='axis', size=3, stride=3)]
    surf.data = [0.0] * 9
    return ref, cmd, surf


def _controller_class() -> type:
    """The echo controller: answers a complete state once lambda1 of the previous one came."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from crane_ros.contract import names
    from crane_ros.nodes.edges import CraneNode, Edges
    from crane_ros.nodes.messages import stamp_to_ns
    from crane_ros.nodes.qos import QOS_DEFAULT

    class EchoController(CraneNode):
        def __init__(self, edges: Edges) -> None:
            super().__init__('echo_controller')
            self.exit_code = None
            self.pubs = [self.create_publisher(t, topic, QOS_DEFAULT) for t, topic in (
                (JointState, names.TOPIC_REFERENCE), (JointState, names.TOPIC_EFFORT_COMMAND),
                (Float64MultiArray, names.TOPIC_SURFACES))]
            self.create_subscription(JointState, names.TOPIC_JOINT_STATES,
                                     lambda m: self._half(m, 0), QOS_DEFAULT)
            self.create_subscription(JointState, names.TOPIC_SWING_STATES,
                                     lambda m: self._half(m, 1), QOS_DEFAULT)
            self.create_subscription(Vector3Stamped, names.TOPIC_LAMBDA1, self._on_lam,
                                     QOS_DEFAULT)
            self._halves: dict[int, list[Any]] = {}
            self._lam_seen = -1
            self._last = -1
            self._waiting: tuple[int, float] | None = None
            self.create_timer(0.005, self._on_timer, clock=_steady())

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
                self._release()

        def _on_timer(self) -> None:
            if self._waiting is not None and time.monotonic() - self._waiting[1] > 1.0:
                self._release()

        def _release(self) -> None:
            assert self._waiting is not None
            stamp, _ = self._waiting
            self._waiting = None
            self._answer(stamp)

        def _answer(self, stamp: int) -> None:
            self._last = stamp
            for pub, msg in zip(self.pubs, _answer_messages(stamp)):
                pub.publish(msg)
    return EchoController


def _tuner_class() -> type:
    """The echo tuner: lambda1 once the state and the reference of a stamp are in."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.edges import CraneNode, Edges
    from crane_ros.nodes.messages import stamp_to_ns
    from crane_ros.nodes.qos import QOS_DEFAULT

    class EchoTuner(CraneNode):
        def __init__(self, edges: Edges) -> None:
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
    return EchoTuner


def _monitor_class() -> type:
    """Like the launcher's monitor before it read /diagnostics: raw 1 kHz subscriptions."""
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.launcher.monitor import stamp_from_cdr
    from crane_ros.nodes.edges import CraneNode, Edges
    from crane_ros.nodes.qos import QOS_DEFAULT

    class EchoMonitor(CraneNode):
        def __init__(self, edges: Edges) -> None:
            super().__init__('echo_monitor')
            self.exit_code = None
            self.n = 0

            def on_raw(data: bytes) -> None:
                stamp_from_cdr(data)
                self.n += 1
            for topic in (names.TOPIC_JOINT_STATES, names.TOPIC_EFFORT_COMMAND):
                self.create_subscription(JointState, topic, on_raw, QOS_DEFAULT, raw=True)
    return EchoMonitor


def _recorder(edges: Any) -> Any:
    from crane_ros.nodes.recorder_node import RecorderNode
    return RecorderNode(edges)


def echo_nodes(keys: Sequence[str], steps: int) -> list[Callable[[], Any]]:
    """Node factories of the echo graph for the node keys of one process."""
    makers: dict[str, Callable[[], Any]] = {
        'plant': lambda: _plant_class(steps), 'controller': _controller_class,
        'fuzzy_tuner': _tuner_class, 'monitor': _monitor_class,
        'recorder': lambda: _recorder}
    return [makers[k]() for k in keys]


def _start_groups(groups: list[str], main_key: str, steps: int, bag: Path, tmp: Path,
                  env: dict[str, str]) -> tuple[dict[str, subprocess.Popen[bytes]], list[Any]]:
    sim = ['--ros-args', '-p', 'use_sim_time:=true', '-p', f'bag_path:={bag}']
    me = [sys.executable, str(Path(__file__).resolve())]
    procs: dict[str, subprocess.Popen[bytes]] = {}
    logs = {g: open(tmp / f'echo_{g.replace(",", "_")}.log', 'wb')  # noqa: SIM115
            for g in groups}
    # recorder first, plant last (it waits for its subscribers anyway)
    for g in sorted(groups, key=lambda g: ('recorder' not in g, g == main_key)):
        procs[g] = subprocess.Popen([*me, g, '--steps', str(steps),
                                     *(sim if g != 'monitor' else [])],
                                    env=env, stdout=logs[g], stderr=subprocess.STDOUT,
                                    start_new_session=True)
    return procs, list(logs.values())


def _stop_groups(procs: dict[str, subprocess.Popen[bytes]]) -> None:
    for g in sorted(procs, key=lambda g: 'recorder' in g):   # the recorder last
        p = procs[g]
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout=15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def run_echo(seconds: float, tmp: Path, layout: str = DEFAULT_LAYOUT,
             priority: int = 0) -> dict[str, Any]:
    """The bare echo graph in ``layout`` (+ a monitor process like the launcher's), recorded
    by the real crane_recorder (in its group of the layout); bag statistics."""
    tmp.mkdir(parents=True, exist_ok=True)
    env = isolated_env()
    if priority:
        env[SCHED_ENV] = str(priority)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    bag = tmp / 'echo_bag'
    groups = [g for g in layout.split(';') if g.strip()] + ['monitor']
    main_key = next(g for g in groups if 'plant' in g.split(','))
    steps = int(seconds * 5000) + 5000   # ample: stopped by time
    procs, logs = _start_groups(groups, main_key, steps, bag, tmp, env)
    sampler = ProcSampler(lambda: [p.pid for p in procs.values()]).start()
    t_start = time.time()
    main_log = tmp / f'echo_{main_key.replace(",", "_")}.log'
    try:
        deadline = time.monotonic() + 90
        while b'ECHO START' not in main_log.read_bytes():
            if time.monotonic() > deadline or procs[main_key].poll() is not None:
                raise RuntimeError('echo graph did not start: '
                                   + main_log.read_text(errors='replace')[-2000:])
            time.sleep(0.1)
        time.sleep(seconds + SKIP_S)
    finally:
        _stop_groups(procs)
        sampler.stop()
        for f in logs:
            f.close()
    stats = bag_stats(bag)
    stats['procs'] = sampler.window(*stats['window'])
    stats['total_wall_s'] = time.time() - t_start
    return stats


def main(argv: list[str] | None = None) -> int:
    """One echo process: ``echo_graph.py GROUP --steps N [--ros-args ...]``."""
    from crane_ros.nodes.spin import run_nodes
    argv = list(sys.argv[1:] if argv is None else argv)
    keys = argv[0].split(',')
    steps = int(argv[argv.index('--steps') + 1])
    ros_args = argv[argv.index('--ros-args'):] if '--ros-args' in argv else []
    return run_nodes(echo_nodes(keys, steps), args=['echo', *ros_args])


if __name__ == '__main__':
    raise SystemExit(main())
