"""``bench/run_all.py`` fills named table blocks of ``docs/performance.md`` and nothing else."""

from __future__ import annotations

from pathlib import Path

import pytest

from crane_ros.devtools.loader import load_file

BENCH = Path(__file__).resolve().parent.parent / 'bench'
PAGE = BENCH.parent / 'docs' / 'performance.md'


@pytest.fixture(scope='module')
def run_all():
    load_file(BENCH / '_util.py', '_util')       # run_all imports it by name, as a script does
    return load_file(BENCH / 'run_all.py', 'bench_run_all')


def test_a_block_is_replaced_and_the_prose_kept(run_all):
    page = ('# Title\n\nprose before\n\n<!-- BEGIN table:a -->\nold a\n<!-- END table:a -->\n\n'
            'prose between\n<!-- BEGIN table:b -->\nold b\n<!-- END table:b -->\nprose after\n')
    out = run_all.fill_blocks(page, {'a': '| new | a |\n'})
    assert out == page.replace('old a', '| new | a |')
    assert 'old b' in out and out.endswith('prose after\n')


@pytest.mark.parametrize('page, reason', [
    ('no markers\n', 'exactly one'),
    ('<!-- BEGIN table:a -->\n<!-- END table:a -->\n<!-- BEGIN table:a -->\n', 'exactly one'),
    ('<!-- END table:a -->\n<!-- BEGIN table:a -->\n', 'comes before'),
])
def test_a_page_without_the_block_is_refused(run_all, page, reason):
    with pytest.raises(ValueError, match=reason):
        run_all.fill_blocks(page, {'a': 'x'})


def test_the_shipped_page_has_every_block_once(run_all):
    page = PAGE.read_text(encoding='utf-8')
    names = ['machine', 'targets', 'steps', *run_all.COMPONENTS, 'graph', 'graph-priority',
             'sil-targets']
    assert run_all.fill_blocks(page, {n: f'({n})' for n in names}).count('(machine)') == 1


@pytest.mark.parametrize('script', sorted(p.name for p in BENCH.glob('*.py')))
def test_every_benchmark_imports(script, monkeypatch):
    """A moved module breaks a benchmark only when it runs: load each one as its runner
    does (its ``main`` guarded by ``__name__``), so a stale import fails here."""
    monkeypatch.syspath_prepend(str(BENCH))
    load_file(BENCH / '_util.py', '_util')
    load_file(BENCH / script, f'bench_import_{script[:-3]}')
