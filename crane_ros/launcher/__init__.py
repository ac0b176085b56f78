"""The crane-sil launcher: start, drive, watch and stop the node graph of a scenario.

Pure parts (no rclpy): :mod:`.process` (child processes), :mod:`.graph` (layout, command lines,
merged parameters, environment), :mod:`.domain` (free ROS_DOMAIN_ID), :mod:`.progress`,
:mod:`.options` (options, result, exit codes), :mod:`.rundir` (run directory, state file),
:mod:`.supervise` (the loop while a graph runs), :mod:`.report` (what a run reports).
:mod:`.monitor` is the launcher's rclpy node; :mod:`.runner` ties them together. It may
import every package below it (the nodes' local bus and QoS included); the sweep and the CLI
import it, the nodes never do.
"""

from crane_ros.launcher.process import ChildExit, ProcessManager, ProcessSpec

__all__ = ['ChildExit', 'ProcessManager', 'ProcessSpec']
