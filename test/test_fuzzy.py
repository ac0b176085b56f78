"""Unit and property tests of crane_ros.control.fuzzy (paper Table 1, eq 47)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest
from script_loader import load_script
import yaml

from crane_ros.control.fuzzy import (
    crossing_sigma,
    FuzzyParams,
    FuzzySystem,
    FuzzyTuner,
    INPUT_CLIP,
    OUTPUT_NAMES,
    RULES,
    SET_NAMES,
)
from crane_ros.parameters.fields import from_dict, ParameterError, to_dict

CONFIG = Path(__file__).resolve().parent.parent / 'config'

finite = st.floats(allow_nan=False, allow_infinity=False)
moderate = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False)

OUTPUT_SETS = [(1.0, 1.5, 2.0), (0.2, 1.0, 5.0), (1.0, 1.0, 1.0), (0.5, 3.0, 3.0)]


def test_rule_table_is_table_1():
    # Table 1 as printed: rows e' NB..PB, columns e NB..PB.
    printed = """B B B Z Z
                 B B Z Z Z
                 B Z Z Z S
                 Z Z Z S S
                 Z Z S S S"""
    assert tuple(tuple(line.split()) for line in printed.splitlines()) == RULES
    assert SET_NAMES == ('NB', 'NS', 'Z', 'PS', 'PB') and OUTPUT_NAMES == ('Z', 'S', 'B')


def _rule_cases():
    for j, row in enumerate(RULES):
        for i, consequent in enumerate(row):
            yield pytest.param(i, j, consequent, id=f'e={SET_NAMES[i]}-de={SET_NAMES[j]}')


@pytest.mark.parametrize('centres', [(1.0, 1.5, 2.0), (0.2, 1.0, 5.0)])
@pytest.mark.parametrize('i,j,consequent', list(_rule_cases()))
def test_every_rule_at_its_centre_point(i, j, consequent, centres):
    fls = FuzzySystem(centres, error_scale=2.0, rate_scale=0.25)
    c = FuzzyParams().input_centres
    y = fls.evaluate(c[i] * 2.0, c[j] * 0.25)
    value = dict(zip(OUTPUT_NAMES, centres))
    # Close to the rule's consequent; with evenly spaced outputs, nearer to it than to any other.
    assert abs(y - value[consequent]) < 0.15 * (centres[2] - centres[0])
    if centres[1] - centres[0] == centres[2] - centres[1]:
        nearest = min(OUTPUT_NAMES, key=lambda n: abs(y - value[n]))
        assert nearest == consequent


@pytest.mark.parametrize('i,j,consequent', list(_rule_cases()))
def test_tuner_rules_in_physical_units(i, j, consequent):
    p = FuzzyParams()
    tuner = FuzzyTuner(p)
    c = p.input_centres
    err = [c[i] * s for s in p.error_scale]
    rate = [c[j] * s for s in p.rate_scale]
    out = tuner.step(err, rate)
    k = OUTPUT_NAMES.index(consequent)
    for axis in range(3):
        gain = p.lambda1[axis] / tuner.zero_output[axis]
        spread = p.output_centres[2] - p.output_centres[0]
        assert abs(out[axis] - p.output_centres[k] * gain) < 0.15 * spread * gain


@pytest.mark.slow
@pytest.mark.parametrize('centres', OUTPUT_SETS)
@settings(max_examples=300, deadline=None)
@given(e=finite, de=finite)
def test_output_inside_z_b(centres, e, de):
    y = FuzzySystem(centres, error_scale=0.7, rate_scale=3.0).evaluate(e, de)
    assert math.isfinite(y)
    assert centres[0] * (1 - 1e-12) <= y <= centres[2] * (1 + 1e-12)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(e=st.lists(st.floats(allow_nan=False), min_size=3, max_size=3),
       de=st.lists(st.floats(allow_nan=False), min_size=3, max_size=3))
def test_tuner_output_positive_finite_within_bounds(e, de):
    tuner = FuzzyTuner()
    out = tuner.step(e, de)
    lo, hi = tuner.bounds
    for k in range(3):
        assert math.isfinite(out[k]) and out[k] > 0
        assert lo[k] * (1 - 1e-12) <= out[k] <= hi[k] * (1 + 1e-12)


@settings(max_examples=300, deadline=None)
@given(u=st.floats(min_value=-2 * INPUT_CLIP, max_value=2 * INPUT_CLIP), v=moderate,
       h=st.floats(min_value=1e-9, max_value=1e-4))
def test_smooth_lipschitz(u, v, h):
    # No jumps: the change over a small step is bounded by a fixed slope in scaled units.
    centres = (1.0, 1.5, 2.0)
    fls = FuzzySystem(centres)
    k = 0.5 / FuzzyParams().input_sigma ** 2
    slope = 4.0 * k * (centres[2] - centres[0])
    assert abs(fls.evaluate(u + h, v) - fls.evaluate(u, v)) <= slope * h * (1 + 1e-6) + 1e-15
    assert abs(fls.evaluate(v, u + h) - fls.evaluate(v, u)) <= slope * h * (1 + 1e-6) + 1e-15


def test_smooth_derivative_continuous():
    # Central differences at two step sizes agree: the output is differentiable.
    fls = FuzzySystem((1.0, 1.5, 2.0))
    for u in np.linspace(-3, 3, 61):
        for v in (-0.7, 0.0, 0.3):
            d1 = (fls.evaluate(u + 1e-4, v) - fls.evaluate(u - 1e-4, v)) / 2e-4
            d2 = (fls.evaluate(u + 1e-5, v) - fls.evaluate(u - 1e-5, v)) / 2e-5
            assert d1 == pytest.approx(d2, rel=1e-3, abs=1e-6)


@settings(max_examples=200, deadline=None)
@given(e=moderate, de=moderate)
def test_symmetric_in_swapping_error_and_rate(e, de):
    # Table 1 is symmetric about its main diagonal; with equal scales so is the output.
    fls = FuzzySystem((1.0, 1.5, 2.0), error_scale=0.8, rate_scale=0.8)
    assert fls.evaluate(e, de) == pytest.approx(fls.evaluate(de, e), rel=1e-12)


@settings(max_examples=200, deadline=None)
@given(e=moderate, de=moderate)
def test_point_reflection_swaps_s_and_b(e, de):
    # Table 1 under (e, e') -> (-e, -e') maps B <-> S and Z -> Z.
    a = FuzzySystem((1.0, 1.5, 2.0), error_scale=0.5, rate_scale=2.0)
    b = FuzzySystem((1.0, 2.0, 1.5), error_scale=0.5, rate_scale=2.0)
    assert a.evaluate(-e, -de) == pytest.approx(b.evaluate(e, de), rel=1e-12)


def test_zero_error_exactly_nominal():
    tuner = FuzzyTuner()
    assert tuner.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) == pytest.approx(
        FuzzyParams().lambda1, rel=1e-15)


def test_zero_error_without_normalisation_documented():
    p = FuzzyParams(normalize_zero=False)
    out = FuzzyTuner(p).step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    # docs/fuzzy.md: y(0, 0) = 1.0047 x nominal with the default sets.
    assert out == pytest.approx([1.0047 * v for v in p.lambda1], rel=1e-4)


def test_zero_output_midpoint_case_is_exact():
    # With S + B = 2 Z, the S and B weights at the origin cancel: y(0, 0) = Z exactly.
    assert FuzzySystem((1.0, 0.5, 1.5)).evaluate(0.0, 0.0) == pytest.approx(1.0, rel=1e-14)


@pytest.mark.parametrize('e,de,expected,tol', [
    (-10.0, -10.0, 'B', 1e-9),  # far behind and falling further behind: big gain
    (10.0, 10.0, 'S', 1e-9),    # far ahead and moving away: small extra gain
    (10.0, -10.0, 'Z', 1e-9),   # converging: no extra gain
    (-10.0, 10.0, 'Z', 1e-9),
    (-10.0, 0.0, 'B', 0.06),    # e' at Z: its neighbours NS, PS still weigh 1/16 each
    (10.0, 0.0, 'S', 0.06),
])
def test_far_inputs_saturate_to_corner_rule(e, de, expected, tol):
    centres = (1.0, 1.5, 2.0)
    y = FuzzySystem(centres).evaluate(e, de)
    assert y == pytest.approx(dict(zip(OUTPUT_NAMES, centres))[expected], abs=tol)


def test_nan_is_refused():
    fls = FuzzySystem((1.0, 1.5, 2.0))
    with pytest.raises(ValueError):
        fls.evaluate(float('nan'), 0.0)
    with pytest.raises(ValueError):
        FuzzyTuner().step((0.0, 0.0, 0.0), (0.0, float('nan'), 0.0))


def test_infinite_input_saturates():
    fls = FuzzySystem((1.0, 1.5, 2.0))
    assert fls.evaluate(-math.inf, -math.inf) == pytest.approx(2.0)
    assert fls.evaluate(math.inf, math.inf) == pytest.approx(1.5)
    assert fls.evaluate(math.inf, -math.inf) == pytest.approx(1.0)
    assert fls.evaluate(1e308, 0.0) == fls.evaluate(math.inf, 0.0) == fls.evaluate(60.0, 0.0)


def test_vectorised_matches_scalar():
    fls = FuzzySystem((0.2, 1.0, 5.0), error_scale=0.3, rate_scale=1.7)
    rng = np.random.default_rng(1)
    e = rng.normal(scale=1.0, size=200)
    de = rng.normal(scale=3.0, size=200)
    y = fls.evaluate_array(e, de)
    assert y == pytest.approx([fls.evaluate(a, b) for a, b in zip(e, de)], rel=1e-12)


def test_step_from_states():
    tuner = FuzzyTuner()
    out = tuner.step_from_states((1.0, 2.0, 3.0), (0.1, 0.2, 0.3),
                                 (1.5, 1.0, 3.0), (0.0, 0.0, 0.6))
    assert out == tuner.step((-0.5, 1.0, 0.0), (0.1, 0.2, -0.3))


def test_crossing_sigma():
    s = crossing_sigma(0.5)
    assert math.exp(-0.25 ** 2 / (2 * s * s)) == pytest.approx(0.5)


@pytest.mark.parametrize('field,value', [
    ('lambda1', (0.05, 0.0, 0.01)),
    ('lambda1', (0.05, -1.0, 0.01)),
    ('lambda1', (0.05, float('nan'), 0.01)),
    ('lambda1', (0.05, 0.06)),
    ('error_scale', (1.0, 0.0, 1.0)),
    ('rate_scale', (1.0, 1.0, float('inf'))),
    ('input_centres', (-1.0, -0.5, 0.0, 0.0, 1.0)),
    ('input_centres', (1.0, 0.5, 0.0, -0.5, -1.0)),
    ('input_sigma', 0.0),
    ('output_centres', (0.0, 1.0, 2.0)),
    ('output_centres', (1.0, 2.5, 2.0)),
    ('output_centres', (2.0, 1.5, 3.0)),
])
def test_parameters_refused_naming_the_parameter(field, value):
    with pytest.raises(ParameterError, match=field):
        FuzzyParams(**{field: value})


def test_from_dict_round_trip():
    p = FuzzyParams(output_centres=(0.5, 1.0, 4.0))
    assert from_dict(FuzzyParams, to_dict(p)) == p


def test_shipped_yaml_equals_defaults():
    doc = yaml.safe_load((CONFIG / 'fuzzy_tuner.yaml').read_text())
    values = doc['crane_fuzzy_tuner']['ros__parameters']
    assert 'lambda1' not in values, 'lambda1 belongs to the shared /** section of gains_*.yaml'
    defaults = to_dict(FuzzyParams())
    for f in dataclasses.fields(FuzzyParams):
        if f.name == 'lambda1':
            continue
        assert values[f.name] == pytest.approx(defaults[f.name]), f.name


def test_shipped_gains_lambda1_valid():
    files = sorted(CONFIG.glob('gains_*.yaml'))
    assert files, 'no config/gains_*.yaml shipped'
    for path in files:
        doc = yaml.safe_load(path.read_text()) or {}
        shared = (doc.get('/**') or {}).get('ros__parameters', {})
        if 'lambda1' in shared:
            assert from_dict(FuzzyParams, {'lambda1': shared['lambda1']}).lambda1, path


@pytest.mark.slow
def test_study_script_smoke(tmp_path):
    # scripts/study_afbhsmc.py keeps working against the controller and simulation API.
    study_afbhsmc = load_script('study_afbhsmc')
    assert study_afbhsmc.main(['--out', str(tmp_path), '--cases', '5.1',
                               '--variants', 'bhsmc,afbhsmc', '--duration', '0.3']) == 0
    text = (tmp_path / 'study_afbhsmc.md').read_text()
    assert '| lambda1/nominal max |' in text
    assert (tmp_path / 'study_afbhsmc_5_1.png').stat().st_size > 10_000
