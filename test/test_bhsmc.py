"""BHSMC law: the collapsed solve equals the paper's term-by-term construction, gain sets,
AFBHSMC mapping, reaching-phase reset, anti-windup, faults, shipped YAML."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
import yaml

from crane_ros.control import law_terms
from crane_ros.control.bhsmc import (
    afbhsmc_gains,
    Bhsmc,
    BhsmcGains,
    ControllerFault,
    PAPER_GAINS,
    reference_law,
    sat,
    scheduled_gains,
    TUNED_GAINS,
)
from crane_ros.parameters.fields import from_dict, ParameterError
from crane_ros.plant import model
from crane_ros.plant.model import CraneParams

ROOT = Path(__file__).resolve().parent.parent
P = CraneParams()
NO_LIMIT = dict(u_max=(1e12, 1e12, 1e12), divergence_factor=1e12, max_swing=10.0)


def random_case(rng):
    x = rng.normal(size=12) * 0.2
    x[2] += rng.uniform(1.0, 20.0)
    ref = ([rng.normal(), rng.normal(), x[2] + rng.normal()], list(rng.normal(size=3) * 0.5),
           list(rng.normal(size=3) * 0.5))
    return x, ref


@pytest.mark.parametrize('gains', [PAPER_GAINS, TUNED_GAINS], ids=['paper', 'tuned'])
@pytest.mark.parametrize('seed', range(4))
def test_collapsed_law_equals_paper_construction(gains, seed):
    rng = np.random.default_rng(seed)
    x, (rp, rv, ra) = random_case(rng)
    law = Bhsmc(gains, P, **NO_LIMIT)
    law.int_z = list(rng.normal(size=6))
    law.int_xi = list(rng.normal(size=6))
    expected = reference_law(gains, P, x, law.int_z, law.int_xi, rp, rv, ra)
    out = law.step(x, rp, rv, ra)
    np.testing.assert_allclose(out.demand, expected, rtol=1e-9, atol=1e-6)


def test_model_terms_match_model_reference_path():
    rng = np.random.default_rng(7)
    for _ in range(5):
        x, _ = random_case(rng)
        m, n = law_terms.model_terms(x, P)
        q, qd = x[:6], x[6:]
        np.testing.assert_allclose(m, model.mass_matrix(q, P), atol=1e-9)
        n_ref = (model.coriolis_matrix(q, qd, P) @ qd + model.damping_matrix(P) @ qd
                 + model.gravity_vector(q, P))
        np.testing.assert_allclose(n, n_ref, atol=1e-8)


def test_ldlt_solve():
    rng = np.random.default_rng(3)
    x, _ = random_case(rng)
    m, _ = law_terms.model_terms(x, P)
    b = [list(rng.normal(size=6)) for _ in range(3)]
    sol = law_terms.solve_spd(m, b)
    np.testing.assert_allclose(np.array(m) @ np.array(sol).T, np.array(b).T, atol=1e-9)


def test_sliding_dynamics_follow_the_design():
    """S' = -beta int S - lambda1 S - lambda2 sat(S/phi) for the unsaturated law."""
    rng = np.random.default_rng(11)
    x, (rp, rv, ra) = random_case(rng)
    g = TUNED_GAINS
    law = Bhsmc(g, P, **NO_LIMIT)
    law.int_z = list(rng.normal(size=6) * 0.1)
    law.int_xi = list(rng.normal(size=6) * 0.1)
    ixi = list(law.int_xi)
    out = law.step(x, rp, rv, ra)
    # xi' from the model with the commanded input
    qdd = model.accelerations_ref(x[:6], x[6:], out.demand, P)
    l1, l2 = np.array(g.l1()), np.array(g.l2())
    z1 = x[:6] - np.r_[rp, 0, 0, 0]
    z2 = x[6:] - np.r_[rv, 0, 0, 0]
    xi_dot = qdd - np.r_[ra, 0, 0, 0] + l2 * z2 + l1 * z1
    a1, a2 = np.array(g.alpha1), np.array(g.alpha2)
    s_dot = a1 * xi_dot[:3] + a2 * xi_dot[3:]
    s = np.array(out.S)
    int_s = a1 * np.array(g.beta1()) * ixi[:3] + a2 * np.array(g.beta2()) * ixi[3:]
    expected = -int_s - np.array(g.lambda1) * s - np.array(g.lambda2) * np.array(
        [sat(v / ph) for v, ph in zip(s, g.phi)])
    np.testing.assert_allclose(s_dot, expected, rtol=1e-7, atol=1e-7)


def test_reset_makes_xi_zero():
    rng = np.random.default_rng(5)
    x, (rp, rv, ra) = random_case(rng)
    law = Bhsmc(TUNED_GAINS, P, **NO_LIMIT)
    law.reset(x, rp, rv)
    out = law.step(x, rp, rv, ra)
    assert np.allclose(out.s1, 0.0, atol=1e-12)
    assert np.allclose(out.s2, 0.0, atol=1e-12)
    assert np.allclose(out.S, 0.0, atol=1e-12)


def test_anti_windup_freezes_integrals_of_saturated_axis():
    x = model.rest_state(0.0, 0.0, 5.0)
    law = Bhsmc(TUNED_GAINS, P, u_max=(10e3, 15e3, 30e3))
    law.reset(x, [0.0, 0.0, 5.0], [0.0, 0.0, 0.0])
    before = list(law.int_z)
    # 0.2 m off (the robust gains ask for about 3e4 N: saturated, below the divergence bound)
    out = law.step(x, [-0.2, 0.05, 5.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert out.saturated[0] and not out.saturated[2]
    assert out.u[0] == pytest.approx(10e3 * math.copysign(1, out.demand[0]))
    assert law.int_z[0] == before[0] and law.int_z[3] == before[3]
    assert law.int_z[1] != before[1] or out.saturated[1]


def test_rest_at_target_holds_gravity():
    x = model.rest_state(3.0, 4.0, 10.0)
    law = Bhsmc(TUNED_GAINS, P)
    law.reset(x, [3.0, 4.0, 10.0], [0.0, 0.0, 0.0])
    out = law.step(x, [3.0, 4.0, 10.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert out.u[0] == pytest.approx(0.0, abs=1e-6)
    assert out.u[1] == pytest.approx(0.0, abs=1e-6)
    assert out.u[2] == pytest.approx(model.holding_torque(x[:6], P), rel=1e-9)


@pytest.mark.parametrize('bad, code', [
    ({'state_nan': True}, 'non_finite'),
    ({'swing': 1.5}, 'diverged'),
    ({'ref': 1e6}, 'diverged'),
])
def test_faults_are_explicit(bad, code):
    x = model.rest_state(0.0, 0.0, 5.0)
    law = Bhsmc(TUNED_GAINS, P, divergence_factor=20.0)
    ref = [0.0, 0.0, 5.0]
    if bad.get('state_nan'):
        x[7] = math.nan
    if 'swing' in bad:
        x[3] = bad['swing']
    if 'ref' in bad:
        ref = [bad['ref'], 0.0, 5.0]
    with pytest.raises(ControllerFault) as info:
        law.step(x, ref, [0.0] * 3, [0.0] * 3)
    assert info.value.code == code


def test_singular_surface_is_a_fault():
    # alpha2 = alpha1 / r in the psi channel makes A singular at rest
    g = dataclasses.replace(TUNED_GAINS, alpha2=(-1.4452, -1.4452, 1.0 / P.r))
    x = model.rest_state(0.0, 0.0, 5.0)
    with pytest.raises(ControllerFault) as info:
        Bhsmc(g, P).step(x, [0.0, 0.0, 5.0], [0.0] * 3, [0.0] * 3)
    assert info.value.code == 'singular'


def test_afbhsmc_nominal_lambda1_reproduces_fixed_gains_exactly():
    for g in (TUNED_GAINS, PAPER_GAINS):
        assert afbhsmc_gains(g, g.lambda1) == g
        a1, a2, l1, l2 = scheduled_gains(g, g.lambda1)
        assert (a1, a2, l1, l2) == (g.alpha1, g.alpha2, g.lambda1, g.lambda2)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.1, 10.0), min_size=3, max_size=3))
def test_afbhsmc_scales_alpha_and_lambda2_with_lambda1(ratio):
    g = TUNED_GAINS
    lam = [r * v for r, v in zip(ratio, g.lambda1)]
    a1, a2, _l1, l2 = scheduled_gains(g, lam)
    for i in range(3):
        assert a1[i] / g.alpha1[i] == pytest.approx(ratio[i])
        assert a2[i] / g.alpha2[i] == pytest.approx(ratio[i])
        assert l2[i] / g.lambda2[i] == pytest.approx(ratio[i])
        assert a2[i] / a1[i] == pytest.approx(g.alpha2[i] / g.alpha1[i])  # surface never turns


def test_afbhsmc_step_with_nominal_lambda1_equals_bhsmc():
    rng = np.random.default_rng(2)
    x, (rp, rv, ra) = random_case(rng)
    a, b = Bhsmc(TUNED_GAINS, P, **NO_LIMIT), Bhsmc(TUNED_GAINS, P, **NO_LIMIT)
    assert a.step(x, rp, rv, ra).demand == b.step(x, rp, rv, ra, TUNED_GAINS.lambda1).demand


@pytest.mark.parametrize('v, expected', [(0.5, 0.5), (-0.3, -0.3), (1.0, 1.0), (2.0, 1.0),
                                         (-7.0, -1.0)])
def test_sat(v, expected):
    assert sat(v) == expected


@pytest.mark.parametrize('field, value', [
    ('Gamma1', (1.0, 1.0, 1.0, 1.0, 1.0, 0.0)),
    ('lambda1', (0.05, math.nan, 0.01)),
    ('alpha1', (0.0, 1.0, 1.0)),
    ('gamma', 1.5),
    ('xi2', (2.0, 1.0, 1.0)),        # violates (39)
    ('phi', (1.0, 1.0)),
])
def test_gain_validation_names_the_parameter(field, value):
    with pytest.raises(ParameterError, match=field if field != 'xi2' else '39'):
        dataclasses.replace(PAPER_GAINS, **{field: value})


@pytest.mark.parametrize('name, gains', [('tuned', TUNED_GAINS), ('paper', PAPER_GAINS)])
def test_shipped_gain_yaml_equals_dataclass(name, gains):
    doc = yaml.safe_load((ROOT / 'config' / f'gains_{name}.yaml').read_text())
    values = dict(doc['crane_controller']['ros__parameters'])
    assert values.pop('gain_set') == name
    values['lambda1'] = doc['/**']['ros__parameters']['lambda1']
    assert from_dict(BhsmcGains, values) == gains


def test_paper_defaults_are_the_printed_values():
    g = PAPER_GAINS
    assert g.Gamma1 == (250, 1, 2, 5000, 0.5, 1)
    assert g.Gamma2 == (150, 15, 70, 80, 20, 10)
    assert g.alpha1 == (1000, 1000, 10) and g.alpha2 == (-50, -50, 30)
    assert g.lambda1 == (0.05, 0.06, 0.01) and g.lambda2 == (0.5, 1, 1)
    assert (g.gamma, g.gamma1, g.gamma2, g.p) == (0.9, 0.9, 0.9, 3)


def _design_module():
    from script_loader import load_script
    return load_script('design_gains')


@pytest.mark.slow
@pytest.mark.parametrize('psi', [0.0, 15.0])
def test_closed_loop_linearisation_matches_the_zero_dynamics_analysis(psi):
    design = _design_module()
    ev = design.closed_loop_eigenvalues(TUNED_GAINS, psi)
    nonzero = np.sort_complex(ev[np.abs(ev) > 1e-5])
    assert np.sum(np.abs(ev) <= 1e-5) == 6
    pred = np.sort_complex(design.predicted_eigenvalues(TUNED_GAINS, psi))
    assert len(nonzero) == len(pred) == 18
    # match each predicted root to the nearest closed-loop eigenvalue
    for p in pred:
        assert np.min(np.abs(nonzero - p)) < 2e-2 * max(1.0, abs(p))
    assert nonzero.real.max() < -0.2


@pytest.mark.slow
def test_design_script_reproduces_tuned_gains():
    assert from_dict(BhsmcGains, _design_module().design()) == TUNED_GAINS


@pytest.mark.slow
@pytest.mark.parametrize('psi', [0.0, 15.0])
def test_tuned_gains_decay_fast_on_every_plant_of_the_robustness_set(psi):
    """The robust design: no slow -0.29 1/s pole, and the short cable stays
    stable when the plant's payload is 30 % lighter than modelled (+3.6 1/s before)."""
    decay = _design_module().robust_decay(TUNED_GAINS, (psi,), normalised=False)
    assert decay > 0.5, decay


@pytest.mark.parametrize('m_c', [3500.0, 6500.0])
def test_observer_takes_the_holding_torque_mismatch_from_the_first_step(m_c):
    """A plant payload of another mass at rest: the second command already carries the
    plant's holding torque (the first residual counts fully, then the running mean)."""
    plant = dataclasses.replace(P, m_c=m_c)
    x = model.rest_state(0.0, 0.0, 10.0, plant)
    law = Bhsmc(TUNED_GAINS, P, observer_time_constant=0.02)
    law.reset(x, [0.0, 0.0, 10.0], [0.0, 0.0, 0.0])
    cmds = []
    for _ in range(3):
        out = law.step(x, [0.0, 0.0, 10.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        cmds.append(out.u[2])
        x = model.step(x, out.u, 1e-3, plant)
    held = model.holding_torque(x[:6], plant)
    assert abs(cmds[0] - held) > 0.2 * abs(held)          # the nominal model's torque
    assert cmds[1] == pytest.approx(held, rel=0.05)
    assert cmds[2] == pytest.approx(held, rel=0.05)
