"""Reference trajectories: S-curve limits and continuity, trapezoid ramps, steps, the queue."""

from __future__ import annotations

import math

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control.trajectory import (
    AxisLimits,
    brake,
    make_profile,
    Profile,
    ramp,
    ReferenceGenerator,
    scurve,
    SetpointQueue,
    step_to,
)

DT = 1e-3


def sample_all(prof: Profile, extra: float = 0.5) -> np.ndarray:
    ts = np.arange(prof.t0, prof.t_end + extra, DT)
    return np.array([prof.sample(t) for t in ts])


@pytest.mark.parametrize('p0, target, v, a, j', [
    (0.0, 10.0, 3.0, 1.0, 2.0),      # cruise reached
    (0.0, 0.5, 3.0, 1.0, 2.0),       # neither v nor a reached
    (0.0, 3.0, 3.0, 1.0, 2.0),       # a reached, v not
    (2.0, -8.0, 1.0, 0.5, 5.0),      # negative direction
    (0.0, 15.0, 5.0, 3.0, 10.0),     # drum
])
def test_scurve_rest_to_rest_respects_limits_and_ends_at_target(p0, target, v, a, j):
    prof = scurve(0.0, p0, target, v, a, j)
    s = sample_all(prof)
    assert s[0] == pytest.approx([p0, 0.0, 0.0])
    assert s[-1].tolist() == [target, 0.0, 0.0]
    assert np.abs(s[:, 1]).max() <= v * (1 + 1e-9)
    assert np.abs(s[:, 2]).max() <= a * (1 + 1e-9)
    # jerk: the acceleration changes by at most j per step
    assert np.abs(np.diff(s[:, 2])).max() <= j * DT * (1 + 1e-6)
    # monotonic rest-to-rest motion, no overshoot
    assert np.all(np.sign(np.diff(s[:, 0])) * np.sign(target - p0) >= -1e-12)
    # continuous at the end (integrated end point agrees with the snapped target)
    assert prof.sample(prof.t_end - 1e-9)[0] == pytest.approx(target, abs=1e-8)


def test_scurve_minimum_time_known_case():
    # 10 m with v=3, a=1, j=2: peak speed solves vp^2 + 0.5 vp - 10 = 0
    vp = 0.5 * (-0.5 + math.sqrt(0.25 + 40.0))
    prof = scurve(0.0, 0.0, 10.0, 3.0, 1.0, 2.0)
    assert prof.duration == pytest.approx(2.0 * (vp / 1.0 + 0.5))


@pytest.mark.slow
@settings(max_examples=60, deadline=None)
@given(v0=st.floats(-3.0, 3.0), a0=st.floats(-1.0, 1.0), target=st.floats(-20.0, 20.0))
def test_scurve_from_motion_is_continuous_and_within_limits(v0, a0, target):
    v, a, j = 3.0, 1.0, 2.0
    prof = scurve(1.0, 0.0, target, v, a, j, v0=v0, a0=a0)
    s0 = prof.sample(1.0)
    assert s0 == pytest.approx((0.0, v0, a0), abs=1e-12)
    s = sample_all(prof, extra=0.01)
    assert np.abs(s[:, 2]).max() <= a * (1 + 1e-9)
    assert np.abs(s[:, 1]).max() <= max(v, abs(v0) + a0 * a0 / (2 * j)) * (1 + 1e-9)
    assert np.abs(np.diff(s[:, 2])).max() <= j * DT * (1 + 1e-6)
    end = prof.sample(prof.t_end - 1e-9)
    assert end[0] == pytest.approx(target, abs=1e-7)
    assert end[1] == pytest.approx(0.0, abs=1e-7)


@settings(max_examples=60, deadline=None)
@given(v0=st.floats(-5.0, 5.0), a0=st.floats(-2.0, 2.0))
def test_brake_reaches_rest(v0, a0):
    prof = Profile(0.0, 0.0, v0, a0, brake(v0, a0, 2.0, 3.0))
    _p, v, a = prof.sample(prof.t_end - 1e-12)
    assert v == pytest.approx(0.0, abs=1e-9)
    assert a == pytest.approx(0.0, abs=1e-9)


def test_trapezoid_is_a_constant_speed_ramp():
    prof = ramp(2.0, 1.0, 5.0, 0.5)
    assert prof.duration == pytest.approx(8.0)
    assert prof.sample(4.0) == pytest.approx((2.0, 0.5, 0.0))
    assert prof.sample(100.0) == (5.0, 0.0, 0.0)
    down = ramp(0.0, 5.0, 1.0, 0.5)
    assert down.sample(2.0) == pytest.approx((4.0, -0.5, 0.0))


def test_step_jumps_to_target():
    prof = step_to(1.0, 7.0)
    assert prof.sample(1.0) == (7.0, 0.0, 0.0)
    assert prof.sample(50.0) == (7.0, 0.0, 0.0)


def test_make_profile_refuses_unknown_mode():
    with pytest.raises(ValueError):
        make_profile('cubic', 0.0, (0.0, 0.0, 0.0), 1.0, AxisLimits(1.0, 1.0, 1.0))


@pytest.mark.parametrize('mode', ['scurve', 'trapezoid', 'step'])
def test_reference_generator_subset_and_retarget(mode):
    lim = AxisLimits(1.0, 0.5, 1.0)
    gen = ReferenceGenerator(mode, [lim, lim, lim])
    gen.reset(0.0, [1.0, 2.0, 3.0])
    assert gen.sample(5.0)[0] == [1.0, 2.0, 3.0]
    gen.set_targets(1.0, {1: 4.0})
    assert gen.targets == (1.0, 4.0, 3.0)
    pos, _, _ = gen.sample(100.0)
    assert pos == [1.0, 4.0, 3.0]
    # retarget mid-motion: the reference stays continuous
    gen.set_targets(101.0, {0: 10.0})
    before = gen.sample(103.0)
    gen.set_targets(103.0, {0: -2.0})
    after = gen.sample(103.0)
    if mode == 'scurve':
        assert after[0][0] == pytest.approx(before[0][0])
        assert after[1][0] == pytest.approx(before[1][0])
        assert after[2][0] == pytest.approx(before[2][0])
    elif mode == 'trapezoid':
        assert after[0][0] == pytest.approx(before[0][0])
    assert gen.sample(1000.0)[0] == [-2.0, 4.0, 3.0]
    assert not gen.moving(1000.0)


def test_setpoint_queue_orders_by_stamp_then_arrival():
    q = SetpointQueue(max_len=3)
    assert q.push(200, {0: 1.0})
    assert q.push(100, {1: 2.0})
    assert q.push(100, {1: 3.0})
    assert not q.push(50, {2: 0.0})  # full
    assert q.due(99) == []
    assert q.due(150) == [(100, {1: 2.0}), (100, {1: 3.0})]
    assert q.due(10_000) == [(200, {0: 1.0})]
    assert len(q) == 0


@pytest.mark.parametrize('v0, a0, target', [(2.0, 0.5, 10.0), (2.0, 0.0, 3.0), (-2.0, 1.0, -10.0),
                                            (0.5, -0.9, 0.3), (3.0, 0.0, 100.0)])
def test_retarget_ahead_does_not_stop_on_the_way(v0, a0, target):
    prof = scurve(0.0, 0.0, target, 3.0, 1.0, 2.0, v0=v0, a0=a0)
    ts = np.arange(0.0, prof.t_end - 1e-3, DT)
    vel = np.array([prof.sample(t)[1] for t in ts])
    assert (vel * np.sign(v0)).min() > 0.0
    # faster than braking to rest and starting again
    stop = Profile(0.0, 0.0, v0, a0, brake(v0, a0, 1.0, 2.0))
    again = scurve(stop.t_end, stop.target, target, 3.0, 1.0, 2.0)
    assert prof.t_end < again.t_end
    assert prof.sample(prof.t_end - 1e-9)[0] == pytest.approx(target, abs=1e-7)


@settings(max_examples=100, deadline=None)
@given(v0=st.floats(-4.0, 4.0), a0=st.floats(-1.0, 1.0), target=st.floats(-50.0, 50.0),
       v=st.floats(0.2, 4.0), a=st.floats(0.2, 3.0), j=st.floats(0.2, 10.0))
def test_scurve_end_point_is_continuous_for_any_limits(v0, a0, target, v, a, j):
    prof = scurve(0.0, 1.0, target, v, a, j, v0=v0, a0=a0)
    end = prof.sample(prof.t_end - 1e-9)
    assert end[0] == pytest.approx(target, abs=1e-6)
    assert end[1] == pytest.approx(0.0, abs=1e-6)
    assert abs(end[2]) <= 1e-6 + 1e-8 * j


@pytest.mark.parametrize('mode', ['scurve', 'trapezoid', 'step'])
@pytest.mark.parametrize('v_meas', [0.0, 1.2, -0.8, 7.5])
def test_restart_replans_from_the_measured_state_to_the_same_target(mode, v_meas):
    lim = AxisLimits(3.0, 1.0, 2.0, 1.0)
    gen = ReferenceGenerator(mode, [lim] * 3)
    gen.reset(0.0, [0.0, 0.0, 0.0])
    gen.set_targets(0.0, {0: 10.0, 1: -4.0})
    gen.restart(2.0, [3.5, -1.0, 0.2], [v_meas, -v_meas, 0.0])
    assert gen.targets == (10.0, -4.0, 0.0)
    pos, vel, _ = gen.sample(2.0)
    if mode == 'step':
        assert pos == [10.0, -4.0, 0.0]
        return
    assert pos == pytest.approx([3.5, -1.0, 0.2])
    if mode == 'scurve':
        # starts with the measured velocity, clipped to v_max
        clip = max(-3.0, min(3.0, v_meas))
        assert vel == pytest.approx([clip, -clip, 0.0])
    end = 2.0 + 60.0
    assert gen.sample(end)[0] == pytest.approx([10.0, -4.0, 0.0], abs=1e-9)
    assert not gen.moving(end)
