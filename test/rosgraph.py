"""Helpers for integration tests that start real ROS 2 processes (imported by conftest)."""

from __future__ import annotations

import itertools
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Iterator, Sequence

_DOMAIN_COUNTER = itertools.count()


def ros_env(tmp_path: Path, domain_id: int | None = None) -> dict[str, str]:
    """Environment for an isolated graph: own domain, localhost discovery, logs in tmp."""
    env = {k: v for k, v in os.environ.items()
           if k not in ('ROS_DOMAIN_ID', 'ROS_STATIC_PEERS')}
    if domain_id is None:
        # Spread over 1..232 by PID and a counter so parallel sessions rarely collide.
        domain_id = 1 + (os.getpid() * 7 + next(_DOMAIN_COUNTER) * 13) % 232
    env['ROS_DOMAIN_ID'] = str(domain_id)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    log_dir = tmp_path / 'ros_log'
    log_dir.mkdir(parents=True, exist_ok=True)
    env['ROS_LOG_DIR'] = str(log_dir)
    env['PYTHONUNBUFFERED'] = '1'
    env.setdefault('AMENT_PREFIX_PATH', sys.prefix)
    return env


class Proc:
    """A child process started by a test; killed (whole group) at teardown."""

    def __init__(self, cmd: Sequence[str], env: dict[str, str], log: Path):
        self.cmd = list(cmd)
        self.log_path = log
        self._log = open(log, 'wb')
        self.popen = subprocess.Popen(self.cmd, env=env, stdout=self._log,
                                      stderr=subprocess.STDOUT, start_new_session=True)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def output(self) -> str:
        self._log.flush()
        return self.log_path.read_text(errors='replace')

    def signal(self, sig: int) -> None:
        """Signal the Python process itself (not a shell wrapper)."""
        if self.popen.poll() is None:
            os.kill(self.popen.pid, sig)

    def wait(self, timeout: float) -> int:
        return self.popen.wait(timeout=timeout)

    def stop(self, timeout: float = 5.0) -> int | None:
        """SIGINT, then SIGKILL the process group after ``timeout`` seconds."""
        if self.popen.poll() is None:
            self.signal(signal.SIGINT)
            try:
                self.popen.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(self.popen.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                self.popen.wait(timeout=5)
        self._log.close()
        return self.popen.returncode


def python_cmd(module: str, *args: str) -> list[str]:
    """Command that runs ``python -m module args`` in this interpreter."""
    return [sys.executable, '-m', module, *args]


def wait_for(predicate, timeout: float, interval: float = 0.05) -> bool:
    """Poll ``predicate`` until true or ``timeout`` seconds pass."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval)
    return bool(predicate())


def iter_procs(procs: Sequence[Proc]) -> Iterator[Proc]:
    yield from procs
