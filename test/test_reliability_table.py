"""The reliability table of ``docs/reliability.md`` is what ``scripts/reliability_table.py``
writes from the tests' ``reliability`` markers (read by syntax tree, nothing run)."""

from __future__ import annotations

import pytest
from script_loader import load_script

table = load_script('reliability_table')

#: the cases the table must cover, by a test that pins each
PINNED = (
    'test_bag_reindex_fuzz.py::test_fuzzed_damage_never_loses_what_is_readable',  # bit flips
    'test_run_outcome.py::test_a_domain_in_use_is_refused_unless_joined_on_purpose',  # domain
    'test_setpoint_storm.py::test_a_setpoint_flood_against_the_graph_never_faults_the_law',
    'test_command_trust.py::test_a_split_layout_run_ignores_a_foreign_controller',  # foreign
    'test_source_trust.py::test_foreign_publishers_on_every_token_topic_are_counted_never_'
    'believed',
    'test_run_outcome.py::test_a_full_filesystem_is_named_in_the_last_line_with_the_partial_bag',
    'test_run_outcome.py::test_an_unusable_out_is_a_one_line_refusal',       # symlink loop
    'test_run_outcome.py::test_a_scenario_above_the_limit_is_refused_before_parsing',
    'test_bag_reindex.py::test_reindex_recovers_everything_flushed',         # killed recording
    'test_bag_reindex.py::test_a_damaged_magic_is_skipped_and_named',
)


@pytest.fixture(scope='module')
def rows():
    return table.collect()


def test_the_doc_holds_the_table_the_script_writes(rows):
    text = table.DOC.read_text(encoding='utf-8')
    assert text == table.rewrite(text, table.render(rows)), \
        'docs/reliability.md is out of date: run python scripts/reliability_table.py'


def test_the_table_covers_the_pinned_cases(rows):
    tests = {t.split('`')[1] for row in rows for t in row.tests}
    assert not set(PINNED) - tests


def _tests_dir(tmp_path, body: str):
    (tmp_path / 'test_x.py').write_text('import pytest\n\n\n' + body)
    return tmp_path


def test_rows_gather_their_tests_in_file_order(tmp_path):
    d = _tests_dir(tmp_path, """
@pytest.mark.reliability(case='c1')
def test_b():
    pass


@pytest.mark.integration
@pytest.mark.reliability(case='c1', behaviour='does | this', loss='<all>')
def test_a():
    pass


class TestK:
    @pytest.mark.reliability(case='c2', behaviour='b2',
                             loss='l2')
    def test_m(self):
        pass
""")
    rows = table.collect(d)
    assert [(r.case, r.behaviour, r.loss) for r in rows] == [('c1', 'does | this', '<all>'),
                                                            ('c2', 'b2', 'l2')]
    assert rows[0].tests == ['`test_x.py::test_b`', '*int* `test_x.py::test_a`']
    assert rows[1].tests == ['`test_x.py::TestK::test_m`']
    out = table.render(rows)
    assert '| c1 | does \\| this | \\<all> | `test_x.py::test_b`, *int* `test_x.py::test_a` |' \
        in out.splitlines()


@pytest.mark.parametrize('body, message', [
    ("@pytest.mark.reliability(case='c')\ndef test_a():\n    pass\n", 'gives behaviour'),
    ("@pytest.mark.reliability('c', behaviour='b', loss='l')\ndef test_a():\n    pass\n",
     'by keyword'),
    ("@pytest.mark.reliability(case='c', behaviour='b', loss='l', cost='x')\n"
     "def test_a():\n    pass\n", 'expected'),
    ("X = 'c'\n@pytest.mark.reliability(case=X, behaviour='b', loss='l')\n"
     "def test_a():\n    pass\n", 'string literals'),
    ("@pytest.mark.reliability(case='c', behaviour='b', loss='l')\ndef test_a():\n    pass\n"
     "@pytest.mark.reliability(case='c', behaviour='other', loss='l')\n"
     "def test_b():\n    pass\n", 'differs'),
])
def test_a_bad_marker_is_refused_naming_file_and_line(tmp_path, body, message):
    with pytest.raises(table.TableError, match=message) as err:
        table.collect(_tests_dir(tmp_path, body))
    assert 'test_x.py:' in str(err.value)


def test_rewrite_replaces_only_the_part_between_the_markers():
    doc = f'head\n{table.BEGIN}\nold\n{table.END}\ntail\n'
    assert table.rewrite(doc, 'NEW') == f'head\n{table.BEGIN}\nNEW\n{table.END}\ntail\n'
    with pytest.raises(table.TableError, match='markers'):
        table.rewrite('no markers', 'NEW')
