"""Path-aware refusals of a run configuration (no rclpy).

:class:`ScenarioError` names the file, the dotted key (``disturbance.pulses[0].width``) and
the reason. The node parameter dataclasses raise
:class:`crane_ros.parameters.fields.ParameterError`
naming their own field (``parameter 'width' must be > 0, got -1.0``); :func:`wrap` turns
that into a :class:`ScenarioError` at the key the value came from, so one rule (the node's)
gives the scenario's error text too.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
import math
from typing import Any, ParamSpec, TypeVar

from crane_ros.contract.names import ACTUATED_JOINTS, JOINT_ALIASES
from crane_ros.parameters.fields import parameter_name, ParameterError

__all__ = [
    'ScenarioError',
    'check_keys',
    'integer',
    'joint',
    'mapping',
    'num',
    'string',
    'vector',
    'wrap',
]

_P = ParamSpec('_P')
_R = TypeVar('_R')


def join_key(prefix: str, key: str) -> str:
    """``join_key('a', 'b') == 'a.b'``, ``join_key('a', '[0]') == 'a[0]'``."""
    if not prefix:
        return key
    if not key:
        return prefix
    return prefix + key if key.startswith('[') else f'{prefix}.{key}'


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
        return ScenarioError(join_key(prefix, self.key), self.reason,
                             file if file is not None else self.file)


def wrap(prefix: str, fn: Callable[_P, _R], *args: _P.args, **kwargs: _P.kwargs) -> _R:
    """Call ``fn``; a refusal becomes a :class:`ScenarioError` under ``prefix``.

    A :class:`ParameterError` naming the field ``width`` becomes ``<prefix>.width``.
    """
    try:
        return fn(*args, **kwargs)
    except ScenarioError as exc:
        raise exc.within(prefix) from None
    except ParameterError as exc:
        name, reason = parameter_name(exc)
        raise ScenarioError(join_key(prefix, name), reason) from None


# ----------------------------------------------------------------------------- plain values

def num(key: str, value: Any) -> float:
    """A finite number (not a bool)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ScenarioError(key, f'must be a number, got {value!r}')
    v = float(value)
    if not math.isfinite(v):
        raise ScenarioError(key, f'must be finite, got {value!r}')
    return v


def integer(key: str, value: Any) -> int:
    """An integer (an integral float is accepted)."""
    if isinstance(value, bool) or not isinstance(value, int):
        if isinstance(value, float) and value.is_integer():
            return int(value)
        raise ScenarioError(key, f'must be an integer, got {value!r}')
    return value


def string(key: str, value: Any, allowed: Sequence[str] | None = None) -> str:
    """A string, optionally one of ``allowed``."""
    if not isinstance(value, str):
        raise ScenarioError(key, f'must be a string, got {value!r}')
    if allowed is not None and value not in allowed:
        raise ScenarioError(key, f'must be one of {list(allowed)}, got {value!r}')
    return value


def vector(key: str, value: Any, n: int,
           kind: Callable[[str, Any], float] | None = None) -> tuple[float, ...]:
    """A list of ``n`` values, each checked by ``kind`` (default :func:`num`)."""
    kind = kind or num
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ScenarioError(key, f'must be a list of {n} values, got {value!r}')
    if len(value) != n:
        raise ScenarioError(key, f'must have {n} entries, got {len(value)}')
    return tuple(kind(f'{key}[{i}]', v) for i, v in enumerate(value))


def mapping(key: str, value: Any) -> Mapping[str, Any]:
    """A mapping with string keys."""
    if not isinstance(value, Mapping):
        raise ScenarioError(key, f'must be a mapping, got {type(value).__name__} {value!r}')
    bad = [k for k in value if not isinstance(k, str)]
    if bad:
        raise ScenarioError(key, f'keys must be strings, got {bad[0]!r}')
    return value


def check_keys(key: str, value: Mapping[str, Any], allowed: Sequence[str],
               required: Sequence[str] = ()) -> None:
    """Refuse keys outside ``allowed`` and missing ``required`` ones."""
    unknown = sorted(set(value) - set(allowed))
    if unknown:
        raise ScenarioError(join_key(key, unknown[0]),
                            f'unknown key (allowed: {", ".join(allowed)})')
    for name in required:
        if name not in value:
            raise ScenarioError(join_key(key, name), 'missing required key')


def joint(key: str, value: Any) -> str:
    """An actuated joint name (short names of :data:`JOINT_ALIASES` accepted)."""
    name = string(key, value)
    name = JOINT_ALIASES.get(name, name)
    if name not in ACTUATED_JOINTS:
        raise ScenarioError(key, f'unknown joint {value!r} (joints: {", ".join(ACTUATED_JOINTS)}'
                                 f'; short names: {", ".join(JOINT_ALIASES)})')
    return name
