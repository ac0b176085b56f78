"""The compiled closed loop (``crane_ros/control/loop_kernel.py``) against the Python objects.

Per step: the kernel's law (BHSMC in both AFBHSMC schedules, LQR), fuzzy system and plant
step against ``Bhsmc.step``, ``Lqr.step``, ``FuzzyTuner.step`` and the NumPy plant oracle
``model.step_ref``, within 1e-12 on random states, parameters and inputs. Over 15 s: the
compiled ``simulate`` against the reference path (``CRANE_JIT=0``, ``model.step_ref`` behind
the plant) within 1e-9, with setpoints, a re-plan and disturbance pulses inside the run.
What the kernel does not run takes the Python path; a failed compile falls back with one
warning.
"""

from __future__ import annotations

import logging

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control import compiled_loop
from crane_ros.control import loop_kernel as L
from crane_ros.control import payload_estimator as pe
from crane_ros.control.bhsmc import Bhsmc, ControllerFault, TUNED_GAINS
from crane_ros.control.closed_loop import ClosedLoop, TunerKernel
from crane_ros.control.fuzzy import FuzzyParams, FuzzyTuner
from crane_ros.control.lqr import Lqr, LqrParams
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
from crane_ros.plant import jit, model
from crane_ros.plant.model import CraneParams
from crane_ros.plant.model_kernel import kernel_params
from crane_ros.plant.simulator import PlantConfig, PlantSim

DT = 1e-3
U_MAX = (10e3, 15e3, 30e3)


@pytest.fixture(scope='module')
def mod():
    kern = compiled_loop.loop_kernel()
    assert kern is not None, 'the compiled loop kernel did not load (see the warning)'
    return kern


def _close(a, b, tol=1e-12):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.all(np.abs(a - b) <= tol * np.maximum(1.0, np.abs(b))), (a, b)


@st.composite
def crane_params(draw):
    return CraneParams(
        m_c=draw(st.floats(500.0, 8000.0)), m_t=draw(st.floats(100.0, 1000.0)),
        J=draw(st.floats(20.0, 400.0)), rho=draw(st.floats(1e5, 1e6)),
        eta_t=draw(st.floats(0.0, 800.0)), eta_b=draw(st.floats(0.0, 800.0)))


@st.composite
def states(draw):
    q = [draw(st.floats(-5.0, 25.0)), draw(st.floats(-5.0, 25.0)), draw(st.floats(5.0, 35.0)),
         draw(st.floats(-0.3, 0.3)), draw(st.floats(-0.3, 0.3)), draw(st.floats(-0.02, 0.05))]
    v = [draw(st.floats(-2.0, 2.0)) for _ in range(3)] + \
        [draw(st.floats(-0.5, 0.5)) for _ in range(2)] + [draw(st.floats(-0.05, 0.05))]
    return np.array(q + v)


refs = st.lists(st.floats(-1.0, 1.0), min_size=18, max_size=18)


#: the run_steps arguments of a loop without the payload estimate
_NO_ESTIMATE = (np.zeros(L.N_EM), np.zeros(14), np.zeros(pe.N_CONST), np.zeros(pe.N_EST))


def _one_step(mod, law, x, ref, p, plant_p, dist, st_in, fz=None, grid=None, gains=None):
    """One kernel step; ``(committed, x_next, demand, st_out)``."""
    g, gr, gn = compiled_loop.law_arrays(law, fz is not None, ([0.05] * 3, [1e3] * 3))
    x = x.copy()
    out = [np.empty((1, 12)), np.empty((1, 3)), np.empty((1, 3)), np.empty((1, 9))]
    done, _ = mod.run_steps(1, x, kernel_params(plant_p), np.array(U_MAX), 1, DT,
                            np.array([dist]), np.array([ref]), g, kernel_params(p), st_in, gr,
                            gn, fz if fz is not None else np.zeros(102), *out, *_NO_ESTIMATE)
    return done, x, out[2][0], st_in


@settings(max_examples=60, deadline=None)
@given(p=crane_params(), x=states(), r=refs, variant=st.sampled_from(['slope', 'paper']),
       lam=st.lists(st.floats(0.5, 3.0), min_size=3, max_size=3),
       dist=st.lists(st.floats(-500.0, 500.0), min_size=3, max_size=3),
       observer=st.sampled_from([0.0, 0.02]))
def test_bhsmc_step_matches_the_law_and_the_numpy_plant(mod, p, x, r, variant, lam, dist,
                                                        observer):
    law = Bhsmc(TUNED_GAINS, p, U_MAX, observer_time_constant=observer, variant=variant)
    ref = np.array(r) * np.array([5, 5, 5, 1, 1, 1, .5, .5, .5, .1, .1, .01, .1, .1, .01,
                                  .1, .1, .01])
    ref[0:3] += x[0:3]
    lam1 = [lam[i] * TUNED_GAINS.lambda1[i] for i in range(3)]
    law._prev = (list(x * 0.999), [[0.1] * 6] * 6, [1.0] * 6, [0.0, 0.0, -1e4])
    st_in = np.zeros(L.N_STATE_ARRAY)
    s, m, n, u = law._prev
    st_in[L.S_PREV_VALID] = 1.0
    st_in[L.S_PREV_S:L.S_PREV_S + 12], st_in[L.S_PREV_M:L.S_PREV_M + 36] = s, np.ravel(m)
    st_in[L.S_PREV_N:L.S_PREV_N + 6], st_in[L.S_PREV_U:L.S_PREV_U + 3] = n, u
    st_in[L.S_LAM:L.S_LAM + 3], st_in[L.S_LAM_VALID] = lam1, 1.0
    fz = compiled_loop.fuzzy_array(FuzzyTuner())
    try:
        out = law.step(x.tolist(), ref[0:3], ref[3:6], ref[6:9], lam1,
                       (ref[9:12], ref[12:15], ref[15:18]))
    except ControllerFault:
        out = None
    done, x_next, demand, st_out = _one_step(mod, law, x, ref, p, p, dist, st_in, fz=fz)
    if out is None:
        assert done == 0
        return
    if done == 0:       # the tuner's value for the next step was out of range or the plant
        return          # faulted: the step runs in Python (checked by the closed-loop tests)
    _close(demand, out.demand)
    _close(st_out[L.S_INT_Z:L.S_INT_Z + 6], law.int_z)
    _close(st_out[L.S_INT_XI:L.S_INT_XI + 6], law.int_xi)
    _close(st_out[L.S_DIST:L.S_DIST + 3], law.disturbance)
    u = np.clip(out.demand, -np.array(U_MAX), np.array(U_MAX))
    _close(x_next, model.step_ref(x, u, DT, p, f_ext=np.array(dist)))


@settings(max_examples=60, deadline=None)
@given(e=st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3),
       r=st.lists(st.floats(-10.0, 10.0), min_size=3, max_size=3),
       sigma=st.floats(0.1, 0.6), scale=st.floats(0.2, 5.0))
def test_fuzzy_output_matches_the_tuner(mod, e, r, sigma, scale):
    tuner = FuzzyTuner(FuzzyParams(input_sigma=sigma, error_scale=(scale, 1.0, 3.0)))
    fz = compiled_loop.fuzzy_array(tuner)
    want = tuner.step(e, r)
    got = [fz[3 * L.FZ_SIZE + i] * L.fuzzy_output(fz, i, e[i], r[i]) for i in range(3)]
    _close(got, want)


@settings(max_examples=80, deadline=None)
@given(p=crane_params(), x0=states(), x1=states(), u_psi=st.floats(-3e4, 3e4),
       dt=st.sampled_from([1e-3, 2e-3, 0.0]), sums=st.lists(st.floats(0.0, 50.0), min_size=5,
                                                           max_size=5),
       samples=st.integers(0, 3000), tau=st.floats(0.01, 5.0))
def test_the_estimator_kernel_matches_the_python_update(p, x0, x1, u_psi, dt, sums, samples,
                                                        tau):
    """``estimator_update`` (what ``PayloadEstimator.update`` and the compiled loop run)
    against ``PayloadEstimator.update_reference`` from the same state."""
    fast, oracle = pe.PayloadEstimator(p, tau), pe.PayloadEstimator(p, tau)
    assert pe.estimator_kernel() is not None
    for est in (fast, oracle):
        est.update_reference(x0, float('nan'), dt)          # the first state of the pair
        est.state[[pe.E_SXX, pe.E_SXY, pe.E_SDD, pe.E_SDZ, pe.E_EXCITED]] = sums
        est.state[pe.E_SXY] *= p.m_c
        est.state[pe.E_SAMPLES] = samples
    try:
        want = oracle.update_reference(x1, u_psi, dt)
    except ControllerFault:
        with pytest.raises(ControllerFault):
            fast.update(x1, u_psi, dt)
        return
    assert fast.update(x1, u_psi, dt) == pytest.approx(want, rel=1e-12, abs=0)
    _close(fast.state, oracle.state)
    assert fast.stiffness == oracle.stiffness


def test_the_estimator_takes_the_python_update_with_compiled_kernels_off(fresh_jit):
    fresh_jit.setenv(jit.ENV, '0')
    assert pe.estimator_kernel() is None
    est = pe.PayloadEstimator(CraneParams())
    calls = []
    real = est.update_reference
    fresh_jit.setattr(est, 'update_reference', lambda *a: calls.append(a) or real(*a))
    x = paper_initial_state()
    est.update(x, float('nan'), DT)
    est.update(x, -14000.0, DT)
    assert len(calls) == 2 and est.samples == 1 and est.mass != CraneParams().m_c


@pytest.fixture(scope='module')
def lqr_law():
    return Lqr(LqrParams(), CraneParams(), U_MAX, divergence_factor=np.inf)


@settings(max_examples=60, deadline=None)
@given(x=states(), r=refs, integral=st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3))
def test_lqr_step_matches_the_law(mod, lqr_law, x, r, integral):
    ref = np.array(r)
    ref[0:3] += x[0:3]
    lqr_law.integral = list(integral)
    st_in = np.zeros(L.N_STATE_ARRAY)
    st_in[L.S_LQR_INT:L.S_LQR_INT + 3] = integral
    out = lqr_law.step(x.tolist(), ref[0:3], ref[3:6], ref[6:9], None,
                       (ref[9:12], ref[12:15], ref[15:18]))
    done, _, demand, st_out = _one_step(mod, lqr_law, x, ref, CraneParams(), CraneParams(),
                                        [0.0] * 3, st_in)
    if done:
        _close(demand, out.demand)
        _close(st_out[L.S_LQR_INT:L.S_LQR_INT + 3], lqr_law.integral)


def _run(kind, t_end=15.0, crane=None, **config):
    ctl = make_controller(kind, TUNED_GAINS, **config)
    tuner = FuzzyTuner() if ctl.adaptive else None
    x0 = paper_initial_state()
    res = simulate(ctl, x0, t_end, setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0}),
                                              (6.3004, {0: 6.0}), (6.35, {1: 12.0})],
                   crane=crane, tuner=tuner,
                   disturbance_edges=[(2_000_000_000, (800.0, -500.0, 300.0)),
                                      (2_500_000_000, (0.0, 0.0, 0.0))])
    return res, ctl


def _short_cable_run(kind):
    """The standard battery's ``short_cable_start``: a lighter payload on a stiffer cable,
    started 0.4 mm above the shortest cable (the cable floor holds trolley and bridge)."""
    ctl = make_controller(kind, TUNED_GAINS)
    tuner = FuzzyTuner() if ctl.adaptive else None
    x0 = [0.0, 0.0, 0.03988] + [0.0] * 9
    assert ctl.cable_floor.shortest > 0.1
    res = simulate(ctl, x0, 15.0, setpoints=[(0.0, {0: 8.0, 1: 6.0, 2: 10.0})],
                   crane=CraneParams(m_c=3500.0, rho=390000.0), tuner=tuner)
    return res, ctl


def _compiled_and_reference(fresh_jit, run):
    """``run()`` through the compiled loop and through the reference path (``CRANE_JIT=0``,
    the NumPy plant): ``(fast, fast controller, reference, steps the kernel ran)``."""
    calls = []
    real = compiled_loop.CompiledLoop.run
    fresh_jit.setattr(compiled_loop.CompiledLoop, 'run',
                      lambda self, *a, **k: calls.append(real(self, *a, **k)) or calls[-1])
    fast, ctl = run()
    fresh_jit.setenv(jit.ENV, '0')
    fresh_jit.setattr(model, 'step', model.step_ref)
    jit.reset()
    oracle, _ = run()
    assert fast.fault is None and oracle.fault is None
    assert fast.x.shape == oracle.x.shape == (15001, 12)
    np.testing.assert_allclose(fast.x, oracle.x, rtol=0, atol=1e-9)
    for a, b in ((fast.u, oracle.u), (fast.demand, oracle.demand),
                 (fast.surfaces, oracle.surfaces), (fast.ref_pos, oracle.ref_pos)):
        np.testing.assert_allclose(a, b, rtol=1e-9, atol=1e-6)
    return fast, ctl, oracle, sum(calls)


@pytest.mark.slow
@pytest.mark.parametrize('kind, config', [
    ('bhsmc', {}), ('afbhsmc', {}), ('afbhsmc', {'afbhsmc_variant': 'paper'}),
    ('lqr', {}), ('bhsmc', {'trajectory': 'scurve'})])
def test_fifteen_seconds_compiled_match_the_reference_path(fresh_jit, kind, config):
    _, ctl, _, kernel_steps = _compiled_and_reference(fresh_jit, lambda: _run(kind, **config))
    assert kernel_steps > 14_000               # the kernel ran almost every step
    assert ctl.payload is not None and ctl.payload.samples > 14_000


@pytest.mark.slow
@pytest.mark.parametrize('kind', ['bhsmc', 'lqr'])
def test_an_off_nominal_payload_updates_the_model_mid_run_like_the_reference(fresh_jit,
                                                                            kind):
    """Payload +30 %: the estimate moves, the kernel stops at each step that updates the
    model, Python updates it, and the run matches the reference path's."""
    plant = CraneParams(m_c=6500.0)
    _, ctl, _, kernel_steps = _compiled_and_reference(
        fresh_jit, lambda: _run(kind, crane=plant))
    assert kernel_steps > 14_000
    assert ctl.model.m_c == pytest.approx(plant.m_c, rel=0.02)     # updated mid-run
    assert ctl.model.m_c != ctl.crane.m_c


@pytest.mark.slow
def test_a_short_cable_start_runs_the_floor_in_python_then_the_kernel(fresh_jit):
    _, ctl, _, kernel_steps = _compiled_and_reference(
        fresh_jit, lambda: _short_cable_run('afbhsmc'))
    assert not ctl.cable_floor.active          # released during the run
    assert 13_000 < kernel_steps < 15_000      # the held start ran in Python


def test_a_fault_inside_a_segment_is_the_python_fault(fresh_jit):
    """A swing beyond ``max_swing`` in the middle of a move: the kernel stops before the
    faulting step, Python runs it and reports the same fault at the same time."""

    def run():
        ctl = make_controller('bhsmc', TUNED_GAINS, max_swing=0.01)
        return simulate(ctl, paper_initial_state(), 8.0,
                        setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})])

    fast = run()
    fresh_jit.setenv(jit.ENV, '0')
    jit.reset()
    ref = run()
    assert fast.fault is not None and fast.fault.startswith('crane_controller: diverged')
    assert fast.fault == ref.fault
    assert len(fast.t) > 50                # it faulted inside a compiled segment
    assert fast.fault_time == ref.fault_time
    np.testing.assert_allclose(fast.x, ref.x, rtol=0, atol=1e-9)


class _Plugin:
    """A user's law: only Python runs it."""

    def __init__(self, model):
        self.model = model

    def step(self, t, x, ref):
        return (0.0, 0.0, -5000.0 * 9.81 * 0.31)


def test_what_the_kernel_does_not_run_takes_the_python_path():
    plant = PlantSim(CraneParams(), PlantConfig(mode='lockstep',
                                                initial_state=(0, 0, 15.0, 0, 0, 0)))
    ctl = make_controller('bhsmc')
    assert compiled_loop.CompiledLoop.create(ClosedLoop(plant, ctl)) is not None
    ctl = make_controller('bhsmc')
    ctl.runner.law.step = lambda t, x, ref: (0.0, 0.0, 0.0)    # a hook replaced in Python
    assert compiled_loop.CompiledLoop.create(ClosedLoop(plant, ctl)) is None
    ctl = make_controller('afbhsmc')
    assert compiled_loop.CompiledLoop.create(
        ClosedLoop(plant, ctl, lambda k, x, r: None)) is None
    assert compiled_loop.CompiledLoop.create(
        ClosedLoop(plant, make_controller('afbhsmc'), TunerKernel(FuzzyTuner()))) is not None


def test_a_users_plugin_runs_in_python(tmp_path):
    path = tmp_path / 'law.py'
    path.write_text('class Hold:\n    def __init__(self, model):\n        pass\n'
                    '    def step(self, t, x, ref):\n        return (0.0, 0.0, -15205.05)\n')
    ctl = make_controller(f'{path}:Hold')
    plant = PlantSim(CraneParams(), PlantConfig(mode='lockstep',
                                                initial_state=(0, 0, 15.0, 0, 0, 0)))
    assert compiled_loop.CompiledLoop.create(ClosedLoop(plant, ctl)) is None
    res = simulate(ctl, [0, 0, 15.0, 0, 0, 0, 0, 0, 0, 0, 0, 0], 0.2)
    assert res.fault is None and len(res.t) == 201


def test_compile_failure_falls_back_with_one_warning(fresh_jit, caplog):
    def bad_probe(kern):
        kern.run_steps(*['not an array'] * 22)     # a typing error inside numba

    fresh_jit.setattr(compiled_loop, '_probe', bad_probe)
    with caplog.at_level(logging.WARNING):
        fast_off = [_run('bhsmc', t_end=0.3)[0] for _ in range(2)]
    warnings = [r for r in caplog.records if 'compiled kernels unavailable' in r.getMessage()]
    assert len(warnings) == 1 and 'TypingError' in warnings[0].getMessage()
    jit.reset()
    fresh_jit.undo()
    fast = _run('bhsmc', t_end=0.3)[0]
    np.testing.assert_allclose(fast_off[0].x, fast.x, rtol=0, atol=1e-12)


def test_a_disturbance_callable_is_sampled_per_step_like_the_python_path(monkeypatch):
    def pulse(t):
        return (600.0, 0.0, -200.0) if 0.5 <= t < 0.9 else (0.0, 0.0, 0.0)

    def run():
        ctl = make_controller('afbhsmc', TUNED_GAINS)
        return simulate(ctl, paper_initial_state(), 2.0, tuner=FuzzyTuner(),
                        setpoints=[(0.0, {0: 3.0, 1: 2.0, 2: 15.0})], disturbance=pulse)

    calls = []
    real = compiled_loop.CompiledLoop.run
    monkeypatch.setattr(compiled_loop.CompiledLoop, 'run',
                        lambda self, *a, **k: calls.append(real(self, *a, **k)) or calls[-1])
    fast = run()
    assert sum(calls) > 1900
    monkeypatch.setattr(compiled_loop.CompiledLoop, 'create', classmethod(lambda c, loop: None))
    python = run()
    np.testing.assert_allclose(fast.x, python.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fast.u, python.u, rtol=1e-12, atol=1e-9)
