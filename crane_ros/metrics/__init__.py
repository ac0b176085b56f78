"""Performance metrics of crane runs, computed on arrays (pure: no rclpy, no file access).

Step-response metrics per actuated axis and per setpoint change (rise time, overshoot, settling
time from the change and from the end of the reference ramp, steady-state error against the
final target), swing (per axis and as the spatial cable angle) and axial-oscillation measures,
input effort and chattering (total variation), Manhattan norms of the sliding surfaces, the
deviation a disturbance causes between two runs, and late / missed command counts from the
log times (real time; in lock-step only the recorder's receive lag, named so).
:func:`run_metrics` gathers them all from a :class:`crane_ros.bag.arrays.BagData`; the targets
come from the bag (``/crane/target``, else ``/crane/setpoint``).

One module per concern: :mod:`~crane_ros.metrics.step` (step response),
:mod:`~crane_ros.metrics.signals` (peak, RMS, total variation, surface norms, swing angle,
deviation), :mod:`~crane_ros.metrics.timing` (late / missed commands, lost states),
:mod:`~crane_ros.metrics.targets` (targets from the bag), :mod:`~crane_ros.metrics.moves`
(moves: the targets accepted at one stamp, settling and overshoot of each from its
acceptance; the fault's time), :mod:`~crane_ros.metrics.run`
(:func:`run_metrics`, :func:`metric_table`); this package exports their public names. It
imports only :mod:`crane_ros.contract` and :mod:`crane_ros.parameters`.
"""

from crane_ros.metrics.moves import fault_time, move_metrics, MoveMetrics, moves
from crane_ros.metrics.run import metric_table, run_deviation, run_metrics, RunMetrics
from crane_ros.metrics.signals import (
    abs_stats,
    actuator_energy,
    deviation,
    manhattan_norms,
    saturation_time,
    spatial_swing,
    SURFACES,
    surfaces_array,
    total_variation,
)
from crane_ros.metrics.step import (
    MetricsConfig,
    overshoot,
    rise_time,
    settling_time,
    steady_state_error,
    step_metrics,
    StepMetrics,
)
from crane_ros.metrics.targets import target_changes, targets_from_setpoints
from crane_ros.metrics.timing import command_timing, CommandTiming, missing_samples

__all__ = [
    'SURFACES',
    'CommandTiming',
    'MetricsConfig',
    'MoveMetrics',
    'RunMetrics',
    'StepMetrics',
    'abs_stats',
    'actuator_energy',
    'command_timing',
    'deviation',
    'fault_time',
    'manhattan_norms',
    'metric_table',
    'missing_samples',
    'move_metrics',
    'moves',
    'overshoot',
    'rise_time',
    'run_deviation',
    'run_metrics',
    'saturation_time',
    'settling_time',
    'spatial_swing',
    'steady_state_error',
    'step_metrics',
    'surfaces_array',
    'target_changes',
    'targets_from_setpoints',
    'total_variation',
]
