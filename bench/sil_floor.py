#!/usr/bin/env python3
"""The floor of the SIL case: an echo plant and an echo controller over DDS, no maths.

What the SIL target (a controller in its own process over DDS, <= 1 % late
commands) asks of rclpy and Fast DDS alone on this machine. Two processes, the graph's own
transport (crane-sil's environment: UDP on 127.0.0.1, ``crane_ros.launcher.graph.child_env``)
and executor (``crane_ros.nodes.spin.run_nodes``):

* ``plant``: a thread sleeping to 1 ms absolute deadlines (the real plant's
  ``sleep_until``) publishes ``/crane/joint_states`` and ``/crane/swing_states`` (constant
  CDR bytes, stamp k ms) and takes what comes back from polled subscriptions (no executor,
  as the composed recorder does): the command and, with ``--outputs 4``, reference,
  surfaces and lambda1, as the real controller and tuner publish them. A command's time is
  the middleware's receive time, as in the recorder's bag; a state's is taken just before
  its joint half is published (the composed recorder's log time).
* ``controller``: an ``EventsExecutor`` node with raw subscriptions to both halves; once
  both halves of a stamp are in it publishes the command first, then the other outputs.
  No control law: everything it spends is the middleware's and rclpy's.

A floor, not a model of the graph: the echo plant has no executor thread competing for the
interpreter lock and no recorder, and ``CRANE_SCHED_PRIORITY`` reaches only the controller
(through ``run_nodes``); ``CRANE_CPU_DMA_LATENCY`` is held for the run as crane-sil holds
it. The transport is crane-sil's for a real-time run over UDP (with
``CRANE_DDS_TRANSPORT=shm`` the launcher would also set asynchronous publication; this
script does not).

Late: the command for state k received after state k+1 was published (the bag's
definition, ``crane_ros.metrics.command_timing``); missed: never received.

    python bench/sil_floor.py [--seconds 15] [--outputs 1|4] [--busy] [--json FILE]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
from pathlib import Path
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

import numpy as np

__all__ = ['main', 'run_floor']

_HERE = Path(__file__).resolve()
_SKIP_S = 1.0   # as graph_measure.SKIP_S: the first second left out
MIN_SECONDS = 2.0
"""The shortest run :func:`run_floor` takes (the first second is left out)."""
MIN_STATES = 1000


def _controller_node(outputs: int) -> Any:
    """The echo controller (a Node class for ``run_nodes``)."""
    from geometry_msgs.msg import Vector3Stamped
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from crane_ros.contract import cdr, names
    from crane_ros.nodes.edges import CraneNode, Edges
    from crane_ros.nodes.qos import QOS_DEFAULT, QOS_PUBLISH_DEEP

    class EchoController(CraneNode):
        def __init__(self, edges: Edges) -> None:
            super().__init__('crane_echo_controller')
            self._halves: dict[int, int] = {}
            self._cmd = cdr.JointStateEncoder(names.ACTUATED_JOINTS, 0, 0, 3)
            self._ref = cdr.JointStateEncoder(names.ACTUATED_JOINTS, 3, 3, 0)
            pub = self.create_publisher
            self._out = [pub(JointState, names.TOPIC_EFFORT_COMMAND, QOS_PUBLISH_DEEP)]
            if outputs > 1:
                self._out += [pub(JointState, names.TOPIC_REFERENCE, QOS_PUBLISH_DEEP),
                              pub(Float64MultiArray, names.TOPIC_SURFACES, QOS_PUBLISH_DEEP),
                              pub(Vector3Stamped, names.TOPIC_LAMBDA1, QOS_PUBLISH_DEEP)]
            self.create_subscription(JointState, names.TOPIC_JOINT_STATES, self._joint,
                                     QOS_DEFAULT, raw=True)
            self.create_subscription(JointState, names.TOPIC_SWING_STATES, self._swing,
                                     QOS_DEFAULT, raw=True)

        def _joint(self, data: bytes) -> None:
            self._half(0, data)

        def _swing(self, data: bytes) -> None:
            self._half(1, data)

        def _half(self, side: int, data: bytes) -> None:
            stamp = cdr.stamp_from_cdr(data)
            if stamp is None:
                return
            seen = self._halves.pop(stamp, None)
            if seen is None or seen == side:
                self._halves[stamp] = side
                if len(self._halves) > 100:
                    self._halves.clear()
                return
            self._out[0].publish(self._cmd.encode(stamp, (), (), (1.0, 2.0, 3.0)))
            if outputs > 1:
                self._out[1].publish(self._ref.encode(stamp, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
                self._out[2].publish(cdr.float64_multi_array([0.0] * 9))
                self._out[3].publish(cdr.vector3_stamped(stamp, (1.0, 1.0, 1.0)))

    return EchoController


def _plant(seconds: float, outputs: int, out: Path) -> int:
    """The echo plant: publish states on deadlines, take what comes back, write times."""
    from geometry_msgs.msg import Vector3Stamped
    import rclpy
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from crane_ros.contract import cdr, names
    from crane_ros.nodes.polling import create_polled_subscription, take_all
    from crane_ros.nodes.qos import QOS_DEFAULT, QOS_PUBLISH_DEEP
    from crane_ros.nodes.sched import set_timer_slack, sleep_until

    rclpy.init()
    node = Node('crane_echo_plant')
    poll = Node('crane_echo_plant_poll')
    pub_j = node.create_publisher(JointState, names.TOPIC_JOINT_STATES, QOS_PUBLISH_DEEP)
    pub_s = node.create_publisher(JointState, names.TOPIC_SWING_STATES, QOS_PUBLISH_DEEP)
    subs = [create_polled_subscription(poll, JointState, names.TOPIC_EFFORT_COMMAND,
                                       QOS_DEFAULT)]
    if outputs > 1:
        subs += [create_polled_subscription(poll, t, topic, QOS_DEFAULT) for t, topic in (
            (JointState, names.TOPIC_REFERENCE), (Float64MultiArray, names.TOPIC_SURFACES),
            (Vector3Stamped, names.TOPIC_LAMBDA1))]
    enc_j = cdr.JointStateEncoder(names.ACTUATED_JOINTS, 3, 3, 3)
    enc_s = cdr.JointStateEncoder(names.SWING_JOINTS, 3, 3, 0)
    deadline = time.monotonic() + 30.0
    while (pub_s.get_subscription_count() < 1
           or poll.count_publishers(names.TOPIC_EFFORT_COMMAND) < 1):
        if time.monotonic() > deadline:
            print('sil_floor: the echo controller did not match in 30 s', file=sys.stderr)
            return 1
        time.sleep(0.01)
    time.sleep(0.5)    # the writer's side of the command match (as the recorder's start)
    n = int(seconds * 1000)
    sent = np.zeros(n, np.int64)
    got: list[tuple[bytes, int]] = []
    failed: list[BaseException] = []

    def steps() -> None:
        try:
            run()
        except BaseException as exc:   # reported by the main thread: no figures from it
            failed.append(exc)

    def run() -> None:
        set_timer_slack(1000)
        t0 = time.monotonic() + 0.01
        for k in range(n):
            sleep_until(t0 + k * 1e-3)
            stamp = k * 1_000_000
            sent[k] = time.time_ns()
            pub_j.publish(enc_j.encode(stamp, (1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                                       (4.0, 5.0, 6.0)))
            pub_s.publish(enc_s.encode(stamp, (0.01, 0.02, 0.0), (0.0, 0.0, 0.0), ()))
            got.extend(take_all(subs[0]))
            for sub in subs[1:]:
                take_all(sub)

    thread = threading.Thread(target=steps, name='echo_plant_steps')
    thread.start()
    thread.join()
    if failed:
        print(f'sil_floor: the echo plant failed: {failed[0]!r}', file=sys.stderr)
        return 1
    time.sleep(0.05)
    got.extend(take_all(subs[0]))
    cmds = [(stamp, t) for stamp, t in ((cdr.stamp_from_cdr(d), t) for d, t in got)
            if stamp is not None]
    np.savez(out, sent=sent, cmd_stamp=np.array([c[0] for c in cmds], np.int64),
             cmd_recv=np.array([c[1] for c in cmds], np.int64))
    node.destroy_node()
    poll.destroy_node()
    rclpy.try_shutdown()
    return 0


def _figures(sent: np.ndarray, cmd_stamp: np.ndarray, cmd_recv: np.ndarray
             ) -> dict[str, float]:
    """Late and missed by the bag's definition (:func:`crane_ros.metrics.command_timing`),
    latency of each state's first command, the state period; the first second left out."""
    from crane_ros.metrics import command_timing

    k0 = int(_SKIP_S * 1000)
    if sent.size < k0 + MIN_STATES:
        raise ValueError(f'{sent.size} states: at least {k0 + MIN_STATES} needed')
    stamps = np.arange(sent.size, dtype=np.int64) * 1_000_000
    keep = cmd_stamp >= k0 * 1_000_000
    timing = command_timing(stamps[k0:], sent[k0:], cmd_stamp[keep], cmd_recv[keep])
    first = np.full(sent.size, -1, np.int64)     # the first command answering each state
    for stamp, t in sorted(zip(cmd_stamp[keep].tolist(), cmd_recv[keep].tolist()),
                           reverse=True):
        if stamp // 1_000_000 < sent.size:
            first[stamp // 1_000_000] = t
    answered = first[k0:-1] >= 0
    lat = (first[k0:-1][answered] - sent[k0:-1][answered]) / 1e6
    period = np.diff(sent[k0:]) / 1e6
    judged = max(timing.states - 1, 1)
    return {'late_pct': 100.0 * timing.late / judged,
            'missed_pct': 100.0 * timing.missed / judged,
            'latency_p50_ms': float(np.percentile(lat, 50)) if lat.size else float('nan'),
            'latency_p99_ms': float(np.percentile(lat, 99)) if lat.size else float('nan'),
            'period_p99_ms': float(np.percentile(period, 99))}


def run_floor(seconds: float = 15.0, outputs: int = 4, tmp: Path | None = None
              ) -> dict[str, float]:
    """One floor run: the two processes on a free domain; late/missed [%], latency p50/p99
    and the state period p99 [ms].

    Raises
    ------
    ValueError
        If ``seconds`` is below :data:`MIN_SECONDS`.
    RuntimeError
        If a process failed (the echo controller died, the plant found no controller).
    """
    from crane_ros.launcher.domain import acquire_domain
    from crane_ros.launcher.graph import child_env
    from crane_ros.nodes.sched import CPU_DMA_LATENCY_ENV, hold_cpu_dma_latency

    if seconds < MIN_SECONDS:
        raise ValueError(f'seconds must be >= {MIN_SECONDS:g}, got {seconds:g}')
    with contextlib.ExitStack() as stack:
        if tmp is None:
            tmp = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix='crane_floor_')))
        tmp.mkdir(parents=True, exist_ok=True)
        domain = stack.enter_context(acquire_domain())
        # the wake-up latency request crane-sil holds for a real-time run, if asked for
        held = stack.enter_context(hold_cpu_dma_latency(os.environ.get(CPU_DMA_LATENCY_ENV)))
        if held:
            print(f'sil_floor: {held}', file=sys.stderr)
        env = child_env(os.environ, domain.domain_id, tmp / 'log')
        me = [sys.executable, str(_HERE)]
        ctl = subprocess.Popen([*me, '--role', 'controller', '--outputs', str(outputs)],
                               env=env)
        stack.callback(_stop, ctl)
        out = tmp / 'times.npz'
        rc = subprocess.run([*me, '--role', 'plant', '--seconds', str(seconds),
                             '--outputs', str(outputs), '--out', str(out)], env=env,
                            timeout=seconds + 60).returncode
        if ctl.poll() is not None:
            raise RuntimeError(f'the echo controller exited with {ctl.returncode} during '
                               'the run')
        if rc != 0:
            raise RuntimeError(f'the echo plant exited with {rc}')
        times = np.load(out)
        return _figures(times['sent'], times['cmd_stamp'], times['cmd_recv'])
    raise AssertionError('unreachable')


def _stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--seconds', type=float, default=15.0)
    ap.add_argument('--outputs', type=int, choices=(1, 4), default=4,
                    help='messages the controller publishes per state (4: as the real one)')
    ap.add_argument('--busy', action='store_true', help="one 'while True' core busy beside")
    ap.add_argument('--json', type=Path)
    ap.add_argument('--role', choices=('plant', 'controller'), help=argparse.SUPPRESS)
    ap.add_argument('--out', type=Path, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.role is None and args.seconds < MIN_SECONDS:
        ap.error(f'--seconds must be >= {MIN_SECONDS:g}')
    if args.role == 'controller':
        from crane_ros.nodes.spin import run_nodes
        return int(run_nodes([_controller_node(args.outputs)], args=[]))
    if args.role == 'plant':
        return _plant(args.seconds, args.outputs, args.out)
    sys.path.insert(0, str(_HERE.parent))
    from graph_measure import busy_core, machine_load
    ctx = busy_core() if args.busy else contextlib.nullcontext()
    with ctx:
        load = machine_load()[0]
        fig = run_floor(args.seconds, args.outputs)
    print(f'SIL floor: echo plant + echo controller over DDS, no maths, {args.seconds:g} s, '
          f'{args.outputs} output(s) per state, {"one core busy" if args.busy else "quiet"}, '
          f'load {load:.2f}')
    print('| figure | value |\n|---|---|')
    for key, label in (('late_pct', 'late commands [%]'), ('missed_pct', 'missed [%]'),
                       ('latency_p50_ms', 'state -> command p50 [ms]'),
                       ('latency_p99_ms', 'state -> command p99 [ms]'),
                       ('period_p99_ms', 'state period p99 [ms]')):
        print(f'| {label} | {fig[key]:.3f} |')
    if args.json:
        args.json.write_text(json.dumps(fig, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
