"""Fuzzy tuning of lambda1 (paper Section 4, Tables 1-3, eq 46-47); pure, no rclpy.

Three identical two-input, one-output fuzzy logic systems (FLS) schedule the diagonal of the
BHSMC reaching gain ``lambda1 = diag(a, b, c)``: ``a`` from the trolley error
``(e_x, e_x')``, ``b`` from the bridge error ``(e_y, e_y')`` and ``c`` from the drum error
``(e_psi, e_psi')``, with errors ``e = state - reference``.

Each input is divided by a per-axis scale (``error_scale``, ``rate_scale``) and covered by five
Gaussian sets NB, NS, Z, PS, PB (``input_centres``, ``input_sigma``, in scaled units). The
output has three sets Z, S, B whose centres (``output_centres``) are multiples of the nominal
``lambda1`` of that axis. Singleton fuzzifier, product inference and centre-average
defuzzifier (eq 47)::

    y(e, e') = sum_ij mu_i(e) nu_j(e') C_ji / (sum_i mu_i(e) * sum_j nu_j(e'))

where ``C_ji`` is the output centre of the rule in row ``j`` (e' set) and column ``i`` (e set)
of Table 1. With ``normalize_zero`` (default) the output is divided by ``y(0, 0)``, so zero
error gives exactly the nominal ``lambda1``; the output then lies in
``[Z, B] / y(0, 0)`` times the nominal value (see ``docs/fuzzy.md``).

Evaluation is finite and smooth for every finite input: the Gaussian exponents of each input
are shifted by their minimum (the nearest set has membership 1, so no 0/0), and the scaled
input is clipped at +-``INPUT_CLIP``, far beyond where the outermost set holds all the weight to
double precision.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
import logging
import math

import numpy as np

from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.parameters.fields import (
    ParameterError,
    require_positive,
    require_range,
    require_vector,
)

__all__ = [
    'INPUT_CLIP',
    'OUTPUT_NAMES',
    'RULES',
    'SET_NAMES',
    'FuzzyParams',
    'FuzzySystem',
    'FuzzyTuner',
    'TunerNodeParams',
    'crossing_sigma',
]

_LOG = logging.getLogger(__name__)

SET_NAMES: tuple[str, ...] = ('NB', 'NS', 'Z', 'PS', 'PB')
"""Input sets, in order of increasing centre."""

OUTPUT_NAMES: tuple[str, ...] = ('Z', 'S', 'B')
"""Output sets, in order of ``output_centres``."""

#: Table 1 (= Tables 2 and 3): ``RULES[j][i]`` is the consequent for e' in set ``j`` (row)
#: and e in set ``i`` (column), both indexing :data:`SET_NAMES`.
RULES: tuple[tuple[str, ...], ...] = (
    ('B', 'B', 'B', 'Z', 'Z'),  # e' NB
    ('B', 'B', 'Z', 'Z', 'Z'),  # e' NS
    ('B', 'Z', 'Z', 'Z', 'S'),  # e' Z
    ('Z', 'Z', 'Z', 'S', 'S'),  # e' PS
    ('Z', 'Z', 'S', 'S', 'S'),  # e' PB
)

INPUT_CLIP = 50.0
"""Scaled inputs are clipped to [-INPUT_CLIP, INPUT_CLIP] (no effect on the output there)."""


def crossing_sigma(spacing: float, level: float = 0.5) -> float:
    """Return the Gaussian width at which two sets ``spacing`` apart cross at ``level``.

    Parameters
    ----------
    spacing
        Distance between neighbouring centres.
    level
        Membership at the midpoint, in (0, 1).

    Returns
    -------
    float
        ``sigma`` with ``exp(-(spacing / 2)**2 / (2 sigma**2)) == level``.
    """
    return 0.5 * spacing / math.sqrt(-2.0 * math.log(level))


_DEFAULT_SIGMA = round(crossing_sigma(0.5), 4)  # 0.2123: neighbours cross at 0.5


@dataclass(frozen=True)
class FuzzyParams:
    """Parameters of the three fuzzy systems (ROS parameters of ``crane_fuzzy_tuner``).

    Attributes
    ----------
    lambda1
        Nominal ``[a, b, c]`` of lambda1; defaults to the default (tuned) gain set's value so
        a tuner started alone agrees with a controller started alone. Shared with the
        controller through the ``/**:`` section of ``config/gains_*.yaml``.
    error_scale
        Position error that maps to scaled input 1.0 (centre of PB) per axis [m, m, rad].
    rate_scale
        Velocity error that maps to scaled input 1.0 per axis [m/s, m/s, rad/s].
    input_centres
        Centres of NB, NS, Z, PS, PB in scaled units, strictly increasing.
    input_sigma
        Width (standard deviation) of every input Gaussian, scaled units.
    output_centres
        Centres of Z, S, B as multiples of the nominal lambda1; ``0 < Z <= S <= B``.
    normalize_zero
        Divide by the zero-error output so that zero error gives exactly the nominal lambda1.
    """

    lambda1: tuple[float, float, float] = field(
        default=TUNED_GAINS.lambda1, metadata={'doc': 'nominal lambda1 [a, b, c] [1/s]'})
    error_scale: tuple[float, float, float] = field(
        default=(1.0, 1.0, 3.0), metadata={'doc': 'error at PB centre [m, m, rad]'})
    rate_scale: tuple[float, float, float] = field(
        default=(0.5, 0.5, 1.5), metadata={'doc': 'rate error at PB centre [m/s, m/s, rad/s]'})
    input_centres: tuple[float, float, float, float, float] = field(
        default=(-1.0, -0.5, 0.0, 0.5, 1.0),
        metadata={'doc': 'centres of NB NS Z PS PB, scaled units'})
    input_sigma: float = field(
        default=_DEFAULT_SIGMA, metadata={'doc': 'Gaussian width of the input sets, scaled'})
    output_centres: tuple[float, float, float] = field(
        default=(1.0, 1.5, 2.0), metadata={'doc': 'centres of Z S B, multiples of lambda1'})
    normalize_zero: bool = field(
        default=True, metadata={'doc': 'zero error gives exactly the nominal lambda1'})

    def __post_init__(self) -> None:
        require_vector('lambda1', self.lambda1, 3, positive=True)
        require_vector('error_scale', self.error_scale, 3, positive=True)
        require_vector('rate_scale', self.rate_scale, 3, positive=True)
        require_vector('input_centres', self.input_centres, 5)
        if any(b <= a for a, b in zip(self.input_centres, self.input_centres[1:])):
            raise ParameterError(
                f"parameter 'input_centres' must be strictly increasing, "
                f'got {list(self.input_centres)}')
        require_positive('input_sigma', self.input_sigma)
        require_vector('output_centres', self.output_centres, 3, positive=True)
        z, s, b = self.output_centres
        if not z <= s <= b:
            raise ParameterError(
                f"parameter 'output_centres' must satisfy 0 < Z <= S <= B, "
                f'got {list(self.output_centres)}')


class FuzzySystem:
    """One two-input, one-output FLS of Table 1 with output centres ``centres`` (Z, S, B).

    Parameters
    ----------
    centres
        Output centres of Z, S, B (any positive unit).
    input_centres, input_sigma
        Input sets (scaled units), as in :class:`FuzzyParams`.
    error_scale, rate_scale
        Divisors that scale e and e'.
    """

    def __init__(self, centres: Sequence[float],
                 input_centres: Sequence[float] = (-1.0, -0.5, 0.0, 0.5, 1.0),
                 input_sigma: float = _DEFAULT_SIGMA,
                 error_scale: float = 1.0, rate_scale: float = 1.0):
        if len(centres) != 3 or len(input_centres) != 5:
            raise ValueError('need 3 output centres and 5 input centres')
        value = dict(zip(OUTPUT_NAMES, (float(c) for c in centres)))
        self.centres: tuple[float, float, float] = (value[OUTPUT_NAMES[0]],
                                                    value[OUTPUT_NAMES[1]],
                                                    value[OUTPUT_NAMES[2]])
        self.input_centres: tuple[float, ...] = tuple(float(c) for c in input_centres)
        self._k = 0.5 / (float(input_sigma) ** 2)
        self._inv_e = 1.0 / float(error_scale)
        self._inv_r = 1.0 / float(rate_scale)
        #: consequent matrix, ``table[j][i]`` for e' set j, e set i
        self.table: tuple[tuple[float, ...], ...] = tuple(
            tuple(value[name] for name in row) for row in RULES)

    def memberships(self, u: float) -> tuple[float, float, float, float, float]:
        """Memberships of the scaled input ``u`` in NB..PB, relative (the nearest set is 1).

        Relative memberships give the same centre-average output as absolute ones (the common
        factor cancels in eq 47) and never all underflow to zero.
        """
        if u != u:  # NaN
            raise ValueError('fuzzy input is NaN')
        if u > INPUT_CLIP:
            u = INPUT_CLIP
        elif u < -INPUT_CLIP:
            u = -INPUT_CLIP
        k = self._k
        c0, c1, c2, c3, c4 = self.input_centres
        d0 = (u - c0) * (u - c0)
        d1 = (u - c1) * (u - c1)
        d2 = (u - c2) * (u - c2)
        d3 = (u - c3) * (u - c3)
        d4 = (u - c4) * (u - c4)
        m = min(d0, d1, d2, d3, d4)
        ex = math.exp
        return (ex(k * (m - d0)), ex(k * (m - d1)), ex(k * (m - d2)), ex(k * (m - d3)),
                ex(k * (m - d4)))

    def evaluate(self, e: float, e_dot: float) -> float:
        """Return the centre-average output (eq 47) for error ``e`` and error rate ``e_dot``.

        Raises
        ------
        ValueError
            If an input is NaN (infinities are clipped like any large input).
        """
        mu = self.memberships(e * self._inv_e)
        nu = self.memberships(e_dot * self._inv_r)
        m0, m1, m2, m3, m4 = mu
        num = 0.0
        for nj, row in zip(nu, self.table):
            num += nj * (m0 * row[0] + m1 * row[1] + m2 * row[2] + m3 * row[3] + m4 * row[4])
        return num / ((m0 + m1 + m2 + m3 + m4) * (nu[0] + nu[1] + nu[2] + nu[3] + nu[4]))

    def evaluate_array(self, e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`evaluate` over broadcastable arrays (for plots and studies)."""
        u = np.clip(np.asarray(e, dtype=float) * self._inv_e, -INPUT_CLIP, INPUT_CLIP)
        v = np.clip(np.asarray(e_dot, dtype=float) * self._inv_r, -INPUT_CLIP, INPUT_CLIP)
        u, v = np.broadcast_arrays(u, v)
        c = np.asarray(self.input_centres)
        du = (u[..., None] - c) ** 2
        dv = (v[..., None] - c) ** 2
        mu = np.exp(self._k * (du.min(axis=-1, keepdims=True) - du))
        nu = np.exp(self._k * (dv.min(axis=-1, keepdims=True) - dv))
        table = np.asarray(self.table)
        num = np.einsum('...j,ji,...i->...', nu, table, mu)
        out: np.ndarray = num / (mu.sum(axis=-1) * nu.sum(axis=-1))
        return out


class FuzzyTuner:
    """The three FLS of the paper: lambda1 = (a, b, c) from the actuated-joint errors.

    Parameters
    ----------
    params
        :class:`FuzzyParams`; output centres are multiples of ``params.lambda1``.

    Attributes
    ----------
    systems
        The three :class:`FuzzySystem` (trolley, bridge, drum), output in multiples of the
        nominal value (before ``normalize_zero``).
    zero_output
        ``y(0, 0)`` of each system in multiples of the nominal value.
    bounds
        ``(lower, upper)``: the smallest and largest lambda1 the tuner can output, per axis.
    """

    def __init__(self, params: FuzzyParams | None = None):
        self.params = params if params is not None else FuzzyParams()
        p = self.params
        self.systems: tuple[FuzzySystem, ...] = tuple(
            FuzzySystem(p.output_centres, p.input_centres, p.input_sigma,
                        p.error_scale[k], p.rate_scale[k]) for k in range(3))
        self.zero_output: tuple[float, ...] = tuple(s.evaluate(0.0, 0.0) for s in self.systems)
        gains = []
        for k in range(3):
            g = p.lambda1[k]
            if p.normalize_zero:
                g /= self.zero_output[k]
            gains.append(g)
        self._gain: tuple[float, float, float] = (gains[0], gains[1], gains[2])
        z, _, b = p.output_centres
        self.bounds: tuple[tuple[float, ...], tuple[float, ...]] = (
            tuple(z * g for g in gains), tuple(b * g for g in gains))
        self._s0, self._s1, self._s2 = self.systems

    @property
    def nominal(self) -> tuple[float, float, float]:
        """The nominal lambda1 (``params.lambda1``)."""
        return self.params.lambda1

    def step(self, error: Sequence[float], error_rate: Sequence[float]
             ) -> tuple[float, float, float]:
        """Return lambda1 ``(a, b, c)`` for errors ``state - reference`` of x, y, psi.

        Parameters
        ----------
        error
            Position errors ``(e_x [m], e_y [m], e_psi [rad])``.
        error_rate
            Velocity errors ``(e_x' [m/s], e_y' [m/s], e_psi' [rad/s])``.

        Returns
        -------
        tuple of float
            ``(a, b, c)``, each within :attr:`bounds` and > 0.

        Raises
        ------
        ValueError
            If an input is NaN or a sequence does not have 3 entries.
        """
        e0, e1, e2 = error
        r0, r1, r2 = error_rate
        g0, g1, g2 = self._gain
        return (g0 * self._s0.evaluate(e0, r0), g1 * self._s1.evaluate(e1, r1),
                g2 * self._s2.evaluate(e2, r2))

    def step_from_states(self, position: Sequence[float], velocity: Sequence[float],
                         ref_position: Sequence[float], ref_velocity: Sequence[float]
                         ) -> tuple[float, float, float]:
        """Return lambda1 from actuated positions/velocities and their references (x, y, psi)."""
        return self.step((position[0] - ref_position[0], position[1] - ref_position[1],
                          position[2] - ref_position[2]),
                         (velocity[0] - ref_velocity[0], velocity[1] - ref_velocity[1],
                          velocity[2] - ref_velocity[2]))


@dataclass(frozen=True)
class TunerNodeParams:
    """Node-level parameters of ``crane_fuzzy_tuner`` (the fuzzy sets are FuzzyParams).

    Kept here, not in the node module, so that the run configuration can build them.

    Attributes
    ----------
    max_pending
        States (or references) kept while their partner has not arrived [-].
    warn_period
        Minimum interval between two warnings of the same kind [s].
    """

    max_pending: int = field(default=64, metadata={'doc': 'unmatched messages kept [-]'})
    warn_period: float = field(default=2.0, metadata={'doc': 'warning throttle period [s]'})

    def __post_init__(self) -> None:
        require_range('max_pending', self.max_pending, 1, 100_000)
        require_positive('warn_period', self.warn_period)
