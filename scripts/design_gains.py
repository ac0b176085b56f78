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

The swing-pair gains come from a seeded random search: stable (decay > MIN_DECAY) for every
operating cable length, scored on the linear response to the default S-curve (settling,
overshoot, swing; see :func:`design_swing`); the hoist pair (no
dependence on L) places four poles at ``-P_HOIST`` exactly. The reaching dynamics
``S' = -beta int S - lambda1 S - lambda2 sat(S / phi)`` get ``lambda1``, ``beta`` and a thin
boundary layer. ``python scripts/design_gains.py`` prints the gains and the YAML.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import signal

from crane_ros.trajectory import scurve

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


def swing_score(L, k, gains, ref, dt, band=0.02):
    """(settling time [s], overshoot [%], max swing [deg]) of the linear 5.1-like move."""
    dist = ref[-1, 0]
    e, th = _swing_response(L, k, gains, ref[:, 2], dt)
    x = ref[:, 0] + e
    out = np.nonzero(np.abs(x - dist) > band * dist)[0]
    ts = 0.0 if out.size == 0 else (out[-1] + 1) * dt if out[-1] + 1 < len(x) else np.inf
    return ts, max(0.0, float((x - dist).max())) / dist * 100.0, float(np.degrees(
        np.abs(th).max()))


def design_swing(samples=SAMPLES, seed=SEED):
    """Random search for the swing-pair gains ``(k, L1e, L2e, L1t, L2t)``.

    Candidates (log-uniform, fixed seed) must keep the zero dynamics' spectral abscissa below
    ``-MIN_DECAY`` for every cable length in ``L_RANGE``; among those, the linear response to
    the default S-curve (10 m, ``V_MAX, A_MAX, J_MAX``) at ``L_EVAL`` is scored by the worst
    settling time + 0.3 overshoot [%] + 0.5 swing beyond 8 deg.
    """
    rng = np.random.default_rng(seed)
    prof = scurve(0.0, 0.0, 10.0, V_MAX, A_MAX, J_MAX)
    dt = 0.01
    ref = np.array([prof.sample(t) for t in np.arange(0.0, 20.0, dt)])
    lengths = np.linspace(L_RANGE[0], L_RANGE[1], 10)
    best = None
    for _ in range(samples):
        k = -float(np.exp(rng.uniform(np.log(0.05), np.log(5.0))))
        gains = [float(v) for v in np.exp(rng.uniform(np.log(0.05), np.log(50.0), 4))]
        if max(abscissa(swing_poly(L, k, *gains)) for L in lengths) > -MIN_DECAY:
            continue
        scores = [swing_score(L, k, gains, ref, dt) for L in L_EVAL]
        cost = (max(s[0] for s in scores) + 0.3 * max(s[1] for s in scores)
                + 0.5 * max(0.0, max(s[2] for s in scores) - 8.0))
        if best is None or cost < best[0]:
            best = (cost, k, gains)
    assert best is not None, 'no stable candidate found'
    _, k, gains = best
    return (round(k, 4), *[round(v, 4) for v in gains])


def design_hoist(p=P_HOIST, k=K_HOIST, r=0.31, m_c=5000.0, rho=3e5, eta_r=260.0):
    """Return ``(k, l1p, l2p, l1d, l2d)`` placing the hoist pair's poles at ``-p`` (x4)."""
    w2, c = rho / m_c, eta_r / m_c
    a4, a3, a2, a1, a0 = np.poly([-p] * 4).real
    dd = 1 - k * r
    l1p = a0 * dd / w2
    l2p = (a1 * dd - c * l1p) / w2
    l1d = (w2 + c * l2p + l1p - a2 * dd) / (k * r)
    l2d = (c + l2p - a3 * dd) / (k * r)
    return k, l1p, l2p, l1d, l2d


def design():
    """Return the tuned gains as a dict of parameter name -> value."""
    kx, l1e, l2e, l1t, l2t = design_swing()
    kp, l1p, l2p, l1d, l2d = design_hoist()
    return {
        'upsilon1': [1.0] * 6,
        'Gamma1': [l1e, l1e, round(float(l1p), 4), l1t, l1t, round(float(l1d), 4)],
        'Gamma2': [l2e, l2e, round(float(l2p), 4), l2t, l2t, round(float(l2d), 4)],
        'upsilon': [1.0] * 3, 'upsilon2': [1.0] * 3, 'upsilon3': [1.0] * 3,
        'xi': [BETA] * 3, 'xi2': [BETA] * 3, 'xi3': [BETA] * 3,
        'gamma': 0.0, 'gamma1': 0.0, 'gamma2': 0.0, 'p': 1.0,
        'alpha1': [1.0, 1.0, 1.0],
        'alpha2': [kx, kx, kp],
        'lambda1': list(LAMBDA1), 'lambda2': list(LAMBDA2), 'phi': list(PHI),
    }


def closed_loop_eigenvalues(gains, psi: float, h: float = 1e-6) -> np.ndarray:
    """Eigenvalues of the full closed loop (plant + BHSMC, unsaturated) linearised at rest.

    The state is (plant 12, int Z1 6, int xi 6). Expected: the zero-dynamics roots of the
    three pairs, two reaching poles per axis, and six zeros (int xi1/int xi2 enter only as
    their alpha-combination, and the rest equilibria form a 3-dimensional set).
    """
    from crane_ros import model
    from crane_ros.bhsmc import Bhsmc

    crane = model.CraneParams()
    ref = [0.0, 0.0, psi]

    def field(z):
        law = Bhsmc(gains, crane, u_max=(1e12,) * 3, divergence_factor=1e12, max_swing=10.0)
        law.int_z = list(z[12:18])
        law.int_xi = list(z[18:24])
        out = law.step(z[:12], ref, [0.0] * 3, [0.0] * 3)
        z1 = z[:6] - np.r_[ref, 0.0, 0.0, 0.0]
        return np.r_[model.dynamics(0.0, z[:12], out.demand, crane), z1, out.s1, out.s2]

    z0 = np.zeros(24)
    z0[:12] = model.rest_state(0.0, 0.0, psi)
    jac = np.zeros((24, 24))
    for i in range(24):
        e = np.zeros(24)
        e[i] = h
        jac[:, i] = (field(z0 + e) - field(z0 - e)) / (2 * h)
    return np.linalg.eigvals(jac)


def predicted_eigenvalues(gains, psi: float) -> np.ndarray:
    """Zero-dynamics and reaching poles predicted by the per-pair analysis (18 values)."""
    from crane_ros.model import CraneParams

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


SCENARIO_51 = [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})]
SCENARIO_52 = [(0.0, {0: 10.0, 1: 5.0, 2: 15.0}), (20.0, {0: 20.0, 1: 10.0}),
               (40.0, {1: 15.0, 2: 10.0}), (60.0, {0: 5.0, 2: 15.0})]


def evaluate() -> list[str]:
    """Run the 5.1 and 5.2 scenarios in the pure closed loop; return Markdown table rows."""
    from crane_ros.bhsmc import PAPER_GAINS, TUNED_GAINS
    from crane_ros.simulate import make_controller, metrics, paper_initial_state, simulate

    rows = []
    cases = [('5.1', 'scurve', 20.0, SCENARIO_51), ('5.1', 'step', 20.0, SCENARIO_51),
             ('5.2', 'trapezoid', 80.0, SCENARIO_52)]
    for name, traj, dur, sps in cases:
        for label, ctype, gains in (('bhsmc tuned', 'bhsmc', TUNED_GAINS),
                                    ('lqr', 'lqr', TUNED_GAINS),
                                    ('bhsmc paper', 'bhsmc', PAPER_GAINS)):
            res = simulate(make_controller(ctype, gains, trajectory=traj),
                           paper_initial_state(), dur, setpoints=sps)
            if res.fault:
                rows.append(f'| {name} | {traj} | {label} | fault at {res.fault_time:.3f} s: '
                            f'`{res.fault[:60]}` | | | | | |')
                continue
            segs = []
            start = res.x[0, :3].copy()
            for j, (t0, _) in enumerate(sps):
                t_end = sps[j + 1][0] if j + 1 < len(sps) else dur
                sel = res.t < t_end - 1e-9
                k0 = int(round(t0 / 1e-3))
                target = res.ref_pos[int(round(t_end / 1e-3)) - 1]
                part = type(res)(t=res.t[sel], x=res.x[sel], u=res.u[sel],
                                 demand=res.demand[sel], ref_pos=res.ref_pos[sel],
                                 ref_vel=res.ref_vel[sel], surfaces=res.surfaces[sel])
                prev = res.ref_pos[k0 - 1] if k0 > 0 else start
                m = metrics(part, target, start=prev, t0=t0)
                segs.append(m)
            ts = [max(m['settling_time']) for m in segs]
            over = max(max(m['overshoot_pct']) for m in segs)
            swing = max(m['max_swing_deg'] for m in segs)
            delta = max(m['max_abs_delta'] for m in segs)
            peak = np.max(np.abs(res.u), axis=0)
            settle = ', '.join(f'{v:.2f}' for v in ts)
            rows.append(f'| {name} | {traj} | {label} | {settle} | {over:.1f} | {swing:.2f} | '
                        f'{delta * 100:.2f} | {peak[0] / 1e3:.2f}, {peak[1] / 1e3:.2f}, '
                        f'{peak[2] / 1e3:.2f} | {segs[-1]["final_swing_deg"]:.3f} |')
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--check', action='store_true',
                        help='compare the full closed-loop linearisation with the analysis')
    parser.add_argument('--evaluate', action='store_true',
                        help='run the 5.1 / 5.2 scenarios and print the results table')
    args = parser.parse_args(argv)
    if args.check or args.evaluate:
        from crane_ros.bhsmc import TUNED_GAINS
    if args.check:
        for psi in (0.0, 5.0, 15.0):
            ev = np.sort_complex(closed_loop_eigenvalues(TUNED_GAINS, psi))
            print(f'psi={psi}: closed loop {np.round(ev[np.abs(ev) > 1e-6], 3)}')
            pred = np.sort_complex(predicted_eigenvalues(TUNED_GAINS, psi))
            print(f'         predicted   {np.round(pred, 3)}')
        return 0
    if args.evaluate:
        print('| scenario | reference | controller | settling [s] per reference change | '
              'overshoot [%] | max swing [deg] | max abs(delta) [cm] | peak u [kN, kN, kN m] | '
              'final swing [deg] |')
        print('|---|---|---|---|---:|---:|---:|---|---:|')
        for row in evaluate():
            print(row)
        return 0
    kx, l1e, l2e, l1t, l2t = design_swing()
    worst = max(abscissa(swing_poly(L, kx, l1e, l2e, l1t, l2t))
                for L in np.linspace(*L_RANGE, 50))
    print(f'swing pairs: k={kx} L1e={l1e} L2e={l2e} L1t={l1t} L2t={l2t}; worst abscissa '
          f'{worst:.3f} 1/s over L in {L_RANGE} m')
    for L in np.linspace(*L_RANGE, 6):
        poles = np.roots(swing_poly(L, kx, l1e, l2e, l1t, l2t))
        print(f'  L={L:5.2f} m poles {np.round(poles, 3)}')
    kp, *hg = design_hoist()
    print(f'hoist pair: k={kp} L1p, L2p, L1d, L2d = {np.round(hg, 4)}; poles '
          f'{np.round(np.roots(hoist_poly(kp, *hg)), 3)}')
    for name, value in design().items():
        print(f'{name}: {value}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
