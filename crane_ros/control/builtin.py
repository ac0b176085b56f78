"""The built-in control laws behind the controller interface (registered as entry points).

* ``bhsmc``: :class:`BhsmcLaw`, backstepping hierarchical sliding mode control
  (:class:`crane_ros.control.bhsmc.Bhsmc`) with its input-disturbance observer;
* ``afbhsmc``: :class:`AfbhsmcLaw`, the same law scheduled by the fuzzy tuner's ``lambda1``
  (:class:`crane_ros.control.Adaptive`: the graph starts the tuner for it);
* ``lqr``: :class:`LqrLaw`, a gain-scheduled LQR baseline (:class:`crane_ros.control.lqr.Lqr`).

They are constructed and called like any user's law (``Class(model, **params)``,
``step(t, x, ref)``); their parameters are ``crane_controller``'s own (the gain set, the LQR
weights, ``observer_time_constant``, ``afbhsmc_variant``, ``divergence_factor``,
``max_swing``), which the pipeline offers by name (:data:`crane_ros.control.pipeline.PROVIDED`).
"""

from __future__ import annotations

from collections.abc import Sequence
import math

import numpy as np

from crane_ros.control.bhsmc import Bhsmc, BhsmcGains, TUNED_GAINS
from crane_ros.control.interface import CraneModel, Reference, SwingReference, Vec3
from crane_ros.control.law_terms import LawOutput
from crane_ros.control.lqr import Lqr, LqrParams

__all__ = ['AfbhsmcLaw', 'BhsmcLaw', 'LqrLaw']

_ZERO: Vec3 = (0.0, 0.0, 0.0)
#: swing reference in the laws' own form: ((thx, thy, delta), rates, accelerations)
SwingTuple = tuple[Vec3, Vec3, Vec3]


def _swing(ref: Reference) -> SwingTuple | None:
    s: SwingReference | None = ref.swing
    return None if s is None else (s.pos, s.vel, s.acc)


def _floats(x: np.ndarray | Sequence[float]) -> list[float]:
    return x.tolist() if isinstance(x, np.ndarray) else [float(v) for v in x]


class BhsmcLaw:
    """BHSMC with fixed gains (``bhsmc``).

    Parameters
    ----------
    model
        The controller's model and limits.
    gains
        The gain set (``crane_controller``'s gain parameters, ``config/gains_<set>.yaml``).
    observer_time_constant
        Input-disturbance observer filter [s]; 0 = off.
    divergence_factor
        A demand beyond this times ``u_max`` is the ``diverged`` fault [-].
    max_swing
        A swing angle beyond this is the ``diverged`` fault [rad].
    """

    variant = 'slope'

    def __init__(self, model: CraneModel, gains: BhsmcGains = TUNED_GAINS,
                 observer_time_constant: float = 0.02, divergence_factor: float = 20.0,
                 max_swing: float = 1.0) -> None:
        self.law = Bhsmc(gains, model.params, model.u_max, dt=model.dt,
                         divergence_factor=divergence_factor, max_swing=max_swing,
                         observer_time_constant=observer_time_constant, variant=self.variant)
        self._lambda1: Sequence[float] | None = None
        self._out: LawOutput | None = None

    def reset(self, x0: np.ndarray, ref: Reference) -> None:
        """Integrals so that ``xi = 0`` (start, every new move)."""
        self.law.reset(_floats(x0), ref.pos, ref.vel, _swing(ref))

    def restart(self, x: np.ndarray, ref: Reference) -> None:
        """After a gap: integrals re-initialised, the observer's previous state forgotten."""
        self.reset(x, ref)
        self.law.restart_observer()

    def step(self, t: float, x: np.ndarray, ref: Reference) -> Vec3:
        """The demand before saturation (the law saturates itself for its anti-windup)."""
        self._out = self.law.step(_floats(x), ref.pos, ref.vel, ref.acc, self._lambda1,
                                  _swing(ref), elapsed=ref.dt)
        return self._out.demand

    def set_model(self, model: CraneModel) -> None:
        """The payload estimate: the law's model terms (holding torque, inertia) follow it."""
        self.law.params = model.params

    def surfaces(self) -> tuple[Vec3, Vec3, Vec3]:
        """``(s1, s2, S)`` of the latest step."""
        out = self._out
        return (_ZERO, _ZERO, _ZERO) if out is None else (out.s1, out.s2, out.S)


class AfbhsmcLaw(BhsmcLaw):
    """BHSMC scheduled by the fuzzy tuner's ``lambda1`` (``afbhsmc``).

    Parameters
    ----------
    variant
        What ``lambda1`` changes: ``slope`` (the first-layer slopes of x, y, psi) or
        ``paper`` (eq 46: alpha1, alpha2, lambda2 with lambda1).
    """

    def __init__(self, model: CraneModel, gains: BhsmcGains = TUNED_GAINS,
                 observer_time_constant: float = 0.02, divergence_factor: float = 20.0,
                 max_swing: float = 1.0, variant: str = 'slope') -> None:
        self.variant = variant
        super().__init__(model, gains, observer_time_constant, divergence_factor, max_swing)

    def set_lambda1(self, lambda1: Sequence[float] | None) -> None:
        """The tuner's value for the next step (None: nominal gains)."""
        self._lambda1 = lambda1


class LqrLaw:
    """Gain-scheduled LQR with integral action (``lqr``).

    Parameters
    ----------
    lqr
        The weights (``crane_controller``'s LQR parameters).
    max_swing
        A swing angle beyond this is the ``diverged`` fault [rad]. A saturated linear law
        legitimately asks for far more than the limit on a large step: no demand bound.
    """

    def __init__(self, model: CraneModel, lqr: LqrParams | None = None,
                 max_swing: float = 1.0) -> None:
        self.law = Lqr(lqr or LqrParams(), model.params, model.u_max, dt=model.dt,
                       divergence_factor=math.inf, max_swing=max_swing)

    def set_model(self, model: CraneModel) -> None:
        """The payload estimate: holding torque and feedforward masses follow it (the gain
        schedule stays the nominal one)."""
        self.law.set_payload(model.params)

    def reset(self, x0: np.ndarray, ref: Reference) -> None:
        """Zero the integrals (start, every new move, after a gap)."""
        self.law.reset(_floats(x0), ref.pos, ref.vel, _swing(ref))

    def step(self, t: float, x: np.ndarray, ref: Reference) -> Vec3:
        """The demand before saturation."""
        out = self.law.step(_floats(x), ref.pos, ref.vel, ref.acc, None, _swing(ref),
                            elapsed=ref.dt)
        return out.demand
