"""Imports between the packages of crane_ros go downward only, and nothing lives beside them.

Reads every module with :mod:`ast` (imports inside functions count: a lazy import couples
two packages as much as one at the top). A package may import the packages of the layers
below its own, never one of its own layer or above; ``crane_ros/__init__.py`` (the version)
is open to all. ``docs/architecture.md`` draws the same layers.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / 'crane_ros'

#: Bottom to top; a package imports only packages of the layers before its own.
LAYERS: tuple[tuple[str, ...], ...] = (
    ('contract', 'parameters', 'devtools'),   # the wire contract; parameter plumbing
    ('plant',),                                # dynamics, step, workspace, compiled kernels
    ('control', 'bag', 'metrics'),             # laws + closed loop; bags; metrics on arrays
    ('live', 'analysis'),                      # live view; reports, plots, scene
    ('runconfig',),                            # one typed run configuration
    ('nodes',),                                # the ROS nodes
    ('launcher',),                             # crane-sil's run of a graph
    ('sweep',),
    ('evaluate',),
    ('cli',),
)
RANK = {pkg: i for i, layer in enumerate(LAYERS) for pkg in layer}


def _package_of(module: str) -> str | None:
    """``crane_ros.plant.model`` -> ``plant``; ``crane_ros`` itself -> None."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 and parts[0] == 'crane_ros' else None


def _imports(tree: ast.AST) -> list[tuple[int, str]]:
    """``(line, module)`` of every crane_ros import (``from crane_ros import x`` gives
    ``crane_ros.x``)."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            if node.module == 'crane_ros':
                out += [(node.lineno, f'crane_ros.{a.name}') for a in node.names]
            elif node.module.startswith('crane_ros.'):
                out.append((node.lineno, node.module))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names if a.name.startswith('crane_ros.')]
    return out


def upward_imports(root: Path) -> list[str]:
    """``'<file>:<line>: <pkg> imports <pkg>'`` for each import that does not go down."""
    bad: list[str] = []
    for path in sorted(root.rglob('*.py')):
        rel = path.relative_to(root.parent).as_posix()
        own = _package_of('.'.join(path.relative_to(root.parent).with_suffix('').parts))
        if own is None or own == '__init__':
            continue
        for line, module in _imports(ast.parse(path.read_text(encoding='utf-8'))):
            other = _package_of(module)
            if other in (None, own, '__version__'):
                continue
            if other not in RANK or own not in RANK or RANK[other] >= RANK[own]:
                bad.append(f'{rel}:{line}: {own} imports {other}')
    return bad


def test_every_package_has_a_layer_and_nothing_lies_beside_them():
    packages = {p.name for p in PACKAGE.iterdir() if (p / '__init__.py').is_file()}
    assert packages == set(RANK), 'a package without a layer, or a layer without a package'
    loose = sorted(p.name for p in PACKAGE.glob('*.py') if p.name != '__init__.py')
    assert not loose, f'modules outside a package (move each into its concept): {loose}'


def test_imports_go_downward_only():
    bad = upward_imports(PACKAGE)
    assert not bad, 'imports against the layers (see LAYERS):\n' + '\n'.join(bad)


@pytest.mark.parametrize('importer,imported,upward', [
    ('plant', 'from crane_ros.control.bhsmc import Gains', True),     # up
    ('control', 'from crane_ros.bag import read_bag', True),          # same layer
    ('control', 'import crane_ros.plant.model', False),               # down
    ('plant', 'from crane_ros import contract', False),               # down, via the root
    ('plant', 'from crane_ros import __version__', False),            # the root
    ('bag', 'def f():\n    from crane_ros.nodes import spin\n', True),  # lazy, up
])
def test_the_check_can_fail(tmp_path, importer, imported, upward):
    pkg = tmp_path / 'crane_ros' / importer
    pkg.mkdir(parents=True)
    (pkg / 'mod.py').write_text(imported + '\n')
    assert bool(upward_imports(tmp_path / 'crane_ros')) == upward
