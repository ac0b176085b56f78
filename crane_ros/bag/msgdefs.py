"""Full ``ros2msg`` message definitions and type hashes from the installed interface files.

rosbag2's MCAP storage stores, per schema, the text of the root ``.msg`` file followed by every
(transitive) dependency, each introduced by a line of 80 ``=`` and a ``MSG: pkg/Type`` header
(the package-relative spelling without ``/msg/``; Foxglove's parser rejects ``pkg/msg/Type``
there). This module rebuilds that text from ``<prefix>/share/<pkg>/msg/<Type>.msg`` without
rclpy, and reads the RIHS01 type hash from the ``.json`` file next to it.
"""

from __future__ import annotations

import functools
import json
import logging
import os
from pathlib import Path
import re
import sys

__all__ = [
    'DELIMITER',
    'MessageDefinitionError',
    'dependencies',
    'find_interface_file',
    'message_definition',
    'normalize_type',
    'share_dirs',
    'type_hash',
]

_LOG = logging.getLogger(__name__)

#: Separator line between the definitions of a schema, as rosbag2 writes it.
DELIMITER = '=' * 80

_PRIMITIVES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring', 'time', 'duration',
})

_FIELD_RE = re.compile(r'^\s*([A-Za-z_][\w/]*)(?:<=\d+)?(?:\[[^\]]*\])?\s+\w')


class MessageDefinitionError(LookupError):
    """An interface file was not found or could not be read."""


def normalize_type(msgtype: str) -> tuple[str, str]:
    """Split ``pkg/msg/Type`` or ``pkg/Type`` into ``(pkg, Type)``.

    Raises
    ------
    MessageDefinitionError
        If the name is not of either form.
    """
    parts = msgtype.strip().split('/')
    if len(parts) == 3 and parts[1] == 'msg':
        return parts[0], parts[2]
    if len(parts) == 2:
        return parts[0], parts[1]
    raise MessageDefinitionError(f'not a message type name: {msgtype!r}')


def share_dirs() -> list[Path]:
    """Return the ``share`` directories searched: ``AMENT_PREFIX_PATH``, then sys.prefix."""
    dirs: list[Path] = []
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share')
    dirs.append(Path(sys.prefix) / 'share')
    seen: list[Path] = []
    for d in dirs:
        if d not in seen:
            seen.append(d)
    return seen


def find_interface_file(msgtype: str, suffix: str = '.msg') -> Path:
    """Locate ``<share>/<pkg>/msg/<Type><suffix>``.

    Raises
    ------
    MessageDefinitionError
        If no share directory has it.
    """
    pkg, name = normalize_type(msgtype)
    for share in share_dirs():
        cand = share / pkg / 'msg' / f'{name}{suffix}'
        if cand.is_file():
            return cand
    raise MessageDefinitionError(
        f'no {suffix} file for {pkg}/msg/{name} in ' + ', '.join(str(d) for d in share_dirs()))


@functools.cache
def _read_msg(pkg: str, name: str) -> str:
    path = find_interface_file(f'{pkg}/{name}', '.msg')
    try:
        return path.read_text(encoding='utf-8')
    except OSError as exc:
        raise MessageDefinitionError(f'cannot read {path}: {exc}') from None


def dependencies(text: str, package: str) -> list[str]:
    """Return the non-primitive field types of a ``.msg`` text as sorted ``pkg/Type`` names.

    Parameters
    ----------
    text
        The ``.msg`` file content.
    package
        Package of that file (context for unqualified names).
    """
    deps: set[str] = set()
    for line in text.splitlines():
        line = line.split('#', 1)[0]
        m = _FIELD_RE.match(line)
        if not m:
            continue
        base = m.group(1)
        if base in _PRIMITIVES:
            continue
        if '/' in base:
            pkg, name = normalize_type(base)
        elif base == 'Header':
            pkg, name = 'std_msgs', 'Header'
        else:
            pkg, name = package, base
        deps.add(f'{pkg}/{name}')
    return sorted(deps)


@functools.cache
def message_definition(msgtype: str) -> str:
    """Return the full ``ros2msg`` definition of ``msgtype`` the way rosbag2 writes it.

    The root text is followed, depth first in sorted order, by each dependency not seen yet:
    ``'\\n' + DELIMITER + '\\nMSG: pkg/Type\\n' + text``.

    Raises
    ------
    MessageDefinitionError
        If an interface file is missing.
    """
    pkg, name = normalize_type(msgtype)
    seen: set[str] = set()

    def append(p: str, n: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f'dependency depth exceeded at {p}/{n}')
        text = _read_msg(p, n)
        out = text
        for dep in dependencies(text, p):
            if dep in seen:
                continue
            seen.add(dep)
            dp, dn = dep.split('/')
            out += '\n' + DELIMITER + '\nMSG: ' + dep + '\n' + append(dp, dn, depth - 1)
        return out

    return append(pkg, name, 50)


@functools.cache
def type_hash(msgtype: str) -> str:
    """Return the RIHS01 type hash of ``msgtype`` from its ``.json`` file, or '' if unknown."""
    pkg, name = normalize_type(msgtype)
    full = f'{pkg}/msg/{name}'
    try:
        path = find_interface_file(full, '.json')
        data = json.loads(path.read_text(encoding='utf-8'))
    except (MessageDefinitionError, OSError, ValueError) as exc:
        _LOG.debug('no type hash for %s: %s', full, exc)
        return ''
    for entry in data.get('type_hashes', []):
        if entry.get('type_name') == full:
            return str(entry.get('hash_string', ''))
    return ''
