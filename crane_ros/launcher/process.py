"""Child-process management for the node graph (no rclpy).

Every child runs in its own session (so its own process group): a Ctrl-C on the launcher's
terminal reaches only the launcher, which then stops the children in order. Each child's
stdout and stderr go to ``<log_dir>/<name>.log``. On Linux each child also gets
``PR_SET_PDEATHSIG`` = SIGTERM, so it ends even if the launcher itself is SIGKILLed.

Stopping (:meth:`ProcessManager.stop`) goes by ``stop_order``: all children of the lowest order
get SIGINT at once, then SIGKILL (their whole process group) once their share of the time
budget is spent; then the next order (the recorder last, so it records everything and
finalises its bag). Exits are detected with ``waitid(WNOWAIT)``, so a child's process group is
killed while its zombie still holds the group id: nothing survives and no unrelated group can
be hit.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
import ctypes
from dataclasses import dataclass
import logging
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

__all__ = ['Child', 'ChildExit', 'ProcessManager', 'ProcessSpec', 'describe_exit']

_LOG = logging.getLogger('crane_ros.launcher')

_PR_SET_PDEATHSIG = 1
try:
    _PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith('linux') \
        else None
except (OSError, AttributeError):  # pragma: no cover - not Linux
    _PRCTL = None


def _child_setup() -> None:  # runs in the child between fork and exec
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)


@dataclass(frozen=True)
class ProcessSpec:
    """One child process of the graph.

    Attributes
    ----------
    name
        Short label (also the log file name), e.g. ``'plant_controller'``.
    argv
        Command line.
    nodes
        ROS node names running in it (for messages: "crane_controller died").
    stop_order
        Children with a lower order are stopped first; the recorder has the highest.
    critical
        If false, its death is reported but need not end the run (the caller decides).
    ours
        One of crane_ros's node processes (their exit codes mean what :func:`describe_exit`
        says); False for a user's process, whose codes are its own.
    """

    name: str
    argv: tuple[str, ...]
    nodes: tuple[str, ...] = ()
    stop_order: int = 0
    critical: bool = True
    ours: bool = True

    @property
    def label(self) -> str:
        """``'crane_plant + crane_controller (process plant_controller)'``."""
        nodes = ' + '.join(self.nodes) if self.nodes else self.name
        return f'{nodes} (process {self.name})'


@dataclass(frozen=True)
class ChildExit:
    """A child that has ended: its spec, pid, return code and the tail of its log."""

    spec: ProcessSpec
    pid: int
    returncode: int
    expected: bool
    log_tail: str = ''

    @property
    def description(self) -> str:
        """Human-readable cause, e.g. ``'killed by SIGKILL'``."""
        if not self.spec.ours and self.returncode >= 0:
            return f'exited with code {self.returncode}'
        return describe_exit(self.returncode)


def describe_exit(code: int) -> str:
    """Describe a ``Popen.returncode`` (negative: killed by that signal)."""
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = f'signal {-code}'
        return f'killed by {name}'
    return {0: 'exited cleanly (code 0)', 1: 'crashed (exit code 1)',
            2: 'refused its parameters (exit code 2)'}.get(code, f'exited with code {code}')


class Child:
    """A started child process (use :class:`ProcessManager` to create them)."""

    def __init__(self, spec: ProcessSpec, env: Mapping[str, str], log_path: Path,
                 cwd: Path | None = None):
        self.spec = spec
        self.log_path = log_path
        self.started = time.monotonic()
        self.stopping = False
        self._exited: int | None = None
        self._reaped = False
        # The child writes to its own copy of the descriptor; the parent's is closed at once.
        with open(log_path, 'ab', buffering=0) as log:
            self.popen = subprocess.Popen(
                list(spec.argv), env=dict(env), cwd=cwd, stdin=subprocess.DEVNULL,
                stdout=log, stderr=subprocess.STDOUT, start_new_session=True,
                preexec_fn=_child_setup if _PRCTL is not None else None)
        self.pid = self.popen.pid

    def poll(self) -> int | None:
        """Return the exit code if the child has ended (killing its group first), else None."""
        if self._exited is not None:
            return self._exited
        try:
            info = os.waitid(os.P_PID, self.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
        except ChildProcessError:
            info = None
            if self.popen.returncode is None:
                return None
        if info is None and self.popen.returncode is None:
            return None
        # The zombie still holds the process-group id: end whatever else is in the group.
        self._killpg(signal.SIGKILL)
        self.popen.wait()
        self._reaped = True
        self._exited = self.popen.returncode
        return self._exited

    @property
    def alive(self) -> bool:
        """True until the child has ended."""
        return self.poll() is None

    def signal(self, sig: int) -> None:
        """Send ``sig`` to the child process itself (not to a shell wrapper)."""
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                pass

    def _killpg(self, sig: int) -> None:
        if self._reaped:
            return
        try:
            os.killpg(self.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def kill(self) -> None:
        """SIGKILL the child's whole process group."""
        if self.poll() is None:
            self._killpg(signal.SIGKILL)

    def wait(self, timeout: float) -> int | None:
        """Wait up to ``timeout`` seconds for the child to end; return its code or None."""
        deadline = time.monotonic() + timeout
        while True:
            code = self.poll()
            if code is not None or time.monotonic() >= deadline:
                return code
            time.sleep(0.01)

    def log_tail(self, lines: int = 12) -> str:
        """The last ``lines`` lines of the child's log."""
        try:
            with open(self.log_path, 'rb') as fh:
                fh.seek(0, os.SEEK_END)
                fh.seek(max(0, fh.tell() - 16384))
                text = fh.read().decode('utf-8', errors='replace')
        except OSError:
            return ''
        return '\n'.join(text.rstrip().splitlines()[-lines:])


class ProcessManager:
    """Start children, watch them, stop them in order within a time budget.

    Parameters
    ----------
    env
        Environment of every child.
    log_dir
        Directory for ``<name>.log`` files (created).
    cwd
        Working directory of the children.

    Use as a context manager: leaving the block stops every child.
    """

    def __init__(self, env: Mapping[str, str], log_dir: Path, cwd: Path | None = None):
        self.env = dict(env)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.cwd = cwd
        self.children: list[Child] = []
        self._reported: set[int] = set()

    def start(self, spec: ProcessSpec, env: Mapping[str, str] | None = None,
              cwd: Path | None = None) -> Child:
        """Start one child; ``env`` and ``cwd`` override the manager's for it."""
        if any(c.spec.name == spec.name for c in self.children):
            raise ValueError(f'a process named {spec.name!r} was already started')
        child_env = dict(self.env if env is None else env)
        child = Child(spec, child_env, self.log_dir / f'{spec.name}.log',
                      self.cwd if cwd is None else cwd)
        self.children.append(child)
        _LOG.info('started %s: pid %d: %s', spec.label, child.pid, ' '.join(spec.argv))
        return child

    def by_name(self, name: str) -> Child:
        """The child started from the spec called ``name``."""
        for child in self.children:
            if child.spec.name == name:
                return child
        raise KeyError(name)

    @property
    def pids(self) -> list[int]:
        """PIDs of every child started (alive or not)."""
        return [c.pid for c in self.children]

    def alive(self) -> list[Child]:
        """Children that have not ended."""
        return [c for c in self.children if c.poll() is None]

    def poll(self) -> list[ChildExit]:
        """Return the children that ended since the last call (each reported once)."""
        out = []
        for child in self.children:
            code = child.poll()
            if code is None or child.pid in self._reported:
                continue
            self._reported.add(child.pid)
            out.append(ChildExit(child.spec, child.pid, code, child.stopping,
                                 child.log_tail()))
        return out

    def stop(self, timeout: float = 5.0, first_signal: int = signal.SIGINT,
             drain: float = 0.2, freeze: float = 0.0,
             settled: Callable[[], bool] | None = None,
             settle_timeout: float = 0.0) -> list[ChildExit]:
        """Stop every child by ``stop_order``, all within ``timeout`` seconds.

        Each order group gets ``first_signal`` and a share of the remaining budget (the last
        group gets all of it), then SIGKILL of its process groups. Between groups the manager
        waits ``drain`` seconds, so that a recorder has taken the last messages off the wire.

        ``freeze`` > 0 first SIGSTOPs every child but the last order group for that long (at
        most a fifth of the budget): the producers stop publishing at once, and a lagging
        recorder can take what was already sent before its publishers exit (a publisher that
        exits takes its undelivered samples with it).

        ``settled`` (with ``freeze``): the freeze lasts until it returns True (checked every
        10 ms after the first ``min(freeze, 0.1)`` s), at most ``settle_timeout`` s, e.g. until
        the recorder reports the last state; that wait is not part of ``timeout``.

        Returns
        -------
        list of ChildExit
            The children that ended during the stop (not reported by :meth:`poll` before).
        """
        end = time.monotonic() + max(timeout - 0.25, 0.1)
        orders = sorted({c.spec.stop_order for c in self.children})
        frozen: list[Child] = []
        if freeze > 0 and len(orders) > 1:
            frozen = [c for c in self.children if c.spec.stop_order != orders[-1] and c.alive]
            for child in frozen:
                child.stopping = True
                child.signal(signal.SIGSTOP)
            if frozen and settled is None:
                time.sleep(min(freeze, timeout / 5))
            elif frozen and settled is not None:
                t_min = time.monotonic() + min(freeze, 0.1)
                t_max = time.monotonic() + max(settle_timeout, min(freeze, timeout / 5))
                while time.monotonic() < t_max and (time.monotonic() < t_min or not settled()):
                    time.sleep(0.01)
                end = time.monotonic() + max(timeout - 0.25, 0.1)
        for i, order in enumerate(orders):
            group = [c for c in self.children if c.spec.stop_order == order and c.alive]
            if not group:
                continue
            if i > 0 and drain > 0 and end - time.monotonic() > 4 * drain:
                time.sleep(drain)
            for child in group:
                child.stopping = True
                child.signal(first_signal)
                if child in frozen:
                    child.signal(signal.SIGCONT)   # the pending signal is handled now
            remaining = end - time.monotonic()
            share = remaining if i == len(orders) - 1 else remaining / 2
            deadline = time.monotonic() + max(share, 0.05)
            while time.monotonic() < deadline and any(c.alive for c in group):
                time.sleep(0.01)
            for child in group:
                if child.alive:
                    _LOG.warning('%s did not stop within %.1f s: SIGKILL', child.spec.label,
                                 max(share, 0.05))
                    child.kill()
                    child.wait(1.0)
        for child in self.children:
            child.stopping = True
        return self.poll()

    def __enter__(self) -> ProcessManager:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()
