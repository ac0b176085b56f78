"""Validation of message contents, free of rclpy: a value, or a reason why not.

Every handler of an incoming message calls one of these before touching its state, so bad
input is rejected with a logged reason and the last valid value stays in force.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np

__all__ = ['Rejected', 'joint_vector']


class Rejected(ValueError):
    """A message was rejected; ``str(exc)`` is the human-readable reason."""


def joint_vector(names: Sequence[str], values: Sequence[float], expected: Sequence[str],
                 *, field: str = 'effort', limit: float | Sequence[float] | None = None
                 ) -> np.ndarray:
    """Return ``values`` reordered to ``expected`` joint order, or raise :class:`Rejected`.

    Parameters
    ----------
    names
        Joint names of the message.
    values
        The message field (e.g. ``effort``), one value per name.
    expected
        All joint names that must be present exactly once (any order).
    field
        Field name used in the reason.
    limit
        Optional magnitude bound per joint (scalar or one per expected joint).

    Raises
    ------
    Rejected
        Wrong or missing names, duplicates, length mismatch, non-finite or out-of-range
        values.
    """
    names = list(names)
    values = list(values)
    if len(values) != len(names):
        raise Rejected(f'{len(names)} names but {len(values)} {field} values')
    if len(set(names)) != len(names):
        raise Rejected(f'duplicate joint names {names}')
    unknown = [n for n in names if n not in expected]
    if unknown:
        raise Rejected(f'unknown joint names {unknown} (expected {list(expected)})')
    missing = [n for n in expected if n not in names]
    if missing:
        raise Rejected(f'missing joints {missing}')
    out = np.empty(len(expected))
    for i, name in enumerate(expected):
        v = float(values[names.index(name)])
        if not math.isfinite(v):
            raise Rejected(f'non-finite {field} {v!r} for {name}')
        out[i] = v
    if limit is not None:
        lim = np.broadcast_to(np.asarray(limit, float), out.shape)
        bad = np.abs(out) > lim
        if bad.any():
            i = int(np.argmax(bad))
            raise Rejected(f'{field} {out[i]!r} for {expected[i]} beyond {lim[i]!r}')
    return out
