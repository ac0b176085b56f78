"""The plant simulator's logic, free of rclpy: ZOH command, disturbances, watchdog, faults.

:class:`PlantSim` owns the state and the step counter. The node feeds it commands and
disturbance edges (with their stamps) and calls :meth:`PlantSim.advance` once per 1 ms step;
everything that decides *what* is integrated lives here so it is testable without ROS.

The step itself (input limits, disturbance, RK4, validity checks) runs in the compiled plant
kernel (``crane_ros/plant/_model_kernel_generated.py``, generated from the model's derivation,
loaded by :mod:`crane_ros.plant.model_kernel`); with compiled kernels off or unavailable it runs
the scalar reference path :func:`crane_ros.plant.model.step`, with the same results.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass, field
import logging
import math
from typing import cast

import numpy as np

from crane_ros.parameters.choices import TIME_MODES
from crane_ros.parameters.fields import (
    ParameterError,
    require_decimation,
    require_in,
    require_nonnegative,
    require_positive,
    require_vector,
)
from crane_ros.plant import model
from crane_ros.plant.fault_reset import at_rest
from crane_ros.plant.model import CraneParams, ModelFault
from crane_ros.plant.model_kernel import kernel, kernel_params

__all__ = ['DT', 'DT_NS', 'CatchUp', 'PlantConfig', 'PlantSim', 'RecorderPacer', 'StepResult']

_log = logging.getLogger(__name__)

DT_NS = 1_000_000
"""Fixed integration step of the contract [ns] (1 ms)."""
DT = DT_NS * 1e-9
_N_STATE = model.N_STATE
_empty = np.empty


def _seq(x: np.ndarray) -> Sequence[float]:
    """An array where the model's signatures say ``Sequence[float]`` (they index it)."""
    return cast(Sequence[float], x)


def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclass(frozen=True)
class PlantConfig:
    """Parameters of ``crane_plant`` besides the model (see ``config/crane.yaml``)."""

    mode: str = field(default='realtime', metadata=_doc('realtime | lockstep'))
    substeps: int = field(default=1, metadata=_doc('RK4 sub-steps per 1 ms step'))
    initial_state: tuple[float, float, float, float, float, float] = field(
        default=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
        metadata=_doc('chi0 = x [m], y [m], psi [rad], thx [rad], thy [rad], delta [m]'))
    initial_velocity: tuple[float, float, float, float, float, float] = field(
        default=(0.0, 0.0, 0.0, 0.0, 0.0, 0.0), metadata=_doc('d(chi0)/dt, SI units'))
    effort_limit: tuple[float, float, float] = field(
        default=(10e3, 15e3, 30e3),
        metadata=_doc('actuator saturation: trolley [N], bridge [N], drum [N m]'))
    command_timeout: float = field(
        default=0.02, metadata=_doc('no command for this long (graph time) -> safe hold [s]'))
    command_loss_timeout: float = field(
        default=1.0, metadata=_doc('safe hold for this long (graph time) -> command_lost '
                                   'fault, which ends a run [s]'))
    lockstep_wall_timeout: float = field(
        default=1.0, metadata=_doc('lock-step: wait this long (wall) for a command, then '
                                   'safe hold [s]'))
    min_subscribers: int = field(
        default=0, metadata=_doc('start publishing once /crane/joint_states has this many '
                                 'subscribers'))
    recorder_window: float = field(
        default=0.25, metadata=_doc('lock-step: never run more than this far (graph time) '
                                    "ahead of the recorder's progress; 0: never wait [s]"))
    recorder_wait_timeout: float = field(
        default=10.0, metadata=_doc('lock-step: stop waiting for a recorder whose progress '
                                   'stalls this long (wall) [s]'))
    lockstep_end: float = field(
        default=0.0, metadata=_doc('lock-step: no step after the state at this graph time, '
                                   "so a run ends exactly there and the recorder's tail "
                                   'is complete (the launcher sets the duration); 0: '
                                   'never [s]'))
    payload_decimation: int = field(default=1, metadata=_doc(
        '/crane/payload on every Nth state only (1 = every one) [states]'))

    def __post_init__(self) -> None:
        require_in('mode', self.mode, TIME_MODES)
        if not 1 <= self.substeps <= 100:
            raise ParameterError(f"parameter 'substeps' must be in [1, 100], got {self.substeps}")
        require_vector('initial_state', self.initial_state, 6)
        require_vector('initial_velocity', self.initial_velocity, 6)
        require_vector('effort_limit', self.effort_limit, 3, positive=True)
        require_positive('command_timeout', self.command_timeout)
        require_positive('command_loss_timeout', self.command_loss_timeout)
        require_positive('lockstep_wall_timeout', self.lockstep_wall_timeout)
        require_nonnegative('min_subscribers', self.min_subscribers)
        require_nonnegative('recorder_window', self.recorder_window)
        if 0 < self.recorder_window < 0.01:
            raise ParameterError("parameter 'recorder_window' must be 0 (off) or >= 0.01 s "
                                 f'(the recorder reports every 50 states), got '
                                 f'{self.recorder_window}')
        require_positive('recorder_wait_timeout', self.recorder_wait_timeout)
        require_nonnegative('lockstep_end', self.lockstep_end)
        require_decimation('payload_decimation', self.payload_decimation)


@dataclass(slots=True)      # built once per step: slots make that and the reads cheaper
class StepResult:
    """What one :meth:`PlantSim.advance` did."""

    stamp_ns: int
    applied: np.ndarray          # input applied (after limits, before disturbance), (3,)
    fault: str | None = None  # set when this step raised a new fault
    hold_started: bool = False   # the watchdog switched to safe hold in this step
    hold_ended: bool = False     # commands came back in this step
    command_lost: bool = False   # the safe hold has lasted command_loss_timeout in this step


class PlantSim:
    """Discrete-time plant: state, command hold, disturbance queue, watchdog, fault latch.

    Parameters
    ----------
    params
        Physical parameters.
    cfg
        Plant configuration; ``initial_state`` is checked with :func:`model.check_state`.

    Raises
    ------
    ParameterError
        If the initial state is not a valid model state.
    """

    def __init__(self, params: CraneParams, cfg: PlantConfig):
        self.params = params
        self.cfg = cfg
        x0 = np.concatenate([np.asarray(cfg.initial_state, float),
                             np.asarray(cfg.initial_velocity, float)])
        try:
            model.check_state(_seq(x0), params)
        except ModelFault as exc:
            raise ParameterError(f"parameter 'initial_state' is not a valid state: {exc}") \
                from None
        self.x = x0
        self.k = 0
        self.limit = np.asarray(cfg.effort_limit, float)
        self._command = np.array([0.0, 0.0, model.holding_torque(_seq(x0[:6]), params)])
        self._command_stamp_ns: int | None = None
        self._command_step = 0          # step index at which the last command arrived
        self._dist_times: list[int] = []
        self._dist_values: list[np.ndarray] = []
        self.disturbance = np.zeros(3)
        self.faulted: str | None = None
        self.holding = False
        self._hold_since = 0
        self.late_commands = 0
        self.missed_commands = 0
        self.rejected_commands = 0
        self.late_disturbances = 0
        self._kernel = kernel()
        self._kp = kernel_params(params)

    # ------------------------------------------------------------------ inputs
    @property
    def compiled(self) -> bool:
        """Whether the steps run in the compiled plant kernel (else the reference path)."""
        return self._kernel is not None

    @property
    def stamp_ns(self) -> int:
        """Stamp of the current state (graph time relative to the start, ns)."""
        return self.k * DT_NS

    @property
    def command_stamp_ns(self) -> int | None:
        """Stamp of the state the held command answers (None before the first command)."""
        return self._command_stamp_ns

    def set_command(self, stamp_ns: int, effort: np.ndarray | Sequence[float]) -> None:
        """Hold ``effort`` (validated by the caller) from now on (zero-order hold)."""
        self._command = np.array(effort, dtype=np.float64)    # own contiguous copy
        self._command_stamp_ns = int(stamp_ns)
        self._command_step = self.k

    def add_disturbance(self, stamp_ns: int, effort: np.ndarray) -> bool:
        """Queue a disturbance edge that applies from ``stamp_ns`` on.

        Returns
        -------
        bool
            True if the edge arrived late (its stamp is before the current state's); it is
            then applied from the next step and counted in ``late_disturbances``.
        """
        late = stamp_ns < self.stamp_ns
        if late:
            self.late_disturbances += 1
            stamp_ns = self.stamp_ns
        i = bisect.bisect_right(self._dist_times, stamp_ns)
        self._dist_times.insert(i, stamp_ns)
        self._dist_values.insert(i, np.array(effort, dtype=np.float64))
        return late

    # ------------------------------------------------------------------ stepping
    def _safe_hold_input(self) -> np.ndarray:
        return np.array([0.0, 0.0, model.holding_torque(_seq(self.x[:6]), self.params)])

    def advance(self, *, command_fresh: bool | None = None) -> StepResult:
        """Integrate one 1 ms step from the current state and return what was applied.

        Parameters
        ----------
        command_fresh
            Overrides the watchdog decision (lock-step passes False once its wall time-out
            expired, True when the command answers this state); by default the command is
            stale when none arrived for ``command_timeout`` of graph time.
        """
        k = self.k
        result = StepResult((k + 1) * DT_NS, self._command)
        if self.faulted is not None:
            # Integration stopped: hold the last valid state, keep the clock running.
            self.k += 1
            result.applied = np.zeros(3)
            return result
        if command_fresh is None:
            age_ns = (self.k - self._command_step) * DT_NS
            command_fresh = (self._command_stamp_ns is not None
                             and age_ns <= self.cfg.command_timeout * 1e9)
            if self._command_stamp_ns is None:
                # Before the first command: the drum holds the load (a safe start), no fault.
                command_fresh = not self.holding
        if not command_fresh and not self.holding:
            self.holding = True
            self._hold_since = self.k
            result.hold_started = True
        elif command_fresh and self.holding and self._command_stamp_ns is not None:
            self.holding = False
            result.hold_ended = True
        if (self.holding and self._command_stamp_ns is not None
                and (self.k - self._hold_since) * DT_NS
                == round(self.cfg.command_loss_timeout * 1e9 / DT_NS) * DT_NS):
            result.command_lost = True
        u = self._safe_hold_input() if self.holding else self._command
        # Disturbance edges whose stamp has come.
        times = self._dist_times
        if times:
            t_now = k * DT_NS
            while times and times[0] <= t_now:
                times.pop(0)
                self.disturbance = self._dist_values.pop(0)
        try:
            if self._kernel is not None:
                x_next = self._step_compiled(u, result)
            else:
                x_next = self._step_reference(u, result)
        except ModelFault as exc:
            self.faulted = str(exc)      # '<code>: <message>'
            result.fault = self.faulted
            self.k += 1
            return result
        except (FloatingPointError, ValueError, np.linalg.LinAlgError) as exc:
            self.faulted = f'non_finite: integration failed ({exc})'
            result.fault = self.faulted
            self.k += 1
            return result
        self.x = x_next
        self.k += 1
        return result

    def _step_compiled(self, u: np.ndarray, result: StepResult) -> np.ndarray:
        """The compiled kernel: limits, RK4, checks; a fault code raises check_state's fault."""
        kern = self._kernel
        assert kern is not None
        x_next = _empty(_N_STATE)
        applied = _empty(3)
        code = kern.plant_step(self.x, u, self.disturbance, self.limit, self._kp, DT,
                               self.cfg.substeps, x_next, applied)
        result.applied = applied
        if code:
            model.check_state(_seq(x_next), self.params)     # raises with the message
            raise ModelFault(kern.FAULT_CODES[code], 'compiled kernel check')
        return x_next

    def _step_reference(self, u: np.ndarray, result: StepResult) -> np.ndarray:
        """The reference path (scalar model code), the same maths as the compiled kernel."""
        u = np.clip(u, -self.limit, self.limit)
        result.applied = u
        x_next = model.step(_seq(self.x), _seq(u), DT, self.params,
                            substeps=self.cfg.substeps, f_ext=_seq(self.disturbance))
        model.check_state(_seq(x_next), self.params)
        return x_next

    def payload(self) -> np.ndarray:
        """Payload position (x_c, y_c, z_c) of the current state [m]."""
        return model.payload_position(_seq(self.x[:6]), self.params)

    def clear_fault(self) -> None:
        """Resume after a latched model fault from the held positions at rest (the caller
        checked that the state allows it: :func:`crane_ros.plant.fault_reset.reset_blocker`)."""
        self.x = np.asarray(at_rest(_seq(self.x)), dtype=float)
        self.faulted = None

    def is_finite(self) -> bool:
        """True if every state entry is finite (always, by construction)."""
        return bool(np.all(np.isfinite(self.x))) and math.isfinite(float(self.k))


class RecorderPacer:
    """Lock-step back-pressure: the plant stays within a window of the recorder's progress.

    In lock-step the graph runs as fast as plant and controller allow; a recorder that falls
    behind by more than its publishers' history (1 s of states) loses samples for good. The
    recorder reports the stamp of the latest state it has written; the plant asks
    :meth:`may_step` before it steps and waits (event driven, no polling of the maths) while the
    next state would be more than ``window_ns`` ahead of it.

    Without any report (no recorder in the graph) or with ``window_ns == 0`` it never waits. A
    recorder whose report does not move for ``wait_timeout`` seconds (wall) while the plant
    waits is declared stalled (it died or hangs): the plant stops waiting for it until its
    report moves again, so a broken recorder never stops the simulation.

    Parameters
    ----------
    window_ns
        Largest lead of the next state over the recorded stamp [ns]; 0 disables pacing.
    wait_timeout
        Wall time after which a wait declares the recorder stalled [s].
    """

    def __init__(self, window_ns: int, wait_timeout: float):
        self.window_ns = int(window_ns)
        self.wait_timeout = float(wait_timeout)
        self.recorded_ns: int | None = None
        self.stalled = False
        self.waits = 0                       # number of times the plant had to wait
        self._wait_since: float | None = None

    def update(self, recorded_ns: int) -> bool:
        """Take a progress report; returns True when it ends a stall."""
        if self.recorded_ns is not None and recorded_ns <= self.recorded_ns:
            return False
        self.recorded_ns = int(recorded_ns)
        resumed, self.stalled = self.stalled, False
        self._wait_since = None
        return resumed

    def may_step(self, next_stamp_ns: int, now: float) -> bool:
        """Whether the state stamped ``next_stamp_ns`` may be computed now.

        ``now`` is the caller's monotonic wall time [s]; a refusal starts (or continues) a
        wait that :meth:`stall_check` times out.
        """
        if self.window_ns <= 0 or self.recorded_ns is None or self.stalled \
                or next_stamp_ns - self.recorded_ns <= self.window_ns:
            self._wait_since = None
            return True
        if self._wait_since is None:
            self._wait_since = now
            self.waits += 1
        return False

    def stall_check(self, now: float) -> bool:
        """True (once) when the current wait has lasted ``wait_timeout``: stalled from now on."""
        if self._wait_since is None or now - self._wait_since < self.wait_timeout:
            return False
        self.stalled = True
        self._wait_since = None
        return True


class CatchUp:
    """Whether a real-time plant behind wall time may step on at once with a fresh command.

    A command that answers the latest state lets a plant that is behind take its next step
    at once (a catch-up chain: state, command, state, ...). Within ``window`` steps of wall
    time it may. Further behind, only while the chain gains at least ``min_gain`` steps on
    wall time every ``window`` chain steps and stays within ``cap`` steps: a graph whose step
    costs about 1 ms or more would otherwise chain steps without end, on whichever thread
    delivered the command, and the process's other work (timers: diagnostics, the stop) and
    the tick's resynchronisation would wait for seconds. Refused, the plant resynchronises
    at its next tick.

    Parameters
    ----------
    window
        Steps behind wall time a chain may always catch up, and the length of the windows
        in which a longer chain must gain [steps].
    min_gain
        Steps a chain beyond ``window`` must gain on wall time per window [steps].
    cap
        Never chase a lag beyond this [steps].
    """

    def __init__(self, window: int = 20, min_gain: int = 5, cap: int = 1000):
        if not 0 < min_gain <= window < cap:
            raise ValueError(f'CatchUp needs 0 < min_gain <= window < cap, got {min_gain}, '
                             f'{window}, {cap}')
        self.window, self.min_gain, self.cap = int(window), int(min_gain), int(cap)
        self._ref: int | None = None    # lag at the start of the current window
        self._n = 0                     # chain steps beyond the window so far

    def allow(self, behind: int) -> bool:
        """Whether to step now, ``behind`` steps behind wall time (a fresh command)."""
        if behind <= 0 or behind > self.cap:
            self.reset()
            return False
        if behind <= self.window:
            self.reset()
            return True
        if self._ref is None:
            self._ref, self._n = behind, 0
        self._n += 1
        if self._n % self.window == 0:
            if self._ref - behind < self.min_gain:
                self.reset()
                return False
            self._ref = behind
        return True

    def reset(self) -> None:
        """Forget the current chain (the plant resynchronised, or caught up)."""
        self._ref, self._n = None, 0
