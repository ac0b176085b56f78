"""Shared fixtures: an isolated ROS environment and process management for integration tests."""

from __future__ import annotations

import importlib.util
import os

import pytest
from rosgraph import Proc, ros_env

HAVE_RCLPY = importlib.util.find_spec('rclpy') is not None


def pytest_runtest_setup(item):
    """rclpy is a dependency of the tested package (the ``ros`` extra): without it each
    integration test fails with the reason instead of being skipped."""
    if not HAVE_RCLPY and 'integration' in item.keywords:
        pytest.fail('rclpy is not installed: install the ros extra '
                    '(pip install -e ".[ros,test]")', pytrace=False)


@pytest.fixture(autouse=True, scope='session')
def _own_state_file(tmp_path_factory):
    """Runs started by tests write their state file (``crane-sil setpoint`` finds the latest
    graph by it) under a temporary XDG_CACHE_HOME, never over a user's running ``up``."""
    old = os.environ.get('XDG_CACHE_HOME')
    os.environ['XDG_CACHE_HOME'] = str(tmp_path_factory.mktemp('xdg_cache'))
    yield
    if old is None:
        os.environ.pop('XDG_CACHE_HOME', None)
    else:
        os.environ['XDG_CACHE_HOME'] = old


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


@pytest.fixture
def fresh_jit(monkeypatch):
    """Forget the loaded compiled kernels before and after (tests that switch ``CRANE_JIT``
    or break numba); yields ``monkeypatch``."""
    from crane_ros.plant import jit
    jit.reset()
    yield monkeypatch
    jit.reset()
