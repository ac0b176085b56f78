"""Whether a run did what it was asked, the cause of a failure, and ``result.yaml`` (no rclpy).

A run succeeds (exit 0) only when all of these held (:func:`judge`, the ``outcome:`` block of
``result.yaml``):

* ``states_recorded``: the bag holds at least one state (without a recorder: the plant
  published at least one);
* ``duration_reached``: graph time reached the scenario's duration (``None`` for ``up``,
  which runs until Ctrl-C);
* ``no_fatal_fault``: no node died, no fatal fault, no stall, no missed start;
* ``bag_finalised``: the recorder wrote ``metadata.yaml`` (``None`` without a recorder).

A failed run's cause is looked for where the user would not look (:func:`failure_cause`):
an operating-system error in a child's log (``No space left on device``, ``Permission
denied``, ...) or a full filesystem under the run directory; with the partial bag's path
(:func:`partial_bag`) it goes into the launcher's last line.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
import os
from pathlib import Path
import re
import tempfile
from typing import Any

import yaml

from crane_ros.launcher.options import (
    EXIT_FAILED,
    EXIT_OK,
    EXIT_SIGINT,
    EXIT_SIGTERM,
    RunOptions,
    RunResult,
)

__all__ = ['OS_ERRORS', 'Outcome', 'failure_cause', 'judge', 'partial_bag', 'write_result']

#: Graph time within half a step of the duration counts as reached [s].
_HALF_STEP = 0.5e-3

#: Operating-system errors worth naming when a child crashed (strerror texts, any errno).
OS_ERRORS = re.compile(
    r'No space left on device|Disk quota exceeded|Permission denied|Read-only file system|'
    r'File too large|Too many open files|Input/output error|Cannot allocate memory|'
    r'Operation not permitted')


@dataclass(frozen=True)
class Outcome:
    """Which conditions of success held (``result.yaml``'s ``outcome:``)."""

    ok: bool
    states_recorded: bool
    duration_reached: bool | None
    no_fatal_fault: bool
    bag_finalised: bool | None
    reason: str

    def as_dict(self) -> dict[str, Any]:
        """The ``outcome:`` block."""
        return asdict(self)


def judge(options: RunOptions, result: RunResult) -> Outcome:
    """Decide the outcome of a finished run; a run that says 0 but missed a condition fails.

    ``result.exit_code`` 0 becomes 1 (with the reason) when a condition did not hold;
    130 / 143 (an interrupted ``run``) and 1 stay as they are.
    """
    bag = result.bag
    finalised = None if bag is None else (bag / 'metadata.yaml').is_file()
    recorded = (result.states_recorded or 0) > 0 if bag is not None else result.states > 0
    reached: bool | None = None
    if not options.open_ended:
        reached = result.duration_reached and \
            result.graph_time >= options.scenario.duration - _HALF_STEP
    no_fault = not result.fault
    why = []
    if not recorded:
        why.append('no state was recorded' if bag is not None
                   else 'the plant published no state')
    if reached is False:
        why.append(f'graph time {result.graph_time:.3f} s did not reach the duration '
                   f'{options.scenario.duration:g} s')
    if not no_fault:
        why.append(result.fault)
    if finalised is False:
        why.append(f'the bag {bag} was not finalised')
    interrupted = result.exit_code in (EXIT_SIGINT, EXIT_SIGTERM)
    ok = not why and not interrupted
    reason = '; '.join(why) or (result.reason if interrupted else '')
    if result.exit_code == EXIT_OK and why:
        result.exit_code = EXIT_FAILED
        result.reason = reason
    return Outcome(ok=ok and result.exit_code == EXIT_OK, states_recorded=recorded,
                   duration_reached=reached, no_fatal_fault=no_fault,
                   bag_finalised=finalised, reason=reason)


def _free_bytes(path: Path) -> int | None:
    try:
        st = os.statvfs(path)
    except OSError:
        return None
    return st.f_bavail * st.f_frsize


def failure_cause(result: RunResult) -> str:
    """The operating-system cause of a failed run, or ``''`` when none is known.

    First an OS error in the log of a child that crashed (its log tail, then the end of its
    log file under ``<run>/logs/``, where the node may have written it after the tail was
    taken; the logs of the others are not read: a warning there is no cause), else a full
    filesystem under the run directory (a child that could not even write its log).
    """
    crashed = [ex for ex in result.exits if ex.returncode > 0]
    texts = [ex.log_tail for ex in crashed]
    if result.run_dir is not None:
        for ex in crashed:
            try:
                log = result.run_dir / 'logs' / f'{ex.spec.name}.log'
                texts.append(log.read_text(encoding='utf-8', errors='replace')[-65536:])
            except OSError:
                continue
    for text in texts:
        found = [m.group(0) for m in OS_ERRORS.finditer(text)]
        if found:
            return found[-1]
    if result.run_dir is not None:
        free = _free_bytes(result.run_dir)
        if free is not None and free < 64 * 1024:
            return f'No space left on device ({free} bytes free under {result.run_dir})'
    return ''


def partial_bag(result: RunResult) -> Path | None:
    """The bag directory when it holds an unfinalised ``.mcap`` (recoverable), else None."""
    bag = result.bag
    if bag is None or (bag / 'metadata.yaml').is_file():
        return None
    try:
        return bag if any(bag.glob('*.mcap')) else None
    except OSError:
        return None


def write_result(run_dir: Path, summary: dict[str, Any]) -> Path:
    """Write ``<run_dir>/result.yaml`` atomically: a temporary file in the same directory,
    flushed to disk, then renamed over the old one. The file is complete or absent, never
    empty or cut short.

    Raises
    ------
    OSError
        The file could not be written (a full disk, no permission); nothing is left behind.
    """
    text = yaml.safe_dump(summary, sort_keys=False)
    path = run_dir / 'result.yaml'
    fd, tmp = tempfile.mkstemp(prefix='.result.', suffix='.tmp', dir=run_dir)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise
    return path
