"""Test batteries: cases with pass criteria, expanded per controller (pure, no rclpy).

A battery (YAML; the shipped one is ``config/batteries/standard.yaml``)::

    name: standard
    description: free text
    criteria:                      # battery defaults (a case overrides key by key; null drops)
      no_fault: true
      swing_max_deg: 6.0
      yardstick_ratio: 1.5
    cases:
      - name: paper_5_1            # unique: [A-Za-z0-9_.-]+
        base: paper_5_1_step       # a shipped scenario or a file (relative to the battery)
        duration: 20.0             # optional: setpoints after / pulses from the end dropped
        set: {parameters.crane_plant.m_c: 3500.0}   # optional: dotted paths, as in sweeps
        criteria: {yardstick_ratio: 1.3}

Every controller runs every case with the same document but ``controller.type`` (and the
user's ``controller.params``): the same seeds, pulses and random draws (common random
numbers). Each expanded document is checked by :func:`crane_ros.runconfig.scenario.parse_scenario`
before anything runs; a refusal names the case, the controller and the key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import copy
import dataclasses
import math
from pathlib import Path
import re
from typing import Any

import yaml

from crane_ros.runconfig.scenario import parse_scenario, ScenarioError
from crane_ros.sweep.spec import (
    Case,
    case_hash,
    cut_duration,
    load_base,
    parse_set,
    set_path,
    SweepError,
)

__all__ = [
    'BATTERY_KEYS',
    'CASE_KEYS',
    'CRITERIA',
    'Battery',
    'BatteryCase',
    'BatteryError',
    'battery_file',
    'expand_battery',
    'load_battery',
    'parse_battery',
    'with_controller',
]

BATTERY_KEYS = ('name', 'description', 'criteria', 'cases')
CASE_KEYS = ('name', 'description', 'base', 'duration', 'set', 'criteria')
#: criterion -> (figure it bounds from above, meaning). ``no_fault`` is a flag.
CRITERIA: dict[str, tuple[str, str]] = {
    'no_fault': ('status', 'the case ends without a fault'),
    'swing_max_deg': ('swing_max_deg', 'spatial swing maximum [deg]; also the yardstick'
                                       "'s swing bound"),
    'swing_residual_deg': ('swing_residual_deg', 'spatial swing after settling [deg]'),
    'overshoot_pct': ('overshoot_excess_pct', 'overshoot beyond the unavoidable [% of the '
                                              'move]'),
    'final_error_mm': ('final_error_mm', 'final error, cable length for the drum [mm]'),
    'yardstick_ratio': ('yardstick_ratio', 'settling time / time-optimal yardstick'),
    'settling_s': ('settling_s', 'settling time of the worst move [s]'),
    'saturation_s': ('saturation_s', 'time with an effort at its limit [s]'),
    'delta_max_mm': ('delta_max_mm', 'axial cable oscillation maximum [mm]'),
    'u_peak_pct': ('u_peak_pct', 'peak effort [% of the limit]'),
}
#: The yardstick's swing bound when no criterion gives one [deg].
DEFAULT_SWING_BOUND_DEG = 6.0
_NAME = re.compile(r'^[A-Za-z0-9_.-]+$')


class BatteryError(ValueError):
    """A battery (or a case of it for a controller) was refused; ``key`` says where."""

    def __init__(self, key: str, reason: str):
        self.key, self.reason = key, reason
        super().__init__(f'{key or "<battery>"}: {reason}')


@dataclasses.dataclass(frozen=True)
class BatteryCase:
    """One case: its scenario document (``set`` and ``duration`` applied) and criteria."""

    name: str
    doc: dict[str, Any] = dataclasses.field(hash=False)
    criteria: dict[str, Any] = dataclasses.field(hash=False)
    description: str = ''
    base: str = ''

    @property
    def swing_bound_deg(self) -> float:
        """The yardstick's swing bound: the case's ``swing_max_deg`` criterion (or 6 deg)."""
        v = self.criteria.get('swing_max_deg')
        return float(v) if v is not None else DEFAULT_SWING_BOUND_DEG


@dataclasses.dataclass(frozen=True)
class Battery:
    """A parsed battery."""

    name: str
    cases: tuple[BatteryCase, ...]
    criteria: dict[str, Any] = dataclasses.field(hash=False)
    description: str = ''
    source: str = ''


def _criteria(key: str, raw: Any, base: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` updated by ``raw`` (None drops a criterion), each value checked."""
    if raw is None:
        return dict(base)
    if not isinstance(raw, Mapping):
        raise BatteryError(key, f'must be a mapping of criteria, got {raw!r}')
    out = dict(base)
    for name, value in raw.items():
        name = str(name)
        if name not in CRITERIA:
            raise BatteryError(f'{key}.{name}', f'unknown criterion (known: '
                                                f'{", ".join(CRITERIA)})')
        if value is None:
            out.pop(name, None)
        elif name == 'no_fault':
            if not isinstance(value, bool):
                raise BatteryError(f'{key}.{name}', f'must be true or false, got {value!r}')
            out[name] = value
        elif isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value) or value < 0:
            raise BatteryError(f'{key}.{name}', f'must be a number >= 0, got {value!r}')
        else:
            out[name] = float(value)
    return out


def _case(i: int, raw: Any, defaults: Mapping[str, Any], where: Path | None) -> BatteryCase:
    key = f'cases[{i}]'
    if not isinstance(raw, Mapping):
        raise BatteryError(key, f'must be a mapping, got {raw!r}')
    unknown = sorted(set(map(str, raw)) - set(CASE_KEYS))
    if unknown:
        raise BatteryError(f'{key}.{unknown[0]}', f'unknown key (allowed: '
                                                  f'{", ".join(CASE_KEYS)})')
    name = raw.get('name')
    if not isinstance(name, str) or not _NAME.match(name):
        raise BatteryError(f'{key}.name', f'must be a name of letters, digits, _ . -, '
                                          f'got {name!r}')
    if 'base' not in raw:
        raise BatteryError(f'{key}.base', 'missing: the scenario of the case')
    try:
        doc, source = load_base(raw['base'], where, key=f'{key}.base')
        fixed = parse_set(raw.get('set') or {}, key=f'{key}.set')
        doc = copy.deepcopy(doc)
        for path, value in fixed:
            set_path(doc, path, value)
    except SweepError as exc:
        raise BatteryError(exc.key if exc.key.startswith(key) else f'{key}.set.{exc.key}',
                           exc.reason) from None
    if raw.get('duration') is not None:
        d = raw['duration']
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not 0 < d < math.inf:
            raise BatteryError(f'{key}.duration', f'must be a number > 0 [s], got {d!r}')
        cut_duration(doc, float(d))
    try:
        parse_scenario(doc, None)
    except ScenarioError as exc:
        raise BatteryError(f'{key} ({name})', f'the scenario refuses it: {exc}') from None
    return BatteryCase(name, doc, _criteria(f'{key}.criteria', raw.get('criteria'), defaults),
                       str(raw.get('description') or ''), source)


def parse_battery(data: Any, *, where: Path | None = None, name: str = 'battery') -> Battery:
    """Validate a battery given as plain data; ``where``: directory of relative ``base``
    files. Raises :class:`BatteryError` naming the key."""
    if not isinstance(data, Mapping):
        raise BatteryError('', f'a battery must be a mapping, got {type(data).__name__}')
    unknown = sorted(set(map(str, data)) - set(BATTERY_KEYS))
    if unknown:
        raise BatteryError(unknown[0], f'unknown key (allowed: {", ".join(BATTERY_KEYS)})')
    bname = data.get('name', name)
    if not isinstance(bname, str) or not _NAME.match(bname):
        raise BatteryError('name', f'must be a plain name, got {bname!r}')
    defaults = _criteria('criteria', data.get('criteria') or {}, {})
    raw_cases = data.get('cases')
    if not isinstance(raw_cases, list) or not raw_cases:
        raise BatteryError('cases', 'must be a non-empty list of cases')
    cases = [_case(i, c, defaults, where) for i, c in enumerate(raw_cases)]
    seen: set[str] = set()
    for i, c in enumerate(cases):
        if c.name in seen:
            raise BatteryError(f'cases[{i}].name', f'{c.name!r} is given twice')
        seen.add(c.name)
    return Battery(bname, tuple(cases), defaults, str(data.get('description') or ''))


def battery_file(name: str | Path) -> Path:
    """A battery file: a path, or a shipped name (``config/batteries/<name>.yaml``)."""
    from crane_ros.runconfig.paths import config_dir

    path = Path(name)
    if path.is_file():
        return path
    shipped = config_dir() / 'batteries' / f'{name}.yaml'
    if shipped.is_file():
        return shipped
    known = sorted(p.stem for p in (config_dir() / 'batteries').glob('*.yaml'))
    raise BatteryError('', f'no battery file {str(name)!r} and no shipped battery of that '
                           f'name (shipped: {", ".join(known) or "none"})')


def load_battery(name: str | Path) -> Battery:
    """Load and validate a battery file or a shipped battery (:func:`parse_battery`)."""
    path = battery_file(name)
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise BatteryError('', f'cannot read {path}: {exc}') from None
    b = parse_battery(data, where=path.parent, name=path.stem)
    return dataclasses.replace(b, source=str(path))


def with_controller(doc: Mapping[str, Any], controller: str,
                    params: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """A copy of a case document run by ``controller`` (``controller.type``), with
    ``params`` as ``controller.params`` when given; the rest of the document (seed, pulses,
    setpoints, gain set, trajectory) is left as it is."""
    out = copy.deepcopy(dict(doc))
    section = dict(out.get('controller') or {})
    section['type'] = controller
    if params:
        section['params'] = copy.deepcopy(dict(params))
    out['controller'] = section
    return out


def expand_battery(battery: Battery, controllers: Sequence[str],
                   params: Mapping[str, Any] | None = None, engine: str = 'simulate'
                   ) -> list[Case]:
    """The cases to run: every battery case for every controller, cases slowest.

    ``controllers[0]`` is the controller under evaluation: it gets ``params`` as
    ``controller.params``; the others (the baselines) run with their defaults. Each case's
    ``values`` are ``{'battery_case': name, 'controller': spec}`` and its ``extra`` the
    yardstick's swing bound.

    Raises
    ------
    BatteryError
        If the scenario refuses a case for a controller (naming both and the key).
    """
    out: list[Case] = []
    for bc in battery.cases:
        for k, ctl in enumerate(controllers):
            doc = with_controller(bc.doc, ctl, params if k == 0 else None)
            try:
                parse_scenario(doc, None)
            except ScenarioError as exc:
                raise BatteryError(f'{bc.name} / {ctl}', str(exc)) from None
            bound = bc.swing_bound_deg
            h = case_hash({'doc': doc, 'yardstick_swing_bound_deg': bound}, engine)
            out.append(Case(len(out), h, {'battery_case': bc.name, 'controller': ctl}, doc,
                            (bound,)))
    return out
