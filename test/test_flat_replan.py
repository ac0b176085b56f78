"""Re-planning the flat reference from a moving state: the one-axis plans, the switch
(continuity of the references), the swing bound, the end on the new target."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control.flat_replan import blend_coefficients, plan_axis, plan_pair, PolyMove
from crane_ros.control.pipeline import ControllerConfig
from crane_ros.control.simulate import make_controller
from crane_ros.control.trajectory import FlatReferenceGenerator

CFG = ControllerConfig()


def generator() -> FlatReferenceGenerator:
    ref = make_controller('bhsmc').reference
    assert isinstance(ref, FlatReferenceGenerator)
    return ref


def test_blend_meets_both_ends():
    coef = blend_coefficients(0.7, -1.2, 3.0, -0.9, 0.6)
    move = PolyMove(0.0, 0.0, [(0.6, coef)])
    assert move.sample(0.0)[2:] == pytest.approx((0.7, -1.2, 3.0), abs=1e-12)
    left = move.sample(0.6 - 1e-12)
    assert left[2:] == pytest.approx((-0.9, 0.0, 0.0), abs=1e-8)


@settings(max_examples=60, deadline=None)
@given(v0=st.floats(-2.9, 2.9), a0=st.floats(-1.0, 1.0), j0=st.floats(-3.0, 3.0),
       s0=st.floats(-10.0, 10.0), dist=st.floats(-25.0, 25.0), tau=st.floats(0.25, 0.9))
def test_axis_plan_starts_on_the_jet_and_ends_at_rest_on_the_target(v0, a0, j0, s0, dist,
                                                                    tau):
    move = plan_axis(2.0, (v0, a0, j0, s0), dist, 1.0, 3.0, tau)
    assert move.sample(2.0) == pytest.approx((0.0, v0, a0, j0, s0), abs=1e-9)
    assert move.end == pytest.approx(dist, abs=1e-6)
    assert move.sample(move.t_end + 1e-6) == (move.end, 0.0, 0.0, 0.0, 0.0)
    # position to snap continuous where the segments meet
    for start, _, _, _, _ in move._segs[1:]:
        left, right = move.sample(start - 1e-9), move.sample(start + 1e-9)
        for k, (a, b) in enumerate(zip(left, right)):
            assert a == pytest.approx(b, abs=1e-5 * 10 ** k), k
    ts = np.linspace(2.0, move.t_end, 600)
    rows = np.array([move.sample(t) for t in ts])
    # within the speed bound, but for what the present acceleration, jerk and snap add
    # before the blend turns them
    carry = 1.5 * abs(a0) * tau + abs(j0) * tau ** 2 + abs(s0) * tau ** 3
    assert np.abs(rows[:, 1]).max() <= max(3.0, abs(v0) + carry) + 1e-6
    # within the bound once the blend from the present acceleration is over
    after = ts >= 2.0 + 2.0 * tau
    assert np.abs(rows[after, 2]).max() <= 1.0 + 1e-6


def test_the_pair_shares_the_spatial_bound():
    moves = plan_pair(0.0, [(2.26, 0.82, 0.0, 0.0), (1.5, 0.55, 0.0, 0.0)], [2.9, 9.9], 0.985,
                      (3.0, 3.0), lambda i, a: 0.4)
    assert all(m is not None for m in moves)
    mx, my = moves
    assert mx is not None and my is not None
    ts = np.linspace(0.0, max(mx.t_end, my.t_end), 800)
    acc = np.hypot([mx.sample(t)[2] for t in ts], [my.sample(t)[2] for t in ts])
    assert acc[ts >= 1.0].max() <= 0.985 * (1 + 1e-6)
    assert mx.t_end == pytest.approx(my.t_end, abs=0.05)       # the fastest split: both end


def _run_to(ref: FlatReferenceGenerator, t_switch: float, target: dict[int, float]):
    """References just before and at ``t_switch`` (plan, trolley/bridge/drum, swing)."""
    before = (ref.payload(t_switch), ref.sample(t_switch), ref.swing(t_switch))
    ref.set_targets(t_switch, target)
    after = (ref.payload(t_switch), ref.sample(t_switch), ref.swing(t_switch))
    return before, after


@settings(max_examples=25, deadline=None)
@given(t_switch=st.floats(0.2, 7.0), x=st.floats(0.0, 25.0), y=st.floats(0.0, 25.0),
       psi=st.floats(5.0, 30.0), first=st.tuples(st.floats(0.0, 25.0), st.floats(0.0, 25.0),
                                                  st.floats(5.0, 30.0)))
def test_a_new_target_mid_move_re_plans_continuously_within_the_swing_bound(
        t_switch, x, y, psi, first):
    ref = generator()
    ref.reset(0.0, [0.0, 0.0, 10.0])
    ref.set_targets(0.0, dict(enumerate(first)))
    before, after = _run_to(ref, t_switch, {0: x, 1: y, 2: psi})
    # the payload plan keeps value to snap; trolley, bridge, drum position, velocity and
    # acceleration and the swing references are continuous at the switch
    for b_row, a_row in zip(before[0], after[0]):
        assert a_row == pytest.approx(b_row, abs=1e-9)
    for part in (1, 2):
        for b, a in zip(before[part], after[part]):
            assert a == pytest.approx(b, abs=1e-7)
    t_end = ref.moving_until(t_switch)
    ts = np.arange(t_switch, t_end + 0.5, 0.02)
    th = np.array([ref.swing(t)[0][:2] for t in ts])
    # the spatial swing within the bound (or the one at the switch, which the blend leaves)
    bound = max(CFG.swing_limit, 1.05 * math.hypot(*before[2][0][:2]))
    assert np.hypot(th[:, 0], th[:, 1]).max() <= bound * 1.02
    assert ref.sample(t_end + 0.5)[0] == pytest.approx([x, y, psi], abs=1e-6)
    assert ref.targets == pytest.approx((x, y, psi), abs=1e-6)
    assert not ref.moving(t_end + 0.5)


def test_the_battery_case_re_plans_within_the_swing_bound_without_a_large_overshoot():
    """15 m x 10 m replaced at 3 s by 6 m x 12 m (the battery's ``new_target_mid_move``):
    superposed, the plan swung the load by 10.4 deg."""
    ref = generator()
    ref.reset(0.0, [0.0, 0.0, 10.0])
    ref.set_targets(0.0, {0: 15.0, 1: 10.0, 2: 10.0})
    ref.set_targets(3.0, {0: 6.0, 1: 12.0})
    ts = np.arange(0.0, ref.moving_until(3.0) + 1.0, 0.01)
    th = np.array([ref.swing(t)[0][:2] for t in ts])
    assert math.degrees(np.hypot(th[:, 0], th[:, 1]).max()) <= 6.0
    y = np.array([ref.sample(t)[0][1] for t in ts])
    assert y.max() <= 12.0 + 0.02 * 10.0       # the bridge does not overshoot its target


def test_superposition_stays_available():
    ref = generator()
    ref.replan_moving = False
    ref.reset(0.0, [0.0, 0.0, 10.0])
    ref.set_targets(0.0, {0: 15.0, 1: 10.0})
    ref.set_targets(3.0, {0: 6.0, 1: 12.0})
    ts = np.arange(0.0, ref.moving_until(3.0), 0.02)
    th = np.array([ref.swing(t)[0][:2] for t in ts])
    assert math.degrees(np.hypot(th[:, 0], th[:, 1]).max()) > 6.0     # what it replaced


@pytest.mark.slow
def test_a_target_every_tenth_of_a_second_keeps_the_efforts_within_their_limits():
    """Paper 5.1 with a random valid target every 0.1 s for 3 s (the re-plan rate limit):
    every one re-plans from a moving state. First ramps shortened to keep the bound raised
    the bridge reference's ``l snap / g`` to 30 m/s^2 and ended ``diverged`` (3e5 N)."""
    import random

    from crane_ros.control.simulate import paper_initial_state, simulate
    from crane_ros.plant.model import CraneParams

    rng = random.Random(0)
    setpoints = [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})] + [
        (round(0.1 * k + rng.uniform(0.0, 0.09), 3),
         {0: rng.uniform(0.0, 25.0), 1: rng.uniform(0.0, 40.0), 2: rng.uniform(5.0, 30.0)})
        for k in range(1, 30)]
    ctl = make_controller('bhsmc')
    res = simulate(ctl, list(paper_initial_state()), 3.0, setpoints=setpoints,
                   crane=CraneParams())
    assert res.fault is None
    peak = np.abs(np.asarray(res.u)).max(axis=0)
    assert peak[0] <= 0.8 * CFG.u_max[0] and peak[1] <= 0.8 * CFG.u_max[1]
