"""What the launcher reports after a run: child exits, the plant's and the bag's state counts,
the loss between them, ``result.yaml``, the metrics table and plot paths."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
import re
import signal
from typing import TextIO

import yaml

from crane_ros import names
from crane_ros.launcher.options import EXIT_OK, RunOptions, RunResult, Say
from crane_ros.launcher.process import ChildExit

__all__ = ['describe', 'finish', 'plant_published', 'recorded_states', 'report_stop',
           'tail_report']


_PLANT_COUNTERS = re.compile(r'^\[crane_plant\] steps=\d+ published=(\d+)', re.MULTILINE)


def plant_published(log_dir: Path) -> int | None:
    """States the plant published, from the counters it logs on close (None: not found)."""
    found = None
    for log in sorted(log_dir.glob('*.log')):
        try:
            text = log.read_text(encoding='utf-8', errors='replace')
        except OSError:
            continue
        for m in _PLANT_COUNTERS.finditer(text):
            found = int(m.group(1))
    return found


def recorded_states(bag: Path) -> int | None:
    """``/crane/joint_states`` messages in the bag's metadata.yaml (None: not readable)."""
    from crane_ros.bag.metadata import BagFormatError, read_metadata
    try:
        info = read_metadata(bag)
    except BagFormatError:
        return None
    for t in info.get('topics_with_message_count') or []:
        if t['topic_metadata']['name'] == names.TOPIC_JOINT_STATES:
            return int(t['message_count'])
    return None


_HINT = re.compile(r'\[(ERROR|FATAL)\]|^error:|Error:|Exception|refused|fault', re.IGNORECASE)


def describe(ex: ChildExit) -> str:
    """``'<nodes> (process <name>), pid N, <how it ended>[: <last error line of its log>]'``."""
    text = f'{ex.spec.label}, pid {ex.pid}, {ex.description}'
    if ex.returncode > 0:
        hints = [ln.strip() for ln in ex.log_tail.splitlines()
                 if ln.strip() and _HINT.search(ln) and not ln.startswith('[INFO]')]
        if hints:
            text += ': ' + hints[-1]
    return text


def report_stop(exits: list[ChildExit], result: RunResult, say: Say) -> None:
    for ex in exits:
        if ex.returncode not in (0, -signal.SIGINT, -signal.SIGTERM) and ex.expected:
            say(f'warning: while stopping: {describe(ex)}')


def tail_report(result: RunResult, say: Say) -> int | None:
    """States the launcher saw but the bag lacks (None: no bag); a warning names the loss."""
    if result.states_recorded is None:
        return None
    lost = max(0, result.states - result.states_recorded)
    if lost or result.states_recorded > result.states:
        where = ''
        if result.last_stamp_ns is not None and result.recorder_stamp_ns is not None:
            where = (f'; the last state seen at stamp {result.last_stamp_ns} ns, the recorder '
                     f'reported {result.recorder_stamp_ns} ns')
        say(f'warning: the launcher saw {result.states} states, the bag has '
            f'{result.states_recorded} ({lost} lost{where})')
    return lost


def finish(options: RunOptions, result: RunResult, say: Say, out: TextIO) -> None:
    run_dir = result.run_dir
    if run_dir is None:
        return
    lost = tail_report(result, say)
    summary = {'exit_code': result.exit_code, 'reason': result.reason,
               'graph_time': result.graph_time, 'states': result.states,
               'states_recorded': result.states_recorded, 'states_lost': lost,
               'late_commands': result.late_commands,
               'recoverable_faults': result.recoverable_faults,
               'rejected_setpoints': result.rejected_setpoints,
               'finished_utc': _dt.datetime.now(_dt.timezone.utc).isoformat()}
    try:
        (run_dir / 'result.yaml').write_text(yaml.safe_dump(summary, sort_keys=False),
                                             encoding='utf-8')
    except OSError:
        pass
    finalised = result.bag is not None and (result.bag / 'metadata.yaml').is_file()
    if finalised and (result.exit_code != EXIT_OK or options.open_ended):
        say(f'crane-sil: analyse the bag with: crane-sil analyze {result.bag}')
    if finalised and options.analyze and result.exit_code == EXIT_OK \
            and not options.open_ended:
        try:
            from crane_ros.analysis import analyze_bag
        except ImportError as exc:
            say(f'warning: analysis not available ({exc}); bag: {result.bag}')
        else:
            try:
                table, plots = analyze_bag(Path(result.bag or ''), plots_dir=run_dir / 'plots')
            except Exception as exc:
                say(f'warning: analysis of {result.bag} failed: {exc}')
            else:
                result.metrics, result.plots = table, list(plots)
                (run_dir / 'metrics.md').write_text(table + '\n', encoding='utf-8')
                out.write(table.rstrip() + '\n\n')
                for p in plots:
                    out.write(f'plot: {p}\n')
    if result.bag is not None and (result.bag / 'metadata.yaml').is_file():
        out.write(f'bag: {result.bag}\n')
    out.write(f'run directory: {run_dir}\n')
    out.flush()
    if result.exit_code == EXIT_OK:
        say(f'crane-sil: done: {result.graph_time:.3f} s of graph time, {result.states} states'
            + (f' ({result.reason})' if result.reason else ''))
    else:
        say(f'crane-sil: FAILED ({result.exit_code}): {result.reason}')
