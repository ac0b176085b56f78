"""The node graph of a run: process layout, command lines, merged parameters (no rclpy).

A *layout* is a tuple of process groups, each a tuple of node keys (``plant``, ``controller``,
``fuzzy_tuner``, ``disturbance``, ``recorder``, ``scene``); a group of one node runs that
node's own executable, a larger group runs ``crane_graph KEY...``. Every process gets the
same merged parameter file (:func:`build_params`): the shipped ``config/*.yaml`` files, then
what the scenario sets (mode, initial state, controller, disturbance, ...), then the
scenario's ``parameters`` overrides.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
import copy
import importlib.util
import logging
import os
from pathlib import Path
import re
import shutil
import sys
from typing import Any

import yaml

from crane_ros.launcher.process import ProcessSpec
from crane_ros.names import ACTUATED_JOINTS
from crane_ros.scenario import Scenario, ScenarioError

__all__ = [
    'JOINT_STATE_SUBSCRIPTIONS',
    'LOCKSTEP_LAMBDA1_WAIT',
    'NODE_KEYS',
    'NODE_MESSAGE_PACKAGES',
    'NODE_PARAMETER_CLASSES',
    'OPTIONAL_NODES',
    'available_nodes',
    'build_params',
    'check_node_parameters',
    'check_overrides',
    'check_workspace',
    'child_env',
    'default_layout',
    'dump_yaml',
    'executable',
    'filter_layout',
    'format_layout',
    'initial_setpoint',
    'load_param_files',
    'local_subscriptions',
    'node_name',
    'parse_layout',
    'process_specs',
    'prune_recorded_topics',
    'shipped_param_files',
    'write_params',
]

_LOG = logging.getLogger('crane_ros.launcher')

NODE_KEYS = ('plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder', 'scene')
#: Nodes a run can do without (a warning says what is lost).
OPTIONAL_NODES = ('fuzzy_tuner', 'disturbance', 'recorder', 'scene')
#: Subscriptions to /crane/joint_states each node creates (for the plant's min_subscribers).
JOINT_STATE_SUBSCRIPTIONS = {'plant': 0, 'controller': 1, 'fuzzy_tuner': 1, 'disturbance': 1,
                             'recorder': 1, 'scene': 1}

Layout = tuple[tuple[str, ...], ...]

#: Lock-step runs: the controller's wall-time wait for lambda1 [s] (at least).
LOCKSTEP_LAMBDA1_WAIT = 0.5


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
    return (('plant', 'controller', 'fuzzy_tuner', 'disturbance', 'recorder', 'scene'),)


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


def format_layout(layout: Layout) -> str:
    """Inverse of :func:`parse_layout`."""
    return ';'.join(','.join(g) for g in layout)


def filter_layout(layout: Layout, wanted: Iterable[str]) -> Layout:
    """Keep only the ``wanted`` nodes (in layout order), dropping empty groups."""
    wanted = set(wanted)
    out = tuple(tuple(k for k in g if k in wanted) for g in layout)
    return tuple(g for g in out if g)


#: Message packages a node needs beyond the contract's (a node without them is not available).
NODE_MESSAGE_PACKAGES: dict[str, tuple[str, ...]] = {'scene': ('visualization_msgs',)}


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


def prune_recorded_topics(params: dict[str, dict[str, Any]], wanted: Iterable[str]) -> None:
    """Drop ``/crane/scene`` from the recorder's topics when the graph has no scene node.

    Nothing would publish it, and without visualization_msgs the recorder could not even
    subscribe to it (the start gate would then wait for a subscription that never comes).
    """
    from crane_ros.names import ALL_TOPICS, TOPIC_SCENE

    rec = params.get('crane_recorder', {}).get('ros__parameters')
    if rec is None or 'scene' in set(wanted):
        return
    topics = list(rec.get('topics') or ALL_TOPICS)
    if TOPIC_SCENE in topics:
        rec['topics'] = [t for t in topics if t != TOPIC_SCENE]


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


def process_specs(layout: Layout, params_file: Path) -> list[ProcessSpec]:
    """One :class:`ProcessSpec` per group of ``layout``, all reading ``params_file``.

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
        name = '_'.join(group)
        critical = bool({'plant', 'controller', 'recorder'} & set(group))
        specs.append(ProcessSpec(name=name, argv=tuple(argv),
                                 nodes=tuple(node_name(k) for k in group),
                                 stop_order=1 if 'recorder' in group else 0,
                                 critical=critical))
    return specs


# ----------------------------------------------------------------------------- parameters

def shipped_param_files(config_dir: Path, gain_set: str) -> list[Path]:
    """The shipped parameter files of a run, in merge order (missing ones are skipped)."""
    names = ['crane.yaml', 'controller.yaml', f'gains_{gain_set}.yaml', 'fuzzy_tuner.yaml',
             'disturbance.yaml', 'recorder.yaml', 'scene.yaml']
    out = []
    for n in names:
        p = Path(config_dir) / n
        if p.is_file():
            out.append(p)
        else:
            _LOG.warning('shipped parameter file %s not found: its nodes use their defaults', p)
    return out


def load_param_files(files: Sequence[Path]) -> dict[str, dict[str, Any]]:
    """Merge ROS parameter files into ``{node: {param: value}}`` (later files win)."""
    merged: dict[str, dict[str, Any]] = {}
    for path in files:
        data = yaml.safe_load(Path(path).read_text(encoding='utf-8')) or {}
        if not isinstance(data, dict):
            raise ValueError(f'{path}: a parameter file must be a mapping')
        for node, section in data.items():
            params = (section or {}).get('ros__parameters', {}) or {}
            merged.setdefault(str(node), {}).update(params)
    return merged


def check_overrides(scenario: Scenario, shipped: Mapping[str, Mapping[str, Any]],
                    source: str | None = None) -> None:
    """Refuse scenario overrides of parameters that no shipped file declares (typos).

    ROS silently ignores an override of a parameter a node does not declare; the shipped
    files list every parameter (they equal the dataclass defaults), so they are the check.

    Raises
    ------
    ScenarioError
        Naming ``parameters.<node>.<param>``.
    """
    shared = set(shipped.get('/**', {}))
    for node, values in scenario.parameters.items():
        if node not in shipped and node != '/**':
            continue  # nothing shipped for that node: its own validation decides
        known = shared | set(shipped.get(node, {}))
        if node == '/**':
            known = set().union(*(set(v) for v in shipped.values())) if shipped else set()
        for key in values:
            if key not in known:
                raise ScenarioError(f'parameters.{node}.{key}',
                                    f'unknown parameter (known: {", ".join(sorted(known))})',
                                    source)


#: node -> the pure parameter dataclasses it builds with declare_dataclass ('module:Class').
NODE_PARAMETER_CLASSES: dict[str, tuple[str, ...]] = {
    'crane_plant': ('crane_ros.model:CraneParams', 'crane_ros.plant:PlantConfig'),
    'crane_controller': ('crane_ros.model:CraneParams', 'crane_ros.controller:ControllerConfig',
                         'crane_ros.bhsmc:BhsmcGains', 'crane_ros.lqr:LqrParams'),
    'crane_fuzzy_tuner': ('crane_ros.fuzzy:FuzzyParams',),
    'crane_disturbance': ('crane_ros.disturbance:DisturbanceConfig',),
    'crane_recorder': ('crane_ros.bag.recording:RecorderParams',),
    'crane_scene': ('crane_ros.scene:SceneParams',),
}

_PARAM_NAME = re.compile(r"parameter '([^']+)'")


def _load_class(target: str) -> Any | None:
    module, _, name = target.partition(':')
    try:
        return getattr(importlib.import_module(module), name)
    except (ImportError, AttributeError):
        return None


def check_node_parameters(scenario: Scenario, params: Mapping[str, Mapping[str, Any]],
                          nodes: Iterable[str], source: str | None = None) -> None:
    """Build each started node's parameter dataclasses from the merged values, as it will.

    A value the node would refuse at start-up (exit code 2) is refused here, before any
    process starts, naming the scenario key that set it.

    Raises
    ------
    ScenarioError
        ``parameters.<node>.<param>`` (a scenario override), the scenario key the launcher
        derived the value from, or ``<node>.<param>``, with the node's reason.
    """
    import dataclasses as dc
    import typing

    from crane_ros.params import from_dict, ParameterError

    for node in nodes:
        values = dict(params.get(node, {}).get('ros__parameters', {}))
        for target in NODE_PARAMETER_CLASSES.get(node, ()):
            cls = _load_class(target)
            if cls is None:
                continue
            hints = typing.get_type_hints(cls)
            kw = {}
            for f in dc.fields(cls):
                if not f.init or f.name not in values:
                    continue
                v = values[f.name]
                optional = type(None) in typing.get_args(hints[f.name])
                if optional and v in ('', 'auto', 'none', 'None'):
                    v = None
                kw[f.name] = v
            if node == 'crane_controller' and target.endswith('BhsmcGains'):
                continue  # its defaults depend on gain_set; the shipped gain files are valid
            try:
                from_dict(cls, kw, strict=False)
            except ParameterError as exc:
                m = _PARAM_NAME.search(str(exc))
                name = m.group(1).split('[')[0] if m else ''
                if name in scenario.parameters.get(node, {}):
                    key = f'parameters.{node}.{name}'
                elif name in scenario.parameters.get('/**', {}):
                    key = f'parameters./**.{name}'
                elif name in ('initial_state', 'initial_velocity'):
                    key = name
                elif name.startswith(('pulse_', 'random_')):
                    key = 'disturbance'
                else:
                    key = f'{node}.{name}' if name else node
                raise ScenarioError(key, f'{node} would refuse it: {exc}', source) from None


def check_workspace(scenario: Scenario, params: Mapping[str, Mapping[str, Any]],
                    source: str | None = None) -> None:
    """Refuse setpoints outside the controller's workspace and an invalid initial cable.

    The controller would reject such a setpoint at run time (and keep its previous target);
    the plant would fault at t = 0 on an initial cable length outside the model's limits.

    Raises
    ------
    ScenarioError
        Naming ``setpoints[i].<joint>`` or ``initial_state[2]``.
    """
    from crane_ros.params import from_dict, ParameterError

    crane_cls = _load_class('crane_ros.model:CraneParams')
    cfg_cls = _load_class('crane_ros.controller:ControllerConfig')
    length = _load_class('crane_ros.model:cable_length')
    if crane_cls is None:
        return
    ctl = dict(params.get('crane_controller', {}).get('ros__parameters', {}))
    plant = dict(params.get('crane_plant', {}).get('ros__parameters', {}))

    def build(cls: Any, values: Mapping[str, Any]) -> Any:
        import dataclasses as dc
        names = {f.name for f in dc.fields(cls) if f.init}
        kw = {k: (None if v in ('', 'auto') else v) for k, v in values.items() if k in names}
        try:
            return from_dict(cls, kw, strict=False)
        except ParameterError:
            return None   # check_node_parameters names it
    crane = build(crane_cls, plant)
    if crane is not None and length is not None:
        lc = length(list(scenario.initial_state), crane)
        if not crane.min_cable_length <= lc <= crane.max_cable_length:
            raise ScenarioError('initial_state[2]',
                                f'initial cable length {lc:.3f} m is outside the model limits '
                                f'[{crane.min_cable_length}, {crane.max_cable_length}] m',
                                source)
    crane = build(crane_cls, ctl)
    cfg = build(cfg_cls, ctl) if cfg_cls is not None else None
    if crane is None or cfg is None or not hasattr(cfg, 'workspace'):
        return
    ws = cfg.workspace(crane)
    ranges = dict(zip(ACTUATED_JOINTS, (ws.x, ws.y, ws.psi)))
    for i, sp in enumerate(scenario.setpoints):
        for joint, value in sp.as_dict.items():
            lo, hi = ranges[joint]
            if not lo <= value <= hi:
                raise ScenarioError(f'setpoints[{i}].{joint}',
                                    f'{value:g} is outside the controller workspace '
                                    f'[{lo:.4g}, {hi:.4g}] (crane_controller x_range, y_range, '
                                    'cable limits)', source)


def initial_setpoint(scenario: Scenario) -> list[float]:
    """The scenario's t = 0 setpoint as a full ``[x, y, psi]`` (a joint it does not name holds
    its initial position), or ``[]`` without one. The launcher publishes it on
    ``/crane/setpoint`` before the plant starts (so the bag holds it)."""
    target = scenario.initial_target
    if not target:
        return []
    chi = scenario.initial_state
    return [float(target.get(j, chi[i])) for i, j in enumerate(ACTUATED_JOINTS)]


def build_params(scenario: Scenario, shipped: Mapping[str, Mapping[str, Any]], *,
                 min_subscribers: int, bag_path: Path | None = None,
                 run_info_file: Path | None = None) -> dict[str, dict[str, Any]]:
    """The merged ROS parameter file of a run, as ``{node: {'ros__parameters': {...}}}``.

    Shared (``/**``) values are copied into every node section so that node-specific values
    win unambiguously; the ``/**`` section keeps only ``use_sim_time``.
    """
    per_node: dict[str, dict[str, Any]] = {}
    shared = dict(shipped.get('/**', {}))
    shared.update(scenario.parameters.get('/**', {}))
    for key in NODE_KEYS:
        name = node_name(key)
        per_node[name] = {**shared, **copy.deepcopy(dict(shipped.get(name, {})))}
    plant = per_node['crane_plant']
    plant.update(mode=scenario.mode, initial_state=list(scenario.initial_state),
                 initial_velocity=list(scenario.initial_velocity),
                 min_subscribers=int(min_subscribers))
    ctl = per_node['crane_controller']
    ctl.update(controller_type=scenario.controller.type, gain_set=scenario.controller.gain_set,
               trajectory=scenario.controller.trajectory,
               initial_target=[])   # the t = 0 setpoint goes over /crane/setpoint (runner)
    if scenario.mode == 'lockstep' and 'lambda1_timeout' in ctl:
        # In lock-step the controller waits this long (wall time) for the tuner's lambda1
        # before it falls back to the nominal gains; a loaded machine misses 50 ms and the
        # run is no longer reproducible. Stay below the plant's lock-step wait (1 s).
        ctl['lambda1_timeout'] = max(float(ctl['lambda1_timeout']), LOCKSTEP_LAMBDA1_WAIT)
    dist = per_node['crane_disturbance']
    spec = scenario.disturbance
    dist.update(pulse_joint=[p.joint for p in spec.pulses],
                pulse_start=[p.start for p in spec.pulses],
                pulse_width=[p.width for p in spec.pulses],
                pulse_amplitude=[p.amplitude for p in spec.pulses],
                seed=scenario.seed)
    if spec.random is not None:
        r = spec.random
        dist.update(random_count=list(r.count), random_amplitude_min=list(r.amplitude_min),
                    random_amplitude_max=list(r.amplitude_max),
                    random_width_min=list(r.width_min), random_width_max=list(r.width_max),
                    random_window_start=r.window_start,
                    random_window_end=(r.window_end if r.window_end is not None
                                       else scenario.duration))
    else:
        dist['random_count'] = [0, 0, 0]
    if spec.lead_time is not None:
        dist['lead_time'] = spec.lead_time
    rec = per_node['crane_recorder']
    if bag_path is not None:
        rec['bag_path'] = str(bag_path)
    if run_info_file is not None:
        rec['run_info_file'] = str(run_info_file)
    for node, values in scenario.parameters.items():
        if node != '/**':
            per_node.setdefault(node, {}).update(copy.deepcopy(values))
    out: dict[str, dict[str, Any]] = {
        '/**': {'ros__parameters': {'use_sim_time': scenario.mode == 'lockstep'}}}
    for name, params in per_node.items():
        out[name] = {'ros__parameters': {k: _drop_empty(v) for k, v in params.items()
                                         if _drop_empty(v) is not _EMPTY}}
    return out


_EMPTY = object()


def _drop_empty(value: Any) -> Any:
    # An empty list has no type in a ROS parameter file; the node's typed declaration then
    # keeps its (empty) default, which is what an empty list means.
    if isinstance(value, list) and not value:
        return _EMPTY
    return value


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
"""rmw_fastrtps's publication mode; real-time graph children default to ``ASYNCHRONOUS``."""


def child_env(base: Mapping[str, str], domain_id: int, ros_log_dir: Path, *,
              discovery_range: str = 'LOCALHOST', static_peers: str | None = None,
              same_venv: bool = True, asynchronous: bool = False) -> dict[str, str]:
    """Environment of the graph's processes: own domain, discovery range, logs in the run.

    ``same_venv=False`` strips the rclpy-wheel bootstrap variables, which break a child
    interpreter from another environment (PLATFORM.md). ``asynchronous`` (real time) sets
    Fast DDS's asynchronous publication mode unless the environment sets one.
    """
    env = dict(base)
    env['ROS_DOMAIN_ID'] = str(int(domain_id))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery_range
    if static_peers:
        env['ROS_STATIC_PEERS'] = static_peers
    else:
        env.pop('ROS_STATIC_PEERS', None)
    env['ROS_LOG_DIR'] = str(ros_log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    env.setdefault('RCUTILS_COLORIZED_OUTPUT', '0')
    if asynchronous:
        # Issue 11, decision 3: writes are sent by Fast DDS's own thread, so a subscriber
        # stopped inside its shared-memory port's lock (SIGSTOP, Ctrl-Z) blocks that thread,
        # not the plant's step; not in lock-step, where it halves the speed of a graph over
        # several processes (docs/performance.md). The user's own setting wins.
        env.setdefault(PUBLICATION_MODE_ENV, 'ASYNCHRONOUS')
    if not same_venv:
        env.pop('_ROS_WHEELS_BOOTSTRAP_COMPLETE', None)
        env.pop('LD_LIBRARY_PATH', None)
    return env
