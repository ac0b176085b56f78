"""The run directory (``<out>/<name>-<UTC time>/``) and the state file of the latest running
graph (``crane-sil setpoint`` / ``status`` find the graph by it)."""

from __future__ import annotations

import datetime as _dt
import logging
import os
from pathlib import Path
from typing import Any

import yaml

__all__ = ['make_run_dir', 'read_run_info', 'read_state', 'remove_state', 'state_file',
           'write_state']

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
    """``$XDG_CACHE_HOME/crane_ros/current.yaml``: the latest running graph (for setpoint)."""
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'crane_ros' / 'current.yaml'


def read_state(path: Path | None = None) -> dict[str, Any] | None:
    """The state of the latest running graph, or None if there is none (or it is gone)."""
    path = path or state_file()
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
    except (OSError, yaml.YAMLError):
        return None
    if not isinstance(data, dict) or 'domain_id' not in data:
        return None
    pid = data.get('pid')
    if isinstance(pid, int):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return None
        except PermissionError:
            pass
    return data


def write_state(info: dict[str, Any]) -> Path | None:
    path = state_file()
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f'.{os.getpid()}.tmp')
        tmp.write_text(yaml.safe_dump(info, sort_keys=False), encoding='utf-8')
        tmp.replace(path)
        return path
    except OSError as exc:
        _LOG.warning('cannot write the state file %s: %s', path, exc)
        return None


def remove_state(path: Path | None) -> None:
    if path is None:
        return
    try:
        data = yaml.safe_load(path.read_text(encoding='utf-8'))
        if isinstance(data, dict) and data.get('pid') == os.getpid():
            path.unlink()
    except (OSError, yaml.YAMLError):
        pass
