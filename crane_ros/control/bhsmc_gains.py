"""BHSMC / AFBHSMC gain sets (paper Section 5) and the eq-(46) schedule (pure, no rclpy).

:class:`BhsmcGains` holds every gain matrix of the paper; ``PAPER_GAINS`` are the printed
values, ``TUNED_GAINS`` the default designed by ``scripts/design_gains.py``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
import math

from crane_ros.parameters.fields import (
    ParameterError,
    require_positive,
    require_range,
    require_vector,
)

__all__ = [
    'GAIN_SETS',
    'PAPER_GAINS',
    'TUNED_GAINS',
    'BhsmcGains',
    'Vec3',
    'Vec6',
    'afbhsmc_gains',
    'scheduled_gains',
]

Vec3 = tuple[float, float, float]

# AFBHSMC_VARIANTS (crane_ros.parameters.choices): what the tuner's lambda1 changes: ``paper`` eq
# (46) (alpha1, alpha2, lambda2 scale with lambda1: S = 0 unchanged), ``slope`` the slope of the
# actuated first-layer surfaces.
Vec6 = tuple[float, float, float, float, float, float]


def _doc(text: str) -> dict[str, str]:
    return {'doc': text}


@dataclass(frozen=True)
class BhsmcGains:
    """Every gain matrix of the paper's Section 5 (diagonals as tuples) plus ``phi``.

    Defaults are the paper's printed values. Only the products ``Upsilon1 Gamma1``,
    ``Upsilon1 Gamma2``, ``beta1``, ``beta2``, the ratio ``alpha2 / alpha1`` and ``lambda1``,
    ``lambda2 / |alpha|``, ``phi / |alpha|`` enter the closed loop; ``Upsilon``, ``Xi`` and
    ``gamma`` only appear in the Lyapunov function (35) and condition (39), which is checked.
    """

    upsilon1: Vec6 = field(default=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
                           metadata=_doc('Upsilon1 diagonal (x y psi thx thy delta) [-]'))
    Gamma1: Vec6 = field(default=(250.0, 1.0, 2.0, 5000.0, 0.5, 1.0),
                         metadata=_doc('Gamma1 diagonal: integral gain of Z1 [1/s^2]'))
    Gamma2: Vec6 = field(default=(150.0, 15.0, 70.0, 80.0, 20.0, 10.0),
                         metadata=_doc('Gamma2 diagonal: proportional gain of Z1 [1/s]'))
    upsilon: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Upsilon diagonal [-]'))
    upsilon2: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Upsilon2 diagonal [-]'))
    upsilon3: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Upsilon3 diagonal [-]'))
    xi: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Xi diagonal [1/s^2]'))
    xi2: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Xi2 diagonal [1/s^2]'))
    xi3: Vec3 = field(default=(1.0, 1.0, 1.0), metadata=_doc('Xi3 diagonal [1/s^2]'))
    gamma: float = field(default=0.9, metadata=_doc('gamma in [0, 1] [-]'))
    gamma1: float = field(default=0.9, metadata=_doc('gamma1 in [0, 1] [-]'))
    gamma2: float = field(default=0.9, metadata=_doc('gamma2 in [0, 1] [-]'))
    p: float = field(default=3.0, metadata=_doc('exponent p > 0 [-]'))
    alpha1: Vec3 = field(default=(1000.0, 1000.0, 10.0),
                         metadata=_doc('alpha1 diagonal: weight of s1 in S [-]'))
    alpha2: Vec3 = field(default=(-50.0, -50.0, 30.0),
                         metadata=_doc('alpha2 diagonal: weight of s2 in S [-]'))
    lambda1: Vec3 = field(default=(0.05, 0.06, 0.01),
                          metadata=_doc('lambda1 diagonal: linear reaching gain [1/s]'))
    lambda2: Vec3 = field(default=(0.5, 1.0, 1.0),
                          metadata=_doc('lambda2 diagonal: switching gain [units of S/s]'))
    phi: Vec3 = field(default=(1.0, 1.0, 1.0),
                      metadata=_doc('boundary-layer width of sat(S / phi) [units of S]'))

    def __post_init__(self) -> None:
        for name in ('upsilon1', 'Gamma1', 'Gamma2'):
            require_vector(name, getattr(self, name), 6, positive=True)
        for name in ('upsilon', 'upsilon2', 'upsilon3', 'xi', 'xi2', 'xi3', 'lambda1',
                     'lambda2', 'phi'):
            require_vector(name, getattr(self, name), 3, positive=True)
        for name in ('alpha1', 'alpha2'):
            require_vector(name, getattr(self, name), 3)
        for i, a in enumerate(self.alpha1):
            if a == 0.0:
                raise ParameterError(f"parameter 'alpha1[{i}]' must be non-zero")
        for name in ('gamma', 'gamma1', 'gamma2'):
            require_range(name, getattr(self, name), 0.0, 1.0)
        require_positive('p', self.p)
        b, b1, b2 = self.beta(), self.beta1(), self.beta2()
        for i in range(3):
            if not (math.isclose(b1[i], b[i], rel_tol=1e-9, abs_tol=1e-15)
                    and math.isclose(b2[i], b[i], rel_tol=1e-9, abs_tol=1e-15)):
                raise ParameterError(
                    "parameters 'xi2', 'xi3', 'upsilon2', 'upsilon3', 'gamma*' violate (39): "
                    f'(1-gamma1)^p Upsilon2 Xi2 = {b1[i]!r}, (1-gamma2)^p Upsilon3 Xi3 = '
                    f'{b2[i]!r}, (1-gamma)^p Xi = {b[i]!r} (axis {i})')

    def beta(self) -> Vec3:
        """``(1 - gamma)^p Xi`` of (39)."""
        c = (1.0 - self.gamma) ** self.p
        return (c * self.xi[0], c * self.xi[1], c * self.xi[2])

    def beta1(self) -> Vec3:
        """``(1 - gamma1)^p Upsilon2 Xi2``: gain of ``int xi1`` in u11eq (32)."""
        c = (1.0 - self.gamma1) ** self.p
        u, x = self.upsilon2, self.xi2
        return (c * u[0] * x[0], c * u[1] * x[1], c * u[2] * x[2])

    def beta2(self) -> Vec3:
        """``(1 - gamma2)^p Upsilon3 Xi3``: gain of ``int xi2`` in u12eq (33)."""
        c = (1.0 - self.gamma2) ** self.p
        u, x = self.upsilon3, self.xi3
        return (c * u[0] * x[0], c * u[1] * x[1], c * u[2] * x[2])

    def l1(self) -> Vec6:
        """``Upsilon1 Gamma1`` (gain of ``int Z1`` in xi)."""
        return tuple(u * g for u, g in zip(self.upsilon1, self.Gamma1))  # type: ignore

    def l2(self) -> Vec6:
        """``Upsilon1 Gamma2`` (gain of ``Z1`` in xi)."""
        return tuple(u * g for u, g in zip(self.upsilon1, self.Gamma2))  # type: ignore


PAPER_GAINS = BhsmcGains()
"""The gains printed in the paper's Section 5 (they diverge on the consistent model)."""

# Designed by scripts/design_gains.py (docs/controller.md): swing pairs and x/y reaching
# dynamics by Nelder-Mead on the closed loop linearised at rest over the cable-length range
# and the robustness set (plant payload mass, cable stiffness +-30 %); exact placement of the
# hoist pair's zero dynamics; reaching S' = -beta int S - (lambda1 + lambda2/phi) S.
TUNED_GAINS = BhsmcGains(
    upsilon1=(1.0, 1.0, 1.0, 1.0, 1.0, 1.0),
    Gamma1=(0.8952, 0.8952, 5.5893, 28.7538, 28.7538, 193.1622),
    Gamma2=(2.7732, 2.7732, 5.5845, 5.6537, 5.6537, 49.4307),
    upsilon=(1.0, 1.0, 1.0), upsilon2=(1.0, 1.0, 1.0), upsilon3=(1.0, 1.0, 1.0),
    xi=(9260.54, 9260.54, 100.0), xi2=(9260.54, 9260.54, 100.0), xi3=(9260.54, 9260.54, 100.0),
    gamma=0.0, gamma1=0.0, gamma2=0.0, p=1.0,
    alpha1=(1.0, 1.0, 1.0), alpha2=(-0.4792, -0.4792, -1.0),
    lambda1=(182.4634, 182.4634, 10.0), lambda2=(1.0, 1.0, 1.0), phi=(0.1, 0.1, 0.1),
)
"""The default gain set, from ``scripts/design_gains.py`` (``docs/controller.md``)."""

GAIN_SETS: dict[str, BhsmcGains] = {'tuned': TUNED_GAINS, 'paper': PAPER_GAINS}


def afbhsmc_gains(gains: BhsmcGains, lambda1: Sequence[float]) -> BhsmcGains:
    """Gains of (46) for a fuzzy ``lambda1``: alpha1, alpha2, lambda2 scale with lambda1.

    ``A2 = alpha1 / lambda1_nom`` etc.; computed as ``nominal * (lambda1 / lambda1_nom)`` so
    the nominal ``lambda1`` reproduces the fixed gains bit for bit.
    """
    ratio = [float(v) / n for v, n in zip(lambda1, gains.lambda1)]
    return replace(gains,
                   lambda1=tuple(float(v) for v in lambda1),  # type: ignore[arg-type]
                   alpha1=tuple(a * c for a, c in zip(gains.alpha1, ratio)),  # type: ignore
                   alpha2=tuple(a * c for a, c in zip(gains.alpha2, ratio)),  # type: ignore
                   lambda2=tuple(a * c for a, c in zip(gains.lambda2, ratio)))  # type: ignore


def scheduled_gains(gains: BhsmcGains, lambda1: Sequence[float]
                    ) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """``(alpha1, alpha2, lambda1, lambda2)`` of (46) without building a dataclass."""
    a1, a2, l2 = [], [], []
    for i in range(3):
        c = float(lambda1[i]) / gains.lambda1[i]
        a1.append(gains.alpha1[i] * c)
        a2.append(gains.alpha2[i] * c)
        l2.append(gains.lambda2[i] * c)
    return ((a1[0], a1[1], a1[2]), (a2[0], a2[1], a2[2]),
            (float(lambda1[0]), float(lambda1[1]), float(lambda1[2])), (l2[0], l2[1], l2[2]))
