"""Import a file of ``scripts/`` by its path (:func:`crane_ros.devtools.loader.load_file`): the
scripts are not installed, and loading the one file keeps ``scripts/`` off ``sys.path``."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from crane_ros.devtools.loader import load_file

SCRIPTS = Path(__file__).resolve().parent.parent / 'scripts'


def load_script(name: str) -> ModuleType:
    """Return ``scripts/<name>.py`` as module ``name`` (imported once per session)."""
    return load_file(SCRIPTS / f'{name}.py', name)
