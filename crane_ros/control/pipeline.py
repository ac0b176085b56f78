"""The controller pipeline, free of rclpy: setpoint queue -> reference -> control law -> limits.

:class:`Controller` is what ``crane_controller`` runs once per state and what the pure
closed-loop simulation (:mod:`crane_ros.control.simulate`) runs at 1 kHz, so both behave
identically. Parameters are :class:`ControllerConfig` (node-level),
:class:`crane_ros.control.bhsmc.BhsmcGains` and :class:`crane_ros.control.lqr.LqrParams`; the
model parameters are the shared :class:`crane_ros.plant.model.CraneParams`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass, field
from functools import cached_property
import logging
import math
from typing import Any

import numpy as np

from crane_ros.contract.decode import Rejected
from crane_ros.contract.names import ACTUATED_JOINTS
from crane_ros.control import registry
from crane_ros.control.bhsmc import BhsmcGains
from crane_ros.control.cable_floor import CableFloor, ESTIMATED_STIFFNESS_MARGIN
from crane_ros.control.interface import (
    ControllerFault,
    CraneModel,
    Reference,
)
from crane_ros.control.law_terms import LawOutput
from crane_ros.control.lqr import LqrParams
from crane_ros.control.payload_estimator import PayloadEstimator
from crane_ros.control.reference_build import make_reference, make_swing
from crane_ros.control.registry import parse_law_params
from crane_ros.control.runner import LawRunner
from crane_ros.control.trajectory import (
    AxisLimits,
    FlatLimits,
    FlatReferenceGenerator,
    ReferenceGenerator,
    SetpointQueue,
)
from crane_ros.parameters.choices import AFBHSMC_VARIANTS, GAIN_SET_NAMES, TRAJECTORIES
from crane_ros.parameters.fields import (
    ParameterError,
    require_decimation,
    require_in,
    require_nonnegative,
    require_positive,
    require_range,
    require_vector,
)
from crane_ros.plant.model import CraneParams, payload_jacobian
from crane_ros.plant.simulator import DT_NS  # the stamps of consecutive states differ by it
from crane_ros.plant.workspace import check_target, psi_range, Workspace

__all__ = [
    'PROVIDED',
    'Controller',
    'ControllerConfig',
    'ControllerFault',
    'StepOutput',
]

#: The node parameters the pipeline offers a law by name (a law's constructor that names one
#: gets the configured value; the built-in laws take theirs this way).
PROVIDED = ('gains', 'lqr', 'observer_time_constant', 'variant', 'divergence_factor',
            'max_swing')

_log = logging.getLogger(__name__)

def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclass(frozen=True)
class ControllerConfig:
    """Parameters of ``crane_controller`` besides gains and model (``config/controller.yaml``)."""

    controller_type: str = field(default='bhsmc', metadata=_doc(
        'the control law: a registered name (bhsmc | afbhsmc | lqr | an installed '
        "plugin's), package.module:Class or path/file.py:Class; external = a controller "
        'outside the graph (this node then generates references only)'))
    controller_params: str = field(default='', metadata=_doc(
        "the law's constructor parameters as a YAML/JSON mapping, e.g. '{kp: 2.0}'"))
    gain_set: str = field(default='tuned', metadata=_doc(
        'tuned | paper: defaults of the BHSMC gain parameters'))
    trajectory: str = field(default='flat', metadata=_doc(
        'flat | scurve | trapezoid | step (flat: swing-aware payload plan, references by '
        'differential flatness)'))
    swing_limit: float = field(default=0.1, metadata=_doc(
        'flat: planned bound of the spatial swing hypot(thx, thy) [rad]'))
    effort_share: float = field(default=0.9, metadata=_doc(
        'flat: share of u_max the reference may use, the rest is left to the feedback [-]'))
    afbhsmc_variant: str = field(default='slope', metadata=_doc(
        "afbhsmc: what the tuner's lambda1 changes: slope (first-layer slopes of x, y, psi) | "
        'paper (eq 46: alpha1, alpha2, lambda2 with lambda1; the surface S = 0 never turns)'))
    observer_time_constant: float = field(default=0.02, metadata=_doc(
        'bhsmc/afbhsmc: input-disturbance observer filter (holding-torque and force '
        'mismatch), 0 = off [s]'))
    payload_estimation: bool = field(default=True, metadata=_doc(
        "estimate the payload mass online from the drum's torque balance and give it to "
        "the law's model (a law with set_model: the built-in ones) and the flat reference's "
        'later plans'))
    payload_estimator_time_constant: float = field(default=0.5, metadata=_doc(
        'payload estimation: forgetting time constant of the least-squares sums [s]'))
    payload_mass_range: tuple[float, float] = field(default=(0.5, 2.0), metadata=_doc(
        'payload estimation: bounds of the estimate, shares of the nominal m_c [-]'))
    v_max: tuple[float, float, float] = field(default=(3.0, 3.0, 4.0), metadata=_doc(
        'reference velocity limit x [m/s], y [m/s], psi [rad/s]'))
    a_max: tuple[float, float, float] = field(default=(1.0, 1.0, 2.0), metadata=_doc(
        'reference acceleration limit x [m/s^2], y [m/s^2], psi [rad/s^2]'))
    j_max: tuple[float, float, float] = field(default=(2.0, 2.0, 4.0), metadata=_doc(
        'reference jerk limit x [m/s^3], y [m/s^3], psi [rad/s^3]'))
    ramp_speed: tuple[float, float, float] = field(default=(1.0, 1.0, 2.0), metadata=_doc(
        'trapezoid mode ramp speed x [m/s], y [m/s], psi [rad/s]'))
    x_range: tuple[float, float] = field(default=(-1.0, 30.0), metadata=_doc(
        'trolley workspace [m]'))
    y_range: tuple[float, float] = field(default=(-1.0, 60.0), metadata=_doc(
        'bridge workspace [m]'))
    cable_margin: float = field(default=0.2, metadata=_doc(
        'psi workspace = rest cable length within [min, max]_cable_length -+ margin [m]; the '
        'hoist approach undershoots its target by several cm, so 0 would admit targets that '
        'fault the model'))
    cable_stiffness_margin: float = field(default=0.3, metadata=_doc(
        'a start below the workspace holds its trolley and bridge targets until the cable '
        'has room for the swing even on a cable this share stiffer than modelled (its '
        'static stretch shorter); 0 = trust the modelled stiffness [-]'))
    u_max: tuple[float, float, float] = field(default=(10e3, 15e3, 30e3), metadata=_doc(
        'actuator limits trolley [N], bridge [N], drum [N m]'))
    resync_gap: float = field(default=0.1, metadata=_doc(
        'a state this far (graph time) after the previous one answered -> bumpless restart: '
        'reference re-planned from the measured state, integrals re-initialised [s]'))
    hold_gap: float = field(default=0.02, metadata=_doc(
        "the plant's command_timeout, beyond which it holds (crane-sil sets it from there, "
        'this value is then not used; 0 in lock-step, where a plant that steps without '
        'the command holds at once): a state more than this + 1 ms (graph time) after the '
        'previous one answered -> integrals and observer re-initialised, the reference kept '
        '(re-planned once the held time adds up to resync_gap) [s]'))
    state_timeout: float = field(default=0.5, metadata=_doc(
        'real time: no complete state for this long (wall) -> stale_state fault [s]'))
    lambda1_timeout: float = field(default=0.05, metadata=_doc(
        'afbhsmc: no valid lambda1 for this long -> nominal gains [s]'))
    lambda1_ratio_range: tuple[float, float] = field(default=(0.05, 20.0), metadata=_doc(
        'accepted lambda1 / nominal lambda1 range [-]'))
    divergence_factor: float = field(default=20.0, metadata=_doc(
        'bhsmc/afbhsmc: demand beyond this factor times u_max -> diverged fault [-]'))
    max_swing: float = field(default=1.0, metadata=_doc(
        'swing angle beyond this -> diverged fault [rad]'))
    max_pending_setpoints: int = field(default=64, metadata=_doc(
        'future setpoints kept in the queue [-]'))
    max_replan_rate: float = field(default=10.0, metadata=_doc(
        'at most this many re-plans for setpoints per second of graph time; setpoints due in '
        'between are coalesced (per axis the latest wins) into the next one [1/s]'))
    initial_target: tuple[float, ...] | None = field(default=None, metadata=_doc(
        "x [m], y [m], psi [rad] to move to from the start; '' / [] = hold the first state"))
    reference_decimation: int = field(default=1, metadata=_doc(
        '/crane/reference on every Nth command only (1 = every one; a composed tuner still '
        'gets every reference) [commands]'))
    surfaces_decimation: int = field(default=1, metadata=_doc(
        '/crane/controller/surfaces on every Nth command only (1 = every one) [commands]'))

    def __post_init__(self) -> None:
        if self.controller_type != registry.EXTERNAL:    # refused here, naming the key
            registry.check_params(registry.resolve(self.controller_type), self.law_params,
                                  provided=PROVIDED)
        elif self.law_params:
            raise ParameterError("parameter 'controller_params': an external controller "
                                 f'takes its parameters itself, got {self.controller_params!r}')
        require_in('gain_set', self.gain_set, GAIN_SET_NAMES)
        require_in('trajectory', self.trajectory, TRAJECTORIES)
        for name in ('v_max', 'a_max', 'j_max', 'ramp_speed', 'u_max'):
            require_vector(name, getattr(self, name), 3, positive=True)
        for name in ('x_range', 'y_range', 'lambda1_ratio_range'):
            value = getattr(self, name)
            require_vector(name, value, 2)
            if not value[0] < value[1]:
                raise ParameterError(f"parameter '{name}' must be [min, max] with min < max, "
                                     f'got {list(value)}')
        if self.lambda1_ratio_range[0] <= 0.0:
            raise ParameterError("parameter 'lambda1_ratio_range' must be > 0, got "
                                 f'{list(self.lambda1_ratio_range)}')
        if self.cable_margin < 0.0:
            raise ParameterError(f"parameter 'cable_margin' must be >= 0, got "
                                 f'{self.cable_margin!r}')
        require_in('afbhsmc_variant', self.afbhsmc_variant, AFBHSMC_VARIANTS)
        require_range('swing_limit', self.swing_limit, 1e-3, 0.5)
        require_range('effort_share', self.effort_share, 0.05, 1.0)
        require_range('observer_time_constant', self.observer_time_constant, 0.0, 10.0)
        require_range('cable_stiffness_margin', self.cable_stiffness_margin, 0.0, 10.0)
        require_range('payload_estimator_time_constant', self.payload_estimator_time_constant,
                      1e-3, 100.0)
        require_vector('payload_mass_range', self.payload_mass_range, 2, positive=True)
        if not self.payload_mass_range[0] < 1.0 < self.payload_mass_range[1]:
            raise ParameterError("parameter 'payload_mass_range' must be [low, high] with "
                                 f'low < 1 < high, got {list(self.payload_mass_range)}')
        if not isinstance(self.payload_estimation, bool):
            raise ParameterError("parameter 'payload_estimation' must be true or false, got "
                                 f'{self.payload_estimation!r}')
        for name in ('state_timeout', 'lambda1_timeout', 'divergence_factor', 'max_swing',
                     'resync_gap', 'max_replan_rate'):
            require_positive(name, getattr(self, name))
        require_nonnegative('hold_gap', self.hold_gap)
        if self.initial_target is not None and len(self.initial_target) not in (0, 3):
            raise ParameterError("parameter 'initial_target' must be empty or have 3 entries, "
                                 f'got {list(self.initial_target)}')
        if self.initial_target:
            require_vector('initial_target', self.initial_target, 3)
        if self.max_pending_setpoints < 1:
            raise ParameterError("parameter 'max_pending_setpoints' must be >= 1, got "
                                 f'{self.max_pending_setpoints}')
        for name in ('reference_decimation', 'surfaces_decimation'):
            require_decimation(name, getattr(self, name))

    def workspace(self, crane: CraneParams) -> Workspace:
        """Setpoint workspace: x, y ranges and the psi range from the cable-length limits."""
        return Workspace(x=self.x_range, y=self.y_range,
                         psi=psi_range(crane.min_cable_length, crane.max_cable_length,
                                       crane.dd, crane.r, self.cable_margin),
                         crane=crane, cable_margin=self.cable_margin)

    @property
    def external(self) -> bool:
        """Whether the law runs outside the graph (``controller_type: external``)."""
        return self.controller_type == registry.EXTERNAL

    @cached_property
    def law_params(self) -> dict[str, Any]:
        """``controller_params`` parsed (a mapping; refused naming the parameter)."""
        return parse_law_params(self.controller_params)

    def lambda1_bounds(self, nominal: Sequence[float]) -> tuple[list[float], list[float]]:
        """Absolute ``(lower, upper)`` bounds of an accepted lambda1."""
        lo, hi = self.lambda1_ratio_range
        return [lo * v for v in nominal], [hi * v for v in nominal]


@dataclass
class StepOutput:
    """Result of one :meth:`Controller.step`."""

    u: tuple[float, float, float]
    demand: tuple[float, float, float]
    saturated: tuple[bool, bool, bool]
    ref_pos: list[float]
    ref_vel: list[float]
    s1: tuple[float, float, float]
    s2: tuple[float, float, float]
    S: tuple[float, float, float]
    applied_setpoints: list[tuple[int, dict[int, float]]]
    resync_gap_ns: int = 0        # > 0: this step restarted after a gap of that length [ns]


class Controller:
    """Reference generation + control law for one crane (any law of the registry).

    Parameters
    ----------
    config
        Node-level parameters.
    gains
        BHSMC gains (nominal; used by bhsmc and afbhsmc).
    crane
        The controller's model parameters.
    lqr
        LQR weights (used by ``lqr``).
    dt
        Control period [s].
    """

    def __init__(self, config: ControllerConfig, gains: BhsmcGains, crane: CraneParams,
                 lqr: LqrParams | None = None, dt: float = 1e-3):
        self.config = config
        self.gains = gains
        self.crane = crane
        self.dt = dt
        self.workspace = config.workspace(crane)
        for i, value in enumerate(config.initial_target or ()):   # the one setpoint rule
            try:
                check_target(ACTUATED_JOINTS[i], value, self.workspace)
            except Rejected as exc:
                raise ParameterError(f"parameter 'initial_target[{i}]': {exc}") from None
        limits = [AxisLimits(v, a, j, r) for v, a, j, r in zip(
            config.v_max, config.a_max, config.j_max, config.ramp_speed)]
        self.reference: ReferenceGenerator | FlatReferenceGenerator
        if config.trajectory == 'flat':
            self.reference = FlatReferenceGenerator(FlatLimits(
                swing_limit=config.swing_limit, effort_share=config.effort_share,
                u_max=config.u_max, v_max=config.v_max, a_max=config.a_max, m_t=crane.m_t,
                m_b=crane.m_b, m_c=crane.m_c, r=crane.r, dd=crane.dd, g=crane.g,
                rho=crane.rho, eta_t=crane.eta_t, eta_b=crane.eta_b, J=crane.J))
        else:
            self.reference = ReferenceGenerator(config.trajectory, limits)
        self.queue = SetpointQueue(config.max_pending_setpoints)
        self.cable_floor = CableFloor(crane, config.swing_limit, config.cable_margin,
                                      config.cable_stiffness_margin)
        self.payload: PayloadEstimator | None = None
        if config.payload_estimation and not config.external:
            self.payload = PayloadEstimator(crane, config.payload_estimator_time_constant,
                                            config.payload_mass_range)
        self._u_psi = math.nan      # the drum torque answering the previous state
        self.model = CraneModel.from_params(crane, u_max=config.u_max, x_range=config.x_range,
                                            y_range=config.y_range,
                                            psi_range=self.workspace.psi, dt=dt)
        # None: the law runs outside the graph (external); this pipeline plans references
        self.runner: LawRunner | None = None
        if not config.external:
            self.runner = _make_runner(config, self.model, gains, lqr)
        self.started = False
        self.resyncs = 0
        self.reanchors = 0
        self._held_ns = 0          # plant-held time of the re-anchored gaps since the last re-plan
        self._last_ns: int | None = None
        self._accepted: dict[int, float] = {}          # axis -> latest accepted target
        self._due: list[tuple[int, dict[int, float]]] = []   # due, waiting for a re-plan slot
        self._next_replan_ns = -1                  # no re-plan for setpoints before this
        self._hold: tuple[float, float, float] | None = None   # first state's positions
        self._in_force = _ZERO3        # the target the reference heads for (from the start)

    @property
    def adaptive(self) -> bool:
        """Whether the law takes the fuzzy tuner's lambda1 (afbhsmc)."""
        return self.runner is not None and self.runner.adaptive

    def start(self, t_ns: int, x: Sequence[float]) -> None:
        """Hold the actuated positions of the first state; integrals so that ``xi = 0``."""
        t = t_ns * 1e-9
        self.reference.reset(t, [float(v) for v in x[:3]], stretch=float(x[5]))
        self.started = True
        self.cable_floor.start(x, self.model.params)
        self._hold = (float(x[0]), float(x[1]), float(x[2]))
        self._in_force = self._hold
        if self.runner is not None:
            self.runner.reset(np.asarray(x, dtype=float), self._sample(t, None))
        if self.config.initial_target:
            self.push_setpoint(0, dict(enumerate(self.config.initial_target)))

    def push_setpoint(self, stamp_ns: int, targets: Mapping[int, float]) -> bool:
        """Queue validated targets that apply from ``stamp_ns`` (False: queue full).

        A stamp of 0 or in the past applies at the next state (on arrival).
        """
        if not self.queue.push(stamp_ns, targets):
            return False
        self._accepted.update(targets)
        if self.runner is not None:
            self.runner.on_target(self.accepted_target())
        return True

    def accepted_target(self) -> tuple[float, float, float]:
        """Full target ``(x, y, psi)`` once every accepted setpoint applied (``/crane/target``).

        An axis no setpoint named holds its position of the first state; before the first
        state that is not known yet (NaN).
        """
        hold = self._hold or (math.nan, math.nan, math.nan)
        return (self._accepted.get(0, hold[0]), self._accepted.get(1, hold[1]),
                self._accepted.get(2, hold[2]))

    def step(self, t_ns: int, x: Sequence[float],
             lambda1: Sequence[float] | None = None) -> StepOutput:
        """Apply due setpoints, sample the reference and evaluate the law for state ``x``.

        Raises
        ------
        ControllerFault
            From the law (the caller stops commanding and reports it).
        """
        if not self.started:
            self.start(t_ns, x)
        t = t_ns * 1e-9
        gap = 0 if self._last_ns is None else t_ns - self._last_ns
        self._last_ns = t_ns
        # the law integrates over the time since the state it answered last: one step (dt
        # itself, bit for bit) when every state is answered, more when states were skipped
        elapsed = self.dt * (gap / DT_NS) if gap > 0 else None
        held = False
        if gap > self.config.resync_gap * 1e9:
            self.resync(t_ns, x)
            elapsed = None
        else:
            held = self._held_through(gap)
            if held and self._held_ns > (self.config.resync_gap - self.config.hold_gap) * 1e9:
                # held through as long as one gap of resync_gap holds it, in several: the
                # crane lags the reference that ran on, re-plan (bounds the lag)
                self.resync(t_ns, x)
                elapsed, held = None, False
            else:
                gap = 0
        applied = self._due_setpoints(t_ns)
        released = self._released_by_floor(x)
        if applied:
            merged: dict[int, float] = {}
            for _, targets in applied:       # coalesced: per axis the latest wins
                merged.update(targets)
            self._in_force = _with_targets(self._in_force, merged)
            released.update(merged)
        if released:      # trolley and bridge wait while the cable floor holds them
            now = self.cable_floor.split(released)
            if 2 in now and math.isnan(now[2]):
                now[2] = self.cable_floor.payout_target(float(x[2]))
            self.reference.set_targets(t, now)
        if held:
            elapsed = None
        ref = self._sample(t, elapsed)
        out = self._evaluate(t, x, ref, lambda1, held=held, applied=bool(released))
        return StepOutput(u=out.u, demand=out.demand, saturated=out.saturated,
                          ref_pos=list(ref.pos), ref_vel=list(ref.vel), s1=out.s1, s2=out.s2,
                          S=out.S, applied_setpoints=applied, resync_gap_ns=gap)

    def _released_by_floor(self, x: Sequence[float]) -> dict[int, float]:
        """The trolley and bridge targets the cable floor releases now (once the payload
        estimate has its first sample, when it is on; none once the floor holds none)."""
        if not self.cable_floor.active:
            return {}
        if self.payload is None:
            return self.cable_floor.released(x, self.model.params)
        if self.payload.samples == 0:
            return {}
        rho = self.payload.stiffness
        if rho is None:
            return self.cable_floor.released(x, self.model.params)
        crane = dataclasses.replace(self.model.params, rho=rho, static_stretch=None)
        return self.cable_floor.released(x, crane, ESTIMATED_STIFFNESS_MARGIN)

    def _evaluate(self, t: float, x: Sequence[float], ref: Reference,
                  lambda1: Sequence[float] | None, *, held: bool, applied: bool) -> LawOutput:
        """The law's output for ``x`` (after a re-anchor or a new move's reset)."""
        runner = self.runner
        if runner is None:
            return _NO_LAW
        xa = np.asarray(x, dtype=float)
        if held:
            self._reanchor(xa, ref)
        elif applied:
            runner.reset(xa, ref)
        runner.set_lambda1(lambda1)
        if self.payload is not None:
            self._estimate_payload(x, ref.dt)
        out = runner.step(t, xa, ref)
        self._u_psi = out.u[2]
        return out

    #: Relative change of the payload estimate that updates the model [-].
    model_update_tolerance = 0.005

    def _estimate_payload(self, x: Sequence[float], dt: float) -> None:
        """Update the payload estimate; past the tolerance, the law's model and the flat
        reference's limits (its later plans) take it."""
        assert self.payload is not None and self.runner is not None
        mass = self.payload.update(x, self._u_psi, dt)
        if abs(mass - self.model.m_c) <= self.model_update_tolerance * self.crane.m_c:
            return
        params = self.payload.params()
        self.model = dataclasses.replace(
            self.model, m_c=params.m_c, static_stretch=params.dd, params=params)
        self.runner.set_model(self.model)
        if isinstance(self.reference, FlatReferenceGenerator):
            self.reference.flat = dataclasses.replace(self.reference.flat, m_c=params.m_c,
                                                      dd=params.dd)

    def _sample(self, t: float, elapsed: float | None) -> Reference:
        """The reference at ``t`` as a law sees it (``elapsed``: None = one period)."""
        gen = self.reference
        pos, vel, acc = gen.sample(t)
        swing = None
        if isinstance(gen, FlatReferenceGenerator):
            th, thd, thdd = gen.swing(t)
            swing = make_swing((th[0], th[1], th[2]), (thd[0], thd[1], thd[2]),
                               (thdd[0], thdd[1], thdd[2]))
        return make_reference(self._in_force, (pos[0], pos[1], pos[2]),
                              (vel[0], vel[1], vel[2]), (acc[0], acc[1], acc[2]), swing,
                              self.dt if elapsed is None else elapsed)

    def _due_setpoints(self, t_ns: int) -> list[tuple[int, dict[int, float]]]:
        """The setpoints a re-plan applies at ``t_ns``, in order (empty: none now).

        At most ``max_replan_rate`` re-plans per second of graph time: setpoints that fall
        due before the next slot wait and are coalesced into it (a flood of valid setpoints
        costs one re-plan and one law reset per slot, not one each: each re-plans the
        reference, 5-15 ms with ``flat``, and re-initialises the integrals).
        """
        self._due.extend(self.queue.due(t_ns))
        if not self._due or t_ns < self._next_replan_ns:
            return []
        due, self._due = self._due, []
        self._next_replan_ns = t_ns + round(1e9 / self.config.max_replan_rate)
        return due

    def resync(self, t_ns: int, x: Sequence[float]) -> None:
        """Bumpless restart from the measured state ``x`` (12,) at ``t_ns``.

        After an outage (states starved, the plant in safe hold) the crane has coasted while the
        reference went on: the demand for the accumulated error (about 3e5 N on the bridge
        after 0.8 s under CPU starvation) would end the run as ``diverged``. Instead the
        reference is re-planned from the measured state towards the same targets (from the
        load's speed: :meth:`_restart_speeds`) and the integrals are re-initialised (reaching
        phase, ``xi = 0``), as at a new setpoint. :meth:`step` calls it when a state comes
        more than ``resync_gap`` after the previous one.
        """
        t = t_ns * 1e-9
        self.reference.restart(t, x[:3], self._restart_speeds(x), state=x)
        if self.runner is not None:
            self.runner.restart(np.asarray(x, dtype=float), self._sample(t, None))
        if self.payload is not None:
            self.payload.restart()
        self.resyncs += 1
        self._held_ns = 0

    def _held_through(self, gap: int) -> bool:
        """Whether the plant held in a gap of ``gap`` ns between answered states (and add
        the held part to ``_held_ns``).

        The plant applies a command while it is at most its ``command_timeout`` old, counted
        from the step it arrived in: with 20 ms a gap of 22 ms is the first it holds in.
        """
        held_ns = gap - round(self.config.hold_gap * 1e9) - DT_NS
        if held_ns <= 0:
            return False
        self._held_ns += held_ns
        return True

    def _reanchor(self, x: np.ndarray, ref: Reference) -> None:
        """Re-initialise the integrals and the observer, keep the reference (a gap the plant
        held in, shorter than ``resync_gap``: :meth:`_held_through`).

        The plant held (zero trolley/bridge force, drum holding torque) for part of the gap,
        so the integrals carried on over the gap and the observer's residual (the command it
        thinks was applied) are those of a crane that was not there: measured (5.1, bhsmc,
        20 ms command timeout, 95 ms gaps every 0.5 s of the move) the demand reached 7.7 x
        u_max (flat) and ended the s-curve ``diverged``; re-anchored, and re-planned once
        the held time adds up (:meth:`step`), at most 0.82 x (flat), 0.67 x (s-curve).
        Cheap (about 10 us): the reference is not re-planned (that costs 5-15 ms, which on
        a slow machine is itself such a gap).
        """
        if self.runner is not None:
            self.runner.restart(x, ref)
        if self.payload is not None:
            self.payload.restart()
        self.reanchors += 1

    def _restart_speeds(self, x: Sequence[float]) -> list[float]:
        """Speeds a re-planned trolley/bridge/drum reference starts from after an outage.

        The flat reference plans the load itself (it takes the full state). The others plan
        the trolley and bridge from the *load's* horizontal speed, the drum from its own:
        in the hold the light trolley (372 kg under 5000 kg) swings to and fro with the load
        while the load keeps the momentum, so its own speed at the restart is a snapshot of
        that oscillation. Measured (5.1, bhsmc, s-curve, 1 s outages at nine phases): from the
        trolley's speed the outage at 6 s asked 2e5 N (``diverged``), from the load's
        7.7 kN; the other phases unchanged (peaks 6.9-8.6 kN).
        """
        if isinstance(self.reference, FlatReferenceGenerator):
            return [float(v) for v in x[6:9]]
        q = np.asarray(x[:6], dtype=float)
        v_load = payload_jacobian(q, self.crane) @ np.asarray(x[6:12], dtype=float)
        return [float(v_load[0]), float(v_load[1]), float(x[8])]


_ZERO3 = (0.0, 0.0, 0.0)
#: the output of a pipeline without a law (``external``): references only
_NO_LAW = LawOutput(u=_ZERO3, demand=_ZERO3, saturated=(False, False, False), s1=_ZERO3,
                    s2=_ZERO3, S=_ZERO3)


def _with_targets(current: tuple[float, float, float],
                  targets: Mapping[int, float]) -> tuple[float, float, float]:
    values = [targets.get(i, current[i]) for i in range(3)]
    return (values[0], values[1], values[2])


def _make_runner(config: ControllerConfig, model: CraneModel, gains: BhsmcGains,
                 lqr: LqrParams | None) -> LawRunner:
    """The configured law, constructed with the parameters it names (:data:`PROVIDED`
    from this node's configuration, then ``controller_params``, which win)."""
    law_class = registry.resolve(config.controller_type)
    offered: dict[str, Any] = {
        'gains': gains, 'lqr': lqr or LqrParams(),
        'observer_time_constant': config.observer_time_constant,
        'variant': config.afbhsmc_variant, 'divergence_factor': config.divergence_factor,
        'max_swing': config.max_swing}
    accepted = law_class.parameters
    params = {k: v for k, v in offered.items() if k in accepted}
    params.update(config.law_params)
    law = registry.create(law_class, model, params)
    return LawRunner(law, law_class.name, config.u_max)
