"""Scenario files: schema, loading and validation (pure, no rclpy).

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

:func:`load_scenario` refuses unknown keys, wrong types and physically impossible values with
a :class:`ScenarioError` that names the file, the key and the reason.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
import math
from pathlib import Path
from typing import Any, ParamSpec, TypeVar

import yaml

from crane_ros.names import ACTUATED_JOINTS, JOINT_ALIASES

__all__ = [
    'CONTROLLER_TYPES',
    'GAIN_SETS',
    'LAUNCHER_OWNED',
    'MAX_DISTURBANCE',
    'MAX_DRUM_ANGLE',
    'MAX_DURATION',
    'MAX_TRAVEL',
    'MIN_DRUM_ANGLE',
    'MODES',
    'NODE_NAMES',
    'TRAJECTORIES',
    'ControllerSpec',
    'DisturbanceSpec',
    'PulseSpec',
    'RandomDisturbanceSpec',
    'Scenario',
    'ScenarioError',
    'SetpointSpec',
    'check_target',
    'load_scenario',
    'parse_scenario',
    'scenario_to_dict',
]

T = TypeVar('T')

MODES = ('realtime', 'lockstep')
CONTROLLER_TYPES = ('bhsmc', 'afbhsmc', 'lqr')
GAIN_SETS = ('tuned', 'paper')
TRAJECTORIES = ('flat', 'scurve', 'trapezoid', 'step')
NODE_NAMES = ('/**', 'crane_plant', 'crane_controller', 'crane_fuzzy_tuner',
              'crane_disturbance', 'crane_recorder')

#: Node parameters the launcher sets itself; a scenario sets them through its own keys.
LAUNCHER_OWNED: dict[str, str] = {
    'use_sim_time': "the scenario's 'mode'",
    'mode': "the scenario's 'mode'",
    'initial_state': "the scenario's 'initial_state'",
    'initial_velocity': "the scenario's 'initial_velocity'",
    'initial_target': "the first entry of 'setpoints'",
    'min_subscribers': 'the launcher (it counts the nodes it starts)',
    'lockstep_end': "the scenario's 'duration'",
    'controller_type': "'controller.type'",
    'gain_set': "'controller.gain_set'",
    'trajectory': "'controller.trajectory'",
    'seed': "the scenario's 'seed'",
    'bag_path': 'the launcher (the run directory)',
    'run_info_file': 'the launcher (the run directory)',
}

#: Longest run a scenario may ask for [s of graph time].
MAX_DURATION = 24 * 3600.0
#: Largest trolley / bridge target [m]; beyond any real crane's rails.
MAX_TRAVEL = 1000.0
#: Largest drum angle [rad] (about 310 m of cable on the paper's 0.31 m drum).
MAX_DRUM_ANGLE = 1000.0
#: Drum angle [rad] at which the default model's cable length ``dd + r psi`` reaches 0; the
#: launcher checks the precise range (the model's minimum / maximum cable length).
MIN_DRUM_ANGLE = -(5000.0 * 9.81 / 3.0e5) / 0.31
#: Largest disturbance amplitude [N or N m].
MAX_DISTURBANCE = 1.0e6
#: Default model values used for the slack-rope check of the initial state (DESIGN.md 2).
_M_C, _G, _RHO = 5000.0, 9.81, 3.0e5

_STATE_NAMES = ('x', 'y', 'psi', 'thx', 'thy', 'delta')


class ScenarioError(ValueError):
    """A scenario was refused: ``file``, ``key`` (dotted path) and ``reason`` say why."""

    def __init__(self, key: str, reason: str, file: str | None = None):
        self.key = key
        self.reason = reason
        self.file = file
        where = f'{file}: ' if file else ''
        super().__init__(f'{where}{key or "<top level>"}: {reason}')

    def within(self, prefix: str = '', file: str | None = None) -> ScenarioError:
        """Return a copy with ``prefix`` prepended to the key and ``file`` set."""
        if not prefix:
            key = self.key
        elif not self.key:
            key = prefix
        elif self.key.startswith('['):
            key = prefix + self.key
        else:
            key = f'{prefix}.{self.key}'
        return ScenarioError(key, self.reason, file if file is not None else self.file)


# ----------------------------------------------------------------------------- value checks

def _num(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(key, f'must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(key, f'must be finite, got {value!r}')
    return v


def _int(key: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ScenarioError(key, f'must be an integer, got {value!r}')
    return value


def _str(key: str, value: Any, allowed: Sequence[str] | None = None) -> str:
    if not isinstance(value, str):
        raise ScenarioError(key, f'must be a string, got {value!r}')
    if allowed is not None and value not in allowed:
        raise ScenarioError(key, f'must be one of {list(allowed)}, got {value!r}')
    return value


def _vec(key: str, value: Any, n: int,
         kind: Callable[[str, Any], float] | None = None) -> tuple[float, ...]:
    kind = kind or _num
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ScenarioError(key, f'must be a list of {n} values, got {value!r}')
    if len(value) != n:
        raise ScenarioError(key, f'must have {n} entries, got {len(value)}')
    return tuple(kind(f'{key}[{i}]', v) for i, v in enumerate(value))


def _mapping(key: str, value: Any) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise ScenarioError(key, f'must be a mapping, got {type(value).__name__} {value!r}')
    bad = [k for k in value if not isinstance(k, str)]
    if bad:
        raise ScenarioError(key, f'keys must be strings, got {bad[0]!r}')
    return value


def _check_keys(key: str, value: Mapping[str, Any], allowed: Sequence[str],
                required: Sequence[str] = ()) -> None:
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        where = f'{key}.{unknown[0]}' if key else unknown[0]
        raise ScenarioError(where, f'unknown key (allowed: {", ".join(allowed)})')
    for name in required:
        if name not in value:
            raise ScenarioError(f'{key}.{name}' if key else name, 'missing required key')


def _joint(key: str, value: Any) -> str:
    name = _str(key, value)
    name = JOINT_ALIASES.get(name, name)
    if name not in ACTUATED_JOINTS:
        raise ScenarioError(key, f'unknown joint {value!r} (joints: {", ".join(ACTUATED_JOINTS)}'
                                 f'; short names: {", ".join(JOINT_ALIASES)})')
    return name


def check_target(joint: str, value: float, key: str | None = None) -> float:
    """Refuse a non-finite or physically impossible target for an actuated joint.

    ``joint`` may be a short name (``JOINT_ALIASES``). Returns the value as float.

    Raises
    ------
    ScenarioError
        Naming ``key`` (default: the joint).
    """
    name = _joint(key or joint, joint)
    v = _num(key or name, value)
    _check_target(key or name, name, v)
    return v


def _check_target(key: str, joint: str, value: float) -> None:
    if joint == 'drum_psi':
        if value <= MIN_DRUM_ANGLE:
            raise ScenarioError(key, f'drum angle {value} rad <= {MIN_DRUM_ANGLE:.3f} rad winds '
                                     'the whole cable onto the drum (cable length r psi + '
                                     'static stretch <= 0, below any minimum length)')
        if value > MAX_DRUM_ANGLE:
            raise ScenarioError(key, f'drum angle {value} rad exceeds {MAX_DRUM_ANGLE} rad')
    elif abs(value) > MAX_TRAVEL:
        raise ScenarioError(key, f'{joint} target {value} m is beyond +-{MAX_TRAVEL} m')


# ----------------------------------------------------------------------------- schema

@dataclass(frozen=True)
class ControllerSpec:
    """Controller choice: ``type``, ``gain_set`` and the reference ``trajectory`` shape."""

    type: str = 'afbhsmc'
    gain_set: str = 'tuned'
    trajectory: str = 'scurve'

    def __post_init__(self) -> None:
        _str('type', self.type, CONTROLLER_TYPES)
        _str('gain_set', self.gain_set, GAIN_SETS)
        _str('trajectory', self.trajectory, TRAJECTORIES)


@dataclass(frozen=True)
class SetpointSpec:
    """Targets for a subset of the actuated joints that apply from scenario time ``t`` [s]."""

    t: float
    targets: tuple[tuple[str, float], ...]

    def __post_init__(self) -> None:
        t = _num('t', self.t)
        if t < 0.0:
            raise ScenarioError('t', f'must be >= 0 s, got {t}')
        if not self.targets:
            raise ScenarioError('', f'names no joint (give any of {", ".join(ACTUATED_JOINTS)})')
        seen = set()
        for joint, value in self.targets:
            if joint not in ACTUATED_JOINTS:
                raise ScenarioError(joint, 'unknown joint')
            if joint in seen:
                raise ScenarioError(joint, 'given twice (also under a short name?)')
            seen.add(joint)
            _check_target(joint, joint, _num(joint, value))
        order = {j: i for i, j in enumerate(ACTUATED_JOINTS)}
        object.__setattr__(self, 'targets', tuple(sorted(
            ((j, float(v)) for j, v in self.targets), key=lambda jv: order[jv[0]])))

    @property
    def as_dict(self) -> dict[str, float]:
        """Targets as ``{joint: position}`` in ACTUATED_JOINTS order."""
        d = dict(self.targets)
        return {j: d[j] for j in ACTUATED_JOINTS if j in d}


@dataclass(frozen=True)
class PulseSpec:
    """One square pulse: ``amplitude`` [N or N m] on ``joint`` from ``start`` for ``width`` [s]."""

    joint: str
    start: float
    width: float
    amplitude: float

    def __post_init__(self) -> None:
        if self.joint not in ACTUATED_JOINTS:
            raise ScenarioError('joint', f'unknown joint {self.joint!r}')
        if _num('start', self.start) < 0.0:
            raise ScenarioError('start', f'must be >= 0 s, got {self.start}')
        if _num('width', self.width) <= 0.0:
            raise ScenarioError('width', f'must be > 0 s, got {self.width}')
        if abs(_num('amplitude', self.amplitude)) > MAX_DISTURBANCE:
            raise ScenarioError('amplitude', f'|{self.amplitude}| exceeds {MAX_DISTURBANCE:g}')


@dataclass(frozen=True)
class RandomDisturbanceSpec:
    """Random square pulses, per joint (trolley, bridge, drum): counts, amplitudes, widths."""

    count: tuple[int, int, int] = (0, 0, 0)
    amplitude_min: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude_max: tuple[float, float, float] = (0.0, 0.0, 0.0)
    width_min: tuple[float, float, float] = (0.5, 0.5, 0.5)
    width_max: tuple[float, float, float] = (1.0, 1.0, 1.0)
    window_start: float = 0.0
    window_end: float | None = None   # None: the end of the run

    def __post_init__(self) -> None:
        for i in range(3):
            j = ACTUATED_JOINTS[i]
            if self.count[i] < 0:
                raise ScenarioError(f'count[{i}]', f'{j}: must be >= 0, got {self.count[i]}')
            lo, hi = self.amplitude_min[i], self.amplitude_max[i]
            if lo < 0.0:
                raise ScenarioError(f'amplitude_min[{i}]',
                                    f'{j}: absolute value, must be >= 0, got {lo}')
            if hi < lo:
                raise ScenarioError(f'amplitude_max[{i}]',
                                    f'{j}: {hi} < amplitude_min {lo}')
            if hi > MAX_DISTURBANCE:
                raise ScenarioError(f'amplitude_max[{i}]', f'{j}: exceeds {MAX_DISTURBANCE:g}')
            wlo, whi = self.width_min[i], self.width_max[i]
            if wlo <= 0.0:
                raise ScenarioError(f'width_min[{i}]', f'{j}: must be > 0 s, got {wlo}')
            if whi < wlo:
                raise ScenarioError(f'width_max[{i}]', f'{j}: {whi} < width_min {wlo}')
        if self.window_start < 0.0:
            raise ScenarioError('window_start', f'must be >= 0 s, got {self.window_start}')
        if self.window_end is not None and any(self.count) \
                and self.window_end <= self.window_start:
            raise ScenarioError('window_end', f'{self.window_end} s must be after '
                                              f'window_start {self.window_start} s')


@dataclass(frozen=True)
class DisturbanceSpec:
    """Disturbance: explicit ``pulses``, optional ``random`` pulses, optional ``lead_time``."""

    pulses: tuple[PulseSpec, ...] = ()
    random: RandomDisturbanceSpec | None = None
    lead_time: float | None = None

    def __post_init__(self) -> None:
        if self.lead_time is not None and _num('lead_time', self.lead_time) <= 0.0:
            raise ScenarioError('lead_time', f'must be > 0 s, got {self.lead_time}')

    @property
    def empty(self) -> bool:
        """True if the spec produces no pulse at all."""
        return not self.pulses and (self.random is None or not any(self.random.count))


@dataclass(frozen=True)
class Scenario:
    """One validated SIL scenario (see the module docstring for the file format)."""

    name: str
    description: str = ''
    mode: str = 'lockstep'
    duration: float = 20.0
    seed: int = 0
    controller: ControllerSpec = field(default_factory=ControllerSpec)
    initial_state: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    initial_velocity: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    setpoints: tuple[SetpointSpec, ...] = ()
    setpoint_lead: float = 0.5
    disturbance: DisturbanceSpec = field(default_factory=DisturbanceSpec)
    parameters: dict[str, dict[str, Any]] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        name = _str('name', self.name)
        if not name or any(c in name for c in '/\\\0') or name.startswith('.'):
            raise ScenarioError('name', f'must be a plain non-empty file-name part, got {name!r}')
        _str('description', self.description)
        _str('mode', self.mode, MODES)
        d = _num('duration', self.duration)
        if not 0.0 < d <= MAX_DURATION:
            raise ScenarioError('duration', f'must be in (0, {MAX_DURATION:g}] s, got {d}')
        seed = _int('seed', self.seed)
        if not 0 <= seed < 2 ** 32:
            raise ScenarioError('seed', f'must be in [0, 2**32), got {seed}')
        if _num('setpoint_lead', self.setpoint_lead) <= 0.0:
            raise ScenarioError('setpoint_lead', f'must be > 0 s, got {self.setpoint_lead}')
        self._check_state()
        last = -1.0
        for i, sp in enumerate(self.setpoints):
            if sp.t < last:
                raise ScenarioError(f'setpoints[{i}].t',
                                    f'{sp.t} s is before the previous setpoint ({last} s): '
                                    'list setpoints in time order')
            if sp.t > d:
                raise ScenarioError(f'setpoints[{i}].t',
                                    f'{sp.t} s is after the end of the run (duration {d} s)')
            last = sp.t
        for i, p in enumerate(self.disturbance.pulses):
            if p.start >= d:
                raise ScenarioError(f'disturbance.pulses[{i}].start',
                                    f'{p.start} s is not before the end of the run '
                                    f'(duration {d} s)')
        self._check_parameters()

    def _check_state(self) -> None:
        chi = _vec('initial_state', self.initial_state, 6)
        _vec('initial_velocity', self.initial_velocity, 6)
        for i in (3, 4):
            if abs(chi[i]) >= math.pi / 2:
                raise ScenarioError(f'initial_state[{i}]',
                                    f'swing angle {_STATE_NAMES[i]} = {chi[i]} rad: |angle| must '
                                    'be < pi/2 (the payload hangs below the trolley)')
        _check_target('initial_state[2]', 'drum_psi', chi[2])
        for i in (0, 1):
            _check_target(f'initial_state[{i}]', ACTUATED_JOINTS[i], chi[i])
        plant = {**self.parameters.get('/**', {}), **self.parameters.get('crane_plant', {})}
        try:
            m_c = float(plant.get('m_c', _M_C))
            g = float(plant.get('g', _G))
            rho = float(plant.get('rho', _RHO))
            stretch = plant.get('static_stretch')
            stretch = m_c * g / rho if stretch in (None, '', 'auto') else float(stretch)
        except (TypeError, ValueError, ZeroDivisionError):
            return  # the plant itself refuses such model parameters, naming them
        if not (m_c > 0 and g > 0 and rho > 0 and math.isfinite(stretch)):
            return  # idem: refused by the model's own validation, with its name
        if chi[5] + stretch <= 0.0:
            raise ScenarioError('initial_state[5]',
                                f'delta = {chi[5]} m makes the rope slack (delta + static '
                                f'stretch {stretch:.4g} m must be > 0)')
        if abs(chi[5]) > 10.0 * max(stretch, 0.01):
            raise ScenarioError('initial_state[5]',
                                f'axial oscillation delta = {chi[5]} m is impossible for a '
                                f'static stretch of {stretch:.4g} m')

    def _check_parameters(self) -> None:
        params = _mapping('parameters', self.parameters)
        for node, values in params.items():
            if node not in NODE_NAMES:
                raise ScenarioError(f'parameters.{node}',
                                    f'unknown node (nodes: {", ".join(NODE_NAMES)})')
            values = _mapping(f'parameters.{node}', values)
            for key, value in values.items():
                where = f'parameters.{node}.{key}'
                if key in LAUNCHER_OWNED:
                    raise ScenarioError(where, f'set by {LAUNCHER_OWNED[key]}, not as a '
                                               'parameter override')
                _param_value(where, value)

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

        ``controller_type`` replaces ``controller.type``. A shorter ``duration`` drops the
        setpoints and pulses after the new end (a run cut short, as ``--duration`` asks).
        """
        changes = {k: v for k, v in changes.items() if v is not None}
        if 'duration' in changes:
            end = _num('duration', changes['duration'])
            changes.setdefault('setpoints', tuple(s for s in self.setpoints if s.t <= end))
            dist = changes.get('disturbance', self.disturbance)
            changes['disturbance'] = dataclasses.replace(
                dist, pulses=tuple(p for p in dist.pulses if p.start < end))
        ctype = changes.pop('controller_type', None)
        if ctype is not None:
            changes['controller'] = _wrap('controller', dataclasses.replace, self.controller,
                                          type=ctype)
        return dataclasses.replace(self, **changes)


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


# ----------------------------------------------------------------------------- parsing

_TOP_KEYS = ('name', 'description', 'mode', 'duration', 'seed', 'controller', 'initial_state',
             'initial_velocity', 'setpoints', 'setpoint_lead', 'disturbance', 'parameters')
_RANDOM_VEC = ('amplitude_min', 'amplitude_max', 'width_min', 'width_max')


_P = ParamSpec('_P')
_R = TypeVar('_R')


def _wrap(prefix: str, fn: Callable[_P, _R], *args: _P.args, **kwargs: _P.kwargs) -> _R:
    try:
        return fn(*args, **kwargs)
    except ScenarioError as exc:
        raise exc.within(prefix) from None


def _parse_setpoint(key: str, raw: Any) -> SetpointSpec:
    raw = _mapping(key, raw)
    allowed = ('t', *ACTUATED_JOINTS, *JOINT_ALIASES)
    _check_keys(key, raw, allowed, required=('t',))
    targets = []
    for k, v in raw.items():
        if k == 't':
            continue
        targets.append((_joint(f'{key}.{k}', k), _num(f'{key}.{k}', v)))
    return _wrap(key, SetpointSpec, _num(f'{key}.t', raw['t']), tuple(targets))


def _parse_pulse(key: str, raw: Any) -> PulseSpec:
    raw = _mapping(key, raw)
    _check_keys(key, raw, ('joint', 'start', 'width', 'amplitude'),
                required=('joint', 'start', 'width', 'amplitude'))
    return _wrap(key, PulseSpec, _joint(f'{key}.joint', raw['joint']),
                 _num(f'{key}.start', raw['start']), _num(f'{key}.width', raw['width']),
                 _num(f'{key}.amplitude', raw['amplitude']))


def _parse_random(key: str, raw: Any) -> RandomDisturbanceSpec:
    raw = _mapping(key, raw)
    fields_ = ('count', *_RANDOM_VEC, 'window_start', 'window_end')
    _check_keys(key, raw, fields_)
    kw: dict[str, Any] = {}
    if 'count' in raw:
        kw['count'] = _vec(f'{key}.count', raw['count'], 3, _int)
    for name in _RANDOM_VEC:
        if name in raw:
            kw[name] = _vec(f'{key}.{name}', raw[name], 3)
    for name in ('window_start', 'window_end'):
        if raw.get(name) is not None:
            kw[name] = _num(f'{key}.{name}', raw[name])
    return _wrap(key, RandomDisturbanceSpec, **kw)


def _parse_disturbance(key: str, raw: Any) -> DisturbanceSpec:
    if raw is None:
        return DisturbanceSpec()
    raw = _mapping(key, raw)
    _check_keys(key, raw, ('pulses', 'random', 'lead_time'))
    pulses = raw.get('pulses') or []
    if not isinstance(pulses, list):
        raise ScenarioError(f'{key}.pulses', f'must be a list, got {pulses!r}')
    spec = _wrap(
        key, DisturbanceSpec,
        pulses=tuple(_parse_pulse(f'{key}.pulses[{i}]', p) for i, p in enumerate(pulses)),
        random=(_parse_random(f'{key}.random', raw['random'])
                if raw.get('random') is not None else None),
        lead_time=(_num(f'{key}.lead_time', raw['lead_time'])
                   if raw.get('lead_time') is not None else None))
    return spec


def parse_scenario(data: Any, source: str | None = None) -> Scenario:
    """Validate a scenario given as plain data (the parsed YAML document).

    Parameters
    ----------
    data
        The document: a mapping with the keys described in the module docstring.
    source
        File name used in error messages.

    Raises
    ------
    ScenarioError
        Naming ``source``, the key and the reason.
    """
    try:
        return _parse(data)
    except ScenarioError as exc:
        raise exc.within('', source) from None


def _parse(data: Any) -> Scenario:
    if data is None:
        raise ScenarioError('', 'the file is empty')
    data = _mapping('', data)
    _check_keys('', data, _TOP_KEYS, required=('name', 'duration'))
    kw: dict[str, Any] = {'name': _str('name', data['name']),
                          'duration': _num('duration', data['duration'])}
    for key in ('description', 'mode'):
        if key in data:
            kw[key] = _str(key, data[key])
    if 'seed' in data:
        kw['seed'] = _int('seed', data['seed'])
    if 'setpoint_lead' in data:
        kw['setpoint_lead'] = _num('setpoint_lead', data['setpoint_lead'])
    if data.get('controller') is not None:
        ctl = _mapping('controller', data['controller'])
        _check_keys('controller', ctl, ('type', 'gain_set', 'trajectory'))
        kw['controller'] = _wrap('controller', ControllerSpec,
                                 **{k: _str(f'controller.{k}', v) for k, v in ctl.items()})
    for key in ('initial_state', 'initial_velocity'):
        if key in data:
            kw[key] = _vec(key, data[key], 6)
    sps = data.get('setpoints') or []
    if not isinstance(sps, list):
        raise ScenarioError('setpoints', f'must be a list, got {sps!r}')
    kw['setpoints'] = tuple(_parse_setpoint(f'setpoints[{i}]', s) for i, s in enumerate(sps))
    kw['disturbance'] = _parse_disturbance('disturbance', data.get('disturbance'))
    params = data.get('parameters') or {}
    params = _mapping('parameters', params)
    kw['parameters'] = {n: dict(_mapping(f'parameters.{n}', v) if v is not None else {})
                        for n, v in params.items()}
    return Scenario(**kw)


def load_scenario(path: str | Path) -> Scenario:
    """Load and validate a scenario file.

    Raises
    ------
    ScenarioError
        If the file cannot be read, is not valid YAML, or is refused (file, key, reason).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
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
    out: dict[str, Any] = {
        'name': sc.name, 'description': sc.description, 'mode': sc.mode,
        'duration': sc.duration, 'seed': sc.seed,
        'controller': dataclasses.asdict(sc.controller),
        'initial_state': list(sc.initial_state), 'initial_velocity': list(sc.initial_velocity),
        'setpoints': [{'t': s.t, **s.as_dict} for s in sc.setpoints],
        'setpoint_lead': sc.setpoint_lead,
    }
    dist: dict[str, Any] = {}
    if sc.disturbance.pulses:
        dist['pulses'] = [dataclasses.asdict(p) for p in sc.disturbance.pulses]
    if sc.disturbance.random is not None:
        dist['random'] = {k: list(v) if isinstance(v, tuple) else v
                          for k, v in dataclasses.asdict(sc.disturbance.random).items()}
    if sc.disturbance.lead_time is not None:
        dist['lead_time'] = sc.disturbance.lead_time
    if dist:
        out['disturbance'] = dist
    if sc.parameters:
        out['parameters'] = {n: dict(v) for n, v in sc.parameters.items()}
    return out
