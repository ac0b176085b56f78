"""Import a file of ``scripts/`` by its path: the scripts are not installed, and loading the
one file keeps ``scripts/`` off ``sys.path`` (every other import resolves to the installed
package)."""

from __future__ import annotations

import importlib.util
from pathlib import Path
import sys
from types import ModuleType

SCRIPTS = Path(__file__).resolve().parent.parent / 'scripts'


def load_script(name: str) -> ModuleType:
    """Return ``scripts/<name>.py`` as module ``name`` (imported once per session)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, SCRIPTS / f'{name}.py')
    if spec is None or spec.loader is None:
        raise ImportError(f'no script {name!r} in {SCRIPTS}')
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # before exec: dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[name]
        raise
    return module
