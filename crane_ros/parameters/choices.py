"""The enumerated values of the run configuration, in one place (no rclpy).

Every module and every command-line ``choices=`` takes these tuples from here; no module
keeps its own copy. ``TIME_MODES`` are the graph's time modes, ``TRAJECTORIES`` the
controller's reference shapes (two different things, two different names).
"""

from __future__ import annotations

__all__ = ['AFBHSMC_VARIANTS', 'CONTROLLER_TYPES', 'GAIN_SET_NAMES', 'TIME_MODES',
           'TRAJECTORIES']

#: Time modes of a run (docs/contract.md section 7): wall-clock 1 kHz, or stepped by the
#: controller.
TIME_MODES: tuple[str, str] = ('realtime', 'lockstep')
#: Control laws of ``crane_controller``.
CONTROLLER_TYPES: tuple[str, str, str] = ('bhsmc', 'afbhsmc', 'lqr')
#: Shipped BHSMC gain sets (``config/gains_<name>.yaml``,
#: :data:`crane_ros.control.bhsmc.GAIN_SETS`).
GAIN_SET_NAMES: tuple[str, str] = ('tuned', 'paper')
#: Reference shapes of the controller's trajectory generator (``step``: the paper's raw step).
TRAJECTORIES: tuple[str, str, str, str] = ('flat', 'scurve', 'trapezoid', 'step')
#: What the tuner's lambda1 changes in the AFBHSMC law.
AFBHSMC_VARIANTS: tuple[str, str] = ('slope', 'paper')
