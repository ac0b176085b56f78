"""The crane's workspace: where a setpoint may put the actuated joints, free of rclpy.

:func:`check_target` is the one setpoint rule: the scenario loader, the controller node,
``crane-sil setpoint`` and the sweep's case check all ask it whether a target is acceptable
for a configuration's :class:`Workspace` (``ControllerConfig.workspace(crane)``: the
controller's x / y ranges and the model's cable limits); :func:`setpoint_targets` checks a
whole setpoint message with it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
import math

from crane_ros.contract.decode import check_joint_names, Rejected
from crane_ros.contract.names import ACTUATED_JOINTS
from crane_ros.plant.model import cable_length, CraneParams

__all__ = ['Workspace', 'check_target', 'psi_range', 'setpoint_targets']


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
        """The three ranges in :data:`crane_ros.contract.names.ACTUATED_JOINTS` order."""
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
        One of :data:`crane_ros.contract.names.ACTUATED_JOINTS`.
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
    check_joint_names(names, len(positions), 'positions', joints,
                 f'expected a subset of {list(joints)}')
    out: dict[int, float] = {}
    for name, value in zip(names, positions):
        out[list(joints).index(name)] = check_target(name, value, workspace)
    return out
