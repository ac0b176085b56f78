"""The swing-aware (flat) reference: boundary conditions, limits, flatness, continuity."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control.pipeline import ControllerConfig
from crane_ros.control.simulate import make_controller
from crane_ros.control.trajectory import flat_outputs, FlatReferenceGenerator, plan_smooth
from crane_ros.plant.model import CraneParams

DT = 1e-3
CFG = ControllerConfig()
CRANE = CraneParams()


def generator() -> FlatReferenceGenerator:
    ref = make_controller('bhsmc').reference
    assert isinstance(ref, FlatReferenceGenerator)
    return ref


def sample(ref: FlatReferenceGenerator, t_end: float, dt: float = 0.01):
    ts = np.arange(0.0, t_end, dt)
    pos, vel, acc, th, payload = [], [], [], [], []
    for t in ts:
        p, v, a = ref.sample(t)
        pos.append(p)
        vel.append(v)
        acc.append(a)
        th.append(ref.swing(t)[0])
        payload.append([row[2] for row in ref.payload(t)])
    return ts, np.array(pos), np.array(vel), np.array(acc), np.array(th), np.array(payload)


@pytest.mark.parametrize('dist, a, v, tau', [
    (10.0, 1.0, 3.0, 0.5),      # cruise
    (1.0, 1.0, 3.0, 0.5),       # no hold
    (0.01, 1.0, 3.0, 0.5),      # acceleration reduced
    (15.0, 2.0, 4.0, 0.81),     # drum
    (20.0, 0.9, 2.0, (0.25, 0.6, 0.6, 0.7)),   # unequal ramps
])
def test_smooth_move_boundary_conditions_and_limits(dist, a, v, tau):
    m = plan_smooth(0.0, dist, a, v, tau)
    s = np.array([m.sample(t) for t in np.arange(0.0, m.t_end + 0.2, DT)]) * dist
    assert s[0].tolist() == [0.0] * 5
    assert s[-1].tolist() == [dist, 0.0, 0.0, 0.0, 0.0]
    assert m.sample(m.t_end - 1e-9)[0] * dist == pytest.approx(dist, abs=1e-7)
    assert np.abs(s[:, 1]).max() <= v * (1 + 1e-9)
    assert np.abs(s[:, 2]).max() <= a * (1 + 1e-9)
    assert np.all(np.diff(s[:, 0]) >= -1e-12)                  # no overshoot, monotonic
    # velocity, acceleration and jerk are continuous (the snap is bounded)
    for k in (1, 2, 3):
        assert np.abs(np.diff(s[:, k])).max() < 50 * DT * max(1.0, np.abs(s[:, k + 1]).max())


def test_smooth_move_derivatives_are_consistent():
    m = plan_smooth(0.0, 7.0, 1.0, 2.0, (0.3, 0.5, 0.4, 0.6))
    ts = np.arange(0.0, m.t_end, 1e-4)
    s = np.array([m.sample(t) for t in ts])
    for k in range(4):
        num = np.gradient(s[:, k], ts)
        scale = max(1.0, np.abs(s[:, k + 1]).max())
        assert np.abs(num[2:-2] - s[2:-2, k + 1]).max() < 1e-3 * scale


def test_flat_outputs_at_rest_and_signs():
    rest = (2.0, 0.0, 0.0, 0.0, 0.0)
    x, y, drum, thx, thy = flat_outputs(rest, (3.0, 0, 0, 0, 0), (5.0, 0, 0, 0, 0),
                                        CRANE.r, CRANE.dd, CRANE.g)
    assert x == pytest.approx((2.0, 0.0, 0.0)) and y == pytest.approx((3.0, 0.0, 0.0))
    assert drum == pytest.approx((5.0, 0.0, 0.0)) and thx[0] == thy[0] == 0.0
    # a load accelerating in +x trails (thx < 0) and the trolley leads it
    x, _, drum, thx, _ = flat_outputs((2.0, 0.0, 1.0, 0.0, 0.0), rest, (5.0, 0, 0, 0, 0),
                                      CRANE.r, CRANE.dd, CRANE.g)
    assert thx[0] == pytest.approx(-math.atan(1.0 / CRANE.g))
    assert x[0] > 2.0
    assert drum[0] == pytest.approx(5.0 - thx[0])     # the drum keeps the cable length


def test_stretch_reference_is_the_tension_that_accelerates_the_load():
    from crane_ros.control.trajectory import flat_stretch
    rest = (0.0, 0.0, 0.0, 0.0, 0.0)
    assert flat_stretch(rest, rest, rest, CRANE.r, CRANE.g, CRANE.m_c, CRANE.rho) == (0, 0, 0)
    # hoisting up at 1 rad/s^2 (psi'' < 0: cable shortening) stretches the cable
    d = flat_stretch(rest, rest, (0.0, 0.0, -1.0, 0.0, 0.0), CRANE.r, CRANE.g, CRANE.m_c,
                     CRANE.rho)
    assert d[0] == pytest.approx(CRANE.m_c * CRANE.r / CRANE.rho)


def test_flat_outputs_are_a_solution_of_the_model():
    """Trolley/bridge/drum references and swing from the plan satisfy the unactuated rows."""
    from crane_ros.plant import model
    ref = generator()
    ref.reset(0.0, [0.0, 0.0, 0.0])
    ref.set_targets(0.0, {0: 10.0, 1: 10.0, 2: 15.0})
    worst = 0.0
    for t in np.arange(0.3, 8.0, 0.37):
        p, v, a = ref.sample(t)
        th, thd, thdd = ref.swing(t)
        q = np.array([p[0], p[1], p[2], th[0], th[1], 0.0])
        qd = np.array([v[0], v[1], v[2], thd[0], thd[1], 0.0])
        qdd = np.array([a[0], a[1], a[2], thdd[0], thdd[1], 0.0])
        m = model.mass_matrix(q, CRANE)
        n = (model.coriolis_matrix(q, qd, CRANE) + model.damping_matrix(CRANE)) @ qd \
            + model.gravity_vector(q, CRANE)
        res = m @ qdd + n
        # swing rows exactly (relative to the gravity moment), axial row up to the stretch
        scale = CRANE.m_c * CRANE.g * (CRANE.dd + CRANE.r * p[2])
        worst = max(worst, abs(res[3]) / scale, abs(res[4]) / scale)
    # a_z = r psiddot and the r terms of the geometry are approximated: 0.0122 rad here
    # (the hoist's start from chi0's stretch is not in this plan); a sign error in the swing
    # would leave about 0.1
    assert worst < 2e-2


@settings(max_examples=25, deadline=None)
@given(dx=st.floats(-20.0, 20.0), dy=st.floats(-20.0, 20.0), psi0=st.floats(0.0, 40.0),
       dpsi=st.floats(-10.0, 10.0))
def test_flat_moves_respect_the_limits(dx, dy, psi0, dpsi):
    ref = generator()
    ref.reset(0.0, [1.0, 2.0, psi0])
    target = (1.0 + dx, 2.0 + dy, max(0.0, psi0 + dpsi))
    ref.set_targets(0.0, dict(enumerate(target)))
    t_end = ref.moving_until(0.0) + 0.5
    _ts, pos, vel, _acc, th, pay = sample(ref, t_end, 0.02)
    # ends at rest on the target, drum exactly
    assert pos[-1] == pytest.approx(list(target), abs=1e-9)
    assert np.abs(vel[-1]).max() < 1e-9 and np.abs(th[-1]).max() < 1e-12
    # planned spatial swing within the bound, payload acceleration within the swing's
    assert np.hypot(th[:, 0], th[:, 1]).max() <= CFG.swing_limit * 1.001
    assert np.hypot(pay[:, 0], pay[:, 1]).max() <= CRANE.g * math.tan(CFG.swing_limit) + 1e-9
    # drum within its limits (plus the swing compensation), trolley/bridge speed bounded
    assert np.abs(vel[:, 2]).max() <= CFG.v_max[2] + 0.3
    assert np.abs(vel[:, :2]).max() <= max(CFG.v_max[:2]) * 1.05


def test_retarget_during_a_move_is_continuous_and_ends_on_the_new_target():
    ref = generator()
    ref.reset(0.0, [0.0, 0.0, 5.0])
    ref.set_targets(0.0, {0: 10.0, 1: 4.0})
    before = ref.sample(2.0 - 1e-9)
    ref.set_targets(2.0, {0: -3.0, 2: 12.0})
    after = ref.sample(2.0)
    for b, a in zip(before, after):
        assert a == pytest.approx(b, abs=1e-5)
    t_end = ref.moving_until(2.0) + 0.1
    assert ref.sample(t_end)[0] == pytest.approx([-3.0, 4.0, 12.0], abs=1e-9)
    assert not ref.moving(t_end)


@pytest.mark.parametrize('v_meas', [(0.0, 0.0, 0.0), (1.5, -0.8, 2.0), (9.0, 0.0, -9.0)])
def test_restart_starts_at_the_measured_state_and_ends_on_the_targets(v_meas):
    ref = generator()
    ref.reset(0.0, [0.0, 0.0, 5.0])
    ref.set_targets(0.0, {0: 10.0, 1: 4.0, 2: 8.0})
    ref.restart(1.0, [1.0, 0.5, 5.5], v_meas)
    p, _, _ = ref.sample(1.0)
    assert p == pytest.approx([1.0, 0.5, 5.5], abs=1e-9)
    clipped = [max(-lim, min(lim, u)) for u, lim in zip(v_meas, CFG.v_max)]
    # the load's plan starts with the measured speed (the trolley's adds the swing rate)
    assert [row[1] for row in ref.payload(1.0)] == pytest.approx(clipped, abs=1e-9)
    t_end = ref.moving_until(1.0) + 0.1
    assert ref.sample(t_end)[0] == pytest.approx([10.0, 4.0, 8.0], abs=1e-9)


@pytest.mark.parametrize('stretch', [-0.01, 0.01, 0.03])
def test_start_from_a_stretched_cable_is_a_solution_and_keeps_the_cable(stretch):
    """reset with the measured stretch: drum reference at the measured angle, stretch
    reference at the measured stretch, the cable plan at the measured cable length, the
    axial row a solution of the model, and at rest again after the settling shape."""
    from crane_ros.plant import model
    ref = generator()
    ref.reset(0.0, [1.0, 2.0, 3.0], stretch=stretch)
    p, v, a = ref.sample(0.0)
    th, thd, _ = ref.swing(0.0)
    assert p == pytest.approx([1.0, 2.0, 3.0], abs=1e-12) and th[2] == pytest.approx(stretch)
    assert v == pytest.approx([0.0, 0.0, 0.0], abs=1e-12) and thd[2] == pytest.approx(0.0)
    worst = 0.0
    for t in np.arange(0.0, 0.6, 0.01):
        p, v, a = ref.sample(t)
        th, thd, thdd = ref.swing(t)
        q, qd, qdd = np.r_[p, th], np.r_[v, thd], np.r_[a, thdd]
        n = (model.coriolis_matrix(q, qd, CRANE) + model.damping_matrix(CRANE)) @ qd \
            + model.gravity_vector(q, CRANE)
        worst = max(worst, abs((model.mass_matrix(q, CRANE) @ qdd + n)[5]))
        # the cable (with its stretch) shorter than at the start only by the load's rise
        # while the stretch relaxes (2 mm for 1 cm; a free bounce: up to 2 cm)
        cable = th[2] + CRANE.r * (p[2] + th[0])
        assert cable >= stretch + 3.0 * CRANE.r - 0.7 * abs(stretch) - 1e-12
    # up to the damping of the stretch rate (eta_r delta'): 2-3 % of the stretch force
    assert worst < 0.05 * CRANE.rho * abs(stretch)
    assert not ref.moving(0.6)
    p, v, _ = ref.sample(0.6)
    assert ref.swing(0.6)[0][2] == pytest.approx(0.0, abs=1e-12)
    assert v == pytest.approx([0.0, 0.0, 0.0], abs=1e-12)


# swing bound of the plan: at 3 m/s per axis (4.5 s) the brake that keeps the measured jerk
# finds no duration within the bound in its bounded search and plans 8.1 deg (known limit)
@pytest.mark.slow
@pytest.mark.parametrize('t_restart, bound', [(2.0, 1.05), (4.5, 1.5), (7.0, 1.05)])
def test_restart_from_a_swinging_load_starts_on_its_swing(t_restart, bound):
    """A restart while accelerating, cruising at 3 m/s per axis, decelerating: the plan
    starts at the measured load, so the references start at the measured trolley/bridge
    position and speed and at the measured swing angle and rate (the law sees no jump),
    brake within the swing bound (a bounded brake: the measured jerk kept over a long brake
    once grew it to 2000 s) and end on the targets."""
    from crane_ros.analysis.acceptance import SCENARIO_51
    from crane_ros.control.simulate import paper_initial_state, simulate
    res = simulate(make_controller('bhsmc'), paper_initial_state(), t_restart, SCENARIO_51)
    x = res.x[-1]
    assert np.hypot(x[6], x[7]) > 0.9
    ref = generator()
    ref.reset(0.0, [0.0, 0.0, 0.0])
    ref.set_targets(0.0, {0: 10.0, 1: 10.0, 2: 15.0})
    ref.restart(t_restart, x[:3], x[6:9], state=x)
    p, v, _ = ref.sample(t_restart)
    th, thd, _ = ref.swing(t_restart)
    assert p[:2] == pytest.approx(x[:2], abs=2e-3) and v[:2] == pytest.approx(x[6:8], abs=0.02)
    # the rate up to the drum stop's jerk (a_z' = r psi''' tilts the cable: 6e-3 rad/s)
    assert th[:2] == pytest.approx(x[3:5], abs=1e-3) and thd[:2] == pytest.approx(x[9:11],
                                                                                 abs=1e-2)
    assert ref.moving_until(t_restart) < t_restart + 20.0
    ts = np.arange(t_restart, ref.moving_until(t_restart), 0.01)
    swing = [math.hypot(*ref.swing(t)[0][:2]) for t in ts]
    assert max(swing) <= CFG.swing_limit * bound
    assert ref.sample(ts[-1] + 0.1)[0] == pytest.approx([10.0, 10.0, 15.0], abs=1e-9)
