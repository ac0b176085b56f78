#!/usr/bin/env python3
"""Write the reliability table of ``docs/reliability.md`` from the tests that pin its rows.

A test pins a row with ``@pytest.mark.reliability(case=..., behaviour=..., loss=...)``
(registered in ``setup.cfg``): the fault or bad input, what the system does, what the user
loses. Several tests may pin one case: one of them gives its ``behaviour`` and ``loss``,
the others give ``case`` alone (or the same texts) and add themselves to the row's "pinned
by". Rows are in the order of their first test (by file name, then line). The tests are
read by their syntax tree (``ast``), never imported or run, so this is fast and needs no
ROS.

Usage: ``python scripts/reliability_table.py`` rewrites the table between the markers
``<!-- reliability-table:begin -->`` and ``<!-- reliability-table:end -->``;
``--check`` only compares (exit 1 when the doc is not what it would write).
"""

from __future__ import annotations

import argparse
import ast
from dataclasses import dataclass, field
from pathlib import Path
import sys

ROOT = Path(__file__).resolve().parents[1]
TESTS = ROOT / 'test'
DOC = ROOT / 'docs' / 'reliability.md'
BEGIN = '<!-- reliability-table:begin -->'
END = '<!-- reliability-table:end -->'
HEADER = ('| fault or bad input | what the system does | what is lost | pinned by |\n'
          '|---|---|---|---|')
FIELDS = ('case', 'behaviour', 'loss')


class TableError(ValueError):
    """A marker this script cannot turn into a row (names file and line)."""


@dataclass
class Row:
    """One case of the table and the tests that pin it."""

    case: str
    behaviour: str | None
    loss: str | None
    tests: list[str] = field(default_factory=list)
    where: str = ''


def _mark_name(node: ast.expr) -> str | None:
    """``'reliability'`` for ``pytest.mark.reliability(...)``, the marker name of any other
    ``pytest.mark.<name>`` decorator, None for the rest."""
    target = node.func if isinstance(node, ast.Call) else node
    if (isinstance(target, ast.Attribute) and isinstance(target.value, ast.Attribute)
            and target.value.attr == 'mark' and isinstance(target.value.value, ast.Name)
            and target.value.value.id == 'pytest'):
        return target.attr
    return None


def _text(value: ast.expr, where: str) -> str:
    if not isinstance(value, ast.Constant) or not isinstance(value.value, str):
        raise TableError(f'{where}: reliability marker arguments must be string literals')
    return ' '.join(value.value.split())


def _tests(tree: ast.Module) -> list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]]:
    """``(pytest id within the file, function)`` of the module's test functions and methods."""
    out: list[tuple[str, ast.FunctionDef | ast.AsyncFunctionDef]] = []
    for node in tree.body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            out.append((node.name, node))
        elif isinstance(node, ast.ClassDef):
            out.extend((f'{node.name}::{f.name}', f) for f in node.body
                       if isinstance(f, (ast.FunctionDef, ast.AsyncFunctionDef)))
    return out


def collect(tests_dir: Path = TESTS) -> list[Row]:
    """The table's rows from every ``test_*.py`` of ``tests_dir``, in file and line order."""
    rows: dict[str, Row] = {}
    for path in sorted(tests_dir.glob('test_*.py')):
        tree = ast.parse(path.read_text(encoding='utf-8'), filename=str(path))
        for name, func in _tests(tree):
            marks = [d for d in func.decorator_list if isinstance(d, ast.Call)
                     and _mark_name(d) == 'reliability']
            integration = any(_mark_name(d) == 'integration' for d in func.decorator_list)
            for mark in marks:
                where = f'{path.name}:{mark.lineno}'
                if mark.args:
                    raise TableError(f'{where}: give case, behaviour and loss by keyword')
                given = {k.arg or '**': _text(k.value, where) for k in mark.keywords}
                unknown = set(given) - set(FIELDS)
                if unknown or 'case' not in given:
                    raise TableError(f'{where}: reliability(case=..., behaviour=..., loss=...)'
                                     f' expected, got {sorted(given)}')
                test = ('*int* ' if integration else '') + f'`{path.name}::{name}`'
                row = rows.setdefault(given['case'], Row(given['case'], None, None,
                                                         where=where))
                for key in ('behaviour', 'loss'):
                    if key not in given:
                        continue
                    if getattr(row, key) not in (None, given[key]):
                        raise TableError(f'{where}: {key} of case {row.case!r} differs from '
                                         f'the one given before')
                    setattr(row, key, given[key])
                row.tests.append(test)
    for row in rows.values():
        if row.behaviour is None or row.loss is None:
            raise TableError(f'{row.where}: no test of case {row.case!r} gives behaviour and '
                             'loss')
    return list(rows.values())


def _cell(text: str) -> str:
    """A table cell: ``|`` escaped, and ``<`` (``<bag>`` would be an HTML tag)."""
    return text.replace('|', '\\|').replace('<', '\\<')


def render(rows: list[Row]) -> str:
    """The markdown table of ``rows`` (header included, no trailing newline)."""
    lines = [HEADER]
    for r in rows:
        lines.append(f'| {_cell(r.case)} | {_cell(r.behaviour or "")} | {_cell(r.loss or "")} | '
                     f'{", ".join(r.tests)} |')
    return '\n'.join(lines)


def rewrite(doc_text: str, table: str) -> str:
    """``doc_text`` with the part between the markers replaced by ``table``."""
    start, end = doc_text.find(BEGIN), doc_text.find(END)
    if start < 0 or end < start:
        raise TableError(f'{DOC.name}: the markers {BEGIN} ... {END} are missing')
    return doc_text[:start + len(BEGIN)] + '\n' + table + '\n' + doc_text[end:]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--check', action='store_true',
                        help='only compare: exit 1 when docs/reliability.md is out of date')
    args = parser.parse_args(argv)
    try:
        text = DOC.read_text(encoding='utf-8')
        new = rewrite(text, render(collect()))
    except (TableError, SyntaxError, OSError) as exc:
        print(f'reliability_table: error: {exc}', file=sys.stderr)
        return 2
    if args.check:
        if new != text:
            print('reliability_table: docs/reliability.md is out of date: run '
                  'python scripts/reliability_table.py', file=sys.stderr)
            return 1
        return 0
    if new != text:
        DOC.write_text(new, encoding='utf-8')
    print(f'reliability_table: {len(collect())} cases in {DOC.relative_to(ROOT)}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
