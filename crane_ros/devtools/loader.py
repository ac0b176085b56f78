"""Import a Python file that is not installed (``scripts/``, test helpers) as a module.

The repository's ``scripts/`` and ``test/`` helpers are not part of the installed package; the
tests and benchmarks load the one file they need by its path with :func:`load_file`, which
keeps those folders off ``sys.path`` (every other import resolves to the installed package).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path
import sys
from types import ModuleType

__all__ = ['load_file']


def load_file(path: Path, name: str | None = None) -> ModuleType:
    """Return the file ``path`` imported as module ``name`` (default: its stem), once.

    Parameters
    ----------
    path
        The ``.py`` file.
    name
        Module name in ``sys.modules``; a module of that name already imported is returned
        as it is.

    Raises
    ------
    ImportError
        If ``path`` cannot be loaded as a module (the error of its code propagates as is).
    """
    path = Path(path)
    name = name or path.stem
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None or not path.is_file():
        raise ImportError(f'cannot load {path} as module {name!r}')
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # before exec: dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module
