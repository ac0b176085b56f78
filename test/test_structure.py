"""Size limits of the code: no module over 600 lines, no function over 80 lines.

Walks ``crane_ros/``, ``bench/`` and ``scripts/`` with :mod:`ast`. Generated code is exempt
(``crane_ros/plant/_model_generated.py``: sympy output of ``scripts/derive_model.py``).
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
ROOTS = ('crane_ros', 'bench', 'scripts')
MAX_MODULE_LINES = 600
MAX_FUNCTION_LINES = 80

#: Generated, not written by hand.
GENERATED = frozenset({'crane_ros/plant/_model_generated.py',
                       'crane_ros/plant/_model_kernel_generated.py'})

def _sources() -> list[Path]:
    files = [p for root in ROOTS for p in sorted((REPO / root).rglob('*.py'))]
    return [p for p in files if p.relative_to(REPO).as_posix() not in GENERATED]


def _functions(tree: ast.AST) -> list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """Every function and method with its bare name (nested ones too)."""
    return [(node.name, node) for node in ast.walk(tree)
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef))]


def oversized(files: list[Path]) -> dict[str, int]:
    """``{'<path>': lines}`` of modules and ``{'<path>:<function>': lines}`` of functions
    over the limits (a function's lines: its ``def`` (decorators not counted) to its last
    line)."""
    out: dict[str, int] = {}
    for path in files:
        rel = path.relative_to(REPO).as_posix()
        text = path.read_text(encoding='utf-8')
        n = len(text.splitlines())
        if n > MAX_MODULE_LINES:
            out[rel] = n
        for name, fn in _functions(ast.parse(text, filename=rel)):
            length = (fn.end_lineno or fn.lineno) - fn.lineno + 1
            if length > MAX_FUNCTION_LINES:
                out[f'{rel}:{name}'] = length
    return out


def test_the_walk_sees_the_code():
    files = {p.relative_to(REPO).as_posix() for p in _sources()}
    assert {'crane_ros/bag/reader.py', 'bench/run_all.py', 'scripts/derive_model.py'} <= files
    assert not files & GENERATED


def test_no_module_over_600_lines_and_no_function_over_80():
    over = oversized(_sources())
    assert not over, ('over the size limits (module > 600 lines, function > 80 lines; '
                      f'split by concern): {over}')


@pytest.mark.parametrize('lines,body_lines,expect', [
    (601, 1, 'module'), (600, 1, None), (100, 79, None), (100, 80, 'function'),
])
def test_the_check_can_fail(tmp_path, monkeypatch, lines, body_lines, expect):
    monkeypatch.setattr(f'{__name__}.REPO', tmp_path)
    src = 'def f():\n' + '    x = 1\n' * body_lines
    src += '# pad\n' * (lines - src.count('\n'))
    path = tmp_path / 'crane_ros' / 'm.py'
    path.parent.mkdir()
    path.write_text(src)
    got = oversized([path])
    if expect is None:
        assert got == {}
    elif expect == 'module':
        assert got == {'crane_ros/m.py': lines}
    else:
        assert got == {'crane_ros/m.py:f': body_lines + 1}


def test_load_file_imports_a_file_once_and_refuses_a_missing_one(tmp_path):
    import sys

    from crane_ros.devtools.loader import load_file
    (tmp_path / 'helper_mod_x.py').write_text('VALUE = 42\n')
    try:
        mod = load_file(tmp_path / 'helper_mod_x.py')
        assert mod.VALUE == 42 and load_file(tmp_path / 'other.py', 'helper_mod_x') is mod
    finally:
        sys.modules.pop('helper_mod_x', None)
    with pytest.raises(ImportError, match='cannot load'):
        load_file(tmp_path / 'missing.py')
    assert 'missing' not in sys.modules
