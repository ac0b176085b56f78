#!/usr/bin/env python3
"""Design the ``tuned`` BHSMC gain set (reproducible; see docs/controller.md).

Method: on the sliding surface ``S = alpha1 xi1 + alpha2 xi2 = 0`` (with ``int S = 0``) the
closed loop linearised at rest splits into three decoupled axis pairs (x, thx), (y, thy),
(psi, delta). With ``k = alpha2 / alpha1`` and ``xi = Z2 + L2 Z1 + L1 int Z1`` the pair's
zero dynamics have the characteristic polynomial

* swing pairs (pendulum length ``L``, unactuated equation ``x'' + L th'' + g th = 0``)::

      (L - k) s^4 + (L L2e - k L2t) s^3 + (L L1e + g - k L1t) s^2 + g L2e s + g L1e

* hoist pair (axial equation ``r psi'' + delta'' + c delta' + w^2 delta = 0``,
  ``w^2 = rho / m_c``, ``c = eta_r / m_c``)::

      (1 - k r) s^4 + (c + L2p - k r L2d) s^3 + (w^2 + c L2p + L1p - k r L1d) s^2
      + (w^2 L2p + c L1p) s + w^2 L1p

The swing-pair gains ``(k, L1e, L2e, L1t, L2t)`` and the x/y reaching dynamics (double pole
at ``-rho_s``: ``lambda1 = 2 rho_s - lambda2/phi``, ``beta = rho_s^2``) are designed with
``scipy.optimize`` (Nelder-Mead, two stages of MAXFEV evaluations each, deterministic) on the
*robustness set*: the full closed loop (plant + law, 24 states) linearised at rest for the
plants of ``crane_ros.analysis.acceptance.ROBUSTNESS_CASES`` (payload mass and cable stiffness +-30
% in the plant, controller nominal) and the drum angles ``PSI_DESIGN`` (cable 0.11 .. 7.9 m).
Cost: the worst decay rate over that set, each divided by ``min(1, 0.5 sqrt(g / L))`` (a
long pendulum cannot decay fast), plus a mild penalty on gains far from 5. The slow real
zero-dynamics pole of the old design (-0.29 1/s at every cable length) and the
short-cable instability under a 30 % lighter plant (+3.6 1/s at psi = 0) are gone: worst decay
0.64 1/s up to 2.5 m of cable, 0.56 at 4.8 m (``--check``). Run time of ``--design``: about
5 min on the shared 2-core machine (2 x 300 evaluations of 25 linearisations); the result is
the ``tuned`` set. The hoist pair (no dependence on L) places four poles at ``-P_HOIST``
exactly. ``python scripts/design_gains.py`` prints the gains and the YAML.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import signal

G = 9.81
L_RANGE = (0.16, 5.0)      # [m] cable lengths of the paper's scenarios (psi 0 .. 15 rad)
L_EVAL = (0.5, 2.5, 4.8)   # [m] cable lengths at which the linear response is scored
MIN_DECAY = 0.25           # [1/s] required decay rate of the swing-pair zero dynamics
SAMPLES = 3000             # random-search candidates
SEED = 0
V_MAX, A_MAX, J_MAX = 3.0, 1.0, 2.0   # default x/y S-curve limits (config/controller.yaml)
P_HOIST = 4.0              # [rad/s] hoist-pair zero-dynamics poles (< sqrt(rho/m_c))
K_HOIST = -1.0             # alpha2/alpha1 of the hoist pair (opposite sign to the paper)
LAMBDA1 = (10.0, 10.0, 10.0)   # [1/s] linear reaching gain
LAMBDA2 = (1.0, 1.0, 1.0)      # switching gain
PHI = (0.1, 0.1, 0.1)          # boundary layer
BETA = 100.0                   # [1/s^2] (1-gamma)^p Xi: S dynamics (s + 10)^2


def swing_poly(L, k, l1e, l2e, l1t, l2t):
    """Characteristic polynomial of a swing pair's zero dynamics (highest power first)."""
    return [L - k, L * l2e - k * l2t, L * l1e + G - k * l1t, G * l2e, G * l1e]


def hoist_poly(k, l1p, l2p, l1d, l2d, r=0.31, m_c=5000.0, rho=3e5, eta_r=260.0):
    """Characteristic polynomial of the (psi, delta) pair's zero dynamics."""
    w2, c = rho / m_c, eta_r / m_c
    return [1 - k * r, c + l2p - k * r * l2d, w2 + c * l2p + l1p - k * r * l1d,
            w2 * l2p + c * l1p, w2 * l1p]


def abscissa(poly):
    return float(np.max(np.roots(poly).real))


def _swing_response(L, k, gains, acc, dt):
    """Linear response (position error, swing) of a swing pair to the reference accel."""
    l1e, l2e, l1t, l2t = gains
    den = swing_poly(L, k, l1e, l2e, l1t, l2t)
    t = np.arange(len(acc)) * dt
    _, e, _ = signal.lsim(([k, k * l2t, k * l1t], den), acc, t)
    _, th, _ = signal.lsim(([-1.0, -l2e, -l1e], den), acc, t)
    return e, th


PSI_DESIGN = (0.0, 2.0, 6.0, 15.0, 25.0)   # [rad] drum angles of the robust design
MAXFEV = 300                               # Nelder-Mead evaluations per stage
# start of stage 1: the previous (random-search) tuned swing gains, lambda1 = 10
START = (1.4452, 1.4956, 6.1795, 17.6309, 1.9609, 10.0)


def robust_gains(p, base=None, stage=2):
    """Gains from the log-parameters ``p`` (stage 1: lambda1 free, stage 2: double pole)."""
    from dataclasses import replace

    from crane_ros.control.bhsmc import TUNED_GAINS

    g0 = TUNED_GAINS if base is None else base
    k = -float(np.exp(p[0]))
    l1e, l2e, l1t, l2t = (float(v) for v in np.exp(p[1:5]))
    g1, g2 = list(g0.Gamma1), list(g0.Gamma2)
    g1[0] = g1[1] = l1e
    g1[3] = g1[4] = l1t
    g2[0] = g2[1] = l2e
    g2[3] = g2[4] = l2t
    out = replace(g0, Gamma1=tuple(g1), Gamma2=tuple(g2), alpha2=(k, k, g0.alpha2[2]))
    if stage == 1:
        lam = float(np.exp(p[5]))
        return replace(out, lambda1=(lam, lam, g0.lambda1[2]))
    rho = float(np.exp(p[5]))
    lam, beta = 2.0 * rho - LAMBDA2[0] / PHI[0], rho * rho
    return replace(out, lambda1=(lam, lam, g0.lambda1[2]), xi=(beta, beta, BETA),
                   xi2=(beta, beta, BETA), xi3=(beta, beta, BETA))


def _rest(psi: float) -> np.ndarray:
    """The closed-loop state (plant 12, int Z1 6, int xi 6) at rest with the drum at ``psi``."""
    from crane_ros.plant import model
    z0 = np.zeros(24)
    z0[:12] = model.rest_state(0.0, 0.0, psi)
    return z0


def _unsaturated_law(gains, crane, psi: float, z):
    """One BHSMC step without saturation at closed-loop state ``z`` (reference at rest)."""
    from crane_ros.control.bhsmc import Bhsmc
    law = Bhsmc(gains, crane, u_max=(1e12,) * 3, divergence_factor=1e12, max_swing=10.0)
    law.int_z = list(z[12:18])
    law.int_xi = list(z[18:24])
    return law.step(z[:12], [0.0, 0.0, psi], [0.0] * 3, [0.0] * 3)


def _closed_loop_jacobian(gains, ctl, plant, psi: float, off, h: float) -> np.ndarray:
    """Central-difference Jacobian at rest of plant ``plant`` driven by the law on model
    ``ctl``, its demand shifted by ``off``."""
    from crane_ros.plant import model

    def field(z):
        out = _unsaturated_law(gains, ctl, psi, z)
        z1 = z[:6] - np.r_[0.0, 0.0, psi, 0.0, 0.0, 0.0]
        return np.r_[model.dynamics(0.0, z[:12], np.array(out.demand) + off, plant), z1,
                     out.s1, out.s2]

    z0 = _rest(psi)
    jac = np.zeros((24, 24))
    for i in range(24):
        e = np.zeros(24)
        e[i] = h
        jac[:, i] = (field(z0 + e) - field(z0 - e)) / (2 * h)
    return jac


def mismatch_eigenvalues(gains, psi, plant, h=1e-6):
    """Eigenvalues of plant ``plant`` + the law with its nominal model, linearised at rest.

    The drum's holding torque is matched (the observer's job), and the six structural zero
    eigenvalues (see :func:`closed_loop_eigenvalues`) are dropped.
    """
    from crane_ros.plant import model

    ctl = model.CraneParams()
    z0 = _rest(psi)
    off = (np.array([0.0, 0.0, -plant.m_c * plant.g * plant.r])
           - np.array(_unsaturated_law(gains, ctl, psi, z0).demand))
    jac = _closed_loop_jacobian(gains, ctl, plant, psi, off, h)
    ev = np.linalg.eigvals(jac)
    return ev[np.argsort(np.abs(ev))[6:]]


def robust_decay(gains, psis=PSI_DESIGN, normalised=True):
    """Worst decay rate [1/s] over the robustness plants and drum angles ``psis``."""
    from crane_ros.analysis.acceptance import plant, ROBUSTNESS_CASES

    worst = np.inf
    for case in ROBUSTNESS_CASES:
        pl = plant(case)
        for psi in psis:
            d = -float(np.max(mismatch_eigenvalues(gains, psi, pl).real))
            if normalised:
                d /= min(1.0, 0.5 * np.sqrt(G / (pl.dd + pl.r * psi)))
            worst = min(worst, d)
    return worst


def design_robust(maxfev=MAXFEV, verbose=False):
    """Two Nelder-Mead stages on :func:`robust_decay`; returns the stage-2 log-parameters."""
    from scipy import optimize

    def cost(p, stage):
        g = robust_gains(p, stage=stage)
        penalty = 0.02 * float(np.sum(np.maximum(np.abs(p[1:5] - np.log(5.0)) - np.log(30.0),
                                                 0.0) ** 2))
        return -robust_decay(g) + penalty

    p = np.log(np.array(START))
    for stage in (1, 2):
        if stage == 2:
            p[5] = np.log(15.0)
        res = optimize.minimize(cost, p, args=(stage,), method='Nelder-Mead',
                                options={'maxfev': maxfev, 'xatol': 1e-3, 'fatol': 1e-4})
        p = np.array(res.x)
        if verbose:
            print(f'stage {stage}: worst normalised decay {-res.fun:.3f} ({res.nfev} evals)')
    return p


def design_swing(maxfev=MAXFEV):
    """``(k, L1e, L2e, L1t, L2t, rho_s)`` of the robust design, rounded to 4 decimals."""
    p = design_robust(maxfev)
    e = np.exp(p)
    return (round(-float(e[0]), 4), *[round(float(v), 4) for v in e[1:]])


def design_hoist(p=P_HOIST, k=K_HOIST, r=0.31, m_c=5000.0, rho=3e5, eta_r=260.0):
    """Return ``(k, l1p, l2p, l1d, l2d)`` placing the hoist pair's poles at ``-p`` (x4)."""
    w2, c = rho / m_c, eta_r / m_c
    _a4, a3, a2, a1, a0 = np.poly([-p] * 4).real
    dd = 1 - k * r
    l1p = a0 * dd / w2
    l2p = (a1 * dd - c * l1p) / w2
    l1d = (w2 + c * l2p + l1p - a2 * dd) / (k * r)
    l2d = (c + l2p - a3 * dd) / (k * r)
    return k, l1p, l2p, l1d, l2d


# result of design_swing() (python scripts/design_gains.py --design)
DESIGNED_SWING = (-0.4792, 0.8952, 2.7732, 28.7538, 5.6537, 96.2317)


def design(swing=DESIGNED_SWING):
    """Return the tuned gains as a dict of parameter name -> value."""
    kx, l1e, l2e, l1t, l2t, rho_s = swing
    kp, l1p, l2p, l1d, l2d = design_hoist()
    lam = round(2.0 * rho_s - LAMBDA2[0] / PHI[0], 4)
    beta = round(rho_s * rho_s, 2)
    return {
        'upsilon1': [1.0] * 6,
        'Gamma1': [l1e, l1e, round(float(l1p), 4), l1t, l1t, round(float(l1d), 4)],
        'Gamma2': [l2e, l2e, round(float(l2p), 4), l2t, l2t, round(float(l2d), 4)],
        'upsilon': [1.0] * 3, 'upsilon2': [1.0] * 3, 'upsilon3': [1.0] * 3,
        'xi': [beta, beta, BETA], 'xi2': [beta, beta, BETA], 'xi3': [beta, beta, BETA],
        'gamma': 0.0, 'gamma1': 0.0, 'gamma2': 0.0, 'p': 1.0,
        'alpha1': [1.0, 1.0, 1.0],
        'alpha2': [kx, kx, kp],
        'lambda1': [lam, lam, LAMBDA1[2]], 'lambda2': list(LAMBDA2), 'phi': list(PHI),
    }


def closed_loop_eigenvalues(gains, psi: float, h: float = 1e-6) -> np.ndarray:
    """Eigenvalues of the full closed loop (plant + BHSMC, unsaturated) linearised at rest.

    The state is (plant 12, int Z1 6, int xi 6). Expected: the zero-dynamics roots of the
    three pairs, two reaching poles per axis, and six zeros (int xi1/int xi2 enter only as
    their alpha-combination, and the rest equilibria form a 3-dimensional set).
    """
    from crane_ros.plant import model

    crane = model.CraneParams()
    jac = _closed_loop_jacobian(gains, crane, crane, psi, np.zeros(3), h)
    return np.linalg.eigvals(jac)


def predicted_eigenvalues(gains, psi: float) -> np.ndarray:
    """Zero-dynamics and reaching poles predicted by the per-pair analysis (18 values)."""
    from crane_ros.plant.model import CraneParams

    crane = CraneParams()
    length = crane.dd + crane.r * psi
    l1, l2 = gains.l1(), gains.l2()
    out = []
    for i in range(2):
        k = gains.alpha2[i] / gains.alpha1[i]
        out += list(np.roots(swing_poly(length, k, l1[i], l2[i], l1[3 + i], l2[3 + i])))
    k = gains.alpha2[2] / gains.alpha1[2]
    out += list(np.roots(hoist_poly(k, l1[2], l2[2], l1[5], l2[5])))
    for i in range(3):
        lam = gains.lambda1[i] + gains.lambda2[i] / gains.phi[i]
        out += list(np.roots([1.0, lam, gains.beta()[i]]))
    return np.array(out)


def evaluate(cases=None, robustness=True) -> list[str]:
    """Run 5.1 and 5.2 in the pure closed loop (plants of the robustness set); Markdown rows.

    Figures of :func:`crane_ros.analysis.acceptance.move_figures` per set-point change (5.2:
    settling from the change, residual swing up to the next change).
    """
    from crane_ros.analysis.acceptance import (
        plant,
        ROBUSTNESS_CASES,
        SCENARIO_51,
        SCENARIO_52,
        segment_figures,
    )
    from crane_ros.control.bhsmc import PAPER_GAINS, TUNED_GAINS
    from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

    rows = []
    cases = cases or [('5.1', 'flat', 14.0, SCENARIO_51), ('5.1', 'scurve', 20.0, SCENARIO_51),
                      ('5.2', 'flat', 80.0, SCENARIO_52)]
    laws = (('bhsmc tuned', 'bhsmc', TUNED_GAINS), ('lqr', 'lqr', TUNED_GAINS),
            ('bhsmc paper', 'bhsmc', PAPER_GAINS))
    plants = list(ROBUSTNESS_CASES) if robustness else ['nominal']
    for name, traj, dur, sps in cases:
        for label, ctype, gains in laws:
            for case in plants:
                res = simulate(make_controller(ctype, gains, trajectory=traj),
                               paper_initial_state(), dur, setpoints=sps, crane=plant(case))
                head = f'| {name} | {traj} | {label} | {case} |'
                if res.fault and res.fault_time is not None and res.fault_time < 1.0:
                    rows.append(f'{head} fault at {res.fault_time:.3f} s: '
                                f'`{res.fault[:48]}` | | | | | | |')
                    continue
                segs = segment_figures(res, sps, dur, paper_initial_state()[:3])
                fault = f' (fault at {res.fault_time:.2f} s)' if res.fault else ''
                ts = ', '.join(f'{m["settle"]:.2f}' for m in segs)
                resid = ', '.join(f'{m["residual_swing"]:.3f}' for m in segs)
                rows.append(
                    f'{head} {ts}{fault} | {max(m["overshoot"] for m in segs):.2f} | '
                    f'{max(m["max_swing"] for m in segs):.2f} | {resid} | '
                    f'{max(m["max_delta"] for m in segs) * 100:.2f} | '
                    f'{max(m["psi_overshoot"] for m in segs):.2f} | '
                    f'{max(m["peak_u0"] for m in segs) / 1e3:.2f}, '
                    f'{max(m["peak_u1"] for m in segs) / 1e3:.2f}, '
                    f'{max(m["peak_u2"] for m in segs) / 1e3:.2f} |')
    return rows


def _law_run(label: str, dur: float, sps, case: str, dist=None):
    """One pure closed-loop run of a table law (afbhsmc with the shipped tuner)."""
    from crane_ros.analysis.acceptance import plant
    from crane_ros.control.fuzzy import FuzzyTuner
    from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
    ctype, kw = TABLE_LAWS[label]
    ctl = make_controller(ctype, **kw)
    tuner = FuzzyTuner() if ctype == 'afbhsmc' else None
    return simulate(ctl, paper_initial_state(), dur, setpoints=sps, crane=plant(case),
                    disturbance=dist, tuner=tuner)


TABLE_LAWS = {'bhsmc': ('bhsmc', {}),
              'afbhsmc paper (eq 46)': ('afbhsmc', {'afbhsmc_variant': 'paper'}),
              'afbhsmc slope (default)': ('afbhsmc', {'afbhsmc_variant': 'slope'}),
              'lqr': ('lqr', {})}


def _row(head: str, res, sps, dur: float) -> str:
    from crane_ros.analysis.acceptance import segment_figures
    from crane_ros.control.simulate import paper_initial_state
    if res.fault and res.fault_time is not None and res.fault_time < 1.0:
        return f'{head} fault at {res.fault_time:.3f} s | | | | | | |'
    segs = segment_figures(res, sps, dur, paper_initial_state()[:3])
    fault = f' (fault at {res.fault_time:.2f} s)' if res.fault else ''
    settle = ', '.join(f"{m['settle']:.2f}" for m in segs)
    resid = ', '.join(f"{m['residual_swing']:.3f}" for m in segs)
    return (f'{head} {settle}{fault} | '
            f'{max(m["overshoot"] for m in segs):.2f} | '
            f'{max(m["max_swing"] for m in segs):.2f} | '
            f'{resid} | '
            f'{max(m["max_delta"] for m in segs) * 100:.2f} | '
            f'{max(m["psi_overshoot"] for m in segs):.2f} | '
            + ', '.join(f"{max(m['peak_u' + str(i)] for m in segs) / 1e3:.2f}"
                        for i in range(3))
            + ' |')


def table() -> list[str]:
    """The one results table of docs/controller.md: 5.1 on the robustness set, 5.2 and the
    5.3 - 5.2 deviation on the nominal plant, for BHSMC, both AFBHSMC variants and the LQR
    (pure closed loop, flat reference, defaults of config/controller.yaml)."""
    from crane_ros.analysis.acceptance import ROBUSTNESS_CASES, SCENARIO_51, SCENARIO_52
    from crane_ros.plant.disturbance import effort_at, Pulse
    from crane_ros.runconfig.paths import scenario_file
    from crane_ros.runconfig.scenario import load_scenario
    rows = []
    for label in TABLE_LAWS:
        for case in ROBUSTNESS_CASES:
            res = _law_run(label, 14.0, SCENARIO_51, case)
            rows.append(_row(f'| 5.1 | {label} | {case} |', res, SCENARIO_51, 14.0))
    pulses = [Pulse(p.joint, p.start, p.width, p.amplitude) for p in
              load_scenario(scenario_file('paper_5_3_disturbed')).disturbance.pulses]
    for label in TABLE_LAWS:
        r52 = _law_run(label, 80.0, SCENARIO_52, 'nominal')
        rows.append(_row(f'| 5.2 | {label} | nominal |', r52, SCENARIO_52, 80.0))
        r53 = _law_run(label, 80.0, SCENARIO_52, 'nominal', lambda t: effort_at(pulses, t))
        n = min(len(r52.t), len(r53.t))
        dev = np.abs(r53.x[:n] - r52.x[:n]).max(axis=0)
        rows.append(f'| 5.3 - 5.2 | {label} | nominal | deviation x {dev[0] * 1e3:.2f} mm, '
                    f'y {dev[1] * 1e3:.2f} mm, psi {dev[2] * 1e3:.1f} mrad, swing '
                    f'{np.degrees(max(dev[3], dev[4])):.3f} deg, delta {dev[5] * 1e3:.2f} mm '
                    '| | | | | | |')
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--check', action='store_true',
                        help='compare the full closed-loop linearisation with the analysis and '
                             'print the robust decay rates')
    parser.add_argument('--design', action='store_true',
                        help='run the robust optimisation (about 5 min) and print the result')
    parser.add_argument('--evaluate', action='store_true',
                        help='run 5.1 / 5.2 on the robustness set and print the results table')
    parser.add_argument('--nominal', action='store_true', help='--evaluate: nominal plant only')
    parser.add_argument('--table', action='store_true',
                        help="docs/controller.md's table: bhsmc, afbhsmc paper / slope, lqr on "
                             '5.1 (robustness set), 5.2, 5.3 - 5.2 (about 5 min)')
    args = parser.parse_args(argv)
    from crane_ros.control.bhsmc import TUNED_GAINS
    if args.check:
        for psi in (0.0, 5.0, 15.0):
            ev = np.sort_complex(closed_loop_eigenvalues(TUNED_GAINS, psi))
            print(f'psi={psi}: closed loop {np.round(ev[np.abs(ev) > 1e-6], 3)}')
            pred = np.sort_complex(predicted_eigenvalues(TUNED_GAINS, psi))
            print(f'         predicted   {np.round(pred, 3)}')
        for psi in PSI_DESIGN:
            print(f'psi={psi}: worst decay over the robustness set '
                  f'{robust_decay(TUNED_GAINS, (psi,), normalised=False):.3f} 1/s')
        return 0
    if args.table:
        print('| scenario | controller | plant | settling [s] per change | overshoot [%] | '
              'max spatial swing [deg] | residual swing [deg] per change | max abs(delta) '
              '[cm] | psi overshoot [%] | peak u [kN, kN, kN m] |')
        print('|---|---|---|---|---:|---:|---|---:|---:|---|')
        for row in table():
            print(row, flush=True)
        return 0
    if args.evaluate:
        print('| scenario | reference | controller | plant | settling [s] per change | '
              'overshoot [%] | max spatial swing [deg] | residual swing [deg] per change | '
              'max abs(delta) [cm] | psi overshoot [%] | peak u [kN, kN, kN m] |')
        print('|---|---|---|---|---|---:|---:|---|---:|---:|---|')
        for row in evaluate(robustness=not args.nominal):
            print(row)
        return 0
    swing = design_swing() if args.design else DESIGNED_SWING
    print(f'swing pairs and x/y reaching (k, L1e, L2e, L1t, L2t, rho_s): {swing}')
    gains = design(swing)
    for name, value in gains.items():
        print(f'{name}: {value}')
    kp, *hg = design_hoist()
    print(f'hoist pair: k={kp} L1p, L2p, L1d, L2d = {np.round(hg, 4)}; poles '
          f'{np.round(np.roots(hoist_poly(kp, *hg)), 3)}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
