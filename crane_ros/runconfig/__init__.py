"""The run configuration: one typed set of node parameters per run (no rclpy).

What lives here: the scenario file parsed and checked (:mod:`~crane_ros.runconfig.scenario`),
the typed :class:`RunConfig` built from it and ``config/*.yaml``
(:mod:`~crane_ros.runconfig.typed`), the key path of a refusal
(:mod:`~crane_ros.runconfig.errors`), the shipped files found
(:mod:`~crane_ros.runconfig.paths`) and input files read within a size limit
(:mod:`~crane_ros.runconfig.input_files`). It may import every package below the nodes
(``contract``, ``parameters``, ``plant``, ``control``, ``bag``, ``metrics``, ``live``,
``analysis``: their parameter dataclasses); the launcher, the sweep and the CLI import it.

A run's configuration is the node parameter dataclasses themselves (:class:`RunConfig`:
model, plant, controller, gains, LQR, tuner, disturbance with its pulses, recorder, scene),
built once from YAML (:func:`crane_ros.runconfig.scenario.load_scenario`), with refusals that name
the
file and the key (:class:`ScenarioError`); the launcher only writes them out
(:func:`ros_parameters`).

Why frozen dataclasses and not pydantic models: the node parameters already are frozen
dataclasses validated in ``__post_init__`` with :mod:`crane_ros.parameters.fields` (errors that
name the
parameter), and the nodes declare their ROS parameters from them (``declare_dataclass``).
Pydantic would give path-aware errors, but as a second schema beside the dataclasses (two
rules again) or a rewrite of every parameter class and of ``declare_dataclass``, plus a new
dependency. What pydantic would add is the key path; :func:`errors.wrap` and
:func:`typed.origin` (about 60 lines) add it to the dataclasses' own messages.
"""

from __future__ import annotations

from crane_ros.runconfig.errors import ScenarioError
from crane_ros.runconfig.typed import (
    build,
    load_param_files,
    NODE_CLASSES,
    NODE_NAMES,
    origin,
    ros_parameters,
    RunConfig,
    shipped_param_files,
    shipped_parameters,
    workspace_from_parameters,
)

__all__ = ['NODE_CLASSES', 'NODE_NAMES', 'RunConfig', 'ScenarioError', 'build',
           'load_param_files', 'origin', 'ros_parameters', 'shipped_param_files',
           'shipped_parameters', 'workspace_from_parameters']
