"""Compiled step kernels: numba compilation with an on-disk cache, one switch, one fallback.

The generated kernel modules (``crane_ros/plant/_model_kernel_generated.py``, written by
``scripts/derive_model.py``) decorate their functions with :func:`jit`. Their users never
import them directly: :func:`load` imports one, makes a first call (which compiles it, or
loads it from numba's on-disk cache) and returns the module, or ``None`` when compiled
kernels are off or unavailable. Callers then run the NumPy / scalar reference path, which
stays the oracle the compiled kernels are tested against.

- ``CRANE_JIT=0`` turns compiled kernels off (reference path, no warning); any other value,
  or none, leaves them on.
- numba missing, a compile failure or an unsupported platform: the reference path with one
  warning naming the cause (logged once per kernel module and process).
- The cache lives where numba puts it: ``__pycache__`` next to the generated module when
  that is writable, else numba's user-wide cache directory (``NUMBA_CACHE_DIR`` sets it);
  with no writable place the kernels are compiled in memory in each process (a warning says
  so, the results are the same).
"""

from __future__ import annotations

from collections.abc import Callable
import importlib
import logging
import os
from types import ModuleType
from typing import Any, TypeVar

__all__ = ['ENV', 'enabled', 'jit', 'load', 'reset']

_log = logging.getLogger(__name__)

ENV = 'CRANE_JIT'
"""Environment variable: ``0`` selects the reference path instead of compiled kernels."""

F = TypeVar('F', bound=Callable[..., Any])

_loaded: dict[str, ModuleType | None] = {}
_no_cache_warned = False


def enabled() -> bool:
    """Whether compiled kernels are wanted (``CRANE_JIT`` is not ``0``)."""
    return os.environ.get(ENV, '1').strip() != '0'


def jit(fn: F) -> F:
    """Compile ``fn`` with numba (nopython, NumPy error model, cached on disk if possible).

    The NumPy error model makes a division by zero give inf / NaN instead of raising, like
    the array code; the kernels turn a non-finite result into their fault code.
    """
    global _no_cache_warned
    import numba  # deferred: importing numba costs about half a second

    options: dict[str, Any] = dict(error_model='numpy', nogil=True)
    try:
        return numba.njit(cache=True, **options)(fn)  # type: ignore[no-any-return]
    except RuntimeError as exc:     # numba: no writable cache locator for this file
        if not _no_cache_warned:
            _no_cache_warned = True
            _log.warning('compiled kernels: no writable cache directory (%s); compiling in '
                         'memory in every process (set NUMBA_CACHE_DIR)', exc)
        return numba.njit(cache=False, **options)(fn)  # type: ignore[no-any-return]


def load(module: str, probe: Callable[[ModuleType], object]) -> ModuleType | None:
    """Import the kernel module ``module`` and compile it by ``probe(module)``, once.

    Returns
    -------
    ModuleType or None
        The module, or None: compiled kernels are off (``CRANE_JIT=0``) or failed (logged
        once as a warning with the cause: the reference path is used).
    """
    if module in _loaded:
        return _loaded[module]
    mod: ModuleType | None = None
    if enabled():
        try:
            mod = importlib.import_module(module)
            probe(mod)
        except Exception as exc:  # any failure means: use the reference path
            mod = None
            _log.warning('compiled kernels unavailable (%s: %s): using the NumPy reference '
                         'path (the same results, slower); %s=0 selects it without this '
                         'warning', type(exc).__name__, exc, ENV)
    _loaded[module] = mod
    return mod


def reset() -> None:
    """Forget what :func:`load` decided (tests that switch ``CRANE_JIT`` or break numba)."""
    _loaded.clear()
