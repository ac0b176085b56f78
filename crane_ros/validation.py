"""Validation of message contents, free of rclpy: a value, or a reason why not.

Every handler of an incoming message calls one of these before touching its state, so bad
input is rejected with a logged reason and the last valid value stays in force.

:func:`check_target` is the one setpoint rule: the scenario loader, the controller node,
``crane-sil setpoint`` and the sweep's case check all ask it whether a target is acceptable
for a configuration's :class:`Workspace` (``ControllerConfig.workspace(crane)``: the
controller's x / y ranges and the model's cable limits).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from crane_ros.cdr import decode_joint_state, JointStateDecoder
from crane_ros.names import ACTUATED_JOINTS
from crane_ros.plant.model import cable_length, CraneParams

__all__ = [
    'Rejected',
    'Workspace',
    'check_target',
    'decode_effort',
    'decode_state_half',
    'joint_vector',
    'lambda1_vector',
    'psi_range',
    'setpoint_targets',
    'stamp_ns',
]


class Rejected(ValueError):
    """A message was rejected; ``str(exc)`` is the human-readable reason."""


def _check_names(names: list[str], n_values: int, values_text: str, known: Sequence[str],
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
    _check_names(names, len(values), f'{field} values', expected, f'expected {list(expected)}')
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


@dataclass(frozen=True)
class Workspace:
    """Closed position ranges of the actuated joints a setpoint may ask for.

    Attributes
    ----------
    x, y
        Trolley and bridge ranges ``(min, max)`` [m].
    psi
        Drum angle range ``(min, max)`` [rad], usually from :func:`psi_range` (shown in the
        reasons).
    crane, cable_margin
        With a model, a drum target is accepted when its rest cable length, computed as the
        model computes it (:func:`crane_ros.plant.model.cable_length`), lies in
        ``[min_cable_length + margin, max_cable_length - margin]``: a target the rule
        accepts never faults the model at rest (``test_validation``'s hypothesis test).
    """

    x: tuple[float, float]
    y: tuple[float, float]
    psi: tuple[float, float]
    crane: CraneParams | None = None
    cable_margin: float = 0.0

    def ranges(self) -> tuple[tuple[float, float], ...]:
        """The three ranges in :data:`crane_ros.names.ACTUATED_JOINTS` order."""
        return (self.x, self.y, self.psi)


def psi_range(min_cable_length: float, max_cable_length: float, static_stretch: float,
              r: float, margin: float = 0.0) -> tuple[float, float]:
    """Drum angles whose rest cable length ``dd + r psi`` lies in the valid cable range.

    Parameters
    ----------
    min_cable_length, max_cable_length
        Valid cable lengths [m] (the model's validity limits).
    static_stretch
        Resolved static stretch ``dd`` [m].
    r
        Drum radius [m].
    margin
        Cable length kept clear of either limit [m] (room for swing and axial oscillation).
    """
    lo = (min_cable_length + margin - static_stretch) / r
    hi = (max_cable_length - margin - static_stretch) / r
    return (lo, hi)


def check_target(joint: str, value: float, workspace: Workspace, what: str = 'target'
                 ) -> float:
    """The one setpoint rule: ``value`` as a target of the actuated ``joint``, or a reason.

    Parameters
    ----------
    joint
        One of :data:`crane_ros.names.ACTUATED_JOINTS`.
    value
        The target [m or rad].
    workspace
        The configuration's workspace.
    what
        Word for the value in the reason (``'target'``, ``'initial position'``).

    Returns
    -------
    float
        The accepted value.

    Raises
    ------
    Rejected
        Unknown joint, non-finite value or outside the workspace, naming the joint, the value
        and the limit (``target 100.0 for trolley_x outside the workspace [-1, 30] m``).
    """
    if joint not in ACTUATED_JOINTS:
        raise Rejected(f'unknown joint {joint!r} (expected one of {list(ACTUATED_JOINTS)})')
    v = float(value)
    if not math.isfinite(v):
        raise Rejected(f'non-finite {what} {v!r} for {joint}')
    axis = ACTUATED_JOINTS.index(joint)
    lo, hi = workspace.ranges()[axis]
    unit = 'rad' if axis == 2 else 'm'
    crane = workspace.crane
    if axis == 2 and crane is not None:
        length = cable_length((0.0, 0.0, v, 0.0, 0.0, 0.0), crane)
        lmin = crane.min_cable_length + workspace.cable_margin
        lmax = crane.max_cable_length - workspace.cable_margin
        if not lmin <= length <= lmax:
            raise Rejected(f'{what} {v!r} for {joint} outside the workspace [{lo:.4g}, '
                           f'{hi:.4g}] rad (rest cable length {length:.4g} m, allowed '
                           f'[{lmin:.4g}, {lmax:.4g}] m)')
    elif not lo <= v <= hi:
        raise Rejected(f'{what} {v!r} for {joint} outside the workspace [{lo:.6g}, {hi:.6g}] '
                       f'{unit}')
    return v


def setpoint_targets(names: Sequence[str], positions: Sequence[float],
                     joints: Sequence[str], workspace: Workspace) -> dict[int, float]:
    """Validate a setpoint: any non-empty subset of ``joints`` with finite in-range targets.

    Parameters
    ----------
    names, positions
        The message's ``name`` and ``position`` fields.
    joints
        The actuated joint names, in axis order.
    workspace
        Allowed ranges per axis.

    Returns
    -------
    dict
        Axis index -> target position.

    Raises
    ------
    Rejected
        Empty, unknown or duplicate names, length mismatch, non-finite or out-of-range values.
    """
    names = list(names)
    positions = list(positions)
    if not names:
        raise Rejected('setpoint names no joint')
    _check_names(names, len(positions), 'positions', joints,
                 f'expected a subset of {list(joints)}')
    out: dict[int, float] = {}
    for name, value in zip(names, positions):
        out[list(joints).index(name)] = check_target(name, value, workspace)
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

    ``fast``: the publisher's usual layout (:class:`crane_ros.cdr.JointStateDecoder`, the
    plant's: names in this order); bytes of that layout with finite values are read without
    the general decoder (about 1 us instead of 10). Everything else (another order, lengths,
    non-finite values) goes through :func:`crane_ros.cdr.decode_joint_state` and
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
