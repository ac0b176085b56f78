"""Pick a free ROS_DOMAIN_ID for an isolated graph (no rclpy).

A domain counts as free when no other crane-sil run holds its lock file and no DDS
participant on this host has bound one of the domain's first unicast discovery ports (Fast
DDS default ports: ``7400 + 250 * domain + 10 + 2 * participant``). The lock is an ``flock``
held for the run's lifetime, so it disappears with the launcher, however it ends.
"""

from __future__ import annotations

import errno
import fcntl
import os
from pathlib import Path
import random
import socket
import tempfile
from typing import IO

__all__ = ['MAX_DOMAIN_ID', 'PROBED_PARTICIPANTS', 'DomainLock', 'acquire_domain',
           'domain_port_in_use', 'lock_dir']

#: 0-232 are valid on Linux (PLATFORM.md); 1-101 avoid the ephemeral port range.
MAX_DOMAIN_ID = 232
_PREFERRED = range(1, 102)


def lock_dir() -> Path:
    """Directory of the per-domain lock files (per user)."""
    base = os.environ.get('XDG_RUNTIME_DIR') or tempfile.gettempdir()
    path = Path(base) / f'crane_ros-{os.getuid()}' / 'domains'
    path.mkdir(parents=True, exist_ok=True)
    return path


#: Participants whose unicast discovery port is probed (the first ones of a domain).
PROBED_PARTICIPANTS = 8


def domain_port_in_use(domain_id: int) -> bool:
    """True if a participant's unicast discovery port of ``domain_id`` is bound on this host.

    Fast DDS gives participant ``i`` the port ``7400 + 250 * domain + 10 + 2 * i``; the first
    :data:`PROBED_PARTICIPANTS` are probed, so a graph whose first participant has gone is
    still seen.
    """
    base = 7400 + 250 * int(domain_id) + 10
    return any(_bound(base + 2 * i) for i in range(PROBED_PARTICIPANTS))


def _bound(port: int) -> bool:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(('0.0.0.0', port))
    except OSError as exc:
        return exc.errno in (errno.EADDRINUSE, errno.EACCES)
    finally:
        sock.close()
    return False


class DomainLock:
    """A held domain: ``domain_id`` plus the open lock file (``release()`` or ``with``)."""

    def __init__(self, domain_id: int, handle: IO[str] | None):
        self.domain_id = domain_id
        self._handle = handle

    @property
    def held(self) -> bool:
        """True if this run holds the domain's lock (no other crane-sil run has it)."""
        return self._handle is not None

    def release(self) -> None:
        """Give the domain back."""
        if self._handle is not None:
            try:
                fcntl.flock(self._handle, fcntl.LOCK_UN)
            finally:
                self._handle.close()
                self._handle = None

    def __enter__(self) -> DomainLock:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def _try_lock(domain_id: int) -> IO[str] | None:
    path = lock_dir() / f'{domain_id}.lock'
    # Returned open: the flock lives as long as the handle (closed by DomainLock.release).
    handle = open(path, 'a+')  # noqa: SIM115
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    handle.seek(0)
    handle.truncate()
    handle.write(f'{os.getpid()}\n')
    handle.flush()
    return handle


def acquire_domain(requested: int | None = None, rng: random.Random | None = None
                   ) -> DomainLock:
    """Hold ``requested`` (locked if possible, never refused: :attr:`DomainLock.held` says
    whether another crane-sil run has it) or a free domain id.

    Raises
    ------
    RuntimeError
        If every domain id is taken.
    ValueError
        If ``requested`` is outside 0..232.
    """
    if requested is not None:
        if not 0 <= int(requested) <= MAX_DOMAIN_ID:
            raise ValueError(f'ROS_DOMAIN_ID must be in 0..{MAX_DOMAIN_ID}, got {requested}')
        return DomainLock(int(requested), _try_lock(int(requested)))
    rng = rng or random.Random()
    first = list(_PREFERRED)
    rest = [d for d in range(1, MAX_DOMAIN_ID + 1) if d not in _PREFERRED]
    rng.shuffle(first)
    rng.shuffle(rest)
    for domain_id in first + rest:
        handle = _try_lock(domain_id)
        if handle is None:
            continue
        if domain_port_in_use(domain_id):
            fcntl.flock(handle, fcntl.LOCK_UN)
            handle.close()
            continue
        return DomainLock(domain_id, handle)
    raise RuntimeError('no free ROS_DOMAIN_ID in 1..232; set ROS_DOMAIN_ID yourself')
