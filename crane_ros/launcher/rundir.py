"""The run directory (``<out>/<name>-<UTC time>/``) and the state file of the live graphs
(``crane-sil setpoint`` / ``status`` find their graph by it).

The state file is shared by every ``up`` and ``run`` of a user: one entry per live run, keyed
by its ``ROS_DOMAIN_ID`` (``runs: {<domain>: {pid, run_dir, scenario, mode, ...}}``), each
added and removed under a lock; entries whose launcher pid is gone are pruned.
"""

from __future__ import annotations

from collections.abc import Callable
import datetime as _dt
import fcntl
import logging
import os
from pathlib import Path
from typing import Any

import yaml

__all__ = ['live_runs', 'make_run_dir', 'read_run_info', 'read_state', 'remove_state',
           'state_file', 'write_state']

_LOG = logging.getLogger('crane_ros.launcher')


def _utc_stamp() -> str:
    return _dt.datetime.now(_dt.timezone.utc).strftime('%Y%m%dT%H%M%SZ')


def make_run_dir(out_dir: Path, name: str) -> Path:
    """Create ``<out_dir>/<name>-<UTC time>[-N]/`` (never reuses an existing directory)."""
    out_dir = Path(out_dir).expanduser().resolve()   # children run with cwd = the run dir
    out_dir.mkdir(parents=True, exist_ok=True)
    base = f'{name}-{_utc_stamp()}'
    for i in range(1000):
        cand = out_dir / (base if i == 0 else f'{base}-{i}')
        try:
            cand.mkdir()
            return cand
        except FileExistsError:
            continue
    raise RuntimeError(f'cannot create a run directory under {out_dir}')


def read_run_info(run_dir: str | Path | None) -> dict[str, Any]:
    """The ``run_info.yaml`` of a run directory as a mapping (``{}``: none, or unreadable)."""
    if not run_dir:
        return {}
    try:
        info = yaml.safe_load((Path(run_dir) / 'run_info.yaml').read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError):
        return {}
    return info if isinstance(info, dict) else {}


def state_file() -> Path:
    """``$XDG_CACHE_HOME/crane_ros/current.yaml``: the live graphs of this user."""
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'crane_ros' / 'current.yaml'


def _alive(pid: object) -> bool:
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _entries(path: Path) -> dict[int, dict[str, Any]]:
    """The entries of the state file by domain (a file of the former one-run form too)."""
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError, UnicodeDecodeError):
        return {}
    if isinstance(data, dict) and 'domain_id' in data:      # one run, the former form
        data = {'runs': {data['domain_id']: data}}
    runs = data.get('runs') if isinstance(data, dict) else None
    out: dict[int, dict[str, Any]] = {}
    for key, entry in (runs or {}).items() if isinstance(runs, dict) else ():
        if isinstance(entry, dict) and isinstance(key, int):
            out[key] = dict(entry, domain_id=key)
    return out


def live_runs(path: Path | None = None) -> list[dict[str, Any]]:
    """The live graphs of the state file (entries whose launcher pid is gone are left out),
    by domain."""
    entries = _entries(path or state_file())
    return [e for _, e in sorted(entries.items()) if _alive(e.get('pid'))]


def read_state(path: Path | None = None) -> dict[str, Any] | None:
    """The only live graph, or None if there is none or there are several (:func:`live_runs`)."""
    runs = live_runs(path)
    return runs[0] if len(runs) == 1 else None


def _update(path: Path, change: Callable[[dict[int, dict[str, Any]]], None]) -> bool:
    """Read, change and rewrite the state file under an exclusive lock (atomic rename);
    dead entries are pruned; an empty file is removed. True if the file was rewritten."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix('.lock'), 'a+') as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        entries = {d: e for d, e in _entries(path).items() if _alive(e.get('pid'))}
        change(entries)
        if not entries:
            path.unlink(missing_ok=True)
            return True
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(yaml.safe_dump({'runs': entries}, sort_keys=True), encoding='utf-8')
        tmp.replace(path)
        return True


def write_state(info: dict[str, Any]) -> Path | None:
    """Add this run (``info`` with ``domain_id`` and ``pid``) to the state file, keyed by its
    domain; returns the file (None: it could not be written, warned)."""
    path = state_file()
    domain = int(info['domain_id'])
    try:
        _update(path, lambda entries: entries.__setitem__(domain, dict(info)))
        return path
    except OSError as exc:
        _LOG.warning('cannot write the state file %s: %s', path, exc)
        return None


def remove_state(path: Path | None, domain_id: int | None = None) -> None:
    """Remove this process's entry (of ``domain_id``, or all of this pid) from the file."""
    if path is None:
        return
    pid = os.getpid()

    def drop(entries: dict[int, dict[str, Any]]) -> None:
        for d in [d for d, e in entries.items()
                  if e.get('pid') == pid and domain_id in (None, d)]:
            del entries[d]
    try:
        _update(path, drop)
    except OSError:
        pass
