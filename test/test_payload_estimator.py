"""The online payload-mass estimate: convergence, disturbance bias, feeding the law's model."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control import payload_estimator
from crane_ros.control.payload_estimator import PayloadEstimator
from crane_ros.control.simulate import make_controller, simulate
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.model import CraneParams

NOMINAL = CraneParams()


def _start(psi: float = 10.0) -> np.ndarray:
    x0 = np.zeros(12)
    x0[2] = psi
    return x0


@pytest.mark.slow
@settings(max_examples=8, deadline=None)
@given(st.floats(0.7, 1.3), st.floats(0.7, 1.3), st.sampled_from(['bhsmc', 'lqr']))
def test_estimate_converges_within_ten_steps(mass_ratio, stiffness_ratio, law):
    """From rest under the nominal holding torque, the estimate has the plant's payload
    within 1 % after ten steps (0.01 s), over payload mass and stiffness +-30 %."""
    plant = CraneParams(m_c=NOMINAL.m_c * mass_ratio, rho=NOMINAL.rho * stiffness_ratio)
    ctl = make_controller(law)
    res = simulate(ctl, _start(), 0.01, crane=plant)
    assert res.fault is None
    assert ctl.payload is not None
    assert ctl.payload.mass == pytest.approx(plant.m_c, rel=0.01)
    # the law's model took it: holding torque -m_c g r of the estimate
    assert ctl.model.m_c == pytest.approx(plant.m_c, rel=0.01)


@pytest.mark.slow
@pytest.mark.parametrize('mass', [3500.0, 6500.0])
def test_estimate_holds_through_a_move(mass):
    """During a diagonal move that lowers the load the estimate stays within 1 %."""
    plant = CraneParams(m_c=mass)
    ctl = make_controller('bhsmc')
    est = []
    res = simulate(ctl, _start(), 3.0, setpoints=[(0.0, {0: 4.0, 1: 3.0, 2: 15.0})],
                   crane=plant)
    assert res.fault is None
    probe = PayloadEstimator(NOMINAL)
    for k in range(len(res.t)):
        est.append(probe.update(res.x[k], res.u[k - 1, 2] if k else np.nan, 1e-3))
    assert np.max(np.abs(np.array(est[10:]) - mass)) < 0.01 * mass


def test_drum_disturbance_biases_by_d_over_g_r():
    """A constant drum disturbance d reads as d / (g r) more payload, reached within a few
    time constants (the documented bias)."""
    d = 1000.0
    ctl = make_controller('bhsmc', payload_estimator_time_constant=0.2)
    res = simulate(ctl, _start(), 1.5, disturbance=lambda t: (0.0, 0.0, d if t >= 0.5 else 0.0))
    assert res.fault is None
    assert ctl.payload is not None
    expected = NOMINAL.m_c + d / (NOMINAL.g * NOMINAL.r)
    assert ctl.payload.mass == pytest.approx(expected, rel=0.02)


def test_estimation_off_keeps_the_nominal_model():
    ctl = make_controller('bhsmc', payload_estimation=False)
    simulate(ctl, _start(), 0.01, crane=CraneParams(m_c=3500.0))
    assert ctl.payload is None
    assert ctl.model.m_c == NOMINAL.m_c


def test_estimate_is_clamped_to_its_range():
    est = PayloadEstimator(NOMINAL, 0.5, (0.8, 1.2))
    x = _start().tolist()
    est.update(x, 0.0, 1e-3)
    x2 = list(x)
    x2[8] = 1e-3 * 50.0            # the drum accelerates hard: a light payload
    assert est.update(x2, 0.0, 1e-3) == pytest.approx(0.8 * NOMINAL.m_c)


@pytest.mark.parametrize('tau, bounds, name', [
    (0.0, (0.5, 2.0), 'payload_estimator_time_constant'),
    (float('nan'), (0.5, 2.0), 'payload_estimator_time_constant'),
    (0.5, (1.0, 2.0), 'payload_mass_range'),
    (0.5, (0.5, 0.9), 'payload_mass_range'),
])
def test_bad_parameters_are_refused_by_name(tau, bounds, name):
    with pytest.raises(ParameterError, match=name):
        PayloadEstimator(NOMINAL, tau, bounds)


@pytest.mark.parametrize('mass_ratio, stiffness_ratio', [(0.7, 1.0), (1.0, 1.3), (1.3, 0.7)])
def test_stiffness_estimate_from_a_stretched_start(mass_ratio, stiffness_ratio):
    """The paper's start (cable stretched 1 cm) rings the stretch: the stiffness estimate
    has the plant's within 3 % after 0.1 s."""
    plant = CraneParams(m_c=NOMINAL.m_c * mass_ratio, rho=NOMINAL.rho * stiffness_ratio)
    ctl = make_controller('bhsmc')
    x0 = np.zeros(12)
    x0[5] = 0.01
    res = simulate(ctl, x0, 0.1, crane=plant)
    assert res.fault is None
    assert ctl.payload is not None and ctl.payload.stiffness is not None
    assert ctl.payload.stiffness == pytest.approx(plant.rho, rel=0.03)


def test_no_stiffness_estimate_from_rest():
    ctl = make_controller('bhsmc')
    simulate(ctl, _start(), 0.05, crane=CraneParams(m_c=3500.0))
    assert ctl.payload is not None and ctl.payload.stiffness is None


def test_the_compiled_update_is_loaded_when_the_estimator_is_built(monkeypatch):
    """A cold numba cache compiles for seconds: in the first step that would trip the
    plant's command watchdog of a fresh checkout's first run, so it happens at construction."""
    loaded = []
    monkeypatch.setattr(payload_estimator.jit, 'load',
                        lambda module, probe: loaded.append(module))
    payload_estimator.PayloadEstimator(CraneParams())
    assert loaded == [payload_estimator.KERNEL_MODULE]
