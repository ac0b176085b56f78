"""When a latched fault may be cleared (``/crane/reset``, ``crane-sil reset``), pure.

Two faults latch: the controller's law faults (``diverged``, ``non_finite``, ``singular``:
commanding stopped) and the plant's model faults (``model_invalid`` codes such as
``cable_too_short``: integration stopped, the last valid state held). A reset clears them
only when the state *allows* (:func:`reset_blocker`): every value finite, the model valid
(rope not slack, cable within ``[min_cable_length, max_cable_length]``), and the swing
``max(|thx|, |thy|)`` below ``swing_bound``. The plant then resumes from the held positions
at rest; the controller re-plans from there (bumpless restart: reference from the measured
state, integrals re-initialised).
"""

from __future__ import annotations

from collections.abc import Sequence
import math

from crane_ros.plant.model import check_state, CraneParams, ModelFault

__all__ = ['PLANT_TRANSIENT', 'RESET_SWING_BOUND', 'at_rest', 'latched_plant_fault',
           'reset_blocker']

#: plant fault codes that do not latch (the plant recovers or the launcher decides)
PLANT_TRANSIENT = frozenset({'command_timeout', 'command_lost', 'reset', 'reset_refused'})

#: a reset needs the swing below this [rad] (the controller's own bound is its max_swing)
RESET_SWING_BOUND = 0.5


def at_rest(x: Sequence[float]) -> list[float]:
    """``x`` (12,) with every velocity zero (the held positions of a reset)."""
    return [float(v) for v in x[:6]] + [0.0] * 6


def reset_blocker(x: Sequence[float] | None, crane: CraneParams,
                  swing_bound: float = RESET_SWING_BOUND) -> str | None:
    """Why the state ``x`` (12,) does not allow a reset; None: it does."""
    if x is None or len(x) != 12:
        return 'no state known yet'
    if not all(math.isfinite(v) for v in x):
        return 'the state is not finite'
    try:
        check_state(at_rest(x), crane)
    except ModelFault as exc:
        return f'the state is outside the model: {exc}'
    swing = max(abs(x[3]), abs(x[4]))
    if swing >= swing_bound:
        return f'swing {swing:.3g} rad >= {swing_bound:g} rad'
    return None


def latched_plant_fault(text: str) -> bool:
    """Whether a ``/crane/fault`` text is a latched plant fault (``crane_plant: <code>: ..``
    with a model code, not one of :data:`PLANT_TRANSIENT`)."""
    parts = [p.strip() for p in text.split(':', 2)]
    return len(parts) >= 2 and parts[0] == 'crane_plant' and parts[1] not in PLANT_TRANSIENT
