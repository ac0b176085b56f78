"""The typed run configuration: every node's parameter dataclasses, built once (no rclpy).

:func:`build` merges, per node, the shipped ``config/*.yaml`` (``/**`` first, then the
node's section), the values the scenario's own keys set (mode, initial state, controller,
disturbance, seed) and the scenario's ``parameters:`` overrides, and builds each node's
parameter dataclasses from them, exactly as the node will (``declare_dataclass``). A value
a node would refuse is refused here, at the key it came from (:func:`origin`).
:func:`ros_parameters` writes the result as a ROS parameter file (``ros__parameters``
form); the launcher does nothing else with it but set, on the typed configuration, what
only it knows (``min_subscribers``, ``lockstep_end`` from the duration of a run that is not
open-ended, the bag and run-info paths: :func:`crane_ros.launcher.graph.build_params`).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
import typing
from typing import Any

import yaml

from crane_ros.analysis.scene import SceneParams
from crane_ros.bag.recording import RecorderParams
from crane_ros.control.bhsmc import BhsmcGains, GAIN_SETS
from crane_ros.control.fuzzy import FuzzyParams, TunerNodeParams
from crane_ros.control.lqr import LqrParams
from crane_ros.control.pipeline import ControllerConfig
from crane_ros.live.config import LiveParams
from crane_ros.parameters.fields import from_dict, parameter_name, ParameterError, unset_to_none
from crane_ros.plant.disturbance import DisturbanceConfig
from crane_ros.plant.model import CraneParams
from crane_ros.plant.simulator import PlantConfig
from crane_ros.plant.workspace import Workspace
from crane_ros.runconfig.errors import ScenarioError
from crane_ros.runconfig.input_files import InputTooLarge, read_input_text

__all__ = ['NODE_CLASSES', 'NODE_NAMES', 'OPTIONAL_SCENARIO_KEYS', 'SCENARIO_KEYS', 'RunConfig',
           'build', 'load_param_files', 'origin', 'ros_parameters', 'shipped_param_files',
           'shipped_parameters', 'workspace_from_parameters']

Sections = dict[str, dict[str, Any]]


@dataclass(frozen=True)
class RunConfig:
    """The parameters of every node of a run, validated (one field per parameter class).

    ``plant_model`` and ``controller_model`` differ when a scenario changes the plant's
    model only (``parameters.crane_plant.m_c``: the controller keeps the nominal model).
    """

    plant_model: CraneParams = field(default_factory=CraneParams)
    plant: PlantConfig = field(default_factory=PlantConfig)
    controller_model: CraneParams = field(default_factory=CraneParams)
    controller: ControllerConfig = field(default_factory=ControllerConfig)
    gains: BhsmcGains = field(default_factory=lambda: GAIN_SETS['tuned'])
    lqr: LqrParams = field(default_factory=LqrParams)
    tuner: FuzzyParams = field(default_factory=FuzzyParams)
    tuner_node: TunerNodeParams = field(default_factory=TunerNodeParams)
    disturbance: DisturbanceConfig = field(default_factory=DisturbanceConfig)
    recorder: RecorderParams = field(default_factory=RecorderParams)
    scene: SceneParams = field(default_factory=SceneParams)
    live: LiveParams = field(default_factory=LiveParams)

    @property
    def workspace(self) -> Workspace:
        """Where setpoints may go (the controller's ranges, its model's cable limits)."""
        return self.controller.workspace(self.controller_model)


#: ROS node name -> (RunConfig field, parameter class) of each class the node declares.
NODE_CLASSES: dict[str, tuple[tuple[str, type[Any]], ...]] = {
    'crane_plant': (('plant_model', CraneParams), ('plant', PlantConfig)),
    'crane_controller': (('controller_model', CraneParams), ('controller', ControllerConfig),
                         ('gains', BhsmcGains), ('lqr', LqrParams)),
    'crane_fuzzy_tuner': (('tuner', FuzzyParams), ('tuner_node', TunerNodeParams)),
    'crane_disturbance': (('disturbance', DisturbanceConfig),),
    'crane_recorder': (('recorder', RecorderParams),),
    'crane_scene': (('scene', SceneParams),),
    'crane_live': (('live', LiveParams),),
}
#: Sections a scenario's ``parameters:`` may name (``/**``: every node).
NODE_NAMES: tuple[str, ...] = ('/**', *NODE_CLASSES)
#: Node parameters a scenario sets through its own keys: node -> {parameter: scenario key}.
SCENARIO_KEYS: dict[str, dict[str, str]] = {
    'crane_plant': {'mode': 'mode', 'initial_state': 'initial_state',
                    'initial_velocity': 'initial_velocity'},
    'crane_controller': {'controller_type': 'controller.type',
                         'controller_params': 'controller.params',
                         'gain_set': 'controller.gain_set',
                         'trajectory': 'controller.trajectory'},
    'crane_disturbance': {'seed': 'seed', 'lead_time': 'disturbance.lead_time'},
}
#: Scenario keys a scenario may leave out; a ``parameters:`` override may then set the
#: parameter. Every other parameter of :data:`SCENARIO_KEYS` is set only through its key
#: (:data:`crane_ros.runconfig.scenario.LAUNCHER_OWNED` is derived from both).
OPTIONAL_SCENARIO_KEYS: frozenset[str] = frozenset({'disturbance.lead_time'})


def fields_of(node: str) -> set[str]:
    """Parameter names ``node`` declares (every node's for ``/**``)."""
    nodes = list(NODE_CLASSES) if node == '/**' else [node]
    return {f.name for n in nodes for _, cls in NODE_CLASSES.get(n, ())
            for f in dataclasses.fields(cls) if f.init}


# ----------------------------------------------------------------------------- files

def shipped_param_files(config_dir: Path, gain_set: str) -> list[Path]:
    """The shipped parameter files of a run, in merge order (missing ones are skipped)."""
    names = ['crane.yaml', 'controller.yaml', f'gains_{gain_set}.yaml', 'fuzzy_tuner.yaml',
             'disturbance.yaml', 'recorder.yaml', 'scene.yaml', 'live.yaml']
    return [Path(config_dir) / n for n in names if (Path(config_dir) / n).is_file()]


def load_param_files(files: Sequence[Path]) -> Sections:
    """Merge ROS parameter files into ``{node: {param: value}}`` (later files win)."""
    merged: Sections = {}
    for path in files:
        try:
            text = read_input_text(path)
        except InputTooLarge as exc:
            raise ValueError(f'{path}: refused: {exc}') from None
        data = yaml.safe_load(text) or {}
        if not isinstance(data, dict):
            raise ValueError(f'{path}: a parameter file must be a mapping')
        for node, section in data.items():
            params = (section or {}).get('ros__parameters', {}) or {}
            merged.setdefault(str(node), {}).update(params)
    return merged


@lru_cache(maxsize=16)
def _cached(files: tuple[tuple[Path, float], ...]) -> Sections:
    return load_param_files([f for f, _ in files])


def shipped_parameters(config_dir: Path, gain_set: str) -> Sections:
    """:func:`load_param_files` of :func:`shipped_param_files` (cached while unchanged)."""
    files = shipped_param_files(config_dir, gain_set)
    merged = _cached(tuple((f, f.stat().st_mtime) for f in files))
    return {node: dict(values) for node, values in merged.items()}


# ----------------------------------------------------------------------------- building

def origin(node: str, name: str, parameters: Mapping[str, Mapping[str, Any]]) -> str:
    """The scenario key a node parameter's value came from (for error messages).

    ``pulse_width[0]`` of ``crane_disturbance`` -> ``disturbance.pulses[0].width``, an
    override -> ``parameters.<node>.<name>``, a shipped value -> ``<node>.<name>``.
    """
    base, _, rest = name.partition('[')
    index = f'[{rest}' if rest else ''
    base, dot, key = base.partition('.')      # controller_params.kp: one law parameter
    index = f'.{key}{index}' if dot else index
    for section in (node, '/**'):
        if base in parameters.get(section, {}):
            return f'parameters.{section}.{name}'
    scenario_keys = SCENARIO_KEYS.get(node, {})
    if base in scenario_keys:
        return scenario_keys[base] + index
    if node == 'crane_disturbance' and base.startswith('pulse_'):
        return f'disturbance.pulses{index}.{base[6:]}' if index else 'disturbance.pulses'
    if node == 'crane_disturbance' and base.startswith('random_'):
        return f'disturbance.random.{base[7:]}{index}'
    return f'{node}.{name}'


def _values(cls: type[Any], section: Mapping[str, Any]) -> dict[str, Any]:
    """The entries of ``section`` that are fields of ``cls`` (``''`` / ``auto``: None)."""
    hints = typing.get_type_hints(cls)
    out = {}
    for f in dataclasses.fields(cls):
        if f.init and f.name in section:
            out[f.name] = unset_to_none(hints[f.name], section[f.name])
    return out


def build(sections: Mapping[str, Mapping[str, Any]],
          key_of: Callable[[str, str], str]) -> RunConfig:
    """Build every node's parameter classes from merged ``{node: {param: value}}`` sections.

    Raises
    ------
    ScenarioError
        At ``key_of(node, param)``, with the parameter class's reason.
    """
    built: dict[str, Any] = {}
    for node, classes in NODE_CLASSES.items():
        section = sections.get(node, {})
        for attr, cls in classes:
            base = GAIN_SETS[built['controller'].gain_set] if cls is BhsmcGains else None
            try:
                built[attr] = from_dict(cls, _values(cls, section), strict=False, base=base)
            except ParameterError as exc:
                name, reason = parameter_name(exc)
                raise ScenarioError(key_of(node, name) if name else node, reason) from None
    return RunConfig(**built)


# ----------------------------------------------------------------------------- serialising

def _plain(value: Any) -> Any:
    if value is None:
        return ''
    if isinstance(value, tuple):
        return [_plain(v) for v in value]
    return value


def ros_parameters(config: RunConfig, *, use_sim_time: bool) -> dict[str, dict[str, Any]]:
    """The ROS parameter file of ``config``: ``{node: {'ros__parameters': {...}}}``.

    Each node's section holds every field of its parameter classes; an empty list is left
    out (it has no type in a parameter file; the node's typed declaration keeps its empty
    default, which is what it means) and None is written as ``''`` (the node reads it back
    as None).
    """
    out: dict[str, dict[str, Any]] = {'/**': {'ros__parameters': {'use_sim_time': use_sim_time}}}
    for node, classes in NODE_CLASSES.items():
        params: dict[str, Any] = {}
        for attr, _ in classes:
            obj = getattr(config, attr)
            for f in dataclasses.fields(obj):
                value = _plain(getattr(obj, f.name))
                if value != []:
                    params[f.name] = value
        out[node] = {'ros__parameters': params}
    return out


def workspace_from_parameters(params: Mapping[str, Any]) -> Workspace:
    """The setpoint workspace of a graph from its parameter file (``run_info.yaml``'s
    ``parameters``: ``{node: {'ros__parameters': {...}}}``), as its controller builds it.

    Raises
    ------
    ParameterError, KeyError, TypeError, AttributeError
        If the file does not hold a valid controller section.
    """
    section = params['crane_controller']['ros__parameters']
    crane = from_dict(CraneParams, _values(CraneParams, section), strict=False)
    cfg = from_dict(ControllerConfig, _values(ControllerConfig, section), strict=False)
    return cfg.workspace(crane)
