"""What the launcher reports after a run: child exits, the plant's and the bag's state counts,
the loss between them, ``result.yaml``, the metrics table and plot paths."""

from __future__ import annotations

import datetime as _dt
from pathlib import Path
import re
import signal
from typing import Any, TextIO

from crane_ros.contract import names
from crane_ros.launcher.options import EXIT_FAILED, EXIT_OK, RunOptions, RunResult, Say
from crane_ros.launcher.outcome import (
    failure_cause,
    judge,
    OS_ERRORS,
    Outcome,
    partial_bag,
    write_result,
)
from crane_ros.launcher.process import ChildExit

__all__ = ['bag_timing', 'describe', 'final_line', 'finish', 'plant_counters', 'plant_published',
           'recorded_states', 'report_stop', 'summary', 'tail_report']


#: Above this many states (33 min at 1 kHz) ``result.yaml`` leaves the late and missed
#: commands to ``crane-sil analyze`` (null): reading them back would hold the end of the run.
MAX_TIMED_STATES = 2_000_000

_PLANT_COUNTERS = re.compile(
    r'^\[crane_plant\] steps=\d+ published=(\d+)(?: late_commands=(\d+))?', re.MULTILINE)


def plant_counters(log_dir: Path) -> tuple[int, int | None] | None:
    """States the plant published and its stale-command steps (``late_commands``), from the
    counters it logs on close (None: not found)."""
    found = None
    for log in sorted(log_dir.glob('*.log')):
        try:
            text = log.read_text(encoding='utf-8', errors='replace')
        except OSError:
            continue
        for m in _PLANT_COUNTERS.finditer(text):
            found = int(m.group(1)), (int(m.group(2)) if m.group(2) else None)
    return found


def plant_published(log_dir: Path) -> int | None:
    """States the plant published, from the counters it logs on close (None: not found)."""
    found = plant_counters(log_dir)
    return found[0] if found else None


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
_ERROR = re.compile(r'\[(ERROR|FATAL)\]')
#: The counters a node prints when it closes (``[crane_plant] steps=... fault=None``): no hint.
_COUNTERS = re.compile(r'^\[crane_\w+\] \w+=')


def _hint(log_tail: str) -> str:
    """The line of a log that best says why its process ended ('' if none): the last line
    naming an operating-system error, else the last ``[ERROR]``/``[FATAL]`` line, else the
    last line that looks like an error (never the closing counters)."""
    lines = [ln.strip() for ln in log_tail.splitlines()
             if ln.strip() and not ln.startswith('[INFO]') and not _COUNTERS.match(ln)]
    for pattern in (OS_ERRORS, _ERROR, _HINT):
        found = [ln for ln in lines if pattern.search(ln)]
        if found:
            return found[-1]
    return ''


def describe(ex: ChildExit) -> str:
    """``'<nodes> (process <name>), pid N, <how it ended>[: <the log line that says why>]'``."""
    text = f'{ex.spec.label}, pid {ex.pid}, {ex.description}'
    if ex.returncode > 0:
        hint = _hint(ex.log_tail)
        if hint:
            text += ': ' + hint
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


def bag_timing(result: RunResult, lockstep: bool) -> None:
    """Late and missed commands of a finalised bag into ``result`` (the definition of
    :func:`crane_ros.metrics.run.bag_command_timing`, as ``crane-sil analyze`` shows them;
    lock-step: none late by construction)."""
    bag = result.bag
    if bag is None or not (bag / 'metadata.yaml').is_file() \
            or (result.states_recorded or 0) > MAX_TIMED_STATES:
        return
    from crane_ros.bag.metadata import BagFormatError
    from crane_ros.bag.reader import read_bag
    from crane_ros.metrics.run import bag_command_timing
    try:
        timing = bag_command_timing(read_bag(bag, [names.TOPIC_JOINT_STATES,
                                                   names.TOPIC_EFFORT_COMMAND]))
    except (BagFormatError, OSError, ValueError):
        return
    if timing is not None:
        result.late_commands = 0 if lockstep else timing.late
        result.missed_commands = timing.missed


def summary(result: RunResult, outcome: Outcome, lost: int | None) -> dict[str, Any]:
    """The content of ``result.yaml``."""
    return {'exit_code': result.exit_code, 'reason': result.reason,
            'outcome': outcome.as_dict(), 'cause': result.cause or None,
            'graph_time': result.graph_time, 'states': result.states,
            'states_recorded': result.states_recorded, 'states_lost': lost,
            'late_commands': result.late_commands,
            'missed_commands': result.missed_commands,
            'stale_command_steps': result.stale_steps,
            'recoverable_faults': result.recoverable_faults,
            'rejected_setpoints': result.rejected_setpoints,
            'finished_utc': _dt.datetime.now(_dt.timezone.utc).isoformat()}


def final_line(result: RunResult) -> str:
    """The launcher's last line: done, or FAILED with the reason, the cause and the bag."""
    if result.exit_code == EXIT_OK:
        return (f'crane-sil: done: {result.graph_time:.3f} s of graph time, {result.states} '
                'states' + (f' ({result.reason})' if result.reason else ''))
    text = f'crane-sil: FAILED ({result.exit_code}): {result.reason}'
    if result.cause and result.cause not in text:
        text += f'; cause: {result.cause}'
    partial = partial_bag(result)
    if partial is not None:
        text += (f'; partial bag: {partial} (recover it with: crane-sil bag reindex '
                 f'{partial})')
    elif result.bag is not None and (result.bag / 'metadata.yaml').is_file():
        text += f'; bag: {result.bag}'
    return text


def _write(run_dir: Path, result: RunResult, outcome: Outcome, lost: int | None,
           say: Say) -> None:
    try:
        write_result(run_dir, summary(result, outcome, lost))
    except OSError as exc:
        why = exc.strerror or str(exc)
        say(f'crane-sil: error: cannot write {run_dir / "result.yaml"}: {why}')
        result.cause = result.cause or why
        if result.exit_code == EXIT_OK:
            result.exit_code = EXIT_FAILED
            result.reason = f'cannot write {run_dir / "result.yaml"}'


def finish(options: RunOptions, result: RunResult, say: Say, out: TextIO) -> None:
    """Judge the run, write ``result.yaml``, analyse a successful run, print the end."""
    run_dir = result.run_dir
    if run_dir is None:
        return
    lost = tail_report(result, say)
    bag_timing(result, options.scenario.mode == 'lockstep')
    outcome = judge(options, result)
    if result.exit_code == EXIT_FAILED:
        result.cause = result.cause or failure_cause(result)
    _write(run_dir, result, outcome, lost, say)
    finalised = result.bag is not None and (result.bag / 'metadata.yaml').is_file()
    if finalised and (result.exit_code != EXIT_OK or options.open_ended):
        say(f'crane-sil: analyse the bag with: crane-sil analyze {result.bag}')
    if finalised and options.analyze and result.exit_code == EXIT_OK \
            and not options.open_ended:
        _analyze(result, run_dir, say, out)
    if finalised:
        out.write(f'bag: {result.bag}\n')
    out.write(f'run directory: {run_dir}\n')
    out.flush()
    say(final_line(result))


def _analyze(result: RunResult, run_dir: Path, say: Say, out: TextIO) -> None:
    try:
        from crane_ros.analysis.report import analyze_bag
    except ImportError as exc:
        say(f'warning: analysis not available ({exc}); bag: {result.bag}')
        return
    try:
        table, plots = analyze_bag(Path(result.bag or ''), plots_dir=run_dir / 'plots')
    except Exception as exc:
        say(f'warning: analysis of {result.bag} failed: {exc}')
        return
    result.metrics, result.plots = table, list(plots)
    try:
        (run_dir / 'metrics.md').write_text(table + '\n', encoding='utf-8')
    except OSError as exc:
        say(f'warning: cannot write {run_dir / "metrics.md"}: {exc.strerror or exc}')
    out.write(table.rstrip() + '\n\n')
    for p in plots:
        out.write(f'plot: {p}\n')
