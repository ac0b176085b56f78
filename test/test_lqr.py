"""LQR baseline: stabilising gains over the schedule, interpolation, feed-forward, limits."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from crane_ros.control.bhsmc import ControllerFault
from crane_ros.control.lqr import design_gain, Lqr, LqrParams
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant import model
from crane_ros.plant.model import CraneParams

P = CraneParams()


@pytest.fixture(scope='module')
def lqr():
    return Lqr(LqrParams(), P)


@pytest.mark.parametrize('psi', [0.0, 5.0, 15.0, 60.0])
def test_gain_stabilises_the_linearisation(psi):
    k = design_gain(psi, LqrParams(), P)
    x0 = model.rest_state(0.0, 0.0, psi)
    a, b = model.linearize(x0, [0.0, 0.0, model.holding_torque(x0[:6], P)], P)
    aa = np.zeros((15, 15))
    aa[:12, :12] = a
    aa[12:, :3] = np.eye(3)
    bb = np.zeros((15, 3))
    bb[:12] = b
    assert k.shape == (3, 15)
    assert np.linalg.eigvals(aa - bb @ k).real.max() < 0.0


def test_schedule_interpolates_between_grid_points(lqr):
    g = lqr.psi_grid
    assert lqr.gain_at(g[0] - 1.0) == lqr._rows[0]
    assert lqr.gain_at(g[-1] + 1.0) == lqr._rows[-1]
    np.testing.assert_allclose(lqr.gain_at(g[3]), lqr._rows[3])
    mid = 0.5 * (g[3] + g[4])
    expected = 0.5 * (np.array(lqr._rows[3]) + np.array(lqr._rows[4]))
    np.testing.assert_allclose(lqr.gain_at(mid), expected)


def test_rest_at_reference_gives_gravity_feed_forward(lqr):
    x = model.rest_state(2.0, 3.0, 10.0)
    lqr.reset(x, [2.0, 3.0, 10.0], [0.0] * 3)
    out = lqr.step(x, [2.0, 3.0, 10.0], [0.0] * 3, [0.0] * 3)
    assert out.u[:2] == pytest.approx((0.0, 0.0), abs=1e-9)
    assert out.u[2] == pytest.approx(model.holding_torque(x[:6], P))


def test_limits_and_anti_windup(lqr):
    x = model.rest_state(0.0, 0.0, 10.0)
    lqr.reset(x, [0.0] * 3, [0.0] * 3)
    out = lqr.step(x, [0.5, 0.0, 10.0], [0.0] * 3, [0.0] * 3)
    assert out.saturated[0] and out.u[0] == 10e3
    assert lqr.integral[0] == 0.0


def test_faults(lqr):
    x = model.rest_state(0.0, 0.0, 10.0)
    x[9] = math.inf
    with pytest.raises(ControllerFault, match='non_finite'):
        lqr.step(x, [0.0, 0.0, 10.0], [0.0] * 3, [0.0] * 3)


@pytest.mark.parametrize('field, value', [('lqr_q', (1.0,) * 14), ('lqr_r', (1.0, 0.0, 1.0)),
                                          ('lqr_schedule_points', 1)])
def test_weight_validation(field, value):
    with pytest.raises(ParameterError, match=field):
        dataclasses.replace(LqrParams(), **{field: value})
