"""The payload estimator's per-step update as a numba kernel.

:func:`estimator_update` is :meth:`crane_ros.control.payload_estimator.PayloadEstimator.
update_reference` on the estimator's state array (the ``E_*`` layout of
:mod:`crane_ros.control.payload_estimator`), with the drum and stretch rows of the
unit-payload model from the generated ``law_terms`` kernel
(``crane_ros/plant/_model_kernel_generated.py``), the same terms the Python update takes
from :func:`crane_ros.control.law_terms.terms_and_solves`. The operations are those of the
Python code in the same order, so both agree to rounding (``test/test_loop_kernel.py``).

It runs per step in :meth:`PayloadEstimator.update` (the Python closed loop: a user's law)
and inside :func:`crane_ros.control.loop_kernel.run_steps` (the compiled loop). Users load it
through :func:`crane_ros.control.payload_estimator.estimator_kernel` (None with
``CRANE_JIT=0`` or without numba: the Python update runs).
"""

from __future__ import annotations

from math import isfinite, nan

import numpy as np

from crane_ros.control.payload_estimator import (
    C_ETA_M,
    C_ETA_R,
    C_G,
    C_HI,
    C_J,
    C_LO,
    C_TAU,
    E_EXCITED,
    E_MASS,
    E_PREV_N,
    E_PREV_ROWS,
    E_PREV_S,
    E_PREV_VALID,
    E_SAMPLES,
    E_SDD,
    E_SDZ,
    E_SXX,
    E_SXY,
)
from crane_ros.plant._model_kernel_generated import law_terms
from crane_ros.plant.jit import jit

__all__ = ['estimator_update']


@jit
def estimator_update(x: np.ndarray, u_psi: float, dt: float, ku: np.ndarray, c: np.ndarray,
                     es: np.ndarray, terms: np.ndarray) -> bool:
    """One update of the state ``es`` from the state ``x`` (12,) and the drum torque
    ``u_psi`` applied over the ``dt`` [s] since the previous state; ``ku``: the unit-payload
    model's kernel parameters, ``c``: the ``C_*`` constants, ``terms``: scratch (66,).

    False (``es`` unchanged): the unit-payload mass matrix is singular (the Python update
    raises ``singular`` there).
    """
    if law_terms(x, ku, terms):  # type: ignore[no-untyped-call]
        return False
    n_drum = terms[38]
    n_str = terms[41] - ku[11] * x[11] - ku[5] * (x[5] + ku[6])
    valid = es[E_PREV_VALID] != 0.0
    sp = es[E_PREV_S:E_PREV_S + 12].copy()
    mp = es[E_PREV_ROWS:E_PREV_ROWS + 12].copy()
    np0, np1 = es[E_PREV_N], es[E_PREV_N + 1]
    es[E_PREV_VALID] = 1.0
    es[E_PREV_S:E_PREV_S + 12] = x
    es[E_PREV_ROWS:E_PREV_ROWS + 6] = terms[12:18]
    es[E_PREV_ROWS + 6:E_PREV_ROWS + 12] = terms[30:36]
    es[E_PREV_N] = n_drum
    es[E_PREV_N + 1] = n_str
    if not valid or not (dt > 0.0 and isfinite(u_psi)):
        return True
    acc = np.empty(6)
    for k in range(6):
        acc[k] = (x[6 + k] - sp[6 + k]) / dt
    drum = c[C_J] * acc[2] + c[C_ETA_M] * 0.5 * (x[8] + sp[8])
    phi = 0.5 * (n_drum + np0) - drum
    for k in range(6):
        phi += 0.5 * (terms[12 + k] + mp[k]) * acc[k]
    y = u_psi - drum
    # the stiffness regression, at the mass estimate before this pair
    delta = 0.5 * (x[5] + sp[5])
    rate = 0.5 * (x[11] + sp[11])
    inertial = 0.5 * (n_str + np1)
    for k in range(6):
        inertial += 0.5 * (terms[30 + k] + mp[6 + k]) * acc[k]
    z = -(es[E_MASS] * (inertial + c[C_G]) + c[C_ETA_R] * rate)
    es[E_SDD] += delta * delta
    es[E_SDZ] += delta * z
    es[E_EXCITED] = max(es[E_EXCITED], abs(x[5]))
    samples = es[E_SAMPLES] + 1.0
    es[E_SAMPLES] = samples
    w = min(max(dt / c[C_TAU], 1.0 / samples), 1.0)
    sxx = es[E_SXX]
    sxy = es[E_SXY]
    sxx += w * (phi * phi - sxx)
    sxy += w * (phi * y - sxy)
    es[E_SXX] = sxx
    es[E_SXY] = sxy
    m = sxy / sxx if sxx > 0.0 else nan
    if isfinite(m):
        es[E_MASS] = min(max(m, c[C_LO]), c[C_HI])
    return True
