"""The 6-DOF crane model (crane_ros.plant.model): physics, fast vs reference path, paper."""

from __future__ import annotations

import dataclasses
import importlib.util
import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import yaml

from crane_ros.parameters.fields import from_dict, ParameterError
from crane_ros.plant import model
from crane_ros.plant.model import CraneParams, ModelFault

ROOT = Path(__file__).resolve().parent.parent
P = CraneParams()
P0 = dataclasses.replace(P, eta_b=0.0, eta_t=0.0, eta_r=0.0, eta_m=0.0)  # no damping


def psi_for_length(length: float, p: CraneParams = P, thx: float = 0.0,
                   delta: float = 0.0) -> float:
    """Drum angle giving cable length ``length``."""
    return (length - delta - p.dd) / p.r - thx


@st.composite
def valid_states(draw, max_angle: float = 0.6, max_speed: float = 2.0) -> np.ndarray:
    """Random states inside the validity domain (cable 0.2 .. 29 m, taut rope)."""
    length = draw(st.floats(0.2, 29.0))
    thx = draw(st.floats(-max_angle, max_angle))
    thy = draw(st.floats(-max_angle, max_angle))
    delta = draw(st.floats(-0.9 * P.dd, 0.1))
    xy = draw(st.lists(st.floats(-20.0, 20.0), min_size=2, max_size=2))
    qd = draw(st.lists(st.floats(-max_speed, max_speed), min_size=6, max_size=6))
    q = [xy[0], xy[1], psi_for_length(length, P, thx, delta), thx, thy, delta]
    return np.array(q + qd)


def test_n_dof_and_shapes():
    x = model.rest_state(1.0, 2.0, 15.0)
    assert model.N_DOF == 6
    assert x.shape == (12,)
    assert model.mass_matrix(x[:6]).shape == (6, 6)
    assert model.coriolis_matrix(x[:6], x[6:]).shape == (6, 6)
    assert model.gravity_vector(x[:6]).shape == (6,)
    assert model.damping_matrix().shape == (6, 6)
    assert model.accelerations(x[:6], x[6:], (0, 0, 0)).shape == (6,)
    assert model.dynamics(0.0, x, (0, 0, 0), P).shape == (12,)
    assert model.step(x, (0, 0, 0), 1e-3).shape == (12,)
    assert model.payload_position(x[:6]).shape == (3,)


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize('name, value', [
    ('m_b', -1.0), ('m_c', 0.0), ('m_t', -372.0), ('J', 0.0), ('r', 0.0), ('r', -0.31),
    ('rho', 0.0), ('g', 0.0), ('m_c', math.nan), ('rho', math.inf),
    ('eta_b', -1.0), ('eta_t', -0.1), ('eta_r', -260.0), ('eta_m', math.nan),
    ('static_stretch', -0.01), ('static_stretch', math.nan),
    ('min_cable_length', 0.0), ('min_cable_length', -1.0), ('max_cable_length', 0.05),
    ('max_cable_length', math.inf),
])
def test_params_refused(name, value):
    with pytest.raises(ParameterError, match=f"'{name}'"):
        CraneParams(**{name: value})


@pytest.mark.parametrize('kwargs', [
    {}, {'eta_b': 0.0, 'eta_t': 0.0, 'eta_r': 0.0, 'eta_m': 0.0}, {'static_stretch': 0.0},
    {'static_stretch': 0.01}, {'min_cable_length': 1.0, 'max_cable_length': 2.0},
])
def test_params_accepted(kwargs):
    CraneParams(**kwargs)


def test_params_defaults_are_paper_section5():
    assert (P.m_b, P.m_c, P.m_t, P.J, P.r, P.rho) == (2316.0, 5000.0, 372.0, 180.0, 0.31, 3e5)
    assert (P.eta_b, P.eta_t, P.eta_r, P.eta_m, P.g) == (350.0, 310.0, 260.0, 170.0, 9.81)
    assert P.static_stretch is None
    assert P.dd == pytest.approx(5000.0 * 9.81 / 3e5)
    assert CraneParams(static_stretch=0.01).dd == 0.01


def test_params_fields_documented():
    for f in dataclasses.fields(CraneParams):
        assert f.metadata.get('doc'), f.name


def test_shared_yaml_section_equals_defaults():
    path = ROOT / 'config' / 'crane.yaml'
    section = yaml.safe_load(path.read_text())['/**']['ros__parameters']
    names = {f.name for f in dataclasses.fields(CraneParams)}
    values = {k: (None if v in ('', 'auto') else v) for k, v in section.items() if k in names}
    assert set(values) == names
    assert from_dict(CraneParams, values) == P


# ---------------------------------------------------------------------------------------------
# Planning facts, the paper's Appendix A
# ---------------------------------------------------------------------------------------------

def test_holding_torque_and_short_cable_at_psi0():
    assert model.holding_torque(np.zeros(6), P) == pytest.approx(-P.m_c * P.g * P.r)
    assert model.holding_torque(np.zeros(6), P) == pytest.approx(-15205.5)
    # at psi = 0 the cable is only the static stretch long (0.1635 m)
    assert model.cable_length(np.zeros(6), P) == pytest.approx(0.1635)
    np.testing.assert_allclose(model.payload_position(model.rest_state(1.0, 2.0, 15.0)[:6]),
                               [1.0 + P.r, 2.0, P.dd + 15.0 * P.r])


def _paper_potential(q, p):
    """The paper's printed potential (5)."""
    lc = model.cable_length(q, p)
    return (p.m_c * p.g * lc * math.cos(q[3]) * math.cos(q[4])
            - p.m_c * p.g * p.r * math.cos(q[4]) * math.sin(q[3]) + 0.5 * p.rho * q[5] ** 2)


@pytest.mark.parametrize('axis', [3, 4])
def test_printed_potential_is_an_inverted_pendulum(axis):
    q = model.rest_state(psi=15.0)[:6]
    e = 1e-4

    def curvature(fn):
        qp, qm = q.copy(), q.copy()
        qp[axis] += e
        qm[axis] -= e
        return (fn(qp, P) - 2 * fn(q, P) + fn(qm, P)) / e**2

    assert curvature(_paper_potential) < 0.0          # printed (5): maximum, unstable
    assert curvature(model.potential_energy) > 0.0    # ours: minimum, hanging load
    lc = model.cable_length(q, P)
    assert curvature(model.potential_energy) == pytest.approx(P.m_c * P.g * lc, rel=1e-4)


def test_paper_g_rows_are_rows_3_to_6_with_inverted_sign():
    q = np.array([0.3, -0.2, 12.0, 0.17, -0.11, 0.004])
    sx, cx, sy, cy = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    lc = model.cable_length(q, P)
    mg = P.m_c * P.g
    g1 = mg * P.r * cx * cy
    g2 = -mg * lc * sx * cy
    g3 = -mg * (lc * sy * cx - P.r * sx * sy)
    g4 = mg * cx * cy + P.rho * P.dd
    gv = model.gravity_vector(q, P)
    assert gv[0] == 0.0 and gv[1] == 0.0
    np.testing.assert_allclose([g1, g2, g3], -gv[2:5], rtol=1e-12)
    # g4: gravity part is -G6's, but the elastic term has the wrong sign (and dd for delta)
    assert g4 != pytest.approx(-gv[5], rel=1e-3)
    assert mg * cx * cy - P.rho * (q[5] + P.dd) == pytest.approx(-gv[5], rel=1e-12)


def _appendix_a(q, p):
    """Appendix A's printed m_ij (1-based), as printed, and our correction of the typos.

    Typos (printed -> correct):
    - m44: ``r delta`` where ``r l`` belongs, and a spurious denominator
      ``r delta sin^2(thy) sin(2 thx)`` (a broken fraction in the typesetting);
    - m55: the same spurious denominator ``r l sin(2 thx) sin^2(thy)``; its numerator is right;
    - m46: printed ``sin^2(theta_v)``, meaning ``theta_y`` (a symbol typo; value right).
    All other entries (m11..m36, m45, m46, m56, m66 and the zeros m12, m15) are right.
    """
    sx, cx, sy, cy = math.sin(q[3]), math.cos(q[3]), math.sin(q[4]), math.cos(q[4])
    s2x, s2y, c2x = math.sin(2 * q[3]), math.sin(2 * q[4]), math.cos(2 * q[3])
    lc = model.cable_length(q, p)
    d = q[5]
    mc, r = p.m_c, p.r
    m44_num = lc**2 + r**2 * sy**2 * cx**2 - r * d * sy**2 * s2x
    m55_num = lc**2 * cx**2 + r**2 * sx**2 * sy**2 - r * lc * s2x * sy**2
    printed = {
        (1, 1): mc + p.m_t, (1, 2): 0.0, (1, 5): 0.0,
        (1, 3): mc * r * sx, (1, 4): mc * lc * cx, (1, 6): mc * sx,
        (2, 2): mc + p.m_b + p.m_t, (2, 3): mc * r * cx * sy,
        (2, 4): mc * (r * cx * sy - lc * sx * sy), (2, 5): mc * lc * cx * cy,
        (2, 6): mc * cx * sy, (3, 3): p.J + mc * r**2, (3, 4): mc * r**2 * cx**2 * sy**2,
        (3, 5): 0.25 * mc * r**2 * s2x * s2y, (3, 6): mc * r,
        (4, 4): mc * m44_num / (r * d * sy**2 * s2x),
        (4, 5): 0.5 * mc * r * lc * s2y * c2x, (4, 6): mc * r * sy**2 * cx**2,
        (5, 5): mc * m55_num / (r * lc * s2x * sy**2),
        (5, 6): 0.25 * mc * r * s2x * s2y, (6, 6): mc,
    }
    corrected = {
        (4, 4): mc * (lc**2 + r**2 * sy**2 * cx**2 - r * lc * sy**2 * s2x),
        (5, 5): mc * m55_num,
    }
    return printed, corrected


APPENDIX_TYPOS = {(4, 4), (5, 5)}
APPENDIX_STATES = [
    [0.0, 0.0, 15.0, 0.1, -0.05, 0.002],
    [1.0, -2.0, 40.0, -0.3, 0.25, -0.01],
    [-3.0, 4.0, 5.0, 0.5, 0.4, 0.03],
]


@pytest.mark.parametrize('q', APPENDIX_STATES)
@pytest.mark.parametrize('ij', [(i, j) for i in range(1, 7) for j in range(i, 7)])
def test_appendix_a_mass_entries(q, ij):
    q = np.array(q)
    printed, corrected = _appendix_a(q, P)
    ours = model.mass_matrix(q, P)[ij[0] - 1, ij[1] - 1]
    if ij in APPENDIX_TYPOS:
        assert printed[ij] != pytest.approx(ours, rel=1e-3), 'printed typo matches?'
        assert corrected[ij] == pytest.approx(ours, rel=1e-12)
    else:
        assert printed[ij] == pytest.approx(ours, rel=1e-12, abs=1e-9)


# ---------------------------------------------------------------------------------------------
# Structure: M, C, G
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(valid_states())
def test_mass_matrix_symmetric_positive_definite(x):
    m = model.mass_matrix(x[:6], P)
    np.testing.assert_allclose(m, m.T, rtol=0, atol=1e-9)
    assert np.linalg.eigvalsh(m).min() > 0.0
    np.linalg.cholesky(m)


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(valid_states())
def test_mdot_minus_2c_is_skew(x):
    q, qd = x[:6], x[6:]
    e = 1e-6
    mdot = (model.mass_matrix(q + e * qd, P) - model.mass_matrix(q - e * qd, P)) / (2 * e)
    c = model.coriolis_matrix(q, qd, P)
    n = mdot - 2.0 * c
    # finite-difference round-off ~ 1e-16 |M| / e; an error in C would be of order |C|
    tol = 1e-8 * np.abs(model.mass_matrix(q, P)).max() * (1.0 + np.abs(qd).max())
    np.testing.assert_allclose(n + n.T, 0.0, atol=tol)


def test_mdot_minus_c_is_not_skew():
    """The skew check above discriminates: a wrongly scaled C fails it."""
    x = model.rest_state(psi=20.0)
    x[3:6] = (0.2, -0.1, 0.01)
    x[6:] = (0.5, -0.3, 0.4, 0.3, -0.2, 0.1)
    q, qd = x[:6], x[6:]
    e = 1e-6
    mdot = (model.mass_matrix(q + e * qd, P) - model.mass_matrix(q - e * qd, P)) / (2 * e)
    n = mdot - model.coriolis_matrix(q, qd, P)
    assert np.abs(n + n.T).max() > 1e3


@settings(max_examples=50, deadline=None)
@given(valid_states())
def test_gravity_is_gradient_of_potential(x):
    q = x[:6]
    e = 1e-6
    grad = np.zeros(6)
    for i in range(6):
        dq = np.zeros(6)
        dq[i] = e
        grad[i] = (model.potential_energy(q + dq, P) - model.potential_energy(q - dq, P)) / (2 * e)
    np.testing.assert_allclose(model.gravity_vector(q, P), grad, rtol=1e-5, atol=1e-2)


@settings(max_examples=50, deadline=None)
@given(valid_states())
def test_kinetic_energy_is_payload_plus_bodies(x):
    q, qd = x[:6], x[6:]
    vc = model.payload_jacobian(q, P) @ qd
    t = (0.5 * P.J * qd[2]**2 + 0.5 * P.m_c * vc @ vc + 0.5 * P.m_t * (qd[0]**2 + qd[1]**2)
         + 0.5 * P.m_b * qd[1]**2)
    assert model.kinetic_energy(x, P) == pytest.approx(t, rel=1e-12, abs=1e-9)
    e = 1e-7
    fd = (model.payload_position(q + e * qd, P) - model.payload_position(q - e * qd, P)) / (2 * e)
    np.testing.assert_allclose(vc, fd, rtol=1e-6, atol=1e-6)


def test_damping_matrix():
    np.testing.assert_array_equal(model.damping_matrix(P),
                                  np.diag([310.0, 350.0, 170.0, 0.0, 0.0, 260.0]))


# ---------------------------------------------------------------------------------------------
# Fast path vs reference path vs sympy
# ---------------------------------------------------------------------------------------------

@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(valid_states(), st.lists(st.floats(-2e4, 2e4), min_size=3, max_size=3))
def test_fast_accelerations_match_reference(x, u):
    fast = model.accelerations(x[:6], x[6:], u, P)
    ref = model.accelerations_ref(x[:6], x[6:], u, P)
    np.testing.assert_allclose(fast, ref, rtol=1e-8, atol=1e-8)


@settings(max_examples=50, deadline=None)
@given(valid_states(), st.lists(st.floats(-2e4, 2e4), min_size=3, max_size=3),
       st.integers(1, 3))
def test_fast_step_matches_reference(x, u, substeps):
    fast = model.step(x, u, 1e-3, P, substeps=substeps)
    ref = model.step_ref(x, u, 1e-3, P, substeps=substeps)
    np.testing.assert_allclose(fast, ref, rtol=1e-10, atol=1e-12)


def test_f_ext_adds_to_input():
    x = model.rest_state(psi=20.0)
    x[3], x[10] = 0.1, 0.2
    u, f = np.array([100.0, -50.0, -15000.0]), np.array([30.0, 20.0, -10.0])
    np.testing.assert_allclose(model.accelerations(x[:6], x[6:], u, P, f_ext=f),
                               model.accelerations(x[:6], x[6:], u + f, P), rtol=1e-14)
    np.testing.assert_allclose(model.accelerations_ref(x[:6], x[6:], u, P, f_ext=f),
                               model.accelerations(x[:6], x[6:], u + f, P), rtol=1e-9)
    np.testing.assert_array_equal(model.step(x, u, 1e-3, P, f_ext=f),
                                  model.step(x, u + f, 1e-3, P))
    assert not np.array_equal(model.step(x, u, 1e-3, P), model.step(x, u + f, 1e-3, P))


def test_step_accepts_lists_and_does_not_mutate():
    x = model.rest_state(psi=10.0)
    x[3] = 0.05
    before = x.copy()
    a = model.step(x, [0.0, 0.0, -15000.0], 1e-3, P, substeps=2)
    b = model.step(x.tolist(), (0.0, 0.0, -15000.0), 1e-3, P, substeps=2)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(x, before)


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('index', [3, 4, 5, 9])
def test_non_finite_state_gives_nan_not_exception(bad, index):
    x = model.rest_state(psi=15.0)
    x[index] = bad
    out = model.step(x, (0.0, 0.0, -15000.0), 1e-3, P)
    assert out.shape == (12,) and not np.all(np.isfinite(out))
    with pytest.raises(ModelFault, match='non_finite'):
        model.check_state(out, P)
    assert not np.all(np.isfinite(model.accelerations(x[:6], x[6:], (0, 0, 0), P)))


def test_zero_cable_length_gives_nan_not_exception():
    x = model.rest_state(psi=psi_for_length(0.0))
    out = model.step(x, (0.0, 0.0, 0.0), 1e-3, P)
    assert out.shape == (12,)
    with pytest.raises(ModelFault):
        model.check_state(out, P)


def test_step_refuses_wrong_state_length():
    with pytest.raises(ValueError, match='12'):
        model.step(np.zeros(11), (0.0, 0.0, 0.0), 1e-3, P)


def test_substeps_converge():
    x = model.rest_state(psi=15.0)
    x[3], x[4], x[9] = 0.2, -0.1, 0.5
    u = (500.0, -300.0, -15000.0)
    fine = model.step(x, u, 0.05, P, substeps=200)
    err1 = np.abs(model.step(x, u, 0.05, P, substeps=5) - fine).max()
    err2 = np.abs(model.step(x, u, 0.05, P, substeps=10) - fine).max()
    assert err2 < err1 / 8.0  # fourth order: ~16x


def _load_derivation():
    spec = importlib.util.spec_from_file_location('derive_model',
                                                  ROOT / 'scripts' / 'derive_model.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope='module')
def derivation():
    mod = _load_derivation()
    return mod, mod.derive()


@pytest.mark.slow
def test_generated_code_matches_fresh_sympy(derivation):
    import sympy as sp

    from crane_ros.plant import _model_generated as gen

    _, d = derivation
    par = [d['params'][n] for n in gen.PARAM_NAMES]
    args = list(d['q']) + list(d['qd']) + par
    f_m = sp.lambdify(args, d['M'], 'numpy')
    f_c = sp.lambdify(args, d['C'], 'numpy')
    f_g = sp.lambdify(args, d['G'], 'numpy')
    f_h = sp.lambdify(args, d['h'], 'numpy')
    rng = np.random.default_rng(1)
    for p in (P, CraneParams(m_c=800.0, r=0.2, rho=5e4, static_stretch=0.02, J=50.0)):
        k = list(p._k)
        for _ in range(20):
            length = rng.uniform(0.2, 29.0)
            q = np.array([*rng.uniform(-10, 10, 2), 0.0, *rng.uniform(-0.6, 0.6, 2),
                          rng.uniform(-0.9, 0.1) * p.dd])
            q[2] = psi_for_length(length, p, q[3], q[5])
            qd = rng.uniform(-2.0, 2.0, 6)
            a = [*q, *qd, *k]
            m_s, c_s, g_s, h_s = (np.array(f(*a), dtype=float) for f in (f_m, f_c, f_g, f_h))
            m_up, h_gen = gen.terms(*q, *qd, p._k)
            iu = np.triu_indices(6)
            np.testing.assert_allclose(m_up, m_s[iu], rtol=1e-11, atol=1e-9)
            np.testing.assert_allclose(h_gen, h_s.ravel(), rtol=1e-9, atol=1e-7)
            # the NumPy reference path against sympy, too
            np.testing.assert_allclose(model.mass_matrix(q, p), m_s, rtol=1e-11, atol=1e-9)
            np.testing.assert_allclose(model.coriolis_matrix(q, qd, p), c_s,
                                       rtol=1e-9, atol=1e-7)
            np.testing.assert_allclose(model.gravity_vector(q, p), g_s.ravel(),
                                       rtol=1e-11, atol=1e-7)


@pytest.mark.slow
def test_generated_file_is_up_to_date(derivation):
    mod, d = derivation
    assert (ROOT / 'crane_ros' / 'plant' / '_model_generated.py').read_text() == mod.generate(d), \
        'run scripts/derive_model.py'


# ---------------------------------------------------------------------------------------------
# Physics: equilibrium, energy, frequencies
# ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize('xy_psi', [(0.0, 0.0, 0.0), (3.0, -4.0, 15.0), (-1.0, 2.0, 80.0)])
@pytest.mark.parametrize('p', [P, CraneParams(m_c=1000.0, rho=1e5)], ids=['default', 'light'])
def test_rest_with_holding_torque_is_equilibrium(xy_psi, p):
    x = model.rest_state(*xy_psi, p=p)
    u = (0.0, 0.0, model.holding_torque(x[:6], p))
    assert np.abs(model.accelerations(x[:6], x[6:], u, p)).max() < 1e-9
    assert np.abs(model.accelerations_ref(x[:6], x[6:], u, p)).max() < 1e-9
    assert np.abs(model.step(x, u, 1e-3, p) - x).max() < 1e-12
    # without the holding torque the load falls (psi accelerates, cable pays out)
    assert model.accelerations(x[:6], x[6:], (0.0, 0.0, 0.0), p)[2] > 1.0


def _hamiltonian(x, u, p):
    """Energy plus the potential of the constant input: conserved without damping."""
    return model.energy(x, p) - float(np.dot(u, x[:3]))


@pytest.mark.slow
def test_energy_conserved_without_damping():
    x = model.rest_state(psi=psi_for_length(5.0))
    x[3], x[4], x[5] = 0.1, -0.05, 0.01
    x[6], x[8], x[10] = 0.5, 0.2, -0.1
    u = np.array([0.0, 0.0, model.holding_torque(np.zeros(6), P0)])
    h0 = _hamiltonian(x, u, P0)
    excitation = h0 - _hamiltonian(model.rest_state(p=P0), u, P0)
    assert excitation > 100.0
    drift = 0.0
    for k in range(20000):
        x = model.step(x, u, 1e-3, P0)
        if k % 50 == 0:
            drift = max(drift, abs(_hamiltonian(x, u, P0) - h0))
    drift = max(drift, abs(_hamiltonian(x, u, P0) - h0))
    assert drift / excitation < 1e-6
    assert abs(x[3]) > 1e-3  # it kept swinging


def test_energy_conserved_with_zero_input_falling_load():
    x = model.rest_state(psi=psi_for_length(5.0))
    x[3], x[7] = 0.1, 0.3
    h0 = model.energy(x, P0)
    for _ in range(2000):
        x = model.step(x, (0.0, 0.0, 0.0), 1e-3, P0)
    assert model.cable_length(x[:6], P0) > 10.0  # it fell
    fell = P0.m_c * P0.g * 5.0
    assert abs(model.energy(x, P0) - h0) / fell < 1e-6


def test_energy_never_increases_with_damping():
    x = model.rest_state(psi=psi_for_length(8.0))
    x[3], x[4], x[5] = 0.2, 0.1, 0.02
    x[6], x[7], x[8], x[11] = 0.5, -0.4, 0.3, 0.1
    for u in ((0.0, 0.0, 0.0), (0.0, 0.0, model.holding_torque(np.zeros(6), P))):
        u = np.array(u)
        xk = x.copy()
        h = _hamiltonian(xk, u, P)
        h_start = h
        for _ in range(2000):
            xk = model.step(xk, u, 1e-3, P)
            hk = _hamiltonian(xk, u, P)
            assert hk <= h + 1e-9 * abs(h_start)
            h = hk
        assert h < h_start - 1.0


def _held_actuator_modes(x0, u0, p, free=()):
    """Angular frequencies of the linearised model with the actuated axes held.

    ``free`` lists actuated axes (0..2) left free. The input acts as the constraint force
    that keeps the held axes' accelerations zero.
    """
    a, b = model.linearize(x0, u0, p)
    kq, kv, bq = a[6:, :6], a[6:, 6:], b[6:]
    held = [i for i in range(3) if i not in free]
    rest = [i for i in range(6) if i not in held]
    bh = bq[np.ix_(held, held)]
    # u on the held axes so that their accelerations vanish
    gain = np.linalg.solve(bh, np.eye(len(held)))
    kr = kq[np.ix_(rest, rest)] - bq[np.ix_(rest, held)] @ gain @ kq[np.ix_(held, rest)]
    vr = kv[np.ix_(rest, rest)] - bq[np.ix_(rest, held)] @ gain @ kv[np.ix_(held, rest)]
    n = len(rest)
    ar = np.block([[np.zeros((n, n)), np.eye(n)], [kr, vr]])
    ev = np.linalg.eigvals(ar)
    return np.sort(np.abs(ev.imag[ev.imag > 1e-6])), ev


@pytest.mark.parametrize('length', [2.0, 5.0, 15.0, 28.0])
def test_small_swing_and_axial_frequencies(length):
    x0 = model.rest_state(psi=psi_for_length(length, P0), p=P0)
    u0 = (0.0, 0.0, model.holding_torque(x0[:6], P0))
    w, ev = _held_actuator_modes(x0, u0, P0)
    assert np.abs(ev.real).max() < 1e-4  # undamped: purely oscillatory
    swing = math.sqrt(P0.g / length)
    axial = math.sqrt(P0.rho / P0.m_c)
    assert len(w) == 3
    expected = np.sort([swing, swing, axial])
    np.testing.assert_allclose(w, expected, rtol=0.02)


def test_swing_frequency_with_free_trolley():
    length = 5.0
    x0 = model.rest_state(psi=psi_for_length(length, P0), p=P0)
    u0 = (0.0, 0.0, model.holding_torque(x0[:6], P0))
    w, _ = _held_actuator_modes(x0, u0, P0, free=(0,))
    cart = math.sqrt(P0.g / length * (1.0 + P0.m_c / P0.m_t))
    assert np.min(np.abs(w - cart)) / cart < 0.02


def test_linearize_input_matrix_is_inverse_mass():
    x0 = model.rest_state(psi=30.0)
    x0[3], x0[4] = 0.1, -0.2
    u0 = (10.0, 20.0, model.holding_torque(x0[:6], P))
    a, b = model.linearize(x0, u0, P)
    minv = np.linalg.inv(model.mass_matrix(x0[:6], P))
    np.testing.assert_allclose(b[6:], minv[:, :3], rtol=1e-6, atol=1e-10)
    np.testing.assert_allclose(b[:6], 0.0)
    np.testing.assert_allclose(a[:6, 6:], np.eye(6))
    np.testing.assert_allclose(a[:6, :6], 0.0)


# ---------------------------------------------------------------------------------------------
# Validity checks
# ---------------------------------------------------------------------------------------------

def _with(x, **kw):
    idx = dict(x=0, y=1, psi=2, thx=3, thy=4, delta=5, xd=6, yd=7, psid=8, thxd=9, thyd=10,
               deltad=11)
    x = x.copy()
    for k, v in kw.items():
        x[idx[k]] = v
    return x


BASE = model.rest_state(psi=15.0)


@pytest.mark.parametrize('state, code', [
    (_with(BASE, delta=-P.dd - 1e-3), 'slack_rope'),
    (_with(BASE, psi=0.0, delta=-P.dd - 1e-6), 'slack_rope'),
    (_with(BASE, psi=-0.5), 'cable_too_short'),
    (_with(BASE, psi=0.0, delta=-0.1), 'cable_too_short'),
    (_with(BASE, psi=100.0), 'cable_too_long'),
    (_with(BASE, thx=math.nan), 'non_finite'),
    (_with(BASE, psid=math.inf), 'non_finite'),
    (np.zeros(11), 'non_finite'),
])
def test_check_state_faults(state, code):
    with pytest.raises(ModelFault) as err:
        model.check_state(state, P)
    assert err.value.code == code
    assert code in str(err.value) and err.value.message
    assert err.value.code in ModelFault.CODES


@pytest.mark.parametrize('state', [
    BASE, model.rest_state(), _with(BASE, thx=0.5, thy=-0.5, delta=0.05, xd=3.0),
    model.rest_state(psi=psi_for_length(29.9)), model.rest_state(psi=psi_for_length(0.1001)),
])
def test_check_state_valid(state):
    model.check_state(state, P)


def test_check_state_respects_limits():
    x = model.rest_state(psi=psi_for_length(3.0))
    model.check_state(x, P)
    with pytest.raises(ModelFault, match='cable_too_short'):
        model.check_state(x, CraneParams(min_cable_length=3.5, max_cable_length=10.0))
    with pytest.raises(ModelFault, match='cable_too_long'):
        model.check_state(x, CraneParams(max_cable_length=2.5))
