"""crane-sil run / up / setpoint / status: run scenarios and command a running graph."""

from __future__ import annotations

import argparse
import logging
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, TYPE_CHECKING

from crane_ros.cli import controller_args
from crane_ros.cli.graph_client import (
    Client,
    cmd_status,
    graph_stamp,
    run_info_of,
    target_graph,
)
from crane_ros.cli.live import add_live_options, live_params
from crane_ros.contract import names
from crane_ros.parameters import choices
from crane_ros.runconfig import paths

if TYPE_CHECKING:

    from crane_ros.launcher.options import RunOptions
    from crane_ros.runconfig.scenario import Scenario

__all__ = ['UP_SCENARIO', 'cmd_run', 'cmd_setpoint', 'cmd_status', 'cmd_up', 'register',
           'setpoint_answer', 'setpoint_readers']

DEFAULT_SCENARIO = 'paper_5_1_step'

#: The graph ``crane-sil up`` starts without a scenario: hanging load, real time, hold. The
#: swing-aware flat reference, as in every shipped scenario: for a 3 m / 2 m move the s-curve
#: it had swung the load 9.5 deg with 11 % overshoot (flat: 5.9 deg, 0.3-0.6 %); a setpoint
#: costs both about the same (the flat planner's 3-4 ms since its fix).
UP_SCENARIO: dict[str, Any] = {
    'name': 'up', 'description': 'interactive graph (crane-sil up)', 'mode': 'realtime',
    'duration': 24 * 3600.0, 'controller': {'type': 'afbhsmc', 'trajectory': 'flat'},
    'initial_state': [0.0, 0.0, 5.0, 0.0, 0.0, 0.0],
}

_JOINT_OPTIONS = {
    'trolley_x': ('--trolley', '--trolley-x', '-x'),
    'bridge_y': ('--bridge', '--bridge-y', '-y'),
    'drum_psi': ('--drum', '--drum-psi', '--psi', '--hoist'),
}


def _graph_options(p: argparse.ArgumentParser, *, mode_default: str | None) -> None:
    p.add_argument('--mode', choices=choices.TIME_MODES, default=mode_default,
                   help="time mode (default: the scenario's)")
    controller_args.add_options(p)
    p.add_argument('--out', type=Path, default=Path('runs'), metavar='DIR',
                   help='parent of the run directory (default: ./runs)')
    p.add_argument('--seed', type=int, metavar='N', help="random seed (default: the scenario's)")
    p.add_argument('--no-record', action='store_true', help='do not start the recorder')
    p.add_argument('--layout', metavar='GROUPS',
                   help="process layout, e.g. 'plant,controller;fuzzy_tuner,disturbance;"
                        "recorder' (';' separates processes)")
    p.add_argument('--domain', type=int, metavar='ID',
                   help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else a free one); a '
                        'domain another graph is on is refused (exit 2)')
    p.add_argument('--join-domain', action='store_true',
                   help='run on the given domain although another graph is already on it '
                        '(the graphs see each other; for a deliberate mixed graph)')
    p.add_argument('--network', choices=('localhost', 'subnet'), default='localhost',
                   help='discovery range (default: localhost; subnet opens the graph to the '
                        'local network: docs/security.md)')
    p.add_argument('--static-peers', metavar='ADDRS',
                   help='ROS_STATIC_PEERS for a cross-host graph (semicolon-separated)')
    p.add_argument('--keep-going', action='store_true',
                   help='report faults and the death of the tuner or disturbance process '
                        'but keep running (exit code still non-zero)')
    p.add_argument('--progress', choices=('auto', 'bar', 'plain'), default='auto',
                   help='progress display (default: a bar on a terminal, else plain lines)')
    p.add_argument('--progress-interval', type=float, default=5.0, metavar='S',
                   help='seconds between plain progress lines (default 5)')
    p.add_argument('--startup-timeout', type=float, default=60.0, metavar='S',
                   help='seconds to wait for the first state (default 60; with --controller '
                        'external: for the foreign controller node too)')
    controller_args.add_command_option(p)
    add_live_options(p)   # --live / --no-live, --live-host, --live-port, --live-rate


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add ``run``, ``up``, ``setpoint`` and ``status`` to the crane-sil parser."""
    p = subparsers.add_parser(
        'run', help='run a scenario for its duration: record a bag, print metrics and plots',
        description='Start the node graph for SCENARIO (a file or a shipped name), run it '
                    'for its duration, record a bag, stop the graph, print the metrics table '
                    'and write the plots next to the bag.')
    p.add_argument('scenario', nargs='?', default=DEFAULT_SCENARIO,
                   help=f'scenario file or shipped name (default: {DEFAULT_SCENARIO}); '
                        'shipped: ' + ', '.join(paths.shipped_scenarios()))
    _graph_options(p, mode_default=None)
    p.add_argument('--duration', type=float, metavar='S',
                   help="graph seconds to run (default: the scenario's)")
    p.add_argument('--no-analysis', action='store_true', help='skip metrics and plots')
    p.set_defaults(func=cmd_run)

    p = subparsers.add_parser(
        'up', help='start a crane that you command (setpoint, status) until Ctrl-C',
        description='Start the node graph (real time by default) and run until Ctrl-C; '
                    'command it with "crane-sil setpoint", watch it with "crane-sil status". '
                    'It records a bag unless --no-record, and serves the graph live to '
                    'Foxglove (ws://127.0.0.1:8765, "crane-sil layout") unless --no-live. '
                    'Recoverable faults (a command '
                    'time-out, a stale state) and refused setpoints are reported as warnings '
                    'and the graph goes on; it exits 0 after Ctrl-C when states were '
                    'recorded and no fatal fault happened, else 1.')
    p.add_argument('scenario', nargs='?', help='optional scenario (initial state, controller, '
                                               'setpoints over time); default: hold position')
    _graph_options(p, mode_default=None)
    p.set_defaults(func=cmd_up)

    p = subparsers.add_parser(
        'setpoint', help='send targets (trolley, bridge, drum) to a running graph; waits for '
                         'the controller to accept or refuse them',
        description='Publish a setpoint to the graph started by "crane-sil up" or "run" '
                    '(--domain or --run, else the live run on $ROS_DOMAIN_ID, else the only '
                    'live run of the state file; several: refused, naming them) and '
                    'wait for the controller\'s answer: prints "accepted: ..." and exits 0, '
                    'or prints the reason and exits 1 (rejected, e.g. out of the workspace, '
                    'or no answer within --timeout). Targets apply on arrival; joints not '
                    'given keep their target. A target outside the workspace of a graph '
                    'whose run directory is known is refused without being sent.')
    for joint, opts in _JOINT_OPTIONS.items():
        unit = 'rad' if joint == 'drum_psi' else 'm'
        p.add_argument(*opts, dest=joint, type=float, metavar=unit.upper(),
                       help=f'{joint} target [{unit}]')
    _target_options(p)
    p.add_argument('--timeout', type=float, default=5.0, metavar='S',
                   help='seconds to wait for the controller (default 5)')
    p.set_defaults(func=cmd_setpoint)

    p = subparsers.add_parser(
        'status', help='print the latest joint and swing states of a running graph',
        description='Print the graph time and the latest joint and swing states of a '
                    'running graph (found as for "crane-sil setpoint").')
    _target_options(p)
    p.add_argument('--timeout', type=float, default=5.0, metavar='S',
                   help='seconds to wait for a state (default 5)')
    p.set_defaults(func=cmd_status)


def _target_options(p: argparse.ArgumentParser) -> None:
    p.add_argument('--domain', type=int, metavar='ID', help='ROS_DOMAIN_ID of the graph')
    p.add_argument('--run', type=Path, metavar='DIR',
                   help="the graph's run directory (its run_info.yaml names the domain)")


def _err(text: str) -> int:
    print(f'crane-sil: error: {text}', file=sys.stderr, flush=True)
    return 2


def _options(args: argparse.Namespace, sc: Scenario, scenario_file: str | None, *,
             open_ended: bool) -> RunOptions:
    from crane_ros.launcher import graph
    from crane_ros.launcher.options import RunOptions

    for option in ('startup_timeout', 'progress_interval'):
        value = getattr(args, option)
        if not math.isfinite(value) or value <= 0:    # nan: never times out
            raise ValueError(f"--{option.replace('_', '-')}: must be a positive number of "
                             f'seconds, got {value:g}')
    layout = graph.parse_layout(args.layout) if args.layout else None
    command = controller_args.controller_command(args, sc.controller.controller_type)
    graph.udp_profile(os.environ, args.network.upper(), args.static_peers)   # refused here
    tty = {'auto': None, 'bar': True, 'plain': False}[args.progress]
    return RunOptions(
        scenario=sc, scenario_file=scenario_file, out_dir=args.out, record=not args.no_record,
        layout=layout, controller_command=command, domain_id=args.domain,
        join_domain=args.join_domain, discovery_range=args.network.upper(),
        static_peers=args.static_peers, open_ended=open_ended, keep_going=args.keep_going,
        startup_timeout=args.startup_timeout, tty=tty,
        progress_interval=args.progress_interval,
        analyze=not getattr(args, 'no_analysis', False), argv=['crane-sil', *sys.argv[1:]],
        live=live_params(args, default=open_ended))   # on by default for up


def _load(args: argparse.Namespace, default: dict[str, Any] | None = None
          ) -> tuple[Scenario, str | None]:
    from crane_ros.runconfig.scenario import load_scenario, parse_scenario

    if args.scenario is None and default is not None:
        return parse_scenario(default, '<crane-sil up>'), None
    path = paths.scenario_file(args.scenario)
    return load_scenario(path), str(path)


def _overrides(args: argparse.Namespace, sc: Scenario, source: str | None) -> Scenario:
    from crane_ros.runconfig.scenario import ScenarioError

    try:
        return sc.with_overrides(mode=args.mode, controller_type=args.controller,
                                 controller_params=controller_args.law_params(
                                     args, sc.controller.law_params),
                                 seed=args.seed, duration=getattr(args, 'duration', None),
                                 gain_set=args.gain_set, trajectory=args.trajectory)
    except ScenarioError as exc:   # the options changed the scenario: say so (--duration 0)
        where = source or '<crane-sil up>'
        raise exc.within('', f'{where} with the command-line options') from None


def _start(args: argparse.Namespace, *, open_ended: bool,
           default: dict[str, Any] | None = None) -> int:
    from crane_ros.launcher.runner import run
    from crane_ros.runconfig.scenario import ScenarioError

    if not logging.getLogger().handlers:
        logging.basicConfig(level=logging.WARNING, format='crane-sil: %(levelname)s: %(message)s')

    try:
        sc, source = _load(args, default)
        sc = _overrides(args, sc, source)
        options = _options(args, sc, source, open_ended=open_ended)
    except FileNotFoundError as exc:
        return _err(str(exc))
    except ScenarioError as exc:
        return _err(str(exc))
    except ValueError as exc:
        return _err(str(exc))
    return run(options).exit_code


def cmd_run(args: argparse.Namespace) -> int:
    """``crane-sil run``."""
    return _start(args, open_ended=False)


def cmd_up(args: argparse.Namespace) -> int:
    """``crane-sil up``."""
    if args.scenario is None and args.mode is None:
        args.mode = 'realtime'
    # An interactive graph survives recoverable faults (e.g. a command time-out on a busy
    # machine: the plant holds safely and resumes); they are reported as warnings.
    args.keep_going = True
    return _start(args, open_ended=True, default=UP_SCENARIO)


# ----------------------------------------------------------------------------- clients

def setpoint_readers(run_info: dict[str, Any]) -> int:
    """Subscriptions of ``/crane/setpoint`` a graph has, from its run info (at least 1).

    The controller, and the recorder when the layout has one that records the topic: the
    CLI keeps its setpoint until all of them have it (a recorder discovered after the CLI's
    publisher went would miss it).
    """
    layout = str(run_info.get('layout') or '')
    nodes = {k.strip() for group in layout.split(';') for k in group.split(',')}
    if 'recorder' not in nodes:
        return 1
    params = run_info.get('parameters')
    rec = params.get('crane_recorder', {}) if isinstance(params, dict) else {}
    topics = rec.get('ros__parameters', {}).get('topics') if isinstance(rec, dict) else None
    return 2 if not isinstance(topics, list) or names.TOPIC_SETPOINT in topics else 1


def setpoint_answer(stamp: int, targets: dict[str, float], kind: str, stamp_seen: int | None,
                    payload: Any) -> tuple[bool, str] | None:
    """Whether one message answers the setpoint ``targets`` stamped ``stamp``.

    Parameters
    ----------
    kind
        ``'target'`` (a ``/crane/target`` message: ``payload`` = its positions, x, y, psi) or
        ``'fault'`` (a ``/crane/fault`` text: ``payload`` = the string).
    stamp_seen
        The target's header stamp (``'fault'``: ignored, the stamp is read from the text).

    Returns
    -------
    ``(True, target text)`` accepted, ``(False, reason)`` rejected, None: not an answer to it.
    """
    from crane_ros.contract.faults import parse_fault

    if kind == 'target':
        if stamp_seen != stamp:
            return None
        pos = list(payload)
        for joint, value in targets.items():
            i = names.ACTUATED_JOINTS.index(joint)
            if i >= len(pos) or pos[i] != value:
                return None
        return True, ', '.join(f'{j}={v:g}' if math.isfinite(v) else f'{j}=held'
                               for j, v in zip(names.ACTUATED_JOINTS, pos))
    fault = parse_fault(str(payload))
    if fault.rejection and fault.setpoint_stamp == stamp:
        return False, fault.text
    return None


def _local_refusal(targets: dict[str, float], info: dict[str, Any]) -> tuple[int, str] | None:
    """The one setpoint rule, applied here: ``(exit code, text)`` if refused, else None.

    A non-finite value is bad input (2). With the graph's run directory known, its parameter
    file gives the controller's workspace, and a target outside it is refused (1) as the
    controller would refuse it; without one (``--domain``) the controller decides.
    """
    from crane_ros.contract.decode import Rejected
    from crane_ros.plant.workspace import check_target, Workspace
    from crane_ros.runconfig import workspace_from_parameters

    unbounded = (-math.inf, math.inf)
    for joint, value in targets.items():
        try:
            check_target(joint, value, Workspace(unbounded, unbounded, unbounded))
        except Rejected as exc:
            return 2, f'{_JOINT_OPTIONS[joint][0]}: {exc}'
    run_dir = info.get('run_dir')
    try:
        ws = workspace_from_parameters(run_info_of(run_dir).get('parameters') or {})
    except (ValueError, KeyError, TypeError, AttributeError):
        return None      # no readable parameter file: the controller's answer decides
    text = ', '.join(f'{j}={v:g}' for j, v in targets.items())
    for joint, value in targets.items():
        try:
            check_target(joint, value, ws)
        except Rejected as exc:
            return 1, (f'setpoint {text} rejected: {exc} (the workspace of the graph in '
                       f'{run_dir}; not sent)')
    return None


def cmd_setpoint(args: argparse.Namespace) -> int:
    """``crane-sil setpoint``: publish targets to a running graph and wait for the answer.

    The setpoint is stamped just after the latest state (graph time; it applies at the next
    state, on arrival, and the stamp identifies it). The publisher stays until
    the controller answered: ``/crane/target`` with that stamp (accepted) or a
    ``setpoint_rejected`` fault naming it. Exit 0 accepted, 1 rejected or no answer, 2 bad
    input.
    """
    targets = {j: getattr(args, j) for j in names.ACTUATED_JOINTS
               if getattr(args, j) is not None}
    if not targets:
        return _err('give at least one target: --trolley M, --bridge M, --drum RAD')
    if not math.isfinite(args.timeout) or args.timeout <= 0:
        return _err(f'--timeout: must be a positive number of seconds, got {args.timeout:g}')
    refused = _local_refusal(targets, {})     # a bad value is refused without a graph
    if refused is None:
        try:
            domain_id, info = target_graph(args)
        except LookupError as exc:
            return _err(str(exc))
        refused = _local_refusal(targets, info)
    if refused is not None:
        code, text = refused
        return _err(text) if code == 2 else _fail(text)
    where = f'ROS_DOMAIN_ID {domain_id}'
    with Client(domain_id, info, f'crane_sil_setpoint_{os.getpid()}') as c:
        answer = _SetpointExchange(c, args.timeout, setpoint_readers(
            run_info_of(info.get('run_dir')))).send(targets)
    text = ', '.join(f'{j}={v:g}' for j, v in targets.items())
    if answer is None:
        return _fail(f'no controller answering {names.TOPIC_SETPOINT} on {where} within '
                     f'{args.timeout:g} s (is the graph running?)')
    stamp, result = answer
    if result is None:
        return _fail(f'setpoint {text} not answered by the controller on {where} within '
                     f'{args.timeout:g} s (stamp {stamp} ns)')
    ok, detail = result
    if not ok:
        return _fail(f'setpoint {text} rejected: {detail}')
    print(f'accepted: {text} -> target {detail} (stamp {stamp * 1e-9:.3f} s, {where})')
    return 0


def _fail(text: str) -> int:
    print(f'crane-sil: error: {text}', file=sys.stderr, flush=True)
    return 1


class _SetpointExchange:
    """One setpoint sent to the controller and its answer, within ``timeout`` seconds."""

    def __init__(self, c: Client, timeout: float, readers: int):
        from rclpy.qos import DurabilityPolicy, QoSProfile
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        from crane_ros.nodes.messages import stamp_to_ns
        from crane_ros.nodes.qos import QOS_SETPOINT

        self.c = c
        self.readers = readers
        self.deadline = time.monotonic() + timeout
        self.answers: list[tuple[str, int | None, Any]] = []
        node = c.node

        def on_target(m: Any) -> None:
            self.answers.append(('target', stamp_to_ns(m.header.stamp), tuple(m.position)))

        def on_fault(m: Any) -> None:
            self.answers.append(('fault', None, m.data))

        self.sub_target = node.create_subscription(
            JointState, names.TOPIC_TARGET, on_target,
            QoSProfile(depth=10, durability=DurabilityPolicy.TRANSIENT_LOCAL))
        self.sub_fault = node.create_subscription(String, names.TOPIC_FAULT, on_fault,
                                                  QoSProfile(depth=100))
        self.pub = node.create_publisher(JointState, names.TOPIC_SETPOINT, QOS_SETPOINT)

    def left(self) -> float:
        return max(0.0, self.deadline - time.monotonic())

    def matched(self) -> bool:
        """Every reader of /crane/setpoint (controller, recorder) matched, and the
        controller's answers reach this node."""
        node = self.c.node
        return bool(self.pub.get_subscription_count() >= max(
                        self.readers, node.count_subscribers(names.TOPIC_SETPOINT))
                    and self.sub_target.get_publisher_count() >= 1
                    and self.sub_fault.get_publisher_count() >= max(1, node.count_publishers(
                        names.TOPIC_FAULT)))

    def stamp(self) -> int:
        """A stamp between the latest state and the next (states are 1 ms apart): it applies
        at the next state, off the millisecond grid the launcher's own setpoints use, with
        the pid telling two operators apart; never the stamp of an older answer."""
        offset = 1 + os.getpid() % 999_998
        latest = graph_stamp(self.c, min(self.left(), 2.0))
        # no state yet (the graph waits at its start gate): a stamp in the first millisecond,
        # in the past once the graph runs
        stamp = offset if latest is None else latest + offset
        latched = [s for k, s, _ in self.answers if k == 'target' and s is not None]
        if latched and stamp <= max(latched):
            stamp = max(latched) + 1
        return stamp

    def send(self, targets: dict[str, float]
             ) -> tuple[int, tuple[bool, str] | None] | None:
        """``(stamp, answer)`` (answer None: none in time), None: no controller matched."""
        from rclpy.duration import Duration

        from crane_ros.nodes.messages import make_joint_state

        if not self.c.spin_until(self.matched, self.left()):
            return None
        stamp = self.stamp()
        self.answers.clear()
        self.pub.publish(make_joint_state(stamp, list(targets), targets.values()))

        def answered() -> tuple[bool, str] | None:
            for kind, seen, payload in self.answers:
                got = setpoint_answer(stamp, targets, kind, seen, payload)
                if got is not None:
                    return got
            return None

        self.c.spin_until(lambda: answered() is not None, self.left())
        result = answered()
        # the other readers (the recorder) have it too before the publisher goes
        self.pub.wait_for_all_acked(Duration(seconds=max(self.left(), 0.5)))
        return stamp, result
