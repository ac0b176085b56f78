#!/usr/bin/env python3
"""Derive the 6-DOF crane model from its Lagrangian with sympy and generate the fast path.

Development tool (needs sympy, the package's ``test`` extra). It

1. builds the Lagrangian of ``docs/contract.md`` section 2: kinematics (2)-(4), kinetic energy (6),
   dissipation (7) and the corrected potential ``E = -m_c g z_c + 1/2 rho (delta + dd)^2``
   with ``l = delta + dd + r (thx + psi)``;
2. derives ``M = d^2 T / d qd^2``, the Euler-Lagrange bias ``h = C(q, qd) qd + G(q)`` (with
   ``C`` in Christoffel form) and ``G = dE/dq``, and checks them against the closed forms
   ``M = diag(m_t, m_t + m_b, J, 0, 0, 0) + m_c Jc^T Jc`` and ``C = m_c Jc^T dJc/dt``;
3. writes ``crane_ros/plant/_model_generated.py``: straight-line scalar ``math`` code (sympy
   ``cse``) for M, h and an unrolled LDL^T solve of ``M qdd = (u, 0, 0, 0) - D qd - h``;
4. writes ``crane_ros/plant/_model_kernel_generated.py``: the same accelerations as numba source
   (decorated with ``crane_ros.plant.jit.jit``) and the compiled plant step around them (input
   limits, disturbance, RK4 with sub-steps, validity checks as a fault code).

Usage::

    python scripts/derive_model.py            # (re)write both generated modules
    python scripts/derive_model.py --check    # exit 1 if either differs from a fresh run
"""

from __future__ import annotations

import argparse
from functools import lru_cache
from pathlib import Path
import sys

import sympy as sp

__all__ = ['KERNEL_OUTPUT', 'OUTPUT', 'derive', 'generate', 'generate_kernel', 'main']

OUTPUT = Path(__file__).resolve().parent.parent / 'crane_ros' / 'plant' / '_model_generated.py'
#: The compiled plant step (numba source, compiled by crane_ros.plant.jit when it is imported).
KERNEL_OUTPUT = OUTPUT.with_name('_model_kernel_generated.py')

# Parameter tuple layout shared with crane_ros.plant.model.CraneParams._k
PARAM_NAMES = ('m_t', 'm_b', 'm_c', 'J', 'r', 'rho', 'dd', 'g',
               'eta_t', 'eta_b', 'eta_m', 'eta_r')


@lru_cache(maxsize=1)
def derive() -> dict:
    """Derive the model symbolically.

    Returns
    -------
    dict
        ``q``, ``qd`` (coordinate and velocity symbols), ``params`` (dict name -> symbol),
        ``pc`` (payload position), ``T``, ``E``, ``Phi``, ``M`` (6x6), ``C`` (6x6 Christoffel
        form), ``G`` (6,), ``h`` (= C qd + G from Euler-Lagrange), ``D`` (6x6).
    """
    q = sp.symbols('x y psi thx thy delta', real=True)
    qd = sp.symbols('xd yd psid thxd thyd deltad', real=True)
    par = {n: sp.Symbol(n, positive=True) for n in PARAM_NAMES}
    m_t, m_b, m_c, J, r, rho, dd, g = (par[n] for n in PARAM_NAMES[:8])
    eta_t, eta_b, eta_m, eta_r = (par[n] for n in PARAM_NAMES[8:])
    x, y, psi, thx, thy, delta = q
    xd, yd, psid, _thxd, _thyd, deltad = qd

    l_expr = delta + dd + r * (thx + psi)
    pc = sp.Matrix([
        x + l_expr * sp.sin(thx) + r * sp.cos(thx),                       # (2)
        y + l_expr * sp.sin(thy) * sp.cos(thx),                           # (3)
        l_expr * sp.cos(thy) * sp.cos(thx) - r * sp.sin(thx) * sp.cos(thy),  # (4), Z down
    ])
    qv = sp.Matrix(q)
    qdv = sp.Matrix(qd)
    jc = pc.jacobian(qv)
    vc = jc * qdv
    T = (J / 2 * psid**2 + m_c / 2 * (vc.T * vc)[0]
         + m_t / 2 * (xd**2 + yd**2) + m_b / 2 * yd**2)                  # (6)
    E = -m_c * g * pc[2] + rho / 2 * (delta + dd)**2                       # corrected (5)
    Phi = (eta_m / 2 * psid**2 + eta_r / 2 * deltad**2
           + eta_t / 2 * xd**2 + eta_b / 2 * yd**2)                        # (7)
    L = T - E
    n = len(q)
    M = sp.hessian(T, qd)
    M = M.applyfunc(sp.simplify)
    # Euler-Lagrange: d/dt dL/dqd - dL/dq = M qdd + h(q, qd); h = (d/dq dL/dqd) qd - dL/dq
    dl_dqd = [sp.diff(L, v) for v in qd]
    h = sp.Matrix([sum(sp.diff(dl_dqd[k], q[j]) * qd[j] for j in range(n)) - sp.diff(L, q[k])
                   for k in range(n)])
    G = sp.Matrix([sp.diff(E, v) for v in q])
    # Christoffel form C_kj = sum_i 1/2 (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) qd_i
    dM = [M.diff(v) for v in q]
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            C[k, j] = sum(sp.Rational(1, 2) * (dM[i][k, j] + dM[j][k, i] - dM[k][i, j]) * qd[i]
                          for i in range(n))
    D = sp.hessian(Phi, qd)
    return dict(q=q, qd=qd, params=par, l=l_expr, pc=pc, jc=jc, T=T, E=E, Phi=Phi, M=M, C=C,
                G=G, h=h, D=D)


def verify(d: dict) -> list[str]:
    """Check the derivation against the closed forms; return a list of failures (empty: ok)."""
    par = d['params']
    q, qd, jc = d['q'], d['qd'], d['jc']
    failures = []
    m0 = sp.diag(par['m_t'], par['m_t'] + par['m_b'], par['J'], 0, 0, 0)
    if sp.simplify(d['M'] - m0 - par['m_c'] * jc.T * jc) != sp.zeros(6, 6):
        failures.append('M != diag + m_c Jc^T Jc')
    jdot = sp.zeros(3, 6)
    for i in range(6):
        jdot += jc.diff(q[i]) * qd[i]
    if sp.simplify(d['C'] - par['m_c'] * jc.T * jdot) != sp.zeros(6, 6):
        failures.append('Christoffel C != m_c Jc^T dJc/dt')
    if sp.simplify(d['C'] * sp.Matrix(qd) + d['G'] - d['h']) != sp.zeros(6, 1):
        failures.append('Euler-Lagrange bias h != C qd + G')
    want_d = sp.diag(par['eta_t'], par['eta_b'], par['eta_m'], 0, 0, par['eta_r'])
    if sp.simplify(d['D'] - want_d) != sp.zeros(6, 6):
        failures.append('D != diag(eta_t, eta_b, eta_m, 0, 0, eta_r)')
    return failures


def _scalar_form(d: dict, exprs: list) -> tuple[list, dict]:
    """Rewrite expressions in the code symbols q0..q5, v0..v5, sx, cx, sy, cy, l, st.

    ``l`` is the cable length, ``st = delta + dd`` the cable stretch; the angles then only
    appear through their sines and cosines, which are reduced modulo ``s^2 + c^2 = 1``.
    """
    q, qd, par = d['q'], d['qd'], d['params']
    sx, cx, sy, cy, lsym, st = sp.symbols('sx cx sy cy l st', real=True)
    qs = sp.symbols('q0:6', real=True)
    vs = sp.symbols('v0:6', real=True)
    thx, thy, delta = q[3], q[4], q[5]
    # the elastic term rho (delta + dd) is the only place delta appears outside l
    elastic = par['rho'] * (delta + par['dd'])
    sub_delta = {delta: lsym - par['dd'] - par['r'] * (thx + q[2])}
    trig = {sp.sin(thx): sx, sp.cos(thx): cx, sp.sin(thy): sy, sp.cos(thy): cy}
    pyth = [sx**2 + cx**2 - 1, sy**2 + cy**2 - 1]
    ren = dict(zip(q, qs))
    ren.update(zip(qd, vs))
    out = []
    for e in exprs:
        n_el = sp.expand(e).coeff(par['rho'])
        e = sp.expand(e - par['rho'] * n_el)
        e = sp.expand(sp.expand_trig(e)).subs(trig)
        e = sp.expand(e.subs(sub_delta))
        if e.has(sx, sy, cx, cy):
            e = sp.reduced(e, pyth, sx, sy, cx, cy, order='lex')[1]
        e = sp.factor_terms(sp.expand(e))
        if n_el != 0:
            if sp.expand(par['rho'] * n_el - elastic) != 0:
                raise RuntimeError(f'unexpected stiffness term {par["rho"] * n_el}')
            e = e + par['rho'] * st
        out.append(e.subs(ren))
    return out, dict(sx=sx, cx=cx, sy=sy, cy=cy, l=lsym, st=st, qs=qs, vs=vs)


def _fmt(e) -> str:
    return sp.pycode(e, fully_qualified_modules=False).replace('math.', '')


def _accel_parts(d: dict) -> dict:
    """The pieces of the scalar code: parameter unpacking, sin/cos/l prelude, cse body, M,
    h, right-hand side and the unrolled solve (lists of source lines, 4-space indent)."""
    M, h = d['M'], d['h']
    upper = [(i, j) for i in range(6) for j in range(i, 6)]
    exprs = [M[i, j] for i, j in upper] + list(h)
    exprs, s = _scalar_form(d, exprs)
    leftover = set().union(*(e.free_symbols for e in exprs)) & (
        set(d['q']) | set(s['qs']) | {d['params']['dd']})
    if leftover:
        raise RuntimeError(f'coordinates left after substitution: {leftover}')
    m_exprs = exprs[:len(upper)]
    h_exprs = exprs[len(upper):]
    zero = {(i, j) for (i, j), e in zip(upper, m_exprs) if e == 0}
    repl, reduced = sp.cse(m_exprs + h_exprs, symbols=sp.numbered_symbols('t'),
                           optimizations='basic')
    rm = reduced[:len(upper)]
    rh = reduced[len(upper):]

    trig = [
        '    sx = sin(q3)',
        '    cx = cos(q3)',
        '    sy = sin(q4)',
        '    cy = cos(q4)',
        '    st = q5 + dd',
        '    l = st + r * (q3 + q2)',
    ]
    body = [f'    {sym} = {_fmt(e)}' for sym, e in repl]
    m_lines = []
    mname = {}
    for (i, j), e in zip(upper, rm):
        if (i, j) in zero:
            continue
        mname[(i, j)] = f'm{i}{j}'
        m_lines.append(f'    m{i}{j} = {_fmt(e)}')
    h_lines = [f'    h{k} = {_fmt(e)}' for k, e in enumerate(rh)]

    # right-hand side: (f, 0, 0, 0) - D v - h
    damp = {0: 'eta_t', 1: 'eta_b', 2: 'eta_m', 5: 'eta_r'}
    rhs = []
    for k in range(6):
        terms = []
        if k < 3:
            terms.append(f'f{k}')
        if k in damp:
            terms.append(f'- {damp[k]} * v{k}')
        terms.append(f'- h{k}')
        rhs.append(f"    b{k} = {' '.join(terms).lstrip('+ ')}")
    return dict(trig=trig, body=body, m_lines=m_lines, h_lines=h_lines, rhs=rhs,
                mname=mname, solve=_ldl_lines(mname))


def generate(d: dict | None = None) -> str:
    """Return the source text of ``crane_ros/plant/_model_generated.py``."""
    d = derive() if d is None else d
    a = _accel_parts(d)
    pre = [f"    {', '.join(PARAM_NAMES)} = k", *a['trig']]
    terms_fn = _terms_fn(pre, a['body'], a['m_lines'], a['h_lines'], a['mname'])
    src = [
        '"""Generated by scripts/derive_model.py from the Lagrangian: do not edit by hand.',
        '',
        'accel(q0..q5, v0..v5, f0, f1, f2, k) -> qdd (6-tuple) solves',
        'M(q) qdd = (f, 0, 0, 0) - D v - (C(q, v) v + G(q)) with an unrolled LDL^T',
        f"factorisation; k = ({', '.join(PARAM_NAMES)}).",
        'terms(q0..q5, v0..v5, k) -> (M upper triangle row-major (21), h = C v + G (6)).',
        '"""',
        '# flake8: noqa',
        '',
        'from math import cos, sin',
        '',
        "__all__ = ['accel', 'terms', 'PARAM_NAMES']",
        '',
        f'PARAM_NAMES = {PARAM_NAMES!r}',
        '',
        '',
        'def accel(q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5, f0, f1, f2, k):',
        *pre, *a['body'], *a['m_lines'], *a['h_lines'], *a['rhs'], *a['solve'],
        '',
        '',
        *terms_fn,
        '',
    ]
    return '\n'.join(src)


# The plant step around the generated accelerations: ZOH input clipped to the effort limits,
# disturbance added, RK4 with sub-steps (the operation order of crane_ros.plant.model._rk4), the
# all-NaN rule of the scalar path and crane_ros.plant.model.check_state's tests as a return code.
_PLANT_STEP = """

@jit
def plant_step(x, u, fext, lim, k, dt, substeps, out, applied):
    for i in range(3):
        w = u[i]
        if w < -lim[i]:
            w = -lim[i]
        if w > lim[i]:
            w = lim[i]
        applied[i] = w
    f0 = applied[0] + fext[0]
    f1 = applied[1] + fext[1]
    f2 = applied[2] + fext[2]
    q0, q1, q2, q3, q4, q5 = x[0], x[1], x[2], x[3], x[4], x[5]
    v0, v1, v2, v3, v4, v5 = x[6], x[7], x[8], x[9], x[10], x[11]
    h = dt / substeps
    h2 = 0.5 * h
    h6 = h / 6.0
    for _ in range(substeps):
        a0, a1, a2, a3, a4, a5 = accel(q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5,
                                       f0, f1, f2, k)
        w0, w1, w2 = v0 + h2 * a0, v1 + h2 * a1, v2 + h2 * a2
        w3, w4, w5 = v3 + h2 * a3, v4 + h2 * a4, v5 + h2 * a5
        b0, b1, b2, b3, b4, b5 = accel(q0 + h2 * v0, q1 + h2 * v1, q2 + h2 * v2,
                                       q3 + h2 * v3, q4 + h2 * v4, q5 + h2 * v5,
                                       w0, w1, w2, w3, w4, w5, f0, f1, f2, k)
        y0, y1, y2 = v0 + h2 * b0, v1 + h2 * b1, v2 + h2 * b2
        y3, y4, y5 = v3 + h2 * b3, v4 + h2 * b4, v5 + h2 * b5
        c0, c1, c2, c3, c4, c5 = accel(q0 + h2 * w0, q1 + h2 * w1, q2 + h2 * w2,
                                       q3 + h2 * w3, q4 + h2 * w4, q5 + h2 * w5,
                                       y0, y1, y2, y3, y4, y5, f0, f1, f2, k)
        z0, z1, z2 = v0 + h * c0, v1 + h * c1, v2 + h * c2
        z3, z4, z5 = v3 + h * c3, v4 + h * c4, v5 + h * c5
        d0, d1, d2, d3, d4, d5 = accel(q0 + h * y0, q1 + h * y1, q2 + h * y2,
                                       q3 + h * y3, q4 + h * y4, q5 + h * y5,
                                       z0, z1, z2, z3, z4, z5, f0, f1, f2, k)
        q0 += h6 * (v0 + 2.0 * (w0 + y0) + z0)
        q1 += h6 * (v1 + 2.0 * (w1 + y1) + z1)
        q2 += h6 * (v2 + 2.0 * (w2 + y2) + z2)
        q3 += h6 * (v3 + 2.0 * (w3 + y3) + z3)
        q4 += h6 * (v4 + 2.0 * (w4 + y4) + z4)
        q5 += h6 * (v5 + 2.0 * (w5 + y5) + z5)
        v0 += h6 * (a0 + 2.0 * (b0 + c0) + d0)
        v1 += h6 * (a1 + 2.0 * (b1 + c1) + d1)
        v2 += h6 * (a2 + 2.0 * (b2 + c2) + d2)
        v3 += h6 * (a3 + 2.0 * (b3 + c3) + d3)
        v4 += h6 * (a4 + 2.0 * (b4 + c4) + d4)
        v5 += h6 * (a5 + 2.0 * (b5 + c5) + d5)
    out[0], out[1], out[2], out[3], out[4], out[5] = q0, q1, q2, q3, q4, q5
    out[6], out[7], out[8], out[9], out[10], out[11] = v0, v1, v2, v3, v4, v5
    for i in range(12):
        if not isfinite(out[i]):
            for j in range(12):
                out[j] = nan
            return FAULT_NON_FINITE
    stretch = q5 + k[6]
    if stretch < 0.0:
        return FAULT_SLACK_ROPE
    lc = q5 + k[6] + k[4] * (q3 + q2)
    if lc < k[12]:
        return FAULT_CABLE_TOO_SHORT
    if lc > k[13]:
        return FAULT_CABLE_TOO_LONG
    return 0
"""


def generate_kernel(d: dict | None = None) -> str:
    """Return the source text of ``crane_ros/plant/_model_kernel_generated.py`` (numba)."""
    d = derive() if d is None else d
    a = _accel_parts(d)
    pre = [f'    {name} = k[{i}]' for i, name in enumerate(PARAM_NAMES)] + a['trig']
    src = [
        '"""Generated by scripts/derive_model.py from the Lagrangian: do not edit by hand.',
        '',
        'The compiled plant step (numba, crane_ros.plant.jit): the accelerations of',
        'crane_ros.plant._model_generated.accel from the same derivation, k a float64 array',
        f"({', '.join(PARAM_NAMES)}, min_cable_length, max_cable_length).",
        'plant_step(x, u, fext, lim, k, dt, substeps, out, applied) -> fault code clips u to',
        '+-lim into applied, takes substeps RK4 steps of dt / substeps with u + fext into out',
        '(all NaN if any entry is not finite) and returns 0 or a FAULT_* code of the result',
        '(the tests of crane_ros.plant.model.check_state).',
        'law_terms(s, k, out) -> 0 | 1: M (6x6), n = C v + D v + G, M^-1 n and the first three',
        'columns of M^-1 into out (66,) for the control laws; 1 if M is not positive definite.',
        '"""',
        '# flake8: noqa',
        '',
        'from math import cos, isfinite, nan, sin',
        '',
        'from crane_ros.plant.jit import jit',
        '',
        "__all__ = ['FAULT_CODES', 'PARAM_NAMES', 'accel', 'law_terms', 'plant_step']",
        '',
        f'PARAM_NAMES = {PARAM_NAMES!r}',
        'FAULT_NON_FINITE = 1',
        'FAULT_SLACK_ROPE = 2',
        'FAULT_CABLE_TOO_SHORT = 3',
        'FAULT_CABLE_TOO_LONG = 4',
        "FAULT_CODES = {1: 'non_finite', 2: 'slack_rope', 3: 'cable_too_short',",
        "               4: 'cable_too_long'}",
        '',
        '',
        '@jit',
        'def accel(q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5, f0, f1, f2, k):',
        *pre, *a['body'], *a['m_lines'], *a['h_lines'], *a['rhs'], *a['solve'],
        *_PLANT_STEP.split('\n')[:-1],
        *_law_terms_lines(a),
        '',
    ]
    return '\n'.join(src)


def _ldl_lines(mname: dict) -> list[str]:
    """Unrolled LDL^T solve of the symmetric system with entries ``mname`` (upper, row-major).

    Structural zeros (absent from ``mname``) and their fill-in are tracked and skipped.
    """
    lines, lnz = _ldl_factor_lines(mname)
    lines += _ldl_subst_lines(lnz, 'b', 'z', 'a')
    lines.append('    return a0, a1, a2, a3, a4, a5')
    return lines


def _ldl_factor_lines(mname: dict, pivot_check: str | None = None) -> tuple[list[str], dict]:
    """The factorisation part of :func:`_ldl_lines` and its structural nonzeros of L.

    ``pivot_check``: a statement run (``if not d_j > 0.0``) for a pivot that is not positive.
    """
    n = 6
    a = {}
    for (i, j), nm in mname.items():
        a[(i, j)] = nm
        a[(j, i)] = nm
    lines = []
    lnz = {}          # (i, j), i > j -> name of L_ij if structurally nonzero
    for j in range(n):
        # d_j = a_jj - sum_k L_jk^2 d_k
        terms = [f'L{j}{k} * w{j}{k}' for k in range(j) if (j, k) in lnz]
        lines.append(f'    d{j} = {a[(j, j)]}' + ''.join(f' - {t}' for t in terms))
        if pivot_check is not None:
            lines += [f'    if not d{j} > 0.0:', f'        {pivot_check}']
        lines.append(f'    id{j} = 1.0 / d{j}')
        for i in range(j + 1, n):
            # w_ij = L_ij d_j (unscaled); L_ij = (a_ij - sum_k L_ik L_jk d_k) / d_j
            terms = [f'L{i}{k} * w{j}{k}' for k in range(j) if (i, k) in lnz and (j, k) in lnz]
            base = a.get((i, j))
            if base is None and not terms:
                continue
            expr = (base or '') + ''.join(f' - {t}' for t in terms)
            expr = expr.lstrip(' ')
            if expr.startswith('- '):
                expr = '-' + expr[2:]
            lines.append(f'    w{i}{j} = {expr}')
            lines.append(f'    L{i}{j} = w{i}{j} * id{j}')
            lnz[(i, j)] = True
    return lines, lnz


def _ldl_subst_lines(lnz: dict, b: str, z: str, out: str) -> list[str]:
    """Forward and backward substitution of one right-hand side ``b0..b5`` into ``out0..5``."""
    n = 6
    lines = []
    # forward: L z = b
    for i in range(n):
        terms = [f'L{i}{k} * {z}{k}' for k in range(i) if (i, k) in lnz]
        lines.append(f'    {z}{i} = {b}{i}' + ''.join(f' - {t}' for t in terms))
    # diagonal and backward: L^T a = D^-1 z
    for i in reversed(range(n)):
        terms = [f'L{k}{i} * {out}{k}' for k in range(i + 1, n) if (k, i) in lnz]
        lines.append(f'    {out}{i} = {z}{i} * id{i}' + ''.join(f' - {t}' for t in terms))
    return lines


def _law_terms_lines(a: dict) -> list[str]:
    """``law_terms(s, k, out) -> 0 | 1``: the control laws' model terms and solves.

    ``out`` (66,): M (6x6 row-major), ``n = C v + D v + G`` (6), then ``M^-1 n`` and the
    first three columns of ``M^-1`` (6 each); 1 (nothing written) if a pivot of the LDL^T
    factorisation is not positive.
    """
    damp = {0: 'eta_t', 1: 'eta_b', 2: 'eta_m', 5: 'eta_r'}
    n_lines = [f'    n{k} = h{k} + {damp[k]} * v{k}' if k in damp else f'    n{k} = h{k}'
               for k in range(6)]
    factor, lnz = _ldl_factor_lines(a['mname'], pivot_check='return 1')
    solves = []
    for col, b in enumerate(('n', 'e0', 'e1', 'e2')):
        if col:
            solves += [f'    {b}{i} = {1.0 if i == col - 1 else 0.0}' for i in range(6)]
        solves += _ldl_subst_lines(lnz, b, f'y{col}', f'x{col}')
    mname = a['mname']
    writes = []
    for i in range(6):
        for j in range(6):
            ij = (min(i, j), max(i, j))
            writes.append(f'    out[{6 * i + j}] = {mname.get(ij, "0.0")}')
    writes += [f'    out[{36 + k}] = n{k}' for k in range(6)]
    writes += [f'    out[{42 + 6 * col + k}] = x{col}{k}' for col in range(4) for k in range(6)]
    pre = ([f'    {name} = k[{i}]' for i, name in enumerate(PARAM_NAMES)]
           + [f'    q{i} = s[{i}]' for i in range(6)]
           + [f'    v{i} = s[{6 + i}]' for i in range(6)] + a['trig'])
    return ['', '', '@jit', 'def law_terms(s, k, out):', *pre, *a['body'], *a['m_lines'],
            *a['h_lines'], *n_lines, *factor, *solves, *writes, '    return 0']


def _terms_fn(pre, body, m_lines, h_lines, mname) -> list[str]:
    upper = [(i, j) for i in range(6) for j in range(i, 6)]
    mlist = ', '.join(mname.get(ij, '0.0') for ij in upper)
    hlist = ', '.join(f'h{k}' for k in range(6))
    return ['def terms(q0, q1, q2, q3, q4, q5, v0, v1, v2, v3, v4, v5, k):',
            *pre, *body, *m_lines, *h_lines,
            f'    return ({mlist}), ({hlist})']


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('--check', action='store_true',
                    help='only compare the generated files with a fresh derivation')
    ap.add_argument('--no-verify', action='store_true',
                    help='skip the (slow) symbolic check against the closed forms')
    args = ap.parse_args(argv)
    d = derive()
    if not args.no_verify:
        failures = verify(d)
        if failures:
            print('derivation check FAILED: ' + '; '.join(failures), file=sys.stderr)
            return 1
        print('derivation check ok: M, Christoffel C, G, D match the closed forms')
    outputs = {OUTPUT: generate(d), KERNEL_OUTPUT: generate_kernel(d)}
    if args.check:
        stale = [path for path, src in outputs.items()
                 if not path.exists() or path.read_text() != src]
        for path in stale:
            print(f'{path} is out of date: run scripts/derive_model.py', file=sys.stderr)
        if stale:
            return 1
        print(f"{', '.join(str(path) for path in outputs)} up to date")
        return 0
    for path, src in outputs.items():
        path.write_text(src)
        print(f'wrote {path}')
    return 0

if __name__ == '__main__':
    sys.exit(main())
