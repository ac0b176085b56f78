"""crane-sil analyze / compare / bag info (library entry points and the console script)."""

from __future__ import annotations

import csv
import inspect
import os
from pathlib import Path
import subprocess
import sys

from bag_synth import write_synthetic_bag
import pytest

from crane_ros.analysis.report import analyze_bag, compare_bags
from crane_ros.cli.main import build_parser, main
from crane_ros.contract import names


@pytest.fixture(scope='module')
def bags(tmp_path_factory):
    d = tmp_path_factory.mktemp('cli')
    # real time (the synthetic bag has /clock, which alone would mean lock-step)
    write_synthetic_bag(d / 'nominal', 2.0, late=[5, 6], missed=[7],
                        run_info={'scenario': {'name': 'synthetic'}, 'mode': 'realtime'})
    write_synthetic_bag(d / 'disturbed', 2.0, disturbance=0.1)
    return d / 'nominal', d / 'disturbed'


def test_analyze_bag_contract_signature():
    sig = inspect.signature(analyze_bag)
    assert list(sig.parameters) == ['bag', 'plots_dir', 'csv_dir']
    assert sig.parameters['plots_dir'].default is None
    assert sig.parameters['csv_dir'].default is None


@pytest.mark.slow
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


def test_a_run_directorys_bag_is_labelled_by_the_run(tmp_path):
    """``<run>/bag`` (how ``crane-sil run`` analyses it, and the README's ``compare``) is
    named after its run, not 'bag'."""
    run = tmp_path / 'paper_5_1_step-bhsmc-20261216T000000Z'
    write_synthetic_bag(run / 'bag', 0.2)
    (run / 'run_info.yaml').write_text('scenario: {name: x}\n')
    for path in (run / 'bag', run / 'bag' / 'bag_0.mcap', run):
        table, _ = analyze_bag(path)
        assert table.startswith(f'## {run.name}\n'), (path, table[:80])


@pytest.mark.slow
def test_compare_with_deviation(bags, tmp_path):
    text, plots = compare_bags(list(bags), tmp_path)
    assert '| metric | unit | nominal | disturbed |' in text
    assert 'deviation from nominal' in text
    line = next(ln for ln in text.splitlines() if ln.startswith('| bridge_y | m |'))
    assert float(line.split('|')[3]) == pytest.approx(0.1, rel=1e-2)
    assert len(plots) == 7   # every figure of crane_ros.analysis.plots.FIGURES
    with pytest.raises(Exception, match='labels'):
        compare_bags(list(bags), labels=['one'])


@pytest.mark.slow
def test_console_entry_points(bags, capsys, tmp_path):
    assert main(['analyze', str(bags[0])]) == 0
    assert '| duration | s | 1.999 |' in capsys.readouterr().out
    assert main(['compare', str(bags[0]), str(bags[1]), '--labels', 'A', 'B']) == 0
    assert '| metric | unit | A | B |' in capsys.readouterr().out
    assert main(['bag', 'info', str(bags[1])]) == 0
    assert '/crane/disturbance' in capsys.readouterr().out
    sub = build_parser()._subparsers._group_actions[0].choices
    assert {'analyze', 'compare', 'replay', 'bag'} <= set(sub)


def _console_script() -> list[str]:
    """The installed ``crane-sil`` (the module where the venv has no script)."""
    exe = Path(sys.executable).with_name('crane-sil')
    return [str(exe)] if exe.exists() else [sys.executable, '-m', 'crane_ros.cli.main']


@pytest.mark.slow
def test_console_script_process(bags):
    cmd = _console_script()
    res = subprocess.run([*cmd, 'bag', 'info', str(bags[0])], capture_output=True, text=True,
                         timeout=60)
    assert res.returncode == 0 and 'messages:' in res.stdout
    res = subprocess.run([*cmd, 'replay', str(bags[0]), '--rate', '-1'], capture_output=True,
                         text=True, timeout=60)
    assert res.returncode == 2 and res.stderr.startswith('crane-sil: error: --rate')


@pytest.mark.slow
def test_a_reader_that_goes_ends_the_command_without_a_traceback(bags):
    # `crane-sil bag info BAG | head -1`: the pipe's reader went before the output was
    # written; the command ends as a pipe writer does (141), with no traceback
    cmd = _console_script()
    read, write = os.pipe()
    os.close(read)
    try:
        res = subprocess.run([*cmd, 'bag', 'info', str(bags[0])], stdout=write,
                             stderr=subprocess.PIPE, text=True, timeout=60)
    finally:
        os.close(write)
    assert res.returncode == 141, res.stderr
    assert 'Traceback' not in res.stderr and 'Exception ignored' not in res.stderr, res.stderr


def test_a_broken_pipe_elsewhere_is_not_taken_for_the_reader_going(monkeypatch):
    # only stdout's reader going ends a command quietly: with stdout open (here pytest's
    # capture) another BrokenPipeError (a child's pipe, a socket) is re-raised by main
    from crane_ros.cli.main import stdout_gone
    assert not stdout_gone()
    read, write = os.pipe()
    try:
        with open(write, 'w', closefd=False) as out:
            monkeypatch.setattr(sys, 'stdout', out)
            assert not stdout_gone()      # a pipe whose reader is there
            os.close(read)
            read = -1
            assert stdout_gone()          # ... and went
    finally:
        os.close(write)
        if read >= 0:
            os.close(read)


def test_bag_info_duration_is_graph_time_and_the_file_is_checked(bags, capsys):
    assert main(['bag', 'info', str(bags[0])]) == 0
    out = capsys.readouterr().out
    # 2 s at 1 kHz: stamps 0 .. 1.999 s; the synthetic log times span the same here
    assert 'duration:  1.999 s of graph time (header stamps, realtime)' in out
    assert 'recorded:' in out and 'wall time' in out
    assert 'check:     ok' in out


@pytest.mark.parametrize('damage', ['truncate', 'count'])
def test_bag_info_reports_a_truncated_file_or_other_counts(bags, tmp_path, capsys, damage):
    import shutil

    import yaml
    bag = tmp_path / 'bag'
    shutil.copytree(bags[0], bag)
    mcap = next(bag.glob('*.mcap'))
    if damage == 'truncate':
        data = mcap.read_bytes()
        mcap.write_bytes(data[:len(data) * 2 // 3])
    else:
        meta_file = bag / 'metadata.yaml'
        meta = yaml.safe_load(meta_file.read_text())
        for t in meta['rosbag2_bagfile_information']['topics_with_message_count']:
            if t['topic_metadata']['name'] == names.TOPIC_JOINT_STATES:
                t['message_count'] += 7
        meta_file.write_text(yaml.safe_dump(meta))
    assert main(['bag', 'info', str(bag)]) == 1
    out = capsys.readouterr().out
    assert 'check:     FAILED' in out
    if damage == 'truncate':
        assert 'truncated or corrupted' in out and 'crane-sil bag reindex' in out
    else:
        assert (f'{names.TOPIC_JOINT_STATES}: metadata.yaml says 2007 messages, the file has '
                '2000') in out


def test_analyze_accepts_a_run_directory(bags, tmp_path, capsys):
    import shutil
    run = tmp_path / 'paper_5_1_step-afbhsmc-20260101T000000Z'
    run.mkdir()
    (run / 'run_info.yaml').write_text('mode: realtime\n')
    shutil.copytree(bags[0], run / 'bag')
    assert main(['analyze', str(run)]) == 0
    assert '| duration | s | 1.999 |' in capsys.readouterr().out
    assert main(['bag', 'info', str(run)]) == 0
    capsys.readouterr()
    empty = tmp_path / 'norecord-bhsmc-20260101T000000Z'
    empty.mkdir()
    (empty / 'run_info.yaml').write_text('mode: realtime\n')
    assert main(['analyze', str(empty)]) == 2
    assert '--no-record' in capsys.readouterr().err


@pytest.mark.parametrize('domain', ['-1', '233'])
def test_replay_domain_is_checked(bags, capsys, domain):
    assert main(['replay', str(bags[0]), '--domain', domain]) == 2
    assert 'ROS_DOMAIN_ID must be 0-232' in capsys.readouterr().err


@pytest.mark.parametrize('argv', [
    ['analyze', '{nope}'], ['compare', '{nope}', '{nope}'], ['replay', '{nope}'],
    ['bag', 'info', '{nope}'], ['bag', 'reindex', '{nope}'],
    ['animate', '{nope}', '--out', '{tmp}/a.gif']])
def test_a_missing_bag_is_refused_input_in_every_sub_command(argv, tmp_path, capsys):
    # README: exit 2 for refused input (as the launcher's), one 'crane-sil: error:' line
    args = [a.format(nope=tmp_path / 'nope', tmp=tmp_path) for a in argv]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith('crane-sil: error: ') and 'no such bag' in err, err
    assert len(err.strip().splitlines()) == 1 and 'Traceback' not in err
