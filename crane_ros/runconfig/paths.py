"""Locate the package's shipped configuration files (no rclpy).

Works from a source checkout / editable install (``<repo>/config``), from a pip install
(``<prefix>/share/crane_ros/config``) and from a colcon install (ament index share directory).
"""

from __future__ import annotations

import os
from pathlib import Path
import sys

__all__ = ['config_dir', 'config_file', 'scenario_file', 'shipped_scenarios']

_PACKAGE = 'crane_ros'


def config_dir() -> Path:
    """Return the directory holding ``crane.yaml`` and the other shipped parameter files.

    Returns
    -------
    pathlib.Path
        The first existing candidate: ``$CRANE_ROS_CONFIG``, the source tree's ``config/``,
        ``<sys.prefix>/share/crane_ros/config``, the ament share directory.

    Raises
    ------
    FileNotFoundError
        If no candidate exists.
    """
    candidates = []
    env = os.environ.get('CRANE_ROS_CONFIG')
    if env:
        candidates.append(Path(env))
    candidates.append(Path(__file__).resolve().parents[2] / 'config')
    candidates.append(Path(sys.prefix) / 'share' / _PACKAGE / 'config')
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            candidates.append(Path(prefix) / 'share' / _PACKAGE / 'config')
    for cand in candidates:
        if (cand / 'crane.yaml').is_file():
            return cand
    raise FileNotFoundError(
        'crane_ros config directory not found; looked in: '
        + ', '.join(str(c) for c in candidates))


def config_file(name: str) -> Path:
    """Return the path of a shipped parameter file, e.g. ``config_file('crane.yaml')``."""
    path = config_dir() / name
    if not path.is_file():
        raise FileNotFoundError(f'no shipped config file {name!r} in {config_dir()}')
    return path


def shipped_scenarios() -> list[str]:
    """Names of the scenarios shipped in ``config/scenarios`` (empty if none are found)."""
    try:
        return sorted(p.stem for p in (config_dir() / 'scenarios').glob('*.yaml'))
    except FileNotFoundError:
        return []


def scenario_file(name: str) -> Path:
    """Resolve a scenario given as a path or as a shipped name (``paper_5_1_step[.yaml]``)."""
    p = Path(name)
    if p.is_file():
        return p
    stem = name if name.endswith('.yaml') else name + '.yaml'
    shipped = config_dir() / 'scenarios' / stem
    if shipped.is_file():
        return shipped
    raise FileNotFoundError(f'scenario {name!r} is neither a file nor a shipped scenario; '
                            f"shipped: {', '.join(shipped_scenarios()) or 'none found'}")
