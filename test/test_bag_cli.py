"""crane-sil analyze / compare / bag info (library entry points and the console script)."""

from __future__ import annotations

import csv
import inspect
from pathlib import Path
import subprocess
import sys

from bag_synth import write_synthetic_bag
import pytest

from crane_ros.cli.analysis import analyze_bag, compare_bags
from crane_ros.cli.main import build_parser, main


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('cli')
    write_synthetic_bag(d / 'nominal', 2.0, late=[5, 6], missed=[7])
    write_synthetic_bag(d / 'disturbed', 2.0, disturbance=0.1)
    return d / 'nominal', d / 'disturbed'


def test_analyze_bag_contract_signature():
    sig = inspect.signature(analyze_bag)
    assert list(sig.parameters) == ['bag', 'plots_dir', 'csv_dir']
    assert sig.parameters['plots_dir'].default is None
    assert sig.parameters['csv_dir'].default is None


def test_analyze_bag_table_plots_csv(bags, tmp_path):
    table, plots = analyze_bag(bags[0], tmp_path / 'plots', tmp_path / 'csv')
    assert table.startswith('## nominal')
    assert '| commands late | - | 2 |' in table and '| commands missed | - | 1 |' in table
    assert '| trolley_x overshoot | % |' in table
    assert plots and all(p.is_file() and p.parent == tmp_path / 'plots' for p in plots)
    with open(tmp_path / 'csv' / 'crane_joint_states.csv') as f:
        rows = list(csv.reader(f))
    assert rows[0][:4] == ['log_time_ns', 'stamp_ns', 't_s', 'position_trolley_x']
    assert len(rows) == 2001
    assert float(rows[-1][2]) == pytest.approx(1.999)
    assert (tmp_path / 'csv' / 'crane_fault.csv').read_text().count('synthetic fault') == 1
    table2, none = analyze_bag(bags[0])
    assert none == [] and table2 == table


def test_compare_with_deviation(bags, tmp_path):
    text, plots = compare_bags(list(bags), tmp_path)
    assert '| metric | unit | nominal | disturbed |' in text
    assert 'deviation from nominal' in text
    line = next(ln for ln in text.splitlines() if ln.startswith('| bridge_y | m |'))
    assert float(line.split('|')[3]) == pytest.approx(0.1, rel=1e-2)
    assert len(plots) == 7   # every figure of crane_ros.plots.FIGURES
    with pytest.raises(Exception, match='labels'):
        compare_bags(list(bags), labels=['one'])


def test_console_entry_points(bags, capsys, tmp_path):
    assert main(['analyze', str(bags[0])]) == 0
    assert '| duration | s | 1.999 |' in capsys.readouterr().out
    assert main(['compare', str(bags[0]), str(bags[1]), '--labels', 'A', 'B']) == 0
    assert '| metric | unit | A | B |' in capsys.readouterr().out
    assert main(['bag', 'info', str(bags[1])]) == 0
    assert '/crane/disturbance' in capsys.readouterr().out
    sub = build_parser()._subparsers._group_actions[0].choices
    assert {'analyze', 'compare', 'replay', 'bag'} <= set(sub)


def test_console_script_process(bags):
    exe = Path(sys.executable).with_name('crane-sil')
    cmd = [str(exe)] if exe.exists() else [sys.executable, '-m', 'crane_ros.cli.main']
    res = subprocess.run([*cmd, 'bag', 'info', str(bags[0])], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and 'messages:' in res.stdout
    res = subprocess.run([*cmd, 'replay', str(bags[0]), '--rate', '-1'], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 1 and res.stderr.startswith('error: --rate')
