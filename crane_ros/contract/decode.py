"""Decoding and checking incoming messages, free of rclpy: a value, or a reason why not.

Every handler of an incoming message calls one of these before touching its state, so bad
input is rejected with a logged reason (:class:`Rejected`) and the last valid value stays in
force: joint vectors by name, lambda1, stamps, the state halves and commands from CDR (the
usual layout on a fast path). Whether a target lies in the crane's workspace is
:mod:`crane_ros.plant.workspace`.
"""

from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np

from crane_ros.contract.cdr import decode_joint_state, JointStateDecoder

__all__ = [
    'Rejected',
    'check_joint_names',
    'decode_effort',
    'decode_state_half',
    'joint_vector',
    'lambda1_vector',
    'stamp_ns',
]


class Rejected(ValueError):
    """A message was rejected; ``str(exc)`` is the human-readable reason."""


def check_joint_names(names: list[str], n_values: int, values_text: str, known: Sequence[str],
                      known_text: str) -> None:
    """Refuse a length mismatch, duplicate names and names outside ``known``."""
    if n_values != len(names):
        raise Rejected(f'{len(names)} names but {n_values} {values_text}')
    if len(set(names)) != len(names):
        raise Rejected(f'duplicate joint names {names}')
    unknown = [n for n in names if n not in known]
    if unknown:
        raise Rejected(f'unknown joint names {unknown} ({known_text})')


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
    check_joint_names(names, len(values), f'{field} values', expected,
                      f'expected {list(expected)}')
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


def lambda1_vector(values: Sequence[float], lower: Sequence[float],
                   upper: Sequence[float]) -> tuple[float, float, float]:
    """Validate a lambda1 message ``(a, b, c)``: finite, > 0 and inside ``[lower, upper]``.

    Raises
    ------
    Rejected
        Naming the offending entry.
    """
    vals = [float(v) for v in values]
    if len(vals) != 3:
        raise Rejected(f'lambda1 needs 3 values, got {len(vals)}')
    for i, (v, lo, hi) in enumerate(zip(vals, lower, upper)):
        label = 'abc'[i]
        if not math.isfinite(v):
            raise Rejected(f'non-finite lambda1 {label} = {v!r}')
        if v <= 0.0:
            raise Rejected(f'lambda1 {label} = {v!r} must be > 0')
        if not lo <= v <= hi:
            raise Rejected(f'lambda1 {label} = {v!r} outside [{lo:.6g}, {hi:.6g}]')
    return vals[0], vals[1], vals[2]


def stamp_ns(sec: int, nanosec: int) -> int:
    """Validate a header stamp and return it in integer nanoseconds.

    Raises
    ------
    Rejected
        Negative seconds or nanoseconds out of ``[0, 1e9)``.
    """
    if sec < 0 or not 0 <= nanosec < 1_000_000_000:
        raise Rejected(f'invalid stamp {sec}.{nanosec:09d}')
    return int(sec) * 1_000_000_000 + int(nanosec)


def _fast_path(data: bytes, joints: Sequence[str], fast: JointStateDecoder | None,
               fields: tuple[int, ...]) -> tuple[int, tuple[tuple[float, ...], ...]] | None:
    """``fast.decode(data)`` if the bytes have its layout and ``fields`` (0 position, 1
    velocity, 2 effort) are finite, else None (the general path decides)."""
    if fast is None:
        return None
    if fast.joint_names != tuple(joints):   # it would read values in its own order
        raise ValueError(f'fast decoder for {list(fast.joint_names)}, not {list(joints)}')
    hit = fast.decode(data)
    if hit is None or not all(all(map(math.isfinite, hit[1][f])) for f in fields):
        return None
    return hit


def decode_state_half(data: bytes, joints: Sequence[str],
                      fast: JointStateDecoder | None = None
                      ) -> tuple[int, list[float], list[float]]:
    """``(stamp_ns, position, velocity)`` of a state half (joint or swing states), in
    ``joints`` order, or raise.

    ``fast``: the publisher's usual layout (:class:`crane_ros.contract.cdr.JointStateDecoder`, the
    plant's: names in this order); bytes of that layout with finite values are read without
    the general decoder (about 1 us instead of 10). Everything else (another order, lengths,
    non-finite values) goes through :func:`crane_ros.contract.cdr.decode_joint_state` and
    :func:`joint_vector`, whose refusal names the reason.

    Raises
    ------
    Rejected
        Wrong, missing or duplicate names, length mismatch, non-finite values.
    ValueError
        Malformed CDR bytes; ``fast`` for other joints than ``joints``.
    """
    hit = _fast_path(data, joints, fast, (0, 1))
    if hit is not None:
        return hit[0], list(hit[1][0]), list(hit[1][1])
    msg = decode_joint_state(data)
    return (msg.stamp_ns,
            joint_vector(msg.name, msg.position, joints, field='position').tolist(),
            joint_vector(msg.name, msg.velocity, joints, field='velocity').tolist())


def decode_effort(data: bytes, joints: Sequence[str], fast: JointStateDecoder | None = None
                  ) -> tuple[int, np.ndarray]:
    """``(stamp_ns, effort)`` of a command (``sensor_msgs/JointState``), in ``joints`` order;
    ``fast`` (the controller's layout) and the refusals as in :func:`decode_state_half`, for
    the efforts."""
    hit = _fast_path(data, joints, fast, (2,))
    if hit is not None:
        return hit[0], np.array(hit[1][2], dtype=float)
    msg = decode_joint_state(data)
    return msg.stamp_ns, joint_vector(msg.name, msg.effort, joints)
