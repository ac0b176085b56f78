"""``crane-sil`` help is written for its users: every command says what it does, every argument
what it takes, no markup of the code's docstrings; a mistyped scenario lists the shipped ones."""

from __future__ import annotations

import re

import pytest

from crane_ros.cli.main import main
from crane_ros.runconfig import paths

COMMANDS = [('run',), ('up',), ('setpoint',), ('status',), ('analyze',), ('compare',),
            ('animate',), ('replay',), ('bag',), ('bag', 'info'), ('bag', 'reindex'),
            ('sweep',), ('reset',), ('layout',), ('evaluate',)]


def _help(capsys, *command: str) -> str:
    with pytest.raises(SystemExit) as exit_:
        main([*command, '--help'])
    assert exit_.value.code == 0
    return capsys.readouterr().out


def _undescribed(text: str) -> list[str]:
    """Arguments listed in a help text without a description (an entry line of its own,
    followed by the next entry or the end of its section)."""
    lines = text.splitlines()
    bare = []
    for k, line in enumerate(lines):
        entry = re.fullmatch(r'  (\S.*)', line)
        if not entry or '  ' in entry.group(1):         # no entry, or described on its line
            continue
        following = lines[k + 1] if k + 1 < len(lines) else ''
        if not following.startswith('   '):              # the description would be indented
            bare.append(entry.group(1))
    return bare


@pytest.mark.parametrize('command', COMMANDS, ids=' '.join)
def test_every_argument_has_a_description(capsys, command):
    text = _help(capsys, *command)
    assert _undescribed(text) == [], text


@pytest.mark.parametrize('command', COMMANDS, ids=' '.join)
def test_the_description_is_plain_text(capsys, command):
    text = _help(capsys, *command)
    usage_end = text.index('\n\n')
    description = text[usage_end:text.index('\n\n', usage_end + 2)].strip()
    assert description and not description.startswith(('positional arguments:', 'options:')), \
        f'{command}: no description'
    for markup in ('``', ':mod:', ':func:', ':class:'):
        assert markup not in text, f'{command}: {markup!r} in its help'


def test_the_helper_finds_an_undescribed_argument():
    text = 'positional arguments:\n  bag\n\noptions:\n  -h, --help  show this help\n'
    assert _undescribed(text) == ['bag']


@pytest.mark.parametrize('command', [['run'], ['up']])
def test_a_mistyped_scenario_lists_the_shipped_ones(capsys, command):
    assert main([*command, 'paper_5_1_stpe', '--no-record']) == 2
    err = capsys.readouterr().err
    assert "scenario 'paper_5_1_stpe'" in err
    shipped = paths.shipped_scenarios()
    assert 'paper_5_1_step' in shipped
    for name in shipped:
        assert name in err
