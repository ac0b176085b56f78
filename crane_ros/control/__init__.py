"""Controllers: the interface a control law implements, the registry that finds laws by name.

What lives here (no rclpy, no ROS messages):

* :mod:`crane_ros.control.interface`: what a controller may know and get each step
  (:class:`CraneModel`, :class:`Reference`) and what it implements (:class:`ControlLaw`, with
  the optional hooks :class:`Resettable`, :class:`Restartable`, :class:`TargetAware`,
  :class:`ReportsDiagnostics`, and for the built-in laws :class:`Adaptive` and
  :class:`SlidingSurfaces`);
* :mod:`crane_ros.control.registry`: a controller spec (a registered name, ``package.module:Class``
  or ``path/file.py:Class``) resolved to its class, its parameters checked against the class's
  signature; installed packages register names in the entry-point group
  ``crane_ros.controllers``, the built-ins too;
* :mod:`crane_ros.control.builtin`: the built-in laws (``bhsmc``, ``afbhsmc``, ``lqr``) behind
  the same interface;
* :mod:`crane_ros.control.runner`: :class:`LawRunner`, which calls any law the same way
  (hooks, output checks, saturation, faults naming the law, CPU time per step).

It may import the pure core (model, laws, parameters); the nodes, the launcher and the
analysis import it, never the reverse. ``docs/controllers.md`` is the user's guide.
"""

from __future__ import annotations

from crane_ros.control.interface import (
    Adaptive,
    ControlLaw,
    ControllerFault,
    CraneModel,
    Reference,
    ReportsDiagnostics,
    Resettable,
    Restartable,
    SlidingSurfaces,
    SwingReference,
    TargetAware,
)

__all__ = [
    'Adaptive',
    'ControlLaw',
    'ControllerFault',
    'CraneModel',
    'Reference',
    'ReportsDiagnostics',
    'Resettable',
    'Restartable',
    'SlidingSurfaces',
    'SwingReference',
    'TargetAware',
]
