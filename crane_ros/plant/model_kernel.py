"""The compiled model kernels (pure, no rclpy): loaded once, with their parameter array.

``crane_ros/plant/_model_kernel_generated.py`` (written by ``scripts/derive_model.py`` from the
model's derivation) holds the plant step (``plant_step``) and the control laws' model terms
and solves (``law_terms``). :func:`kernel` compiles both on first use (numba's disk cache
makes that fast after the first time) or returns None: compiled kernels off
(``CRANE_JIT=0``) or unavailable (one warning; :mod:`crane_ros.plant.jit`). Callers then run the
reference code, which is also what the kernels are tested against.
"""

from __future__ import annotations

from types import ModuleType

import numpy as np

from crane_ros.plant import jit
from crane_ros.plant.model import CraneParams, N_STATE, rest_state

__all__ = ['MODULE', 'kernel', 'kernel_params']

MODULE = 'crane_ros.plant._model_kernel_generated'


def kernel_params(p: CraneParams) -> np.ndarray:
    """The kernels' parameter array: the model's tuple and the cable length limits."""
    return np.array([*p._k, p.min_cable_length, p.max_cable_length], dtype=np.float64)


def _probe(mod: ModuleType) -> None:
    """First call of every kernel: compiles them (or loads them from the disk cache)."""
    p = CraneParams()
    x, k = rest_state(psi=10.0, p=p), kernel_params(p)
    mod.plant_step(x, np.zeros(3), np.zeros(3), np.ones(3), k, 1e-3, 1, np.empty(N_STATE),
                   np.empty(3))
    mod.law_terms(x, k, np.empty(66))


def kernel() -> ModuleType | None:
    """The compiled kernel module, or None (use the reference code)."""
    return jit.load(MODULE, _probe)
