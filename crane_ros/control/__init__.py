"""Controllers: the interface a control law implements, the registry that finds laws by name.

What lives here (no rclpy, no ROS messages):

* :mod:`crane_ros.control.interface`: what a controller may know and get each step
  (:class:`CraneModel`, :class:`Reference`) and what it implements (:class:`ControlLaw`, with
  the optional hooks :class:`Resettable`, :class:`Restartable`, :class:`TargetAware`,
  :class:`ReportsDiagnostics`, :class:`ModelAware`, and for the built-in laws
  :class:`Adaptive` and :class:`SlidingSurfaces`);
* :mod:`crane_ros.control.registry`: a controller spec (a registered name, ``package.module:Class``
  or ``path/file.py:Class``) resolved to its class, its parameters checked against the class's
  signature; installed packages register names in the entry-point group
  ``crane_ros.controllers``, the built-ins too;
* :mod:`crane_ros.control.builtin`: the built-in laws (``bhsmc``, ``afbhsmc``, ``lqr``) behind
  the same interface;
* :mod:`crane_ros.control.runner`: :class:`LawRunner`, which calls any law the same way
  (hooks, output checks, saturation, faults naming the law, CPU time per step).
* the built-in laws' mathematics: :mod:`~crane_ros.control.bhsmc` (BHSMC / AFBHSMC),
  :mod:`~crane_ros.control.bhsmc_gains`, :mod:`~crane_ros.control.law_terms` (scalar model
  terms and solves), :mod:`~crane_ros.control.lqr`, :mod:`~crane_ros.control.fuzzy` (the
  fuzzy tuner's system);
* the references: :mod:`~crane_ros.control.trajectory` (profiles, setpoint queue),
  :mod:`~crane_ros.control.flat_reference` (the swing-aware payload plan) and its
  :mod:`~crane_ros.control.smooth_move`;
* :mod:`crane_ros.control.pipeline`: :class:`~crane_ros.control.pipeline.Controller`,
  setpoints -> reference -> law -> limits, once per state;
* :mod:`crane_ros.control.closed_loop`: the closed loop's step (state join, lambda1
  arbitration, the tuner's join, :class:`~crane_ros.control.closed_loop.ClosedLoop`);
* :mod:`crane_ros.control.simulate`: the pure closed-loop simulation on it (tests, gain
  design, sweeps, benchmarks).

It imports :mod:`crane_ros.plant`, :mod:`crane_ros.contract` and :mod:`crane_ros.parameters`;
the nodes, the launcher, the sweep and the analysis import it, never the reverse.
``docs/controllers.md`` is the user's guide.
"""

from __future__ import annotations

from crane_ros.control.interface import (
    Adaptive,
    ControlLaw,
    ControllerFault,
    CraneModel,
    ModelAware,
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
    'ModelAware',
    'Reference',
    'ReportsDiagnostics',
    'Resettable',
    'Restartable',
    'SlidingSurfaces',
    'SwingReference',
    'TargetAware',
]
