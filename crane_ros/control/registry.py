"""Find a control law by its spec, check its parameters, construct it.

A controller spec is one of

* a registered name: an entry point of the group :data:`ENTRY_POINT_GROUP`
  (``crane_ros.controllers``); the built-ins ``bhsmc``, ``afbhsmc`` and ``lqr`` are registered
  there by this package, an installed package adds its own in its ``pyproject.toml``::

      [project.entry-points."crane_ros.controllers"]
      my_pd = "my_package.laws:PdLaw"

* ``package.module:Class``: an importable module;
* ``path/to/file.py:Class``: a Python file (relative paths from the current directory).

:func:`resolve` finds the class; :func:`check_params` checks a parameter mapping against the
class's constructor ``Class(model, **params)`` (an unknown key, a missing required one or a
value of the wrong type is refused with a
:class:`crane_ros.parameters.fields.ParameterError` naming the key); :func:`create` does both
and constructs the law. :data:`EXTERNAL` is the reserved name of a controller outside the
graph (no class: the graph runs the reference generator only).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from dataclasses import dataclass
import functools
import importlib
import importlib.metadata
import importlib.util
import inspect
import json
from pathlib import Path
import sys
import types
import typing
from typing import Any

import yaml

from crane_ros.control.interface import Adaptive, ControlLaw, CraneModel
from crane_ros.parameters.fields import ParameterError

__all__ = ['ENTRY_POINT_GROUP', 'EXTERNAL', 'LawClass', 'absolute_spec', 'check_params',
           'create', 'describe', 'format_law_params', 'is_adaptive', 'parse_law_params',
           'registered', 'resolve', 'short_name']

#: Entry-point group of registered controllers (name -> ``module:Class``).
ENTRY_POINT_GROUP = 'crane_ros.controllers'
#: The spec of a controller outside the graph (a node of the user's, any language).
EXTERNAL = 'external'


@dataclass(frozen=True)
class LawClass:
    """A resolved controller spec.

    Attributes
    ----------
    spec
        The spec as given.
    name
        A short name for messages and reports: the registered name, else ``Class``.
    cls
        The class (constructed as ``cls(model, **params)``).
    """

    spec: str
    name: str
    cls: type

    @property
    def parameters(self) -> dict[str, inspect.Parameter]:
        """The constructor's keyword parameters after ``model`` (name -> parameter)."""
        return _keyword_parameters(self.cls)

    @property
    def takes_any(self) -> bool:
        """Whether the constructor takes ``**kwargs``."""
        sig = inspect.signature(self.cls)
        return any(p.kind is p.VAR_KEYWORD for p in sig.parameters.values())


@functools.cache
def _entry_points() -> dict[str, importlib.metadata.EntryPoint]:
    return {ep.name: ep for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP)}


def registered() -> tuple[str, ...]:
    """The registered controller names (entry points), sorted, plus :data:`EXTERNAL`."""
    return (*sorted(_entry_points()), EXTERNAL)


@functools.cache
def resolve(spec: str) -> LawClass:
    """The class of a controller spec (cached: a file is loaded once per process).

    Raises
    ------
    ParameterError
        Naming ``controller_type``: an unknown name, a module or file that cannot be
        imported (with the reason), a missing attribute, or something that is not a class
        with a ``step`` method.
    """
    spec = spec.strip()
    if spec == EXTERNAL:
        raise ParameterError(f"parameter 'controller_type': {EXTERNAL!r} is a controller "
                             'outside the graph: it has no class to construct')
    points = _entry_points()
    if spec in points:
        cls = _load_entry_point(spec, points[spec])
        return _checked(LawClass(spec, spec, cls))
    if ':' not in spec:
        raise ParameterError(
            f"parameter 'controller_type': no controller registered as {spec!r} (registered: "
            f"{', '.join(registered())}; or give package.module:Class or path/file.py:Class)")
    where, _, attr = spec.rpartition(':')
    if not where or not attr:
        raise ParameterError(f"parameter 'controller_type': {spec!r} is not "
                             'package.module:Class or path/file.py:Class')
    module = _load_file(where) if where.endswith('.py') else _import(where)
    obj: Any = module
    for part in attr.split('.'):
        if not hasattr(obj, part):
            raise ParameterError(f"parameter 'controller_type': {where} has no {attr!r}")
        obj = getattr(obj, part)
    return _checked(LawClass(spec, attr.split('.')[-1], obj))


def is_adaptive(spec: str) -> bool:
    """Whether the law of ``spec`` takes the fuzzy tuner's lambda1 (the graph starts the
    tuner for it): its class implements :class:`crane_ros.control.Adaptive`."""
    return spec != EXTERNAL and issubclass(resolve(spec).cls, Adaptive)


def short_name(spec: str) -> str:
    """A name for run directories and reports: the registered name, else the class name."""
    return EXTERNAL if spec == EXTERNAL else resolve(spec).name


def describe(spec: str, gain_set: str) -> str:
    """The law for a start line: ``bhsmc/tuned`` (a law that takes the gain set), else the
    spec itself (a plugin: the file or module it comes from)."""
    if spec != EXTERNAL and 'gains' in resolve(spec).parameters:
        return f'{spec}/{gain_set}'
    return spec


def check_params(law: LawClass, params: Mapping[str, Any],
                 provided: Collection[str] = ()) -> dict[str, Any]:
    """``params`` checked against ``law``'s constructor; values converted where safe
    (an int for a float, a list for a tuple). ``provided``: names the caller supplies itself
    (not missing when absent from ``params``).

    Raises
    ------
    ParameterError
        Naming ``controller_params.<key>``: unknown, missing (required) or ill-typed.
    """
    accepted = law.parameters
    out: dict[str, Any] = {}
    for key, value in params.items():
        if key not in accepted:
            if law.takes_any:
                out[key] = value
                continue
            known = ', '.join(accepted) or 'none'
            raise ParameterError(f"parameter 'controller_params.{key}': {law.name} takes no "
                                 f'parameter {key!r} (it takes: {known})')
        out[key] = _converted(law, key, value, accepted[key])
    missing = [k for k, p in accepted.items()
               if p.default is p.empty and k not in out and k not in provided]
    if missing:
        raise ParameterError(f"parameter 'controller_params.{missing[0]}': {law.name} needs "
                             f'it (required: {", ".join(missing)})')
    return out


def create(law: LawClass, model: CraneModel, params: Mapping[str, Any]) -> ControlLaw:
    """``law.cls(model, **check_params(law, params))``.

    Raises
    ------
    ParameterError
        Refused parameters, or the constructor raised (the reason names the law).
    """
    kwargs = check_params(law, params)
    try:
        obj = law.cls(model, **kwargs)
    except ParameterError:
        raise
    except Exception as exc:   # a user's constructor: any failure is a refusal naming it
        raise ParameterError(f"parameter 'controller_type': {law.name}({_args(kwargs)}) "
                             f'raised {type(exc).__name__}: {exc}') from None
    return typing.cast(ControlLaw, obj)


def parse_law_params(text: str) -> dict[str, Any]:
    """A law's parameters from their ROS parameter form (a YAML/JSON mapping; '' = none).

    Raises
    ------
    ParameterError
        Naming ``controller_params``: not YAML, or not a mapping with string keys.
    """
    if not text.strip():
        return {}
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParameterError(f"parameter 'controller_params' is not a YAML mapping: "
                             f'{str(exc).splitlines()[0]}') from None
    if data is None:
        return {}
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise ParameterError("parameter 'controller_params' must be a mapping of names to "
                             f'values, got {text!r}')
    return data


def format_law_params(params: Mapping[str, Any]) -> str:
    """The ROS parameter form of a law's parameters (JSON, keys sorted; '' for none)."""
    return json.dumps(dict(params), sort_keys=True) if params else ''


def absolute_spec(spec: str, base: Path | None = None) -> str:
    """``spec`` with a relative ``file.py:Class`` path made absolute (from ``base``, default
    the current directory), so that nodes and workers started elsewhere find the file."""
    where, sep, attr = spec.rpartition(':')
    if not sep or not where.endswith('.py'):
        return spec
    path = Path(where).expanduser()
    if not path.is_absolute():
        path = (base or Path.cwd()) / path
    return f'{path.resolve()}:{attr}'


def _args(kwargs: Mapping[str, Any]) -> str:
    return ', '.join(['model', *(f'{k}={v!r}' for k, v in kwargs.items())])


def _load_entry_point(name: str, ep: importlib.metadata.EntryPoint) -> type:
    try:
        return typing.cast(type, ep.load())
    except Exception as exc:
        raise ParameterError(f"parameter 'controller_type': the controller registered as "
                             f'{name!r} ({ep.value}) cannot be loaded: '
                             f'{type(exc).__name__}: {exc}') from None


def _import(module: str) -> types.ModuleType:
    try:
        return importlib.import_module(module)
    except Exception as exc:
        raise ParameterError(f"parameter 'controller_type': cannot import {module!r}: "
                             f'{type(exc).__name__}: {exc}') from None


def _load_file(path_text: str) -> types.ModuleType:
    path = Path(path_text).expanduser().resolve()
    if not path.is_file():
        raise ParameterError(f"parameter 'controller_type': no file {path_text!r}")
    # one module per file, named by its path, so two files of the same name do not clash
    name = 'crane_ros_user_law_' + ''.join(c if c.isalnum() else '_' for c in str(path))
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ParameterError(f"parameter 'controller_type': cannot load {path_text!r}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as exc:
        del sys.modules[name]
        raise ParameterError(f"parameter 'controller_type': {path_text} failed to load: "
                             f'{type(exc).__name__}: {exc}') from None
    return module


def _checked(law: LawClass) -> LawClass:
    if not inspect.isclass(law.cls) or not callable(getattr(law.cls, 'step', None)):
        raise ParameterError(f"parameter 'controller_type': {law.spec} is not a class with "
                             'a step(t, x, ref) method')
    try:
        inspect.signature(law.cls)
    except (TypeError, ValueError) as exc:
        raise ParameterError(f"parameter 'controller_type': {law.spec}: its constructor "
                             f'has no signature ({exc})') from None
    positional = [p for p in inspect.signature(law.cls).parameters.values()
                  if p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD)]
    if not positional:
        raise ParameterError(f"parameter 'controller_type': {law.spec} must be constructed "
                             'as Class(model, **params): its constructor takes no model')
    return law


def _keyword_parameters(cls: type) -> dict[str, inspect.Parameter]:
    params = list(inspect.signature(cls).parameters.values())
    after_model = params[1:] if params and params[0].kind in (
        inspect.Parameter.POSITIONAL_ONLY, inspect.Parameter.POSITIONAL_OR_KEYWORD) else params
    return {p.name: p for p in after_model
            if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)}


def _converted(law: LawClass, key: str, value: Any, param: inspect.Parameter) -> Any:
    """``value`` as the annotation of ``param`` asks (simple types only; others as given)."""
    hint = _hint(law.cls, key)
    if hint is None:
        return value
    ok, converted = _convert(value, hint)
    if not ok:
        raise ParameterError(f"parameter 'controller_params.{key}': {law.name} expects "
                             f'{_hint_text(hint)}, got {value!r}')
    return converted


def _hint(cls: type, key: str) -> Any:
    try:
        annotation = inspect.signature(cls, eval_str=True).parameters[key].annotation
    except Exception:       # unresolvable annotations: no type check, values as given
        return None
    return None if annotation is inspect.Parameter.empty else annotation


def _convert(value: Any, hint: Any) -> tuple[bool, Any]:
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if hint is Any:
        return True, value
    if origin in (typing.Union, types.UnionType):
        for arm in args:
            ok, converted = _convert(value, arm)
            if ok:
                return True, converted
        return False, None
    if hint is type(None):
        return value is None, None
    if hint is bool:
        return isinstance(value, bool), value
    if hint is int:
        return isinstance(value, int) and not isinstance(value, bool), value
    if hint is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        return ok, float(value) if ok else None
    if hint is str:
        return isinstance(value, str), value
    if origin in (tuple, list) and isinstance(value, (list, tuple)):
        return _convert_sequence(value, origin, args)
    if origin is None and isinstance(hint, type):
        return isinstance(value, hint), value
    return True, value          # a hint this check does not know: the value as given


def _convert_sequence(value: list[Any] | tuple[Any, ...], origin: Any,
                      args: tuple[Any, ...]) -> tuple[bool, Any]:
    if origin is tuple and args and args[-1] is not Ellipsis:
        if len(args) != len(value):
            return False, None
        items = list(zip(value, args))
    else:
        item_type = args[0] if args else Any
        items = [(v, item_type) for v in value]
    out = []
    for v, t in items:
        ok, converted = _convert(v, t)
        if not ok:
            return False, None
        out.append(converted)
    return True, tuple(out) if origin is tuple else out


def _hint_text(hint: Any) -> str:
    return getattr(hint, '__name__', None) or str(hint).replace('typing.', '')
