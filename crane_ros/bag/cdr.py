"""CDR builders of the contract message types for synthetic bags (tests, benchmarks).

A view of :mod:`crane_ros.cdr`, the one codec of the project (the hot path of the nodes and
the bag reader use the same module); the builders here pad to 4 bytes as DDS delivers
serialized payloads.
"""

from __future__ import annotations

from crane_ros.cdr import (
    clock,
    float64_multi_array,
    joint_state,
    pad4,
    point_stamped,
    stamp_from_cdr,
    string,
    vector3_stamped,
)

__all__ = [
    'clock',
    'float64_multi_array',
    'joint_state',
    'pad4',
    'point_stamped',
    'stamp_from_cdr',
    'string',
    'vector3_stamped',
]
