"""The cable floor: a start just above the shortest cable lowers the load before it swings.

A soft constraint of the reference (pure, no rclpy). In the model the load hangs from the
drum's tangent point, ``r`` from the drum's axis, so a swing ``thx`` shortens the cable by
``r thx`` at a constant load height (``l = delta + dd + r (thx + psi)``): the trolley's first
acceleration takes up to ``r sin(swing_limit)`` (3.1 cm with the defaults) out of the cable
while the load, hanging on a spring of about 10 rad/s, cannot be lowered faster. Measured on
a plant with payload -30 % and stiffness +30 % started 0.4 mm above the 0.1 m minimum (the
standard battery's ``short_cable_start``), every law reached the minimum
(``cable_too_short``) within 50 ms; a drum torque barrier on the cable length (stiffness
30-120 rad/s, with or without the measured stretch) moved the drum but not the load and
faulted too (45-670 ms).

So, from a start whose cable is shorter than the workspace's shortest (``min_cable_length +
cable_margin`` by the controller's model), the trolley and bridge targets of the first
move wait until the measured cable has been paid out by :attr:`CableFloor.clearance`
(``r sin(swing_limit)`` plus :data:`CLEARANCE_MARGIN`), or is within the clearance of the
workspace's shortest cable (which every drum target passes); the drum moves first (to its target,
or by twice the clearance when the move names no drum target). The clearance is measured
from the start's own cable length (changes of ``delta``, ``thx``, ``psi`` are measured
exactly), so it holds whatever the plant's real static stretch (payload mass and stiffness
unknown to the controller). The room counts the payload estimate and, once the stretch
has moved (a start with a stretched cable, such as the paper's), the stiffness estimate
(:class:`crane_ros.control.payload_estimator.PayloadEstimator`), then with a margin of
:data:`ESTIMATED_STIFFNESS_MARGIN` only.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import math

from crane_ros.plant.model import CraneParams

__all__ = ['CLEARANCE_SHARE', 'ESTIMATED_STIFFNESS_MARGIN', 'STIFFNESS_MARGIN', 'CableFloor']

#: Share of the swing's take-up ``r sin(swing_limit)`` the cable's room must have before
#: the trolley and bridge start [-].
CLEARANCE_SHARE = 0.55
#: Default share by which the plant's cable may be stiffer than modelled [-].
STIFFNESS_MARGIN = 0.3
#: The same share once the stiffness has been estimated from the stretch's dynamics [-].
ESTIMATED_STIFFNESS_MARGIN = 0.02


def _cable(x: Sequence[float], crane: CraneParams) -> float:
    """The model's cable length of state ``x`` [m]."""
    return float(x[5]) + crane.dd + crane.r * (float(x[3]) + float(x[2]))


class CableFloor:
    """Holds the trolley and bridge targets of a start too close to the shortest cable.

    Parameters
    ----------
    crane
        The controller's nominal model.
    swing_limit
        The reference's planned swing bound [rad].
    cable_margin
        The workspace's margin above ``min_cable_length`` [m]: a start with a longer
        cable (by the model) is never held.
    stiffness_margin
        Share by which the plant's cable may be stiffer than modelled [-]: its static
        stretch, so its cable, shorter by ``dd stiffness_margin / (1 + stiffness_margin)``.
    """

    def __init__(self, crane: CraneParams, swing_limit: float, cable_margin: float,
                 stiffness_margin: float = STIFFNESS_MARGIN):
        self.clearance = crane.r * math.sin(swing_limit) * CLEARANCE_SHARE
        self.shortest = crane.min_cable_length + cable_margin
        self.stiffness_margin = float(stiffness_margin)
        self._deferred: dict[int, float] = {}
        self._start_cable = math.nan
        self._r = crane.r
        self.active = False

    def room(self, x: Sequence[float], crane: CraneParams,
             stiffness_margin: float | None = None) -> float:
        """The cable of ``x`` above the minimum [m] by ``crane`` (the controller's current
        model), less the static stretch a cable ``stiffness_margin`` (default: the
        configured one) stiffer would not have."""
        margin = self.stiffness_margin if stiffness_margin is None else stiffness_margin
        short = crane.dd * margin / (1.0 + margin)
        return _cable(x, crane) - short - crane.min_cable_length

    def start(self, x: Sequence[float], crane: CraneParams) -> None:
        """At the first state: whether this start may need the drum to move first."""
        self._start_cable = _cable(x, crane)
        self.active = self._start_cable < self.shortest
        self._deferred = {}

    def split(self, targets: Mapping[int, float]) -> dict[int, float]:
        """The targets that apply now; the trolley and bridge ones wait while :attr:`active`.

        A move with no drum target then gets one that pays out twice the clearance (the
        drum moves first).
        """
        if not self.active:
            return dict(targets)
        now = {k: v for k, v in targets.items() if k == 2}
        self._deferred.update({k: v for k, v in targets.items() if k != 2})
        if self._deferred and 2 not in now:
            now[2] = math.nan       # filled in by the pipeline: psi_start + 2 clearance / r
        return now

    def payout_target(self, psi: float) -> float:
        """The drum target of a held move that names none, from the drum angle ``psi``."""
        return psi + 2.0 * self.clearance / self._r

    def released(self, x: Sequence[float], crane: CraneParams,
                 stiffness_margin: float | None = None) -> dict[int, float]:
        """The waiting targets once the room exceeds the clearance (else {}); ``crane``:
        the controller's current model (with the payload estimate, and the stiffness
        estimate with its own ``stiffness_margin`` once there is one)."""
        if not self.active or self.room(x, crane, stiffness_margin) < self.clearance:
            return {}
        self.active = False
        out, self._deferred = self._deferred, {}
        return out
