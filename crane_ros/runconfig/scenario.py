"""Scenario files: the run configuration of one SIL run, loaded and validated (no rclpy).

A scenario describes one SIL run: the initial state, the setpoint schedule, the disturbance,
the controller and gain set, the time mode, the duration and the seed, plus optional
per-node parameter overrides. Example (``config/scenarios/paper_5_1_step.yaml``)::

    name: paper_5_1_step
    description: Paper Section 5.1, set-point regulation
    mode: lockstep               # realtime | lockstep
    duration: 20.0               # [s] of graph time
    seed: 1
    controller: {type: afbhsmc, gain_set: tuned, trajectory: step}
    initial_state: [0, 0, 0, 0, 0, 0.01]   # x [m], y [m], psi [rad], thx, thy [rad], delta [m]
    setpoints:
      - {t: 0.0, trolley_x: 10.0, bridge_y: 10.0, drum_psi: 15.0}
    disturbance:
      pulses:
        - {joint: trolley_x, start: 25.0, width: 2.0, amplitude: 1500.0}   # [s], [s], [N]
    parameters:
      crane_controller: {v_max: [1.0, 1.0, 2.0]}

:func:`load_scenario` builds the :class:`Scenario` once: its ``config`` holds every node's
own parameter dataclasses (:class:`crane_ros.runconfig.RunConfig`, from ``config/*.yaml`` +
the scenario's keys + its ``parameters``), its pulses are the disturbance node's
:class:`crane_ros.plant.disturbance.Pulse` and its setpoints pass the one setpoint rule
(:func:`crane_ros.plant.workspace.check_target`). A refusal is a :class:`ScenarioError` naming the
file, the key and the reason: ``x.yaml: disturbance.pulses[0].width: must be > 0, got -1.0``.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any

import yaml

from crane_ros.contract.decode import Rejected
from crane_ros.contract.names import ACTUATED_JOINTS, JOINT_ALIASES
from crane_ros.control import registry
from crane_ros.control.pipeline import ControllerConfig
from crane_ros.parameters import choices
from crane_ros.plant.disturbance import DisturbanceConfig, Pulse
from crane_ros.plant.model import check_state, ModelFault
from crane_ros.plant.workspace import check_target
from crane_ros.runconfig import errors as E
from crane_ros.runconfig import paths, typed
from crane_ros.runconfig.errors import ScenarioError
from crane_ros.runconfig.input_files import InputTooLarge, read_input_text
from crane_ros.runconfig.typed import NODE_NAMES, RunConfig

__all__ = [
    'LAUNCHER_OWNED',
    'LOCKSTEP_LAMBDA1_WAIT',
    'MAX_DURATION',
    'NODE_NAMES',
    'Scenario',
    'ScenarioError',
    'SetpointSpec',
    'load_scenario',
    'parse_scenario',
    'scenario_to_dict',
]

#: Node parameters the launcher sets itself; a scenario sets them through its own keys
#: (parameter -> what sets it, for the refusal of an override): every parameter of
#: :data:`crane_ros.runconfig.typed.SCENARIO_KEYS` but the optional keys', and those below.
LAUNCHER_OWNED: dict[str, str] = {
    **{param: f"'{key}'" if '.' in key else f"the scenario's '{key}'"
       for keys in typed.SCENARIO_KEYS.values() for param, key in keys.items()
       if key not in typed.OPTIONAL_SCENARIO_KEYS},
    'use_sim_time': "the scenario's 'mode'",
    'initial_target': "the first entry of 'setpoints'",
    'min_subscribers': 'the launcher (it counts the nodes it starts)',
    'lockstep_end': "the scenario's 'duration'",
    'bag_path': 'the launcher (the run directory)',
    'run_info_file': 'the launcher (the run directory)',
    'expected_publishers': 'the launcher (from the layout it starts)',
    'hold_gap': "crane_plant's 'command_timeout'",
}

#: Longest run a scenario may ask for [s of graph time].
MAX_DURATION = 24 * 3600.0
#: Lock-step runs: the controller's wall-time wait for lambda1 [s] (at least).
LOCKSTEP_LAMBDA1_WAIT = 0.5

_STATE_NAMES = ('x', 'y', 'psi', 'thx', 'thy', 'delta')
_TOP_KEYS = ('name', 'description', 'mode', 'duration', 'seed', 'controller', 'initial_state',
             'initial_velocity', 'setpoints', 'setpoint_lead', 'disturbance', 'parameters')
_RANDOM_VEC = ('amplitude_min', 'amplitude_max', 'width_min', 'width_max')
_RANDOM_KEYS = ('count', *_RANDOM_VEC, 'window_start', 'window_end')
#: The parameters that bound a joint's targets (named in a refused setpoint).
_WORKSPACE_KEYS = dict(zip(ACTUATED_JOINTS, (
    'crane_controller.x_range', 'crane_controller.y_range',
    'the cable limits min_cable_length, max_cable_length and crane_controller.cable_margin')))
#: ``controller.<key>`` -> the controller node's parameter
_CONTROLLER_KEYS = {key.split('.')[1]: param for param, key
                    in typed.SCENARIO_KEYS['crane_controller'].items()}


@dataclass(frozen=True)
class SetpointSpec:
    """Targets for a subset of the actuated joints that apply from scenario time ``t`` [s]."""

    t: float
    targets: tuple[tuple[str, float], ...]

    @property
    def as_dict(self) -> dict[str, float]:
        """Targets as ``{joint: position}`` in ACTUATED_JOINTS order."""
        d = dict(self.targets)
        return {j: d[j] for j in ACTUATED_JOINTS if j in d}


@dataclass(frozen=True)
class Scenario:
    """One validated SIL scenario (see the module docstring for the file format).

    ``config`` holds the node parameter dataclasses; ``mode``, ``controller``,
    ``initial_state``, ``initial_velocity`` and ``disturbance`` read them.
    """

    name: str
    config: RunConfig
    description: str = ''
    duration: float = 20.0
    seed: int = 0
    setpoints: tuple[SetpointSpec, ...] = ()
    setpoint_lead: float = 0.5
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict, hash=False)
    #: ``disturbance.random`` and ``.lead_time`` as given (a random window without an end
    #: follows the duration).
    disturbance_section: dict[str, Any] = field(default_factory=dict, hash=False,
                                                compare=False, repr=False)

    @property
    def mode(self) -> str:
        """Time mode (:data:`crane_ros.parameters.choices.TIME_MODES`)."""
        return self.config.plant.mode

    @property
    def controller(self) -> ControllerConfig:
        """The controller node's parameters (type, gain set, trajectory, ...)."""
        return self.config.controller

    @property
    def initial_state(self) -> tuple[float, ...]:
        """chi0: x [m], y [m], psi [rad], thx [rad], thy [rad], delta [m]."""
        return self.config.plant.initial_state

    @property
    def initial_velocity(self) -> tuple[float, ...]:
        """d(chi0)/dt."""
        return self.config.plant.initial_velocity

    @property
    def disturbance(self) -> DisturbanceConfig:
        """The disturbance node's parameters (``.pulses``: the explicit pulses)."""
        return self.config.disturbance

    @property
    def initial_target(self) -> dict[str, float]:
        """Targets of the setpoint at t = 0 (the launcher publishes it before the plant starts)."""
        if self.setpoints and self.setpoints[0].t == 0.0:
            return self.setpoints[0].as_dict
        return {}

    @property
    def timed_setpoints(self) -> tuple[SetpointSpec, ...]:
        """Setpoints the launcher publishes during the run (all but one at t = 0)."""
        if self.setpoints and self.setpoints[0].t == 0.0:
            return self.setpoints[1:]
        return self.setpoints

    def with_overrides(self, **changes: Any) -> Scenario:
        """Return a re-validated copy; ``None`` values are ignored (CLI options not given).

        Keys: ``mode``, ``seed``, ``duration``, ``controller_type``, ``gain_set``,
        ``trajectory``. A shorter ``duration`` drops the setpoints and pulses after the new
        end (a run cut short, as ``--duration`` asks).
        """
        doc = scenario_to_dict(self)
        changes = {k: v for k, v in changes.items() if v is not None}
        for key in ('mode', 'seed', 'duration'):
            if key in changes:
                doc[key] = changes.pop(key)
        for key, param in _CONTROLLER_KEYS.items():
            if param in changes:
                doc['controller'][key] = changes.pop(param)
        if changes:
            raise TypeError(f'unknown override(s) {sorted(changes)}')
        if 'duration' in doc and doc['duration'] != self.duration:
            end = E.num('duration', doc['duration'])
            doc['setpoints'] = [s for s in doc['setpoints'] if s['t'] <= end]
            dist = doc.get('disturbance', {})
            if 'pulses' in dist:
                dist['pulses'] = [p for p in dist['pulses'] if p['start'] < end]
        return parse_scenario(doc)


# ----------------------------------------------------------------------------- parsing

def _parse_setpoint(key: str, raw: Any) -> SetpointSpec:
    raw = E.mapping(key, raw)
    E.check_keys(key, raw, ('t', *ACTUATED_JOINTS, *JOINT_ALIASES), required=('t',))
    t = E.num(f'{key}.t', raw['t'])
    if t < 0.0:
        raise ScenarioError(f'{key}.t', f'must be >= 0 s, got {t}')
    targets: dict[str, float] = {}
    for k, v in raw.items():
        if k == 't':
            continue
        joint = E.joint(f'{key}.{k}', k)
        if joint in targets:
            raise ScenarioError(f'{key}.{joint}', 'given twice (also under a short name?)')
        targets[joint] = E.num(f'{key}.{k}', v)
    if not targets:
        raise ScenarioError(key, f'names no joint (give any of {", ".join(ACTUATED_JOINTS)})')
    return SetpointSpec(t, tuple((j, targets[j]) for j in ACTUATED_JOINTS if j in targets))


def _parse_pulse(key: str, raw: Any) -> Pulse:
    raw = E.mapping(key, raw)
    fields = ('joint', 'start', 'width', 'amplitude')
    E.check_keys(key, raw, fields, required=fields)
    return E.wrap(key, Pulse, E.joint(f'{key}.joint', raw['joint']),
                  *(E.num(f'{key}.{k}', raw[k]) for k in fields[1:]))


def _parse_disturbance(key: str, raw: Any) -> tuple[tuple[Pulse, ...], dict[str, Any]]:
    """The explicit pulses and the normalised section (random and lead_time as given)."""
    if raw is None:
        return (), {}
    raw = E.mapping(key, raw)
    E.check_keys(key, raw, ('pulses', 'random', 'lead_time'))
    pulses = raw.get('pulses') or []
    if not isinstance(pulses, list):
        raise ScenarioError(f'{key}.pulses', f'must be a list, got {pulses!r}')
    out = tuple(_parse_pulse(f'{key}.pulses[{i}]', p) for i, p in enumerate(pulses))
    section: dict[str, Any] = {}
    if raw.get('random') is not None:
        rnd = E.mapping(f'{key}.random', raw['random'])
        E.check_keys(f'{key}.random', rnd, _RANDOM_KEYS)
        given: dict[str, Any] = {}
        if 'count' in rnd:
            given['count'] = list(E.vector(f'{key}.random.count', rnd['count'], 3, E.integer))
        for name in _RANDOM_VEC:
            if name in rnd:
                given[name] = list(E.vector(f'{key}.random.{name}', rnd[name], 3))
        for name in ('window_start', 'window_end'):
            if rnd.get(name) is not None:
                given[name] = E.num(f'{key}.random.{name}', rnd[name])
        section['random'] = given
    if raw.get('lead_time') is not None:
        section['lead_time'] = E.num(f'{key}.lead_time', raw['lead_time'])
    return out, section


def _param_value(key: str, value: Any) -> None:
    if isinstance(value, (bool, int, str)):
        return
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ScenarioError(key, f'must be finite, got {value!r}')
        return
    if isinstance(value, list):
        kinds = {'bool' if isinstance(v, bool) else 'number' if isinstance(v, (int, float))
                 else 'string' if isinstance(v, str) else 'other' for v in value}
        if 'other' in kinds:
            bad = next(v for v in value if not isinstance(v, (bool, int, float, str)))
            raise ScenarioError(key, f'list entries must be plain values, got {bad!r}')
        if len(kinds) > 1:
            raise ScenarioError(key, f'a list must hold values of one type, got {value!r}')
        for i, v in enumerate(value):
            _param_value(f'{key}[{i}]', v)
        return
    raise ScenarioError(key, f'must be a number, string, boolean or list, got {value!r}')


def _parse_parameters(raw: Any) -> dict[str, dict[str, Any]]:
    params = E.mapping('parameters', raw or {})
    out: dict[str, dict[str, Any]] = {}
    for node, values in params.items():
        if node not in NODE_NAMES:
            raise ScenarioError(f'parameters.{node}',
                                f'unknown node (nodes: {", ".join(NODE_NAMES)})')
        values = E.mapping(f'parameters.{node}', values if values is not None else {})
        known = typed.fields_of(node)
        for key, value in values.items():
            where = f'parameters.{node}.{key}'
            if key in LAUNCHER_OWNED:
                raise ScenarioError(where, f'set by {LAUNCHER_OWNED[key]}, not as a '
                                           'parameter override')
            _param_value(where, value)
            if key not in known:
                raise ScenarioError(where, 'unknown parameter (known: '
                                           f'{", ".join(sorted(known))})')
        out[node] = copy.deepcopy(dict(values))
    return out


def _scalars(data: Any) -> dict[str, Any]:
    """The top-level keys other than setpoints, disturbance and parameters, checked."""
    if data is None:
        raise ScenarioError('', 'the file is empty')
    data = E.mapping('', data)
    E.check_keys('', data, _TOP_KEYS, required=('name', 'duration'))
    name = E.string('name', data['name'])
    if not name or any(c in name for c in '/\\\0') or name.startswith('.'):
        raise ScenarioError('name', f'must be a plain non-empty file-name part, got {name!r}')
    kw: dict[str, Any] = {'name': name,
                          'description': E.string('description', data.get('description', '')),
                          'mode': E.string('mode', data.get('mode', 'lockstep'))}
    duration = E.num('duration', data['duration'])
    if not 0.0 < duration <= MAX_DURATION:
        raise ScenarioError('duration', f'must be in (0, {MAX_DURATION:g}] s, got {duration}')
    seed = E.integer('seed', data.get('seed', 0))
    if not 0 <= seed < 2 ** 32:
        raise ScenarioError('seed', f'must be in [0, 2**32), got {seed}')
    lead = E.num('setpoint_lead', data.get('setpoint_lead', 0.5))
    if lead <= 0.0:
        raise ScenarioError('setpoint_lead', f'must be > 0 s, got {lead}')
    ctl = dict(E.mapping('controller', data.get('controller') or {}))
    E.check_keys('controller', ctl, tuple(_CONTROLLER_KEYS))
    # trajectory: absent -> the shipped controller's (config/controller.yaml), not a copy here
    law_params = E.mapping('controller.params', ctl.pop('params', None) or {})
    controller = {'type': 'afbhsmc', 'gain_set': 'tuned',
                  **{k: E.string(f'controller.{k}', v) for k, v in ctl.items()}}
    controller['type'] = registry.absolute_spec(controller['type'])
    controller['params'] = registry.format_law_params(law_params)
    E.string('controller.gain_set', controller['gain_set'], choices.GAIN_SET_NAMES)
    kw.update(duration=duration, seed=seed, setpoint_lead=lead, controller=controller)
    for key in ('initial_state', 'initial_velocity'):
        kw[key] = list(E.vector(key, data.get(key, [0.0] * 6), 6))
    return kw


def _derived(kw: dict[str, Any], pulses: tuple[Pulse, ...], dist: dict[str, Any],
             shipped_ctl: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The node parameters the scenario's own keys set."""
    ctl = {param: kw['controller'][key] for key, param in _CONTROLLER_KEYS.items()
           if key in kw['controller']}
    ctl['initial_target'] = None     # the t = 0 setpoint goes over /crane/setpoint (runner)
    if kw['mode'] == 'lockstep' and 'lambda1_timeout' in shipped_ctl:
        # In lock-step the controller waits this long (wall time) for the tuner's lambda1
        # before it falls back to the nominal gains; a loaded machine misses 50 ms and the
        # run is no longer reproducible. Stay below the plant's lock-step wait (1 s).
        ctl['lambda1_timeout'] = max(float(shipped_ctl['lambda1_timeout']),
                                     LOCKSTEP_LAMBDA1_WAIT)
    disturbance: dict[str, Any] = {
        'pulse_joint': [p.joint for p in pulses], 'pulse_start': [p.start for p in pulses],
        'pulse_width': [p.width for p in pulses],
        'pulse_amplitude': [p.amplitude for p in pulses], 'seed': kw['seed'],
        'random_count': [0, 0, 0]}
    if 'random' in dist:
        disturbance.update({f'random_{k}': v for k, v in dist['random'].items()})
        disturbance.setdefault('random_window_end', kw['duration'])
    if 'lead_time' in dist:
        disturbance['lead_time'] = dist['lead_time']
    return {'crane_plant': {'mode': kw['mode'], 'initial_state': kw['initial_state'],
                            'initial_velocity': kw['initial_velocity']},
            'crane_controller': ctl, 'crane_disturbance': disturbance}


def _sections(shipped: dict[str, dict[str, Any]], derived: dict[str, dict[str, Any]],
              parameters: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per node: shipped ``/**``, the node's shipped section, the ``/**`` overrides, the
    scenario's keys, the node's overrides (later wins).

    A ``/**`` override beats every shipped value: the shipped node sections set all of their
    parameters, so below them ``parameters./**.substeps`` would be accepted and ignored.
    """
    shared = parameters.get('/**', {})
    return {node: {**shipped.get('/**', {}), **shipped.get(node, {}), **shared,
                   **derived.get(node, {}), **parameters.get(node, {})}
            for node in typed.NODE_CLASSES}


def _with_overrides_named(exc: ScenarioError, parameters: dict[str, dict[str, Any]]
                          ) -> ScenarioError:
    """A refused shipped value (key ``<node>.<name>``) was refused by a rule across fields
    (``max_cable_length`` > ``min_cable_length``): name the scenario's overrides of that node,
    which made it invalid."""
    node = exc.key.partition('.')[0]
    if node not in typed.NODE_CLASSES:
        return exc
    known = typed.fields_of(node)
    given = [f'parameters.{section}.{name}' for section in ('/**', node)
             for name in parameters.get(section, {}) if name in known]
    if not given:
        return exc
    return ScenarioError(exc.key, f'{exc.reason} (a shipped value; the scenario sets '
                                  f'{", ".join(given)})')


def _check_state(config: RunConfig) -> None:
    chi = config.plant.initial_state
    for i in (3, 4):
        if abs(chi[i]) >= math.pi / 2:
            raise ScenarioError(f'initial_state[{i}]',
                                f'swing angle {_STATE_NAMES[i]} = {chi[i]} rad: |angle| must '
                                'be < pi/2 (the payload hangs below the trolley)')
    model = config.plant_model
    try:
        check_state([*chi, *config.plant.initial_velocity], model)
    except ModelFault as exc:
        key = 'initial_state[5]' if exc.code == 'slack_rope' else 'initial_state[2]'
        raise ScenarioError(key, f'{exc.message} (the plant would fault at t = 0)') from None
    if abs(chi[5]) > 10.0 * max(model.dd, 0.01):
        raise ScenarioError('initial_state[5]',
                            f'axial oscillation delta = {chi[5]} m is impossible for a '
                            f'static stretch of {model.dd:.4g} m')
    for i in (0, 1):
        try:
            check_target(ACTUATED_JOINTS[i], chi[i], config.workspace, 'initial position')
        except Rejected as exc:
            raise ScenarioError(f'initial_state[{i}]', str(exc)) from None


def _check_schedule(sc: Scenario) -> None:
    last = -1.0
    for i, sp in enumerate(sc.setpoints):
        if sp.t < last:
            raise ScenarioError(f'setpoints[{i}].t',
                                f'{sp.t} s is before the previous setpoint ({last} s): '
                                'list setpoints in time order')
        if sp.t > sc.duration:
            raise ScenarioError(f'setpoints[{i}].t', f'{sp.t} s is after the end of the run '
                                                     f'(duration {sc.duration} s)')
        last = sp.t
        for joint, value in sp.targets:
            try:
                check_target(joint, value, sc.config.workspace)
            except Rejected as exc:
                raise ScenarioError(f'setpoints[{i}].{joint}',
                                    f'{exc} (workspace from {_WORKSPACE_KEYS[joint]})'
                                    ) from None
    for i, p in enumerate(sc.disturbance.pulses):
        if p.start >= sc.duration:
            raise ScenarioError(f'disturbance.pulses[{i}].start',
                                f'{p.start} s is not before the end of the run '
                                f'(duration {sc.duration} s)')


def _parse(data: Any, config_dir: Path | None) -> Scenario:
    kw = _scalars(data)
    sps = data.get('setpoints') or []
    if not isinstance(sps, list):
        raise ScenarioError('setpoints', f'must be a list, got {sps!r}')
    setpoints = tuple(_parse_setpoint(f'setpoints[{i}]', s) for i, s in enumerate(sps))
    pulses, dist = _parse_disturbance('disturbance', data.get('disturbance'))
    parameters = _parse_parameters(data.get('parameters'))
    shipped = typed.shipped_parameters(config_dir or paths.config_dir(),
                                       kw['controller']['gain_set'])
    derived = _derived(kw, pulses, dist, {**shipped.get('/**', {}),
                                          **shipped.get('crane_controller', {}),
                                          **parameters.get('/**', {})})
    try:
        config = typed.build(_sections(shipped, derived, parameters),
                             lambda node, name: typed.origin(node, name, parameters))
    except ScenarioError as exc:
        raise _with_overrides_named(exc, parameters) from None
    _check_state(config)
    sc = Scenario(name=kw['name'], config=config, description=kw['description'],
                  duration=kw['duration'], seed=kw['seed'], setpoints=setpoints,
                  setpoint_lead=kw['setpoint_lead'], parameters=parameters,
                  disturbance_section=dist)
    _check_schedule(sc)
    return sc


def parse_scenario(data: Any, source: str | None = None, *,
                   config_dir: Path | None = None) -> Scenario:
    """Validate a scenario given as plain data (the parsed YAML document).

    Parameters
    ----------
    data
        The document: a mapping with the keys described in the module docstring.
    source
        File name used in error messages.
    config_dir
        Where the shipped parameter files are (default
        :func:`crane_ros.runconfig.paths.config_dir`).

    Raises
    ------
    ScenarioError
        Naming ``source``, the key and the reason.
    """
    try:
        return _parse(data, config_dir)
    except ScenarioError as exc:
        raise exc.within('', source) from None


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Raises
    ------
    ScenarioError
        If the file cannot be read, is larger than
        :data:`crane_ros.runconfig.input_files.MAX_INPUT_BYTES` (refused before parsing), is not
        valid YAML, or is refused (file, key, reason).
    """
    path = Path(path)
    try:
        text = read_input_text(path)
    except InputTooLarge as exc:
        raise ScenarioError('', f'refused: {exc}', str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError('', f'cannot read the file: {exc}', str(path)) from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, 'problem_mark', None)
        where = f' (line {mark.line + 1}, column {mark.column + 1})' if mark else ''
        problem = getattr(exc, 'problem', None) or str(exc)
        raise ScenarioError('', f'not valid YAML{where}: {problem}', str(path)) from None
    return parse_scenario(data, str(path))


def scenario_to_dict(sc: Scenario) -> dict[str, Any]:
    """Return the scenario as plain data in the file format (``parse_scenario`` inverts it)."""
    ctl = sc.controller
    if ctl.law_params:
        law = {'params': copy.deepcopy(ctl.law_params)}
    else:
        law = {}
    out: dict[str, Any] = {
        'name': sc.name, 'description': sc.description, 'mode': sc.mode,
        'duration': sc.duration, 'seed': sc.seed,
        'controller': {'type': ctl.controller_type, 'gain_set': ctl.gain_set,
                       'trajectory': ctl.trajectory, **law},
        'initial_state': list(sc.initial_state), 'initial_velocity': list(sc.initial_velocity),
        'setpoints': [{'t': s.t, **s.as_dict} for s in sc.setpoints],
        'setpoint_lead': sc.setpoint_lead,
    }
    dist: dict[str, Any] = copy.deepcopy(sc.disturbance_section)
    pulses = sc.disturbance.pulses
    if pulses:
        dist = {'pulses': [{'joint': p.joint, 'start': p.start, 'width': p.width,
                            'amplitude': p.amplitude} for p in pulses], **dist}
    if dist:
        out['disturbance'] = dist
    if sc.parameters:
        out['parameters'] = copy.deepcopy(sc.parameters)
    return out
