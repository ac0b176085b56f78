"""The compiled model kernels against their reference, their fallback and their generator.

The plant step's oracle is :func:`crane_ros.plant.model.step_ref` (closed-form M, C, G and
``np.linalg.solve``), the scalar path :func:`crane_ros.plant.model.step` its runtime fallback; the
control laws' terms and solves are checked against :func:`crane_ros.control.law_terms.model_terms`
and :func:`crane_ros.control.law_terms.solve_spd`. Compilation happens once per checkout (numba's
disk cache), so these tests load the kernels in about a second.
"""

from __future__ import annotations

import importlib.util
import logging
from pathlib import Path
import sys

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control import law_terms
from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
from crane_ros.plant import jit, model
from crane_ros.plant.model import CraneParams
from crane_ros.plant.model_kernel import kernel as compiled_kernel
from crane_ros.plant.model_kernel import kernel_params
from crane_ros.plant.simulator import PlantConfig, PlantSim

ROOT = Path(__file__).resolve().parent.parent
DT = 1e-3


@pytest.fixture(scope='module')
def kernel():
    mod = compiled_kernel()
    assert mod is not None, 'the compiled plant kernel did not load (see the warning)'
    return mod


@st.composite
def crane_params(draw):
    return CraneParams(
        m_b=draw(st.floats(500.0, 5000.0)), m_c=draw(st.floats(200.0, 8000.0)),
        m_t=draw(st.floats(100.0, 1000.0)), J=draw(st.floats(20.0, 400.0)),
        r=draw(st.floats(0.1, 0.5)), rho=draw(st.floats(5e4, 1e6)),
        eta_b=draw(st.floats(0.0, 800.0)), eta_t=draw(st.floats(0.0, 800.0)),
        eta_r=draw(st.floats(0.0, 800.0)), eta_m=draw(st.floats(0.0, 400.0)))


@st.composite
def case(draw):
    """(params, state, command, disturbance, limits, substeps) within the model's domain."""
    p = draw(crane_params())
    length = draw(st.floats(0.5, 25.0))
    thx, thy = draw(st.floats(-0.6, 0.6)), draw(st.floats(-0.6, 0.6))
    delta = draw(st.floats(-0.5, 0.5)) * p.dd
    psi = (length - delta - p.dd) / p.r - thx
    xy = draw(st.lists(st.floats(-20.0, 20.0), min_size=2, max_size=2))
    qd = draw(st.lists(st.floats(-2.0, 2.0), min_size=6, max_size=6))
    x = np.array([*xy, psi, thx, thy, delta, *qd])
    hold = model.holding_torque(x[:6], p)
    u = np.array([draw(st.floats(-2e4, 2e4)), draw(st.floats(-2e4, 2e4)),
                  hold + draw(st.floats(-3e4, 3e4))])
    f_ext = np.array([draw(st.floats(-3e3, 3e3)) for _ in range(3)])
    lim = np.array([draw(st.floats(1e3, 3e4)), draw(st.floats(1e3, 3e4)),
                    abs(hold) + draw(st.floats(1e3, 3e4))])
    return p, x, u, f_ext, lim, draw(st.integers(1, 4))


@settings(max_examples=150, deadline=None)
@given(case())
def test_compiled_step_matches_the_numpy_oracle(kernel, c):
    p, x, u, f_ext, lim, substeps = c
    out, applied = np.empty(12), np.empty(3)
    code = kernel.plant_step(x, u, f_ext, lim, kernel_params(p), DT, substeps, out, applied)
    clipped = np.clip(u, -lim, lim)
    np.testing.assert_array_equal(applied, clipped)
    ref = model.step_ref(x, clipped, DT, p, substeps=substeps, f_ext=f_ext)
    np.testing.assert_allclose(out, ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out, model.step(x, clipped, DT, p, substeps=substeps,
                                               f_ext=f_ext), rtol=1e-12, atol=1e-12)
    try:
        model.check_state(ref, p)
        want = 0
    except model.ModelFault as exc:
        want = next(k for k, v in kernel.FAULT_CODES.items() if v == exc.code)
    assert code == want


@settings(max_examples=150, deadline=None)
@given(case())
def test_compiled_law_terms_match_the_reference(kernel, c):
    p, x = c[0], c[1]
    out = np.empty(66)
    assert kernel.law_terms(x, kernel_params(p), out) == 0
    m, n = law_terms.model_terms(x.tolist(), p)
    solved = law_terms.solve_spd(m, [n, [1.0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0, 0, 0],
                                     [0, 0, 1.0, 0, 0, 0]])
    for got, want in ((out[:36], np.ravel(m)), (out[36:42], n), (out[42:], np.ravel(solved))):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    got_m, got_n, got_solved = law_terms.terms_and_solves(x.tolist(), p)
    np.testing.assert_array_equal(got_n, out[36:42])
    np.testing.assert_array_equal(np.ravel(got_m), out[:36])
    np.testing.assert_array_equal(np.ravel(got_solved), out[42:])


def test_law_terms_pivot_failure_is_the_singular_fault(kernel, monkeypatch):
    bad = kernel_params(CraneParams())
    bad[0] = -1e6                         # m_t < 0: the first pivot is negative
    monkeypatch.setattr(law_terms, '_params', lambda p: bad)
    with pytest.raises(law_terms.ControllerFault) as exc:
        law_terms.terms_and_solves(model.rest_state(psi=15.0).tolist(), CraneParams())
    assert exc.value.code == 'singular'


def _sims(x0, monkeypatch):
    """The same plant, compiled and on the reference path."""
    cfg = PlantConfig(initial_state=tuple(x0[:6]), initial_velocity=tuple(x0[6:]))
    compiled = PlantSim(CraneParams(), cfg)
    monkeypatch.setenv(jit.ENV, '0')
    jit.reset()
    reference = PlantSim(CraneParams(), cfg)
    assert compiled.compiled and not reference.compiled
    return compiled, reference


@pytest.mark.parametrize('x0,effort,fault', [
    # hoisting in fast at the shortest cable: cable_too_short
    ([0, 0, (0.12 - CraneParams().dd) / 0.31, 0, 0, 0, 0, 0, -20.0, 0, 0, 0],
     [0.0, 0.0, -15e3], 'cable_too_short'),
    # paying out fast at the longest cable: cable_too_long
    ([0, 0, (29.99 - CraneParams().dd) / 0.31, 0, 0, 0, 0, 0, 20.0, 0, 0, 0],
     [0.0, 0.0, -15e3], 'cable_too_long'),
    # the stretch going below zero: slack_rope
    ([0, 0, 30.0, 0, 0, -0.999 * CraneParams().dd, 0, 0, 0, 0, 0, -5.0],
     [0.0, 0.0, -15e3], 'slack_rope'),
    # velocities so large the step overflows: non_finite
    ([0, 0, 30.0, 0, 0, 0, 0, 0, 0, 1e200, 1e200, 0], [0.0, 0.0, -15e3], 'non_finite'),
])
def test_faults_are_the_reference_faults(fresh_jit, x0, effort, fault):
    compiled, reference = _sims(np.array(x0, dtype=float), fresh_jit)
    got = []
    for sim in (compiled, reference):
        for k in range(200):
            sim.set_command(k * 1_000_000, np.array(effort))
            res = sim.advance(command_fresh=True)
            if res.fault is not None:
                break
        got.append((res.fault, sim.k, sim.x.tolist(), res.applied.tolist()))
    assert got[0][0] is not None and got[0][0].startswith(fault)
    assert got[0] == got[1]


def test_disturbance_and_limits_as_on_the_reference_path(fresh_jit):
    x0 = np.zeros(12)
    x0[2] = 15.0
    compiled, reference = _sims(x0, fresh_jit)
    for sim in (compiled, reference):
        sim.add_disturbance(3_000_000, np.array([500.0, -200.0, 100.0]))
        sim.add_disturbance(7_000_000, np.zeros(3))
    for k in range(12):
        cmd = np.array([2e4 * (-1) ** k, 300.0, -15e3])
        out = []
        for sim in (compiled, reference):
            sim.set_command(k * 1_000_000, cmd)
            out.append(sim.advance(command_fresh=True).applied)
        np.testing.assert_array_equal(out[0], out[1])
        np.testing.assert_allclose(compiled.x, reference.x, rtol=1e-12, atol=1e-15)


@pytest.mark.slow
def test_fifteen_second_closed_loop_matches_the_numpy_oracle(fresh_jit):
    """The paper's 5.1 step, 15 s of BHSMC with disturbance pulses: compiled plant and law
    terms vs the reference (model.step_ref behind the plant, the Python law), within 1e-9."""
    edges = [(2_000_000_000, (800.0, -500.0, 300.0)), (2_500_000_000, (0.0, 0.0, 0.0))]

    def run():
        ctl = make_controller('bhsmc', TUNED_GAINS)
        return simulate(ctl, paper_initial_state(), 15.0,
                        setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})],
                        disturbance_edges=edges)

    fast = run()
    fresh_jit.setenv(jit.ENV, '0')
    fresh_jit.setattr(model, 'step', model.step_ref)
    jit.reset()
    oracle = run()
    assert fast.fault is None and oracle.fault is None
    assert fast.x.shape == oracle.x.shape == (15001, 12)
    np.testing.assert_allclose(fast.x, oracle.x, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fast.u, oracle.u, rtol=1e-9, atol=1e-6)
    assert not np.array_equal(fast.u, oracle.u)    # two paths, not one


def test_crane_jit_0_selects_the_reference_path_silently(fresh_jit, caplog):
    fresh_jit.setenv(jit.ENV, '0')
    with caplog.at_level(logging.WARNING):
        sim = PlantSim(CraneParams(), PlantConfig(initial_state=(0, 0, 15.0, 0, 0, 0)))
        sim.advance()
    assert not sim.compiled
    assert not caplog.records


def test_numba_missing_falls_back_with_one_warning(fresh_jit, caplog):
    fresh_jit.setitem(sys.modules, 'numba', None)          # import numba -> ImportError
    fresh_jit.delitem(sys.modules, 'crane_ros.plant._model_kernel_generated', raising=False)
    x0 = (0.0, 0.0, 15.0, 0.1, 0.0, 0.0)
    with caplog.at_level(logging.WARNING):
        sims = [PlantSim(CraneParams(), PlantConfig(initial_state=x0)) for _ in range(3)]
    warnings = [r for r in caplog.records if 'compiled kernels unavailable' in r.getMessage()]
    assert len(warnings) == 1 and 'numba' in warnings[0].getMessage()
    assert not any(s.compiled for s in sims)
    res = sims[0].advance()
    x = np.array([*x0, *[0.0] * 6])
    np.testing.assert_array_equal(sims[0].x, model.step(x, res.applied, DT, CraneParams()))


def test_compile_failure_falls_back_with_one_warning(fresh_jit, caplog):
    def bad_probe(mod):
        mod.plant_step('not', 'arrays')       # a typing error inside numba

    with caplog.at_level(logging.WARNING):
        assert jit.load('crane_ros.plant._model_kernel_generated', bad_probe) is None
        assert jit.load('crane_ros.plant._model_kernel_generated', bad_probe) is None
    assert len([r for r in caplog.records
                if 'compiled kernels unavailable' in r.getMessage()]) == 1


def test_no_writable_cache_compiles_in_memory(fresh_jit, caplog):
    import numba

    real = numba.njit
    calls = []

    def njit(*args, **kwargs):
        calls.append(kwargs.get('cache'))
        if kwargs.get('cache'):
            raise RuntimeError('cannot cache function: no locator available')
        return real(*args, **kwargs)

    fresh_jit.setattr(numba, 'njit', njit)
    fresh_jit.setattr(jit, '_no_cache_warned', False)

    def add(a, b):
        return a + b

    with caplog.at_level(logging.WARNING):
        fn = jit.jit(add)
    assert fn(2.0, 3.0) == 5.0
    assert calls == [True, False]
    assert any('no writable cache directory' in r.getMessage() for r in caplog.records)


@pytest.mark.slow
def test_generated_kernel_is_up_to_date():
    spec = importlib.util.spec_from_file_location('derive_model',
                                                  ROOT / 'scripts' / 'derive_model.py')
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.KERNEL_OUTPUT.read_text() == mod.generate_kernel(), \
        'run scripts/derive_model.py'
