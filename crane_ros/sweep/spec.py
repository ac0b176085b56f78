"""Sweep specifications: parsing, expansion into case documents, refusals (pure, no rclpy).

A sweep spec (YAML) names a base scenario and what to change::

    base: paper_5_1_step          # shipped scenario name or a file (relative to the spec)
    duration: 20.0                # optional: every case runs this long [s]
    set:                          # optional: fixed changes to the base document
      disturbance.random.count: [1, 1, 1]
    vary:                         # grid: the cross product of the lists
      controller.type: [bhsmc, afbhsmc, lqr]
      parameters.crane_plant.m_c: [3500.0, 5000.0, 6500.0]
    random:                       # Monte Carlo: n draws (crossed with the grid)
      n: 8
      seed: 1                     # generator seed
      setpoints.0.trolley_x: {uniform: [5.0, 15.0]}
      keys: {seed: {integers: [0, 1000]}}   # paths named n or seed go under keys

Keys are dotted paths into the scenario document (list entries by index):
``parameters./**.m_c`` changes the shared model section, i.e. the plant *and* the controller's
model (a true model change); ``parameters.crane_plant.m_c`` changes the plant only (the
controller keeps the nominal model), exactly as the graph merges parameters
(:func:`crane_ros.launcher.graph.build_params`). Distributions: ``{uniform: [lo, hi]}``,
``{normal: [mu, sigma]}``, ``{integers: [lo, hi]}`` (both ends included), ``{choice: [...]}``.
Each random key has its own generator (seeded by ``seed`` and the key), so adding a key does
not change the draws of the others.

:func:`expand` validates every case document with
:func:`crane_ros.runconfig.scenario.parse_scenario`
(every node's parameters, the one setpoint rule) before anything runs; a refusal is a
:class:`SweepError` naming the spec key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import copy
import dataclasses
import hashlib
import itertools
import json
import math
from pathlib import Path
import re
from typing import Any
import zlib

import numpy as np
import yaml

from crane_ros.runconfig.input_files import InputTooLarge, read_input_text
from crane_ros.runconfig.scenario import parse_scenario, Scenario, ScenarioError

__all__ = [
    'DISTRIBUTIONS',
    'SPEC_KEYS',
    'Case',
    'SweepError',
    'SweepSpec',
    'case_hash',
    'cut_duration',
    'draw',
    'expand',
    'get_path',
    'load_base',
    'load_spec',
    'parse_set',
    'parse_spec',
    'set_path',
    'split_path',
]

SPEC_KEYS = ('name', 'description', 'base', 'duration', 'set', 'vary', 'random')
DISTRIBUTIONS = ('uniform', 'normal', 'integers', 'choice')
#: Most cases one sweep may expand to (a typo in a grid should not fill the disk).
MAX_CASES = 1_000_000


class SweepError(ValueError):
    """A sweep spec was refused: ``key`` (the spec key or path) and ``reason`` say why."""

    def __init__(self, key: str, reason: str):
        self.key = key
        self.reason = reason
        super().__init__(f'{key or "<spec>"}: {reason}')


@dataclasses.dataclass(frozen=True)
class SweepSpec:
    """A parsed spec: the base document and what to change (see the module docstring)."""

    name: str
    base_doc: dict[str, Any] = dataclasses.field(hash=False)
    base_source: str = ''
    description: str = ''
    duration: float | None = None
    fixed: tuple[tuple[str, Any], ...] = ()
    grid: tuple[tuple[str, tuple[Any, ...]], ...] = ()
    n_random: int = 0
    random_seed: int = 0
    random: tuple[tuple[str, str, tuple[Any, ...]], ...] = ()   # (path, kind, args)

    @property
    def varied(self) -> list[str]:
        """Varied paths: grid keys, then random keys (the result columns, in this order)."""
        return [k for k, _ in self.grid] + [k for k, _, _ in self.random]


@dataclasses.dataclass(frozen=True)
class Case:
    """One expanded case: its index, hash, varied values and full scenario document.

    ``extra``: further arguments of the case function after ``(doc, engine, out_dir,
    timeout)`` (none for a sweep; ``crane-sil evaluate`` passes the case's yardstick bound).
    """

    index: int
    hash: str
    values: dict[str, Any] = dataclasses.field(hash=False)
    doc: dict[str, Any] = dataclasses.field(hash=False)
    extra: tuple[Any, ...] = ()

    @property
    def case_id(self) -> str:
        """``c<index>-<hash prefix>``: stable across runs of the same spec."""
        return f'c{self.index:04d}-{self.hash[:8]}'


# ----------------------------------------------------------------------------- paths

_INDEX = re.compile(r'\[(\d+)\]')


def split_path(path: str) -> list[str | int]:
    """``'setpoints.0.trolley_x'`` -> ``['setpoints', 0, 'trolley_x']`` (``[0]`` also works)."""
    if not isinstance(path, str) or not path.strip():
        raise SweepError(str(path), 'a key must be a non-empty dotted path')
    parts: list[str | int] = []
    for raw in _INDEX.sub(r'.\1', path).split('.'):
        if raw == '':
            raise SweepError(path, 'empty part in the dotted path')
        parts.append(int(raw) if raw.isdigit() else raw)
    return parts


def get_path(doc: Any, path: str) -> Any:
    """The value at ``path`` in ``doc`` (KeyError / IndexError if absent)."""
    node = doc
    for part in split_path(path):
        node = node[part]
    return node


def set_path(doc: dict[str, Any], path: str, value: Any) -> None:
    """Set ``path`` in ``doc`` in place, creating missing mappings on the way.

    List entries must exist (an index cannot add a setpoint). Unknown names are caught
    afterwards by the scenario's own validation, which names the key.

    Raises
    ------
    SweepError
        If the path crosses a plain value or a missing list entry.
    """
    parts = split_path(path)
    node: Any = doc
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = '.'.join(str(p) for p in parts[:i]) or '<document>'
        if isinstance(node, list):
            if not isinstance(part, int):
                raise SweepError(path, f'{where} is a list: index it with a number, got {part!r}')
            if part >= len(node):
                raise SweepError(path, f'{where} has {len(node)} entries: no entry {part}')
        elif isinstance(node, dict):
            if isinstance(part, int):
                part_key: Any = str(part)
                if part not in node and part_key not in node:
                    raise SweepError(path, f'{where} is a mapping, not a list: no entry {part}')
                part = part if part in node else part_key
        else:
            raise SweepError(path, f'{where} is a plain value ({node!r}), not a mapping or list')
        if last:
            node[part] = copy.deepcopy(value)
            return
        if isinstance(node, dict) and node.get(part) is None:
            node[part] = {}
        node = node[part]


def _norm_key(key: str) -> str:
    return _INDEX.sub(r'.\1', key)


# ----------------------------------------------------------------------------- parsing

def _plain(key: str, value: Any) -> Any:
    """Refuse values YAML cannot hold in a scenario (and NaN/inf numbers)."""
    if isinstance(value, float) and not math.isfinite(value):
        raise SweepError(key, f'must be finite, got {value!r}')
    if isinstance(value, (list, tuple)):
        return [_plain(key, v) for v in value]
    if isinstance(value, Mapping):
        return {str(k): _plain(key, v) for k, v in value.items()}
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    raise SweepError(key, f'unsupported value {value!r}')


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(float(value)):
        raise SweepError(key, f'must be a finite number, got {value!r}')
    return float(value)


def _parse_distribution(key: str, raw: Any) -> tuple[str, tuple[Any, ...]]:
    if not isinstance(raw, Mapping) or len(raw) != 1:
        raise SweepError(key, 'a random key needs exactly one distribution, one of '
                              f'{", ".join(f"{{{d}: ...}}" for d in DISTRIBUTIONS)}; got {raw!r}')
    kind, args = next(iter(raw.items()))
    if kind not in DISTRIBUTIONS:
        raise SweepError(key, f'unknown distribution {kind!r} (known: {", ".join(DISTRIBUTIONS)})')
    if not isinstance(args, list) or not args:
        raise SweepError(key, f'{kind} needs a list of arguments, got {args!r}')
    if kind == 'choice':
        return kind, tuple(_plain(key, a) for a in args)
    if len(args) != 2:
        what = 'mu, sigma' if kind == 'normal' else 'lo, hi'
        raise SweepError(key, f'{kind} needs 2 numbers [{what}], got {args!r}')
    a, b = (_number(key, v) for v in args)
    if kind == 'uniform' and not a < b:
        raise SweepError(key, f'uniform needs lo < hi, got {args!r}')
    if kind == 'normal' and not b > 0:
        raise SweepError(key, f'normal needs sigma > 0, got {args!r}')
    if kind == 'integers':
        if not (a.is_integer() and b.is_integer()) or a > b:
            raise SweepError(key, f'integers needs integer lo <= hi, got {args!r}')
        return kind, (int(a), int(b))
    return kind, (a, b)


def load_base(base: Any, spec_dir: Path | None, key: str = 'base'
              ) -> tuple[dict[str, Any], str]:
    """The scenario document named by ``base`` (a file, first relative to ``spec_dir``, or a
    shipped name) and its path; refused (naming ``key``) unless the scenario loads."""
    from crane_ros.runconfig.paths import scenario_file

    if not isinstance(base, str) or not base:
        raise SweepError(key, f'must name a scenario (a shipped name or a file), got {base!r}')
    cands = [Path(base)]
    if spec_dir is not None and not Path(base).is_absolute():
        cands.insert(0, spec_dir / base)
    path = next((c for c in cands if c.is_file()), None)
    if path is None:
        try:
            path = scenario_file(base)
        except FileNotFoundError as exc:
            raise SweepError(key, str(exc)) from None
    try:
        doc = yaml.safe_load(read_input_text(path))
    except (OSError, UnicodeDecodeError, yaml.YAMLError, InputTooLarge) as exc:
        raise SweepError(key, f'cannot read {path}: {exc}') from None
    if not isinstance(doc, dict):
        raise SweepError(key, f'{path} is not a scenario document (a mapping)')
    try:
        parse_scenario(doc, str(path))
    except ScenarioError as exc:
        raise SweepError(key, f'the base scenario is refused: {exc}') from None
    return doc, str(path)


def parse_set(raw_set: Any, key: str = 'set') -> list[tuple[str, Any]]:
    """``set``: fixed values by dotted path (refusals name ``key``)."""
    fixed = []
    if not isinstance(raw_set, Mapping):
        raise SweepError(key, f'must be a mapping of dotted paths to values, got {raw_set!r}')
    for key, value in raw_set.items():
        split_path(str(key))
        fixed.append((str(key), _plain(str(key), value)))
    return fixed


def _parse_vary(raw_vary: Any) -> list[tuple[str, tuple[Any, ...]]]:
    """``vary``: the grid, one list of distinct values per dotted path."""
    grid: list[tuple[str, tuple[Any, ...]]] = []
    if raw_vary is None:
        return grid
    if not isinstance(raw_vary, Mapping):
        raise SweepError('vary', f'must be a mapping of dotted paths to lists, got '
                                 f'{raw_vary!r}')
    if not raw_vary:
        raise SweepError('vary', 'empty: give at least one key with a list of values')
    for key, values in raw_vary.items():
        key = str(key)
        split_path(key)
        if not isinstance(values, list):
            raise SweepError(f'vary.{key}', f'must be a list of values, got {values!r}')
        if not values:
            raise SweepError(f'vary.{key}', 'empty list: the sweep would have no case')
        texts = [json.dumps(v, sort_keys=True) for v in values]
        dup = next((v for v, t in zip(values, texts) if texts.count(t) > 1), None)
        if dup is not None:
            raise SweepError(f'vary.{key}', f'{dup!r} is given twice')
        grid.append((key, tuple(_plain(key, v) for v in values)))
    return grid


def _parse_random(raw_rand: Any, grid: Sequence[tuple[str, Any]]
                  ) -> tuple[int, Any, list[tuple[str, str, tuple[Any, ...]]]]:
    """``random``: ``(n draws, seed, [(path, distribution, args)])`` (0, 0, [] if absent)."""
    rand: list[tuple[str, str, tuple[Any, ...]]] = []
    if raw_rand is None:
        return 0, 0, rand
    if not isinstance(raw_rand, Mapping):
        raise SweepError('random', f'must be a mapping, got {raw_rand!r}')
    entries = {str(k): v for k, v in raw_rand.items() if k not in ('n', 'seed', 'keys')}
    extra = raw_rand.get('keys') or {}
    if not isinstance(extra, Mapping):
        raise SweepError('random.keys', f'must be a mapping, got {extra!r}')
    for key, value in extra.items():
        if str(key) in entries:
            raise SweepError(f'random.keys.{key}', 'given twice (also directly under random)')
        entries[str(key)] = value
    if 'n' not in raw_rand:
        raise SweepError('random.n', 'missing: how many random draws')
    n = raw_rand['n']
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise SweepError('random.n', f'must be an integer >= 1, got {n!r}')
    seed = raw_rand.get('seed', 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed < 2 ** 63:
        raise SweepError('random.seed', f'must be an integer >= 0 (the generator seed), '
                                        f'got {seed!r}')
    if not entries:
        raise SweepError('random', 'no random key: give at least one path with a '
                                   'distribution')
    for key, value in entries.items():
        split_path(key)
        if key in dict(grid):
            raise SweepError(f'random.{key}', 'also in vary: a key is varied one way')
        kind, args = _parse_distribution(f'random.{key}', value)
        rand.append((key, kind, args))
    return n, seed, rand


def parse_spec(data: Any, *, spec_dir: Path | None = None, name: str = 'sweep') -> SweepSpec:
    """Validate a spec given as plain data (the parsed YAML document).

    Parameters
    ----------
    data
        The spec mapping (module docstring).
    spec_dir
        Directory that a relative ``base`` file is looked up in first.
    name
        Name when the spec has none.

    Raises
    ------
    SweepError
        Naming the key: unknown keys, bad lists / distributions, an empty sweep.
    """
    if not isinstance(data, Mapping):
        raise SweepError('', f'a sweep spec must be a mapping, got {type(data).__name__}')
    unknown = sorted(set(map(str, data)) - set(SPEC_KEYS))
    if unknown:
        raise SweepError(unknown[0], f'unknown key (allowed: {", ".join(SPEC_KEYS)})')
    if 'base' not in data:
        raise SweepError('base', 'missing required key (the scenario to vary)')
    base_doc, source = load_base(data['base'], spec_dir)
    spec_name = data.get('name', name)
    if not isinstance(spec_name, str) or not spec_name or '/' in spec_name:
        raise SweepError('name', f'must be a plain non-empty name, got {spec_name!r}')
    duration = None
    if data.get('duration') is not None:
        duration = _number('duration', data['duration'])
        if duration <= 0:
            raise SweepError('duration', f'must be > 0 s, got {duration}')
    fixed = parse_set(data.get('set') or {})
    grid = _parse_vary(data.get('vary'))
    n_random, seed, rand = _parse_random(data.get('random'), grid)
    if not grid and not rand:
        raise SweepError('vary', 'empty sweep: give vary (a grid) and/or random (draws)')
    total = math.prod(len(v) for _, v in grid) * max(n_random, 1)
    if total > MAX_CASES:
        raise SweepError('vary', f'{total} cases exceed the limit of {MAX_CASES}')
    desc = data.get('description', '')
    return SweepSpec(name=spec_name, base_doc=base_doc, base_source=source,
                     description=str(desc or ''), duration=duration, fixed=tuple(fixed),
                     grid=tuple(grid), n_random=n_random, random_seed=int(seed),
                     random=tuple(rand))


def load_spec(path: str | Path) -> SweepSpec:
    """Load and validate a sweep spec file (:func:`parse_spec`)."""
    path = Path(path)
    try:
        data = yaml.safe_load(read_input_text(path))
    except InputTooLarge as exc:
        raise SweepError('', f'refused: {exc}') from None
    except OSError as exc:
        raise SweepError('', f'cannot read the file: {exc.strerror or exc}') from None
    except UnicodeDecodeError as exc:
        raise SweepError('', f'cannot read the file: {exc}') from None
    except yaml.YAMLError as exc:
        raise SweepError('', f'not valid YAML: {exc}') from None
    return parse_spec(data, spec_dir=path.parent, name=path.stem)


# ----------------------------------------------------------------------------- expansion

def draw(seed: int, key: str, kind: str, args: Sequence[Any], n: int) -> list[Any]:
    """``n`` draws of one random key; its generator is seeded by ``(seed, crc32(key))``."""
    rng = np.random.default_rng([int(seed), zlib.crc32(key.encode())])
    if kind == 'uniform':
        return [float(v) for v in rng.uniform(args[0], args[1], n)]
    if kind == 'normal':
        return [float(v) for v in rng.normal(args[0], args[1], n)]
    if kind == 'integers':
        return [int(v) for v in rng.integers(args[0], args[1], n, endpoint=True)]
    if kind == 'choice':
        return [copy.deepcopy(args[int(i)]) for i in rng.integers(0, len(args), n)]
    raise SweepError(key, f'unknown distribution {kind!r}')


def case_hash(doc: Mapping[str, Any], engine: str = 'simulate') -> str:
    """SHA-256 of the canonical JSON of ``(engine, doc)``: the resume key of a case."""
    text = json.dumps({'engine': engine, 'doc': doc}, sort_keys=True, separators=(',', ':'),
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def cut_duration(doc: dict[str, Any], end: float) -> None:
    """Drop setpoints after and pulses from ``end`` (as ``--duration`` cuts a run)."""
    doc['duration'] = end
    sps = doc.get('setpoints')
    if isinstance(sps, list):
        doc['setpoints'] = [s for s in sps if not isinstance(s, Mapping)
                            or not isinstance(s.get('t'), (int, float)) or s['t'] <= end]
    dist = doc.get('disturbance')
    if isinstance(dist, dict) and isinstance(dist.get('pulses'), list):
        dist['pulses'] = [p for p in dist['pulses'] if not isinstance(p, Mapping)
                          or not isinstance(p.get('start'), (int, float)) or p['start'] < end]


def _refusal(exc: ScenarioError, values: Mapping[str, Any], grid: Sequence[str],
             fixed: Sequence[str]) -> SweepError:
    """Name the spec key behind a scenario refusal (else the scenario key, with the case)."""
    bad = _norm_key(exc.key)
    for key in list(values) + list(fixed):
        k = _norm_key(key)
        if bad == k or bad.startswith(k + '.') or k.startswith(bad + '.'):
            if key in values:
                section = 'vary' if key in grid else 'random'
                return SweepError(f'{section}.{key}', f'{key} = {values[key]!r}: the scenario '
                                                      f'refuses it: {exc}')
            return SweepError(f'set.{key}', f'the scenario refuses it: {exc}')
    shown = ', '.join(f'{k} = {v!r}' for k, v in values.items())
    return SweepError(exc.key, f'{exc.reason} (case {shown})')


def _check_case(doc: dict[str, Any], values: Mapping[str, Any], grid: Sequence[str],
                fixed: Sequence[str]) -> Scenario:
    """Parse a case document: its typed configuration, setpoint rule and node checks."""
    try:
        sc = parse_scenario(doc, None)
    except ScenarioError as exc:
        raise _refusal(exc, values, grid, fixed) from None
    return sc


def _culprit(exc: SweepError, base: dict[str, Any], values: Mapping[str, Any],
             grid: Sequence[str], fixed: Sequence[str]) -> SweepError:
    """Name the varied key behind a refusal of another key (e.g. a payload mass that makes
    the initial cable too short): the one whose base value makes the case acceptable."""
    if exc.key.split('.', 1)[-1] in values or exc.key.startswith(('vary.', 'random.', 'set.')):
        return exc
    for key in values:
        doc = copy.deepcopy(base)
        for other, value in values.items():
            if other != key:
                set_path(doc, other, value)
        try:
            _check_case(doc, {k: v for k, v in values.items() if k != key}, grid, fixed)
        except SweepError:
            continue
        section = 'vary' if key in grid else 'random'
        return SweepError(f'{section}.{key}', f'{key} = {values[key]!r} makes the scenario '
                                              f'refuse {exc.key}: {exc.reason}')
    return exc


def expand(spec: SweepSpec, engine: str = 'simulate') -> list[Case]:
    """All cases of ``spec``: the grid (cross product, first key slowest) x the random draws.

    Every case document is validated before this returns (nothing has run yet).

    Raises
    ------
    SweepError
        Naming the spec key whose value the scenario (or a node) would refuse.
    """
    base = copy.deepcopy(spec.base_doc)
    fixed_keys = [k for k, _ in spec.fixed]
    for key, value in spec.fixed:
        set_path(base, key, value)
    if spec.fixed:
        try:
            parse_scenario(base, None)
        except ScenarioError as exc:
            raise _refusal(exc, {}, [], fixed_keys) from None
    if spec.duration is not None:
        cut_duration(base, spec.duration)
    draws = {key: draw(spec.random_seed, key, kind, args, spec.n_random)
             for key, kind, args in spec.random}
    grid_keys = [k for k, _ in spec.grid]
    cases: list[Case] = []
    for combo in itertools.product(*(v for _, v in spec.grid)):
        for i in range(max(spec.n_random, 1) if spec.random else 1):
            values = dict(zip(grid_keys, combo))
            values.update({k: d[i] for k, d in draws.items()})
            doc = copy.deepcopy(base)
            for key, value in values.items():
                set_path(doc, key, value)
            try:
                _check_case(doc, values, grid_keys, fixed_keys)
            except SweepError as exc:
                raise _culprit(exc, base, values, grid_keys, fixed_keys) from None
            h = case_hash(doc, engine)
            cases.append(Case(len(cases), h, values, doc))
    if not cases:
        raise SweepError('vary', 'empty sweep')
    return cases
