"""The compiled closed loop: many 1 ms steps of law + tuner + plant in one numba call.

:func:`run_steps` runs the steps ``0 .. n-1`` of a segment (no setpoint, re-plan or
disturbance edge inside it): per step the payload estimate's update
(:func:`crane_ros.control.estimator_kernel.estimator_update`, when the pipeline estimates
the payload; a step whose estimate would update the law's model is not committed, Python
runs it), the built-in law (BHSMC with its integrals,
anti-windup and observer, in the ``slope`` or ``paper`` AFBHSMC schedule, or the LQR
baseline), the runner's saturation, the fuzzy tuner's ``lambda1`` for the next step
(AFBHSMC) and the plant's RK4 step with the disturbance, all in the order
:class:`crane_ros.control.closed_loop.ClosedLoop` runs them. The model terms come from the
kernels generated from the model's derivation (``law_terms`` and ``plant_step`` of
``crane_ros/plant/_model_kernel_generated.py``); the law's model parameters are an input
array (``lk``), so an updated model takes effect at the next call.

The reference of every step comes in as an array, sampled in Python from the reference
generator's public methods; the law's, tuner's and plant's state come in and go out as
arrays (:mod:`crane_ros.control.compiled_loop` moves them to and from the objects).

A step that would fault, or meets anything else unusual (a rejected ``lambda1``), is not
committed: :func:`run_steps` returns its index and the caller runs that step through the
Python objects, which raise or log exactly as without compiled kernels. This module is the
compiled path only; the Python classes are the reference it is tested against.

Layouts (float64 arrays; offsets are the ``G_*``, ``S_*`` constants below):

- ``g``: the law's gains and limits, :func:`crane_ros.control.compiled_loop.law_arrays`;
- ``st``: the law's state (integrals, observer, its previous step, lambda1, LQR integral);
- ``fz``: the three fuzzy systems (``k``, ``1/e``, ``1/r``, 5 centres, 25 rule centres each)
  and the output gains;
- ``ref``: per step ``pos, vel, acc`` (3 each) and the swing ``th, thd, thdd`` (3 each).
"""

from __future__ import annotations

from math import cos, exp, isfinite

import numpy as np

from crane_ros.control.estimator_kernel import estimator_update
from crane_ros.control.payload_estimator import E_MASS
from crane_ros.plant._model_kernel_generated import law_terms, plant_step
from crane_ros.plant.jit import jit

__all__ = ['EM_MODEL_MC', 'EM_ON', 'EM_TOL', 'EM_U_PSI', 'N_EM', 'N_STATE_ARRAY', 'STOP_DONE',
           'STOP_LAMBDA1', 'STOP_LAW', 'STOP_MODEL', 'STOP_PLANT', 'run_steps']

# ``g``: gains and limits
G_L1, G_L2, G_B1, G_B2 = 0, 6, 12, 15
G_AL1, G_AL2, G_LAM1, G_LAM2, G_PHI, G_UMAX = 18, 21, 24, 27, 30, 33
G_DIV, G_MAX_SWING, G_OBS_TC, G_VARIANT, G_DT, G_KIND, G_ADAPTIVE = 36, 37, 38, 39, 40, 41, 42
G_LAM_LO, G_LAM_HI = 43, 46
G_MX, G_MY, G_JPSI, G_MC, G_G, G_R = 49, 50, 51, 52, 53, 54
N_G = 55
#: law kinds and schedules
KIND_BHSMC, KIND_LQR = 0, 1
VARIANT_SLOPE, VARIANT_PAPER = 1, 2

# ``st``: law state
S_INT_Z, S_INT_XI, S_DIST, S_PREV_VALID, S_OBS_COUNT = 0, 6, 12, 15, 16
S_PREV_S, S_PREV_M, S_PREV_N, S_PREV_U = 17, 29, 65, 71
S_LAM, S_LAM_VALID, S_LQR_INT = 74, 77, 78
N_STATE_ARRAY = 81

# ``fz``: per system 33 values, then the three output gains
FZ_SIZE = 33

STOP_DONE, STOP_LAW, STOP_LAMBDA1, STOP_PLANT, STOP_MODEL = 0, 1, 2, 3, 4

# ``em``: the pipeline's payload estimate: on (1) / off (0), the law's model mass, the
# change that updates the model [kg], the drum torque answering the state before step 0
EM_ON, EM_MODEL_MC, EM_TOL, EM_U_PSI = 0, 1, 2, 3
N_EM = 4


@jit
def _sat(v: float) -> float:
    if -1.0 <= v <= 1.0:
        return v
    return 1.0 if v > 0 else -1.0


@jit
def _memberships(u: float, k: float, c: np.ndarray, mu: np.ndarray) -> None:
    if u > 50.0:
        u = 50.0
    elif u < -50.0:
        u = -50.0
    d0 = (u - c[0]) * (u - c[0])
    d1 = (u - c[1]) * (u - c[1])
    d2 = (u - c[2]) * (u - c[2])
    d3 = (u - c[3]) * (u - c[3])
    d4 = (u - c[4]) * (u - c[4])
    m = min(d0, d1, d2, d3, d4)
    mu[0] = exp(k * (m - d0))
    mu[1] = exp(k * (m - d1))
    mu[2] = exp(k * (m - d2))
    mu[3] = exp(k * (m - d3))
    mu[4] = exp(k * (m - d4))


@jit
def fuzzy_output(fz: np.ndarray, axis: int, e: float, e_dot: float) -> float:
    """``FuzzySystem.evaluate`` of system ``axis`` (NaN for a NaN input)."""
    base = axis * FZ_SIZE
    k, inv_e, inv_r = fz[base], fz[base + 1], fz[base + 2]
    c = fz[base + 3:base + 8]
    u, v = e * inv_e, e_dot * inv_r
    if u != u or v != v:
        return np.nan
    mu = np.empty(5)
    nu = np.empty(5)
    _memberships(u, k, c, mu)
    _memberships(v, k, c, nu)
    m0, m1, m2, m3, m4 = mu[0], mu[1], mu[2], mu[3], mu[4]
    num = 0.0
    for j in range(5):
        row = base + 8 + 5 * j
        num += nu[j] * (m0 * fz[row] + m1 * fz[row + 1] + m2 * fz[row + 2]
                        + m3 * fz[row + 3] + m4 * fz[row + 4])
    out: float = num / ((m0 + m1 + m2 + m3 + m4) * (nu[0] + nu[1] + nu[2] + nu[3] + nu[4]))
    return out


@jit
def _solve3(a: np.ndarray, b: np.ndarray, scale: float, out: np.ndarray) -> bool:
    """``law_terms.solve3``; False where it raises ``singular``."""
    a00, a01, a02 = a[0], a[1], a[2]
    a10, a11, a12 = a[3], a[4], a[5]
    a20, a21, a22 = a[6], a[7], a[8]
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not (isfinite(det) and abs(det) > 1e-9 * scale and scale > 0.0):
        return False
    b0, b1, b2 = b[0], b[1], b[2]
    out[0] = (b0 * c00 + b1 * (a02 * a21 - a01 * a22) + b2 * (a01 * a12 - a02 * a11)) / det
    out[1] = (b0 * c01 + b1 * (a00 * a22 - a02 * a20) + b2 * (a02 * a10 - a00 * a12)) / det
    out[2] = (b0 * c02 + b1 * (a01 * a20 - a00 * a21) + b2 * (a00 * a11 - a01 * a10)) / det
    return True


@jit
def _schedule(g: np.ndarray, lam: np.ndarray, al1: np.ndarray, al2: np.ndarray,
              lam1: np.ndarray, lam2: np.ndarray, l2: np.ndarray) -> None:
    """``Bhsmc._scheduled`` for the tuner's ``lam`` (the gains are changed in place)."""
    if int(g[G_VARIANT]) == VARIANT_PAPER:
        for i in range(3):
            c = lam[i] / g[G_LAM1 + i]
            al1[i] = g[G_AL1 + i] * c
            al2[i] = g[G_AL2 + i] * c
            lam2[i] = g[G_LAM2 + i] * c
            lam1[i] = lam[i]
    else:
        for i in range(3):
            l2[i] *= lam[i] / g[G_LAM1 + i]


@jit
def _observe(s: np.ndarray, terms: np.ndarray, tc: float, dt: float, st: np.ndarray) -> None:
    """``Bhsmc._observe``: the drum's disturbance estimate from the previous step."""
    st[S_OBS_COUNT] += 1.0
    w = min(max(dt / tc, 1.0 / st[S_OBS_COUNT]), 1.0)
    res = 0.5 * (terms[38] + st[S_PREV_N + 2]) - st[S_PREV_U + 2]
    for k in range(6):
        acc = (s[6 + k] - st[S_PREV_S + 6 + k]) / dt
        res += 0.5 * (terms[12 + k] + st[S_PREV_M + 12 + k]) * acc
    st[S_DIST + 2] += w * (res - st[S_DIST + 2])


@jit
def _bhsmc(s: np.ndarray, r: np.ndarray, g: np.ndarray, lk: np.ndarray, st: np.ndarray,
           lam: np.ndarray, lam_given: bool, demand: np.ndarray, surf: np.ndarray) -> bool:
    """``Bhsmc.step`` (demand and surfaces; ``st`` advanced); False: it would raise."""
    al1 = g[G_AL1:G_AL1 + 3].copy()
    al2 = g[G_AL2:G_AL2 + 3].copy()
    lam1 = g[G_LAM1:G_LAM1 + 3].copy()
    lam2 = g[G_LAM2:G_LAM2 + 3].copy()
    l2 = g[G_L2:G_L2 + 6].copy()
    if lam_given:
        _schedule(g, lam, al1, al2, lam1, lam2, l2)
    z1 = np.empty(6)
    z2 = np.empty(6)
    xi = np.empty(6)
    for k in range(6):
        z1[k] = s[k] - r[k if k < 3 else 6 + k]
        z2[k] = s[6 + k] - r[3 + k if k < 3 else 9 + k]
        xi[k] = z2[k] + l2[k] * z1[k] + g[G_L1 + k] * st[S_INT_Z + k]
    terms = np.empty(66)
    if law_terms(s, lk, terms):  # type: ignore[no-untyped-call]
        return False
    dt = g[G_DT]
    observe = g[G_OBS_TC] > 0.0
    if observe and st[S_PREV_VALID] != 0.0:
        _observe(s, terms, g[G_OBS_TC], dt, st)
    amat = np.empty(9)
    rhs = np.empty(3)
    scale = 1.0
    for i in range(3):
        j = 3 + i
        si = al1[i] * xi[i] + al2[i] * xi[j]
        surf[6 + i] = si
        h1 = -terms[42 + i] - r[6 + i] + l2[i] * z2[i] + g[G_L1 + i] * z1[i]
        h2 = -terms[42 + j] - r[15 + i] + l2[j] * z2[j] + g[G_L1 + j] * z1[j]
        rhs[i] = (al1[i] * (h1 + g[G_B1 + i] * st[S_INT_XI + i])
                  + al2[i] * (h2 + g[G_B2 + i] * st[S_INT_XI + j])
                  + lam1[i] * si + lam2[i] * _sat(si / g[G_PHI + i]))
        e0i, e1i, e2i = terms[48 + i], terms[54 + i], terms[60 + i]
        e0j, e1j, e2j = terms[48 + j], terms[54 + j], terms[60 + j]
        amat[3 * i] = al1[i] * e0i + al2[i] * e0j
        amat[3 * i + 1] = al1[i] * e1i + al2[i] * e1j
        amat[3 * i + 2] = al1[i] * e2i + al2[i] * e2j
        scale *= (abs(al1[i]) * (abs(e0i) + abs(e1i) + abs(e2i))
                  + abs(al2[i]) * (abs(e0j) + abs(e1j) + abs(e2j)))
    u = np.empty(3)
    if not _solve3(amat, rhs, scale, u):
        return False
    for i in range(3):
        dh = st[S_DIST + i] if observe else 0.0
        demand[i] = -u[i] - dh
        if not isfinite(demand[i]) or abs(demand[i]) > g[G_DIV] * g[G_UMAX + i]:
            return False
    sat = np.empty(3, dtype=np.bool_)
    for i in range(3):
        lim = g[G_UMAX + i]
        c = min(max(demand[i], -lim), lim)
        sat[i] = c != demand[i]
        if observe:
            st[S_PREV_U + i] = c
    if observe:
        st[S_PREV_VALID] = 1.0
        st[S_PREV_S:S_PREV_S + 12] = s
        st[S_PREV_M:S_PREV_M + 36] = terms[0:36]
        st[S_PREV_N:S_PREV_N + 6] = terms[36:42]
    for i in range(3):
        if sat[i]:
            continue
        for k in (i, 3 + i):
            st[S_INT_Z + k] += dt * z1[k]
            st[S_INT_XI + k] += dt * xi[k]
    surf[0:6] = xi
    return True


@jit
def _lqr(s: np.ndarray, r: np.ndarray, g: np.ndarray, grid: np.ndarray, gains: np.ndarray,
         st: np.ndarray, demand: np.ndarray) -> bool:
    """``Lqr.step`` (demand; the integral advanced); False: it would raise."""
    e = np.empty(15)
    for i in range(3):
        e[i] = s[i] - r[i]
        e[6 + i] = s[6 + i] - r[3 + i]
        e[12 + i] = st[S_LQR_INT + i]
    e[3] = s[3] - r[9]
    e[4] = s[4] - r[10]
    e[5] = s[5]
    e[9] = s[9] - r[12]
    e[10] = s[10] - r[13]
    e[11] = s[11]
    psi = s[2]
    n = grid.shape[0]
    if psi <= grid[0]:
        kk = gains[0].copy()
    elif psi >= grid[n - 1]:
        kk = gains[n - 1].copy()
    else:
        i = np.searchsorted(grid, psi, side='right') - 1
        w = (psi - grid[i]) / (grid[i + 1] - grid[i])
        kk = np.empty((3, 15))
        for a in range(3):
            for b in range(15):
                k0 = gains[i, a, b]
                kk[a, b] = k0 + w * (gains[i + 1, a, b] - k0)
    hold = -g[G_MC] * g[G_G] * g[G_R] * cos(s[3]) * cos(s[4])
    ff0, ff1, ff2 = g[G_MX] * r[6], g[G_MY] * r[7], g[G_JPSI] * r[8] + hold
    for a in range(3):
        acc = 0.0
        for b in range(15):
            acc += kk[a, b] * e[b]
        demand[a] = (ff0 if a == 0 else ff1 if a == 1 else ff2) - acc
    for i in range(3):
        if not isfinite(demand[i]) or abs(demand[i]) > g[G_DIV] * g[G_UMAX + i]:
            return False
    for i in range(3):
        lim = g[G_UMAX + i]
        c = min(max(demand[i], -lim), lim)
        if c == demand[i]:
            st[S_LQR_INT + i] += g[G_DT] * e[i]
    return True


@jit
def run_steps(n: int, x: np.ndarray, kp: np.ndarray, lim: np.ndarray, substeps: int,
              dt: float, dist: np.ndarray, ref: np.ndarray, g: np.ndarray, lk: np.ndarray,
              st: np.ndarray, grid: np.ndarray, gains: np.ndarray, fz: np.ndarray,
              xs: np.ndarray, us: np.ndarray, ds: np.ndarray, sf: np.ndarray,
              em: np.ndarray, ku: np.ndarray, ec: np.ndarray, es: np.ndarray
              ) -> tuple[int, int]:
    """Run up to ``n`` steps; ``(steps committed, STOP_* code)``.

    ``x`` (the plant state), ``st`` (the law's state) and ``es`` (the payload estimator's,
    updated per step before the law when ``em[EM_ON]``; ``ku``, ``ec``: its unit-payload
    model and constants) hold the state after the last committed step; row ``k`` of ``xs,
    us, ds, sf`` the state of step ``k``, the command, the demand and the surfaces (s1, s2,
    S) answering it. A step whose estimate moves more than ``em[EM_TOL]`` from the law's
    model mass is not committed (``STOP_MODEL``): Python runs it and updates the model.
    """
    work = st.copy()
    est = es.copy()
    est_on = em[EM_ON] != 0.0
    u_psi = em[EM_U_PSI]
    scratch = np.empty(66)
    x_next = np.empty(12)
    applied = np.empty(3)
    demand = np.empty(3)
    surf = np.zeros(9)
    u = np.empty(3)
    kind = int(g[G_KIND])
    adaptive = g[G_ADAPTIVE] != 0.0
    max_swing = g[G_MAX_SWING]
    for k in range(n):
        work[:] = st
        r = ref[k]
        for i in range(12):
            if not isfinite(x[i]):
                return k, STOP_LAW
        if abs(x[3]) > max_swing or abs(x[4]) > max_swing:
            return k, STOP_LAW
        if est_on:
            est[:] = es
            if not estimator_update(x, u_psi, dt, ku, ec, est, scratch):
                return k, STOP_LAW
            if not abs(est[E_MASS] - em[EM_MODEL_MC]) <= em[EM_TOL]:
                return k, STOP_MODEL
        if kind == KIND_LQR:
            ok = _lqr(x, r, g, grid, gains, work, demand)
        else:
            lam = work[S_LAM:S_LAM + 3].copy()
            ok = _bhsmc(x, r, g, lk, work, lam, adaptive and work[S_LAM_VALID] != 0.0,
                        demand, surf)
        if not ok:
            return k, STOP_LAW
        for i in range(3):
            lmax = g[G_UMAX + i]
            u[i] = min(max(demand[i], -lmax), lmax)
        if adaptive:
            for i in range(3):
                v = fz[3 * FZ_SIZE + i] * fuzzy_output(fz, i, x[i] - r[i], x[6 + i] - r[3 + i])
                if not (isfinite(v) and v > 0.0 and g[G_LAM_LO + i] <= v <= g[G_LAM_HI + i]):
                    return k, STOP_LAMBDA1
                work[S_LAM + i] = v
            work[S_LAM_VALID] = 1.0
        if plant_step(x, u, dist[k], lim, kp, dt, substeps,  # type: ignore[no-untyped-call]
                      x_next, applied):
            return k, STOP_PLANT
        xs[k] = x
        us[k] = u
        ds[k] = demand
        sf[k] = surf
        x[:] = x_next
        st[:] = work
        if est_on:
            es[:] = est
            u_psi = u[2]
    return n, STOP_DONE
