"""The node graph of a run: process layout, command lines, merged parameters (no rclpy).

A *layout* is a tuple of process groups, each a tuple of node keys (``plant``, ``controller``,
``fuzzy_tuner``, ``disturbance``, ``recorder``, ``scene``); a group of one node runs that
node's own executable, a larger group runs ``crane_graph KEY...``. Every process gets the
same parameter file (:func:`build_params`): the scenario's typed configuration
(:class:`crane_ros.runconfig.RunConfig`, already merged from the shipped ``config/*.yaml``,
the scenario's keys and its ``parameters`` overrides, and validated) written out.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
import dataclasses
import importlib.util
import os
from pathlib import Path
import shutil
import sys
from typing import Any

import yaml

from crane_ros.contract.names import ACTUATED_JOINTS, TOPIC_JOINT_STATES
from crane_ros.contract.sources import RUN_TOKEN_ENV
from crane_ros.launcher.process import ProcessSpec
from crane_ros.runconfig import load_param_files, ros_parameters, shipped_param_files
from crane_ros.runconfig.paths import config_file
from crane_ros.runconfig.scenario import LOCKSTEP_LAMBDA1_WAIT, Scenario

__all__ = [
    'DIAGNOSTICS_PUBLISHERS',
    'FAULT_PUBLISHERS',
    'JOINT_STATE_SUBSCRIPTIONS',
    'LOCKSTEP_LAMBDA1_WAIT',
    'NODE_KEYS',
    'NODE_MESSAGE_PACKAGES',
    'OPTIONAL_NODES',
    'available_nodes',
    'build_params',
    'child_env',
    'default_layout',
    'dump_yaml',
    'executable',
    'external_layout',
    'filter_layout',
    'format_layout',
    'initial_setpoint',
    'load_param_files',
    'local_subscriptions',
    'node_name',
    'parse_layout',
    'plant_mode',
    'process_specs',
    'prune_recorded_topics',
    'recorded_topics',
    'recorder_publishers',
    'shipped_param_files',
    'state_subscriptions',
    'udp_profile',
    'write_params',
]

NODE_KEYS = ('plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder', 'scene', 'live')
#: Nodes that publish /crane/fault.
FAULT_PUBLISHERS = ('plant', 'controller')
#: Nodes that publish /diagnostics (their health, 5 Hz).
DIAGNOSTICS_PUBLISHERS = ('plant', 'controller', 'fuzzy_tuner')
#: Nodes a run can do without (a warning says what is lost).
OPTIONAL_NODES = ('fuzzy_tuner', 'disturbance', 'recorder', 'scene', 'live')
#: Subscriptions to /crane/joint_states each node creates (for the plant's min_subscribers).
JOINT_STATE_SUBSCRIPTIONS = {'plant': 0, 'controller': 1, 'fuzzy_tuner': 1, 'disturbance': 1,
                             'recorder': 1, 'scene': 1, 'live': 1}

Layout = tuple[tuple[str, ...], ...]


def state_subscriptions(layout: Layout) -> int:
    """Subscriptions of /crane/joint_states the plant can see (over DDS or on its own local
    bus): one per node of ``layout`` that takes the states, less those that take them from a
    composed controller instead (a tuner composed with the controller but not the plant)."""
    from crane_ros.nodes.local import local_subscriptions as group_local
    n = sum(JOINT_STATE_SUBSCRIPTIONS[k] for group in layout for k in group)
    return n - sum(group_local(group).count(TOPIC_JOINT_STATES)
                   for group in layout if 'plant' not in group)


def local_subscriptions(layout: Layout, recorded: Iterable[str] = ()) -> list[str]:
    """DDS subscriptions the processes of ``layout`` do not create (local delivery), one
    entry per subscription (:func:`crane_ros.nodes.local.local_subscriptions`)."""
    from crane_ros.nodes.local import local_subscriptions as group_local
    recorded = list(recorded)
    return [t for group in layout for t in group_local(group, recorded)]


def node_name(key: str) -> str:
    """ROS node name of a node key: ``'plant'`` -> ``'crane_plant'``."""
    return f'crane_{key}'


def default_layout() -> Layout:
    """Every node in one ``crane_graph`` process, with local delivery between them.

    Measured (docs/performance.md, 2026-12-16): lock-step 2336 steps/s against 529 for main's
    three processes (plant + controller; tuner + disturbance; recorder) on the same machine;
    each 1 kHz message then crosses no process and no middleware. The scene node (when
    recording) joins them: it takes the plant's bytes locally, where a process of its own
    made the plant write two 1 kHz topics to DDS for it.
    """
    return (('plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder', 'scene', 'live'),)


def parse_layout(text: str) -> Layout:
    """Parse ``'plant,controller;fuzzy_tuner,disturbance;recorder'`` into a layout.

    Raises
    ------
    ValueError
        On an unknown node key, a node given twice, or a layout without plant or controller.
    """
    groups = []
    seen: set[str] = set()
    for part in text.split(';'):
        keys = tuple(k.strip() for k in part.split(',') if k.strip())
        if not keys:
            continue
        for k in keys:
            if k not in NODE_KEYS:
                raise ValueError(f'layout: unknown node {k!r} (nodes: {", ".join(NODE_KEYS)})')
            if k in seen:
                raise ValueError(f'layout: node {k!r} appears twice')
            seen.add(k)
        groups.append(keys)
    for k in ('plant', 'controller'):
        if k not in seen:
            raise ValueError(f'layout: the graph needs the {k} node')
    return tuple(groups)


def external_layout(layout: Layout) -> Layout:
    """``layout`` for a foreign controller (``--controller external``): ``crane_controller``,
    a reference generator only, in a process of its own after the others.

    Composed nodes take a topic of ``crane_controller`` from the local bus (the plant its
    commands, a recorder the commands it would record), and nothing arrives there in this
    mode: in a process of its own, every node takes the foreign node's
    ``/crane/effort_command`` over DDS. Deciding it here, where the graph is assembled,
    keeps the nodes free of a branch on the controller type.
    """
    out = filter_layout(layout, [k for g in layout for k in g if k != 'controller'])
    return (*out, ('controller',))


def format_layout(layout: Layout) -> str:
    """Inverse of :func:`parse_layout`."""
    return ';'.join(','.join(g) for g in layout)


def filter_layout(layout: Layout, wanted: Iterable[str]) -> Layout:
    """Keep only the ``wanted`` nodes (in layout order), dropping empty groups."""
    wanted = set(wanted)
    out = tuple(tuple(k for k in g if k in wanted) for g in layout)
    return tuple(g for g in out if g)


#: Message packages a node needs beyond the contract's (a node without them is not available).
NODE_MESSAGE_PACKAGES: dict[str, tuple[str, ...]] = {'scene': ('visualization_msgs',),
                                                     'live': ('foxglove',)}


def available_nodes() -> set[str]:
    """Node keys whose module (``crane_ros.nodes.<key>_node``) and message packages are
    installed."""
    out = set()
    for key in NODE_KEYS:
        try:
            if importlib.util.find_spec(f'crane_ros.nodes.{key}_node') is not None and all(
                    importlib.util.find_spec(pkg) is not None
                    for pkg in NODE_MESSAGE_PACKAGES.get(key, ())):
                out.add(key)
        except (ImportError, ValueError):
            pass
    return out


def recorded_topics(params: Mapping[str, Any]) -> list[str]:
    """The recorder's topics in a run's parameters (unset: every contract topic)."""
    from crane_ros.contract.names import ALL_TOPICS

    rec = params.get('crane_recorder', {}).get('ros__parameters', {})
    return list(rec.get('topics') or ALL_TOPICS)


def plant_mode(params: Mapping[str, Any]) -> str | None:
    """The plant's ``mode`` (``realtime`` | ``lockstep``) in a run's parameters."""
    mode = params.get('crane_plant', {}).get('ros__parameters', {}).get('mode')
    return None if mode is None else str(mode)


def prune_recorded_topics(params: dict[str, dict[str, Any]], wanted: Iterable[str], *,
                          external: bool = False) -> None:
    """Drop ``/crane/scene`` from the recorder's topics when the graph has no scene node,
    and ``/crane/controller/surfaces`` with an ``external`` controller.

    Nothing would publish them, and without visualization_msgs the recorder could not even
    subscribe to the scene (the start gate would then wait for a subscription that never
    comes).
    """
    from crane_ros.contract.names import TOPIC_SCENE, TOPIC_SURFACES

    rec = params.get('crane_recorder', {}).get('ros__parameters')
    if rec is None:
        return
    drop = ({TOPIC_SCENE} if 'scene' not in set(wanted) else set()) | (
        {TOPIC_SURFACES} if external else set())
    topics = recorded_topics(params)
    if drop & set(topics):
        rec['topics'] = [t for t in topics if t not in drop]


def recorder_publishers(layout: Layout, params: Mapping[str, Any], *,
                        external: bool = False) -> list[str]:
    """The recorder's ``expected_publishers`` for ``layout``: ``'topic=N'`` per recorded
    topic it takes over DDS, N its publishers among the layout's nodes (with an ``external``
    controller: the foreign node's ``/crane/effort_command`` instead of the controller's).

    Left out: the joint states (the subscription held back until the others matched), the
    latched topics (a late match still gets their last message), topics a composed
    publisher hands the recorder locally, and ``/clock`` in real time (no publisher).
    """
    from crane_ros.contract.names import (
        LATCHED_TOPICS,
        TOPIC_CLOCK,
        TOPIC_DIAGNOSTICS,
        TOPIC_EFFORT_COMMAND,
        TOPIC_FAULT,
    )
    from crane_ros.nodes.local import local_subscriptions as group_local
    from crane_ros.nodes.local import PUBLISHED_BY

    group = next((g for g in layout if 'recorder' in g), None)
    if group is None:
        return []
    topics = recorded_topics(params)
    lockstep = plant_mode(params) == 'lockstep'
    local_here = set(group_local(group, topics))
    nodes = [k for g in layout for k in g]
    out = []
    for topic in topics:
        if (topic == TOPIC_JOINT_STATES or topic in LATCHED_TOPICS or topic in local_here
                or (topic == TOPIC_CLOCK and not lockstep)):
            continue
        pubs = {TOPIC_FAULT: FAULT_PUBLISHERS, TOPIC_DIAGNOSTICS: DIAGNOSTICS_PUBLISHERS}.get(
            topic, (PUBLISHED_BY.get(topic),))
        n = sum(1 for k in nodes if k in pubs)
        if external and topic == TOPIC_EFFORT_COMMAND:
            n = 1   # the foreign controller's (crane_controller publishes no command)
        if n:
            out.append(f'{topic}={n}')
    return out


def executable(name: str) -> list[str]:
    """Command that runs the console script ``name`` of this installation.

    Looks next to the interpreter (a venv's ``bin/``), in ``<prefix>/lib/crane_ros`` (colcon
    and ``setup.cfg`` script dir), then on ``PATH``; falls back to running the entry point
    with this interpreter.
    """
    here = Path(sys.executable).parent
    for cand in (here / name, Path(sys.prefix) / 'lib' / 'crane_ros' / name):
        if cand.is_file() and os.access(cand, os.X_OK):
            return [str(cand)]
    found = shutil.which(name)
    if found:
        return [found]
    module = 'container' if name == 'crane_graph' else name.replace('crane_', '') + '_node'
    return [sys.executable, '-c',
            f'import sys; from crane_ros.nodes.{module} import main; sys.exit(main())']


def process_specs(layout: Layout, params_file: Path,
                  recorder_args: Iterable[str] = ()) -> list[ProcessSpec]:
    """One :class:`ProcessSpec` per group of ``layout``, all reading ``params_file``;
    the recorder's process also gets ``recorder_args`` (ROS arguments after the file).

    Groups with the recorder are stopped last; groups without plant, controller or recorder
    are not critical.
    """
    specs = []
    for group in layout:
        if len(group) == 1:
            argv = executable(node_name(group[0]))
        else:
            argv = [*executable('crane_graph'), *group]
        argv += ['--ros-args', '--params-file', str(params_file)]
        if 'recorder' in group:
            argv += list(recorder_args)
        name = '_'.join(group)
        critical = bool({'plant', 'controller', 'recorder'} & set(group))
        specs.append(ProcessSpec(name=name, argv=tuple(argv),
                                 nodes=tuple(node_name(k) for k in group),
                                 stop_order=1 if 'recorder' in group else 0,
                                 critical=critical))
    return specs


# ----------------------------------------------------------------------------- parameters

def initial_setpoint(scenario: Scenario) -> list[float]:
    """The scenario's t = 0 setpoint as a full ``[x, y, psi]`` (a joint it does not name holds
    its initial position), or ``[]`` without one. The launcher publishes it on
    ``/crane/setpoint`` before the plant starts (so the bag holds it)."""
    target = scenario.initial_target
    if not target:
        return []
    chi = scenario.initial_state
    return [float(target.get(j, chi[i])) for i, j in enumerate(ACTUATED_JOINTS)]


def build_params(scenario: Scenario, *, min_subscribers: int, bag_path: Path | None = None,
                 run_info_file: Path | None = None, stop_at_end: bool = False
                 ) -> dict[str, dict[str, Any]]:
    """The ROS parameter file of a run, as ``{node: {'ros__parameters': {...}}}``.

    The scenario's typed configuration, with what only the launcher knows (the number of
    joint-state subscribers to wait for, the bag and run-info paths, and with
    ``stop_at_end`` in lock-step the plant's ``lockstep_end``: the scenario's duration, so
    the plant takes no step after the run's last state: nothing is produced that the bag
    could miss, and the writers stay alive to repair what the recorder lags; 0, never, for
    an open-ended run, and the controller's ``hold_gap``: in real time the plant's
    ``command_timeout``, beyond which the plant holds, 0 in lock-step); nothing is validated
    again (the configuration was, when the scenario was built).
    """
    cfg = scenario.config
    rec = cfg.recorder
    end = float(scenario.duration) if stop_at_end and scenario.mode == 'lockstep' else 0.0
    cfg = dataclasses.replace(
        cfg, plant=dataclasses.replace(cfg.plant, min_subscribers=int(min_subscribers),
                                       lockstep_end=end),
        # in lock-step a plant stepping without the command (its wall time-out) holds at
        # once; in real time once the command is command_timeout old
        controller=dataclasses.replace(
            cfg.controller,
            hold_gap=0.0 if scenario.mode == 'lockstep' else cfg.plant.command_timeout),
        recorder=dataclasses.replace(
            rec, bag_path=str(bag_path) if bag_path is not None else rec.bag_path,
            run_info_file=str(run_info_file) if run_info_file is not None
            else rec.run_info_file))
    return ros_parameters(cfg, use_sim_time=scenario.mode == 'lockstep')


class _NoAliasDumper(yaml.SafeDumper):
    """The rcl YAML parser refuses anchors and aliases: write every value out."""

    def ignore_aliases(self, data: Any) -> bool:
        return True


def dump_yaml(data: Any) -> str:
    """YAML text without anchors/aliases, keys in insertion order."""
    return yaml.dump(data, Dumper=_NoAliasDumper, sort_keys=False, default_flow_style=None,
                     width=99)


def write_params(params: Mapping[str, Any], path: Path) -> Path:
    """Write the merged parameter file (ROS 2 ``--params-file`` format)."""
    path = Path(path)
    path.write_text('# Merged parameters of this run, written by crane-sil (shipped config + '
                    'scenario).\n' + dump_yaml(dict(params)), encoding='utf-8')
    return path


# ----------------------------------------------------------------------------- environment

PUBLICATION_MODE_ENV = 'RMW_FASTRTPS_PUBLICATION_MODE'
"""rmw_fastrtps's publication mode; ``ASYNCHRONOUS`` for real-time children over shared
memory only (:func:`child_env`)."""

PROFILES_ENV = 'FASTRTPS_DEFAULT_PROFILES_FILE'
"""Fast DDS's default XML profile file (the name Fast DDS 2.14 of the Jazzy wheels reads)."""

TRANSPORT_ENV = 'CRANE_DDS_TRANSPORT'
"""``udp`` (default) or ``shm``: the graph's transport for the LOCALHOST discovery range."""

UDP_PROFILE = 'fastdds_localhost_udp.xml'
"""The shipped Fast DDS profile of the graph's processes: UDPv4 on 127.0.0.1 only."""


def udp_profile(base: Mapping[str, str], discovery_range: str = 'LOCALHOST',
                static_peers: str | None = None) -> Path | None:
    """The Fast DDS profile the graph's processes get, or None for rmw's own transports.

    The shipped :data:`UDP_PROFILE` (UDPv4 on 127.0.0.1 only) for the ``LOCALHOST`` range
    without static peers, unless ``CRANE_DDS_TRANSPORT=shm`` or the environment names a
    profile file of its own (a non-empty ``FASTRTPS_DEFAULT_PROFILES_FILE`` other than this
    one, which the launcher itself puts into its own environment).

    Raises
    ------
    ValueError
        If ``CRANE_DDS_TRANSPORT`` is neither ``udp`` nor ``shm``, or the profile is missing
        from the config directory.
    """
    transport = base.get(TRANSPORT_ENV, 'udp').strip().lower() or 'udp'
    if transport not in ('udp', 'shm'):
        raise ValueError(f"{TRANSPORT_ENV}: must be 'udp' or 'shm', got {transport!r}")
    if transport == 'shm' or discovery_range != 'LOCALHOST' or static_peers:
        return None
    try:
        path = config_file(UDP_PROFILE)
    except FileNotFoundError as exc:
        raise ValueError(f'{exc}; set {TRANSPORT_ENV}=shm to run without it') from None
    own = base.get(PROFILES_ENV, '').strip()
    return None if own and own != str(path) else path


def child_env(base: Mapping[str, str], domain_id: int, ros_log_dir: Path, *,
              discovery_range: str = 'LOCALHOST', static_peers: str | None = None,
              same_venv: bool = True, asynchronous: bool = False,
              run_token: str | None = None) -> dict[str, str]:
    """Environment of the graph's processes: own domain, discovery range, logs in the run.

    ``run_token`` goes to ``CRANE_RUN_TOKEN`` (:mod:`crane_ros.contract.sources`: the controller
    stamps its commands with it, the plant believes no others); None (a controller outside
    the graph) removes it, and the plant binds to the first command source.
    ``same_venv=False`` strips the rclpy-wheel bootstrap variables, which break a child
    interpreter from another environment (PLATFORM.md). ``ROS_LOCALHOST_ONLY`` is removed
    (rcl lets it override the discovery range).

    With :func:`udp_profile` (the ``LOCALHOST`` range, no static peers) the processes talk
    UDPv4 over the loopback interface only, with the discovery range ``SYSTEM_DEFAULT`` so
    that rmw_fastrtps keeps the profile's transports (for ``LOCALHOST`` it sets shared memory
    + UDP itself): a listener process stopped inside its shared-memory port's lock would
    block every writer to that port. Over UDP a write never waits for
    a reader, and synchronous publication (rmw's default) is kept: in the SIL layout it cut
    late commands from 13 % to 3 % (docs/performance.md, 2026-12-19 late). Without the
    profile (``CRANE_DDS_TRANSPORT=shm``, a profile of the user's own) ``asynchronous`` (real
    time) sets Fast DDS's asynchronous publication mode unless the environment sets one, so
    that such a block falls on Fast DDS's sender thread instead of the plant's step.

    Raises
    ------
    ValueError
        See :func:`udp_profile`.
    """
    profile = udp_profile(base, discovery_range, static_peers)
    env = dict(base)
    env.pop('ROS_LOCALHOST_ONLY', None)
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range
    if static_peers:
        env['ROS_STATIC_PEERS'] = static_peers
    else:
        env.pop('ROS_STATIC_PEERS', None)
    if profile is not None:
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'SYSTEM_DEFAULT'
        env[PROFILES_ENV] = str(profile)
    elif Path(env.get(PROFILES_ENV, '')).name == UDP_PROFILE:
        del env[PROFILES_ENV]   # an earlier run's, left in the launcher's own environment
    env['ROS_LOG_DIR'] = str(ros_log_dir)
    if run_token:
        env[RUN_TOKEN_ENV] = run_token
    else:
        env.pop(RUN_TOKEN_ENV, None)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    if asynchronous and profile is None:
        # With shared memory: writes are sent by Fast DDS's own thread,
        # so a subscriber stopped inside its port's lock blocks that thread, not the plant's
        # step; not in lock-step, where it halves the speed of a graph over several processes
        # (docs/performance.md). The user's own setting wins.
        env.setdefault(PUBLICATION_MODE_ENV, 'ASYNCHRONOUS')
    if not same_venv:
        env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
        env.pop('LD_LIBRARY_PATH', None)
    return env
