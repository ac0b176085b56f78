"""Shared fixtures: an isolated ROS environment and process management for integration tests."""

from __future__ import annotations

import importlib.util

import pytest
from rosgraph import Proc, ros_env

HAVE_RCLPY = importlib.util.find_spec('rclpy') is not None


def pytest_collection_modifyitems(config, items):
    if HAVE_RCLPY:
        return
    skip = pytest.mark.skip(reason='rclpy not installed (pip install -e ".[ros]")')
    for item in items:
        if 'integration' in item.keywords:
            item.add_marker(skip)


@pytest.fixture
def rosenv(tmp_path):
    """Environment dict for child processes on an isolated domain with logs under tmp_path."""
    return ros_env(tmp_path)


@pytest.fixture
def procs(tmp_path):
    """Start processes with ``procs.start(cmd, env, name)``; all are stopped at teardown."""
    started: list[Proc] = []

    class _Starter:
        def start(self, cmd, env, name='proc'):
            p = Proc(cmd, env, tmp_path / f'{name}.log')
            started.append(p)
            return p

        @property
        def all(self):
            return list(started)

    yield _Starter()
    for p in reversed(started):
        p.stop()
