"""The fault strings on ``/crane/fault`` (``"<node>: <code>: <text>"``): parsing, which are
recoverable, and which are refused setpoints rather than faults (no rclpy).

One definition for every report: the launcher's fault policy (:mod:`crane_ros.launcher`),
``crane-sil setpoint`` and the metrics of a bag (:mod:`crane_ros.metrics.run`) all classify a
fault here. A refused setpoint (:data:`SETPOINT_REJECTED`) is the controller's answer to an
operator, not a fault of the graph: it is counted and printed as a refusal, never as a fault.
"""

from __future__ import annotations

from dataclasses import dataclass
import re

__all__ = ['RECOVERABLE', 'SETPOINT_REJECTED', 'Fault', 'is_refusal', 'parse_fault',
           'rejected_stamp']

_REJECTED_STAMP = re.compile(r'\(stamp (-?\d+) ns\)\s*$')


def rejected_stamp(text: str) -> int | None:
    """The stamp a ``setpoint_rejected`` fault names (``'... (stamp N ns)'``), or None."""
    m = _REJECTED_STAMP.search(text)
    return int(m.group(1)) if m else None


@dataclass(frozen=True)
class Fault:
    """A message from ``/crane/fault``: ``"<node>: <code>: <text>"``."""

    node: str
    code: str
    text: str
    raw: str
    graph_time: float

    def __str__(self) -> str:
        return f'{self.node} reported {self.code}: {self.text}' if self.code else self.raw

    @property
    def recoverable(self) -> bool:
        """True for faults the graph recovers from by itself (see :data:`RECOVERABLE`)."""
        return (self.node, self.code) in RECOVERABLE

    @property
    def rejection(self) -> bool:
        """True for a refused setpoint (:data:`SETPOINT_REJECTED`): an answer, not a failure."""
        return (self.node, self.code) == SETPOINT_REJECTED

    @property
    def setpoint_stamp(self) -> int | None:
        """The stamp of the setpoint a rejection answers (None for other faults)."""
        return rejected_stamp(self.text) if self.rejection else None


#: The controller refused a setpoint (bad names or values, out of the workspace, queue full)
#: and kept its previous target; the text ends with ``(stamp N ns)`` of that setpoint.
SETPOINT_REJECTED = ('crane_controller', 'setpoint_rejected')

#: Faults after which the node returns to normal operation by itself: the plant's command
#: watchdog (safe hold until commands return), the controller's stale-state time-out (cleared
#: when states return) and a rejected setpoint (the previous target is kept; the launcher
#: does not count these against ``max_recoverable``: they answer an operator, they say
#: nothing about the graph's health). Every other fault code, and any unknown one, is fatal.
RECOVERABLE: frozenset[tuple[str, str]] = frozenset({
    ('crane_plant', 'command_timeout'),
    ('crane_controller', 'stale_state'),
    SETPOINT_REJECTED,
    # answers to /crane/reset (crane-sil reset), not faults of the graph
    ('crane_plant', 'reset'), ('crane_plant', 'reset_refused'),
    ('crane_controller', 'reset'), ('crane_controller', 'reset_refused'),
})


def parse_fault(raw: str, graph_time: float = 0.0) -> Fault:
    """Split a fault string; malformed ones keep the whole text with node ``'unknown'``."""
    parts = [p.strip() for p in raw.split(':', 2)]
    if len(parts) == 3 and parts[0] and parts[1]:
        return Fault(parts[0], parts[1], parts[2], raw, graph_time)
    if len(parts) == 2 and parts[0]:
        return Fault(parts[0], '', parts[1], raw, graph_time)
    return Fault('unknown', '', raw, raw, graph_time)


def is_refusal(raw: str) -> bool:
    """True if the fault string ``raw`` is a refused setpoint (not a fault)."""
    return parse_fault(raw).rejection
