"""The controller interface: what a control law may know, what it gets, what it implements.

A control law is a class constructed as ``Class(model, **params)`` with one method::

    def step(self, t: float, x: numpy.ndarray, ref: Reference) -> Sequence[float]

returning the three efforts (trolley force [N], bridge force [N], drum torque [N m]) for the
state ``x`` at graph time ``t``. The SIL does everything else: setpoint validation, the
reference trajectory, saturation to :attr:`CraneModel.u_max`, stamps, the lock-step
handshake, faults. Optional hooks are the small protocols below; the SIL finds them with
``isinstance`` against these protocols (structural typing: a class needs no base class).

State order of ``x`` (12,), SI units: ``x [m], y [m], psi [rad], thx [rad], thy [rad],
delta [m]``, then the six rates in the same order.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from crane_ros.plant.model import cable_length, CraneParams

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

Vec3 = tuple[float, float, float]


class ControllerFault(Exception):
    """The control law cannot produce a valid command; the run ends with this fault.

    A law may raise it itself (any other exception is turned into one, naming the law).

    Attributes
    ----------
    code
        Short code on ``/crane/fault``: ``'non_finite'`` (NaN/inf in state or command),
        ``'singular'``, ``'diverged'`` (demand or swing beyond the divergence bounds),
        ``'law_error'`` (the law raised), ``'bad_output'`` (not three numbers).
    """

    def __init__(self, code: str, message: str) -> None:
        super().__init__(f'{code}: {message}')
        self.code = code
        self.message = message


@dataclass(frozen=True)
class CraneModel:
    """What a controller may know of the crane: the nominal model and the limits.

    The physical values are the controller's nominal model (``crane_controller``'s
    parameters), not necessarily the plant's (an off-nominal plant is a robustness test).

    Attributes
    ----------
    m_t, m_b, m_c
        Trolley, bridge and payload mass [kg].
    J
        Hoisting drum inertia [kg m^2].
    r
        Drum radius [m].
    rho
        Axial cable stiffness [N/m].
    static_stretch
        Static cable stretch at rest, ``m_c g / rho`` by default [m].
    g
        Gravitational acceleration [m/s^2].
    eta_t, eta_b, eta_r, eta_m
        Damping of trolley [N s/m], bridge [N s/m], cable [N s/m], drum [N m s/rad].
    u_max
        Effort limits (trolley [N], bridge [N], drum [N m]): the SIL saturates to them.
    x_range, y_range, psi_range
        Workspace of the targets (trolley [m], bridge [m], drum [rad]).
    min_cable_length, max_cable_length
        Valid cable lengths [m]; outside them the plant faults.
    dt
        Control period [s] (one state per ``dt`` when none is skipped).
    params
        The full :class:`crane_ros.plant.model.CraneParams` (for laws that use the model's own
        functions, e.g. :func:`crane_ros.plant.model.mass_matrix`).
    """

    m_t: float
    m_b: float
    m_c: float
    J: float
    r: float
    rho: float
    static_stretch: float
    g: float
    eta_t: float
    eta_b: float
    eta_r: float
    eta_m: float
    u_max: Vec3
    x_range: tuple[float, float]
    y_range: tuple[float, float]
    psi_range: tuple[float, float]
    min_cable_length: float
    max_cable_length: float
    dt: float
    params: CraneParams

    @classmethod
    def from_params(cls, crane: CraneParams, *, u_max: Sequence[float],
                    x_range: Sequence[float], y_range: Sequence[float],
                    psi_range: Sequence[float], dt: float = 1e-3) -> CraneModel:
        """The model of ``crane`` with the controller's limits and workspace."""
        return cls(m_t=crane.m_t, m_b=crane.m_b, m_c=crane.m_c, J=crane.J, r=crane.r,
                   rho=crane.rho, static_stretch=crane.dd, g=crane.g, eta_t=crane.eta_t,
                   eta_b=crane.eta_b, eta_r=crane.eta_r, eta_m=crane.eta_m,
                   u_max=_vec3(u_max), x_range=_pair(x_range), y_range=_pair(y_range),
                   psi_range=_pair(psi_range), min_cable_length=crane.min_cable_length,
                   max_cable_length=crane.max_cable_length, dt=float(dt), params=crane)

    def cable_length(self, x: Sequence[float]) -> float:
        """Cable length of state ``x`` [m] (the model's definition)."""
        return float(cable_length(np.asarray(x[:6], dtype=float), self.params))

    @property
    def holding_torque(self) -> float:
        """Drum torque that holds the nominal payload at rest, ``-m_c g r`` [N m]."""
        return -self.m_c * self.g * self.r


@dataclass(frozen=True)
class SwingReference:
    """Planned swing and stretch of a swing-aware (``flat``) reference.

    Each of ``pos``, ``vel``, ``acc`` is ``(thx [rad], thy [rad], delta [m])`` and its first
    and second time derivatives: the unactuated coordinates the plan expects.
    """

    pos: Vec3
    vel: Vec3
    acc: Vec3


@dataclass(frozen=True)
class Reference:
    """What the SIL's reference generator asks of the crane at time ``t``.

    Attributes
    ----------
    target
        The target in force (trolley x [m], bridge y [m], drum psi [rad]): the latest
        setpoint that applied, for axes no setpoint named the position of the first state.
    pos, vel, acc
        The configured trajectory (``flat``, ``scurve``, ``trapezoid`` or ``step``) of the
        actuated joints at ``t``: position, velocity, acceleration.
    swing
        The planned swing angles and cable stretch of the ``flat`` reference, else None.
    dt
        Time since the previous state this controller answered [s]: ``model.dt`` unless
        states were skipped (a controller that fell behind answers the newest state).
    """

    target: Vec3
    pos: Vec3
    vel: Vec3
    acc: Vec3
    swing: SwingReference | None
    dt: float


@runtime_checkable
class ControlLaw(Protocol):
    """A control law: three efforts for the state ``x`` (12,) at time ``t`` [s]."""

    def step(self, t: float, x: np.ndarray, ref: Reference) -> Sequence[float]:
        """Trolley force [N], bridge force [N], drum torque [N m] (before saturation)."""


@runtime_checkable
class Resettable(Protocol):
    """Called at the start and whenever a setpoint applies (a new move starts at ``x``)."""

    def reset(self, x0: np.ndarray, ref: Reference) -> None:
        """Re-initialise internal state (integrals, filters) for a move from ``x0``."""


@runtime_checkable
class Restartable(Protocol):
    """Called after a gap in the states (the plant held, or states were lost).

    Without this hook the SIL calls :meth:`Resettable.reset` there instead.
    """

    def restart(self, x: np.ndarray, ref: Reference) -> None:
        """Forget what depends on the states before the gap (observers, integrals)."""


@runtime_checkable
class TargetAware(Protocol):
    """Called when a setpoint is accepted (before it applies), with the full target."""

    def on_target(self, target: Vec3) -> None:
        """``target``: trolley x [m], bridge y [m], drum psi [rad]."""


@runtime_checkable
class ReportsDiagnostics(Protocol):
    """Figures published on ``/diagnostics`` (and so recorded) a few times a second."""

    def diagnostics(self) -> Mapping[str, float]:
        """Name -> value; names should carry their unit, e.g. ``'gain [N/m]'``."""


@runtime_checkable
class Adaptive(Protocol):
    """A law scheduled by the fuzzy tuner's ``lambda1`` (the graph then starts the tuner)."""

    def set_lambda1(self, lambda1: Sequence[float] | None) -> None:
        """``lambda1`` for the next :meth:`ControlLaw.step` (None: nominal gains)."""


@runtime_checkable
class ModelAware(Protocol):
    """Takes the SIL's updated model: the payload-mass estimate (``payload_estimation``).

    Called before a :meth:`ControlLaw.step` whenever the estimate has moved by more than
    the pipeline's tolerance; ``model`` is the nominal one with the estimated ``m_c`` (and
    its static stretch ``m_c g / rho``).
    """

    def set_model(self, model: CraneModel) -> None:
        """Use ``model`` from the next step on."""


@runtime_checkable
class SlidingSurfaces(Protocol):
    """A sliding-mode law's surfaces, published on ``/crane/controller/surfaces``."""

    def surfaces(self) -> tuple[Vec3, Vec3, Vec3]:
        """``(s1, s2, S)`` of the latest step, per actuated axis."""


def _vec3(values: Sequence[float]) -> Vec3:
    a, b, c = (float(v) for v in values)
    return (a, b, c)


def _pair(values: Sequence[float]) -> tuple[float, float]:
    lo, hi = (float(v) for v in values)
    return (lo, hi)
