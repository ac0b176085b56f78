"""Parameter plumbing shared by all parameter dataclasses (no rclpy).

Every node's parameters are a frozen dataclass whose defaults equal the shipped
``config/*.yaml``; :func:`from_dict` builds one from plain values (ROS parameters, YAML,
scenario files) and the dataclass' ``__post_init__`` validates it, raising
:class:`ParameterError` with a message that names the parameter.
"""

from __future__ import annotations

from collections.abc import Mapping
import dataclasses
import math
import re
import types
import typing
from typing import Any, TypeVar, Union

__all__ = [
    'ParameterError',
    'from_dict',
    'parameter_name',
    'require_decimation',
    'require_finite',
    'require_in',
    'require_nonnegative',
    'require_positive',
    'require_range',
    'require_vector',
    'to_dict',
    'unset_to_none',
]

if typing.TYPE_CHECKING:
    from _typeshed import DataclassInstance

T = TypeVar('T', bound='DataclassInstance')


class ParameterError(ValueError):
    """A parameter value was refused; the message names the parameter and the reason."""


def _coerce(name: str, value: Any, hint: Any) -> Any:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if origin in (Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(name, value, arg)
            except ParameterError as exc:
                errors.append(str(exc))
        raise ParameterError(errors[-1] if errors else f"parameter '{name}': bad value {value!r}")
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f"parameter '{name}' must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            if isinstance(value, float) and value.is_integer():
                return int(value)
            raise ParameterError(f"parameter '{name}' must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ParameterError(f"parameter '{name}' must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ParameterError(f"parameter '{name}' must be a string, got {value!r}")
        return value
    if origin is tuple:
        if isinstance(value, (str, bytes)) or not hasattr(value, '__iter__'):
            raise ParameterError(f"parameter '{name}' must be a list, got {value!r}")
        items = list(value)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_coerce(f'{name}[{i}]', v, args[0]) for i, v in enumerate(items))
        if len(items) != len(args):
            raise ParameterError(
                f"parameter '{name}' must have {len(args)} entries, got {len(items)}")
        return tuple(_coerce(f'{name}[{i}]', v, a) for i, (v, a) in enumerate(zip(items, args)))
    if typing.get_origin(hint) is typing.Literal:
        if value not in args:
            raise ParameterError(f"parameter '{name}' must be one of {list(args)}, got {value!r}")
        return value
    return value


def from_dict(cls: type[T], values: Mapping[str, Any], *, strict: bool = True,
              prefix: str = '', base: T | None = None) -> T:
    """Build the parameter dataclass ``cls`` from plain values, coercing and validating.

    Parameters
    ----------
    cls
        A (frozen) dataclass type; missing keys keep the dataclass default.
    values
        Plain values, e.g. from ROS parameters or YAML.
    strict
        Refuse keys that are not fields of ``cls``.
    prefix
        Prepended to names in error messages (e.g. ``'crane_plant.'``).
    base
        Instance whose values replace the dataclass defaults (e.g. a gain set).

    Returns
    -------
    T
        The validated instance.

    Raises
    ------
    ParameterError
        On an unknown key, a wrong type or a value refused by ``cls.__post_init__``.
    """
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init}
    if strict:
        unknown = sorted(set(values) - names)
        if unknown:
            raise ParameterError(
                f"unknown parameter(s) {', '.join(prefix + u for u in unknown)} "
                f"(known: {', '.join(sorted(names))})")
    kwargs = {k: _coerce(prefix + k, v, hints[k]) for k, v in values.items() if k in names}
    if base is not None:
        kwargs = {**{n: getattr(base, n) for n in names}, **kwargs}
    try:
        return cls(**kwargs)
    except ParameterError as exc:
        if prefix and "parameter '" in str(exc):
            raise ParameterError(str(exc).replace("parameter '", f"parameter '{prefix}", 1)) \
                from None
        raise


#: Text values that mean "not set" (None) for an optional field (a ROS parameter cannot be
#: None: ``static_stretch: auto``, ``initial_target: ''``).
UNSET = ('', 'auto', 'none', 'None')


def unset_to_none(hint: Any, value: Any) -> Any:
    """``value``, or None if the field's type ``hint`` is optional and ``value`` is in UNSET."""
    if type(None) in typing.get_args(hint) and isinstance(value, str) and value in UNSET:
        return None
    return value


_NAME = re.compile(r"^parameter '([^']+)':? (.*)$", re.S)


def parameter_name(exc: ParameterError) -> tuple[str, str]:
    """Split ``"parameter 'v_max[1]' must be > 0, got -1"`` into ``('v_max[1]', 'must be > 0,
    got -1')``; ``('', message)`` when the message names no parameter."""
    m = _NAME.match(str(exc))
    return (m.group(1), m.group(2)) if m else ('', str(exc))


def to_dict(obj: Any) -> dict[str, Any]:
    """Return the dataclass ``obj`` as plain YAML/ROS-friendly values (tuples become lists)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if isinstance(v, tuple):
            v = [list(x) if isinstance(x, tuple) else x for x in v]
        out[f.name] = v
    return out


def require_finite(name: str, value: float) -> None:
    """Refuse NaN and infinity."""
    if not math.isfinite(value):
        raise ParameterError(f"parameter '{name}' must be finite, got {value!r}")


def require_positive(name: str, value: float) -> None:
    """Refuse values that are not finite and > 0."""
    require_finite(name, value)
    if value <= 0.0:
        raise ParameterError(f"parameter '{name}' must be > 0, got {value!r}")


def require_nonnegative(name: str, value: float) -> None:
    """Refuse values that are not finite and >= 0."""
    require_finite(name, value)
    if value < 0.0:
        raise ParameterError(f"parameter '{name}' must be >= 0, got {value!r}")


def require_range(name: str, value: float, lo: float, hi: float) -> None:
    """Refuse values outside the closed interval [lo, hi]."""
    require_finite(name, value)
    if not lo <= value <= hi:
        raise ParameterError(f"parameter '{name}' must be in [{lo}, {hi}], got {value!r}")


def require_decimation(name: str, value: Any) -> None:
    """Refuse a decimation factor (publish every Nth message) that is not an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ParameterError(f"parameter '{name}' must be an integer >= 1 (publish every Nth; "
                             f'1 = every one), got {value!r}')


def require_in(name: str, value: Any, allowed: typing.Iterable[Any]) -> None:
    """Refuse values not in ``allowed``."""
    allowed = list(allowed)
    if value not in allowed:
        raise ParameterError(f"parameter '{name}' must be one of {allowed}, got {value!r}")


def require_vector(name: str, value: typing.Sequence[float], length: int, *,
                   positive: bool = False, nonnegative: bool = False) -> None:
    """Refuse vectors of the wrong length or with non-finite / out-of-sign entries."""
    if len(value) != length:
        raise ParameterError(
            f"parameter '{name}' must have {length} entries, got {len(value)}")
    for i, v in enumerate(value):
        if positive:
            require_positive(f'{name}[{i}]', v)
        elif nonnegative:
            require_nonnegative(f'{name}[{i}]', v)
        else:
            require_finite(f'{name}[{i}]', v)
