"""Finding the graph a ``crane-sil setpoint`` / ``status`` means, a short-lived client node on
it, and ``crane-sil status``.

The graph: ``--domain ID``, else ``--run DIR`` (its ``run_info.yaml``), else the state file of
the live runs (:mod:`crane_ros.launcher.rundir`): the run on this terminal's
``$ROS_DOMAIN_ID`` if that one is live, else the only live run; with several live runs and
none on ``$ROS_DOMAIN_ID`` it refuses (exit 2), naming them.
"""

from __future__ import annotations

import argparse
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, TYPE_CHECKING

from crane_ros.contract import names

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

__all__ = ['Client', 'choose_run', 'cmd_status', 'graph_stamp', 'graph_time_line', 'run_info_of',
           'target_graph']


def _err(text: str) -> int:
    print(f'crane-sil: error: {text}', file=sys.stderr, flush=True)
    return 2


def _env_domain() -> int | None:
    try:
        return int(os.environ.get('ROS_DOMAIN_ID', '').strip())
    except ValueError:
        return None


def choose_run(runs: list[dict[str, Any]], env_domain: int | None) -> dict[str, Any]:
    """The live run a client means (see the module docstring).

    Raises
    ------
    LookupError
        No live run, or several and none on ``env_domain`` (the text names them).
    """
    from crane_ros.launcher.rundir import state_file

    mine = [r for r in runs if env_domain is not None and r.get('domain_id') == env_domain]
    if mine:
        return mine[0]
    if len(runs) == 1:
        return runs[0]
    if not runs:
        raise LookupError(f'no running graph found: {state_file()} names none (it names every '
                          '"crane-sil up" or "run" while it runs); start one with '
                          '"crane-sil up", or give --domain ID / --run DIR')
    listed = '; '.join(f"ROS_DOMAIN_ID {r.get('domain_id')} ({r.get('scenario', '?')}, "
                       f"pid {r.get('pid')}, run {r.get('run_dir', '?')})" for r in runs)
    where = ('' if env_domain is None
             else f" and none on this terminal's ROS_DOMAIN_ID {env_domain}")
    raise LookupError(f'{len(runs)} graphs are running{where}: {listed}; pick one with '
                      '--domain ID or --run DIR (or set ROS_DOMAIN_ID)')


def target_graph(args: argparse.Namespace) -> tuple[int, dict[str, Any]]:
    """Domain id of the graph to talk to, and what is known about it (LookupError: none)."""
    import yaml

    from crane_ros.launcher.rundir import live_runs

    if args.domain is not None:
        return args.domain, {}
    if args.run is not None:
        info_file = Path(args.run) / 'run_info.yaml'
        try:
            info = yaml.safe_load(info_file.read_text(encoding='utf-8'))
            return int(info['ros_domain_id']), {
                'run_dir': str(args.run), 'discovery_range': info.get('discovery_range')}
        except (OSError, yaml.YAMLError, KeyError, TypeError, ValueError) as exc:
            raise LookupError(f'cannot read the domain from {info_file}: {exc}') from None
    state = choose_run(live_runs(), _env_domain())
    return int(state['domain_id']), state


def run_info_of(run_dir: str | None) -> dict[str, Any]:
    """The run info (``run_info.yaml``) of a run directory, ``{}`` if unreadable."""
    from crane_ros.launcher.rundir import read_run_info
    return read_run_info(run_dir)


class Client:
    """A short-lived rclpy node on the graph's domain."""

    def __init__(self, domain_id: int, info: dict[str, Any], name: str):
        self.domain_id = domain_id
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = str(
            info.get('discovery_range') or 'LOCALHOST')
        self.name = name

    def __enter__(self) -> Client:
        import rclpy
        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node(self.name, context=self.context)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        return self

    def spin_until(self, predicate: Callable[[], object], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return bool(predicate())

    def __exit__(self, *exc: object) -> None:
        try:
            self.node.destroy_node()
        finally:
            self.rclpy.try_shutdown(context=self.context)


def graph_stamp(c: Client, timeout: float) -> int | None:
    """Stamp of the latest ``/crane/joint_states`` (graph time), None if none came in time."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import JointState

    from crane_ros.contract.cdr import stamp_from_cdr

    seen: list[int] = []

    def take(data: bytes) -> None:
        stamp = stamp_from_cdr(data)
        if stamp is not None:
            seen.append(stamp)

    # best effort, depth 1: this short-lived reader can never hold the plant back
    sub = c.node.create_subscription(
        JointState, names.TOPIC_JOINT_STATES, take,
        QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
    c.spin_until(lambda: bool(seen), timeout)
    c.node.destroy_subscription(sub)
    return max(seen) if seen else None


def cmd_status(args: argparse.Namespace) -> int:
    """``crane-sil status``: print the latest state of a running graph."""
    try:
        domain_id, info = target_graph(args)
    except LookupError as exc:
        return _err(str(exc))
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.qos import DurabilityPolicy, QoSProfile
    from sensor_msgs.msg import JointState

    from crane_ros.cli.faults import latched_lines, watch_faults
    from crane_ros.nodes.messages import stamp_to_ns

    latest: dict[str, JointState] = {}
    with Client(domain_id, info, f'crane_sil_status_{os.getpid()}') as c:
        def keep(topic: str) -> Callable[[Any], None]:
            return lambda m: latest.__setitem__(topic, m)

        for topic in (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES):
            c.node.create_subscription(JointState, topic, keep(topic), QoSProfile(depth=1))
        # the controller's latched answer: the target it tracks
        c.node.create_subscription(JointState, names.TOPIC_TARGET, keep(names.TOPIC_TARGET),
                                   QoSProfile(depth=1,
                                              durability=DurabilityPolicy.TRANSIENT_LOCAL))
        t0: list[int] = []      # the plant's state 0 (its status on /diagnostics, 5 Hz)
        c.node.create_subscription(DiagnosticArray, names.TOPIC_DIAGNOSTICS,
                                   lambda m: t0.extend(_plant_t0(m)), QoSProfile(depth=10))
        faults = watch_faults(c.node)        # latched faults, from /diagnostics (5 Hz)
        states = (names.TOPIC_JOINT_STATES, names.TOPIC_SWING_STATES)
        ok = c.spin_until(lambda: all(t in latest for t in states), args.timeout)
        if ok:
            c.spin_until(lambda: names.TOPIC_TARGET in latest and bool(t0)
                         and len(faults) >= 2, 1.0)
    where = f'ROS_DOMAIN_ID {domain_id}'
    if info.get('run_dir'):
        where += f", run {info['run_dir']}"
    if info.get('scenario'):
        where += f", scenario {info['scenario']} ({info.get('mode', '?')})"
    if not ok:
        print(f'crane-sil: error: no state from {where} within {args.timeout:g} s',
              file=sys.stderr)
        return 1
    js = latest[names.TOPIC_JOINT_STATES]
    print(f'graph: {where}')
    for line in latched_lines(faults):      # first: nothing commands the crane meanwhile
        print(line)
    print(graph_time_line(stamp_to_ns(js.header.stamp), t0[-1] if t0 else None))
    print(f'| {"joint":<12} | {"position":>12} | {"velocity":>12} | {"effort":>12} |')
    print(f'|{"-" * 14}|{"-" * 14}|{"-" * 14}|{"-" * 14}|')
    for msg in (js, latest[names.TOPIC_SWING_STATES]):
        for i, name in enumerate(msg.name):
            vals = [_at(msg.position, i), _at(msg.velocity, i), _at(msg.effort, i)]
            cells = ' | '.join(f'{v:>12.5g}' if v is not None else f'{"":>12}' for v in vals)
            print(f'| {name:<12} | {cells} |')
    target = latest.get(names.TOPIC_TARGET)
    if target is not None:
        print('target: ' + ', '.join(f'{j}={v:g}' for j, v in zip(target.name, target.position))
              + f' (answering the setpoint stamped {stamp_to_ns(target.header.stamp)} ns)')
    return 0


def _plant_t0(msg: Any) -> list[int]:
    """The plant's state-0 stamp from one ``/diagnostics`` message (empty: not in it)."""
    from crane_ros.contract.diagnostics import parse_plant, PLANT_STATUS_NAME
    out = []
    for st in msg.status:
        if st.name == PLANT_STATUS_NAME:
            level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
            report = parse_plant(level, st.message, {kv.key: kv.value for kv in st.values})
            if report.started:
                out.append(report.t0_ns)
    return out


def graph_time_line(stamp_ns: int, t0_ns: int | None) -> str:
    """``'graph time: 12.345 s (state stamp N ns)'``: the state's graph time, as the
    launcher's progress shows it (stamp minus the plant's state 0; a real-time stamp is
    wall-clock time). Without the plant's status the stamp alone."""
    if t0_ns is None:
        return (f'graph time: unknown (no plant status on {names.TOPIC_DIAGNOSTICS}); '
                f'state stamp {stamp_ns} ns')
    return f'graph time: {(stamp_ns - t0_ns) * 1e-9:.3f} s (state stamp {stamp_ns} ns)'


def _at(seq: Sequence[float], i: int) -> float | None:
    try:
        v = float(seq[i])
    except (IndexError, TypeError):
        return None
    return v if math.isfinite(v) else None
