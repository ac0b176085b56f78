"""The vectorised reference sampler (``rows``) against the per-time ``sample``/``swing``:
random moves, re-plans from a moving state, brakes of a crowded group, restarts from a
measured state, a start from a stretched cable; the s-curve, trapezoid and step modes."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control.simulate import make_controller
from crane_ros.control.trajectory import FlatReferenceGenerator, ReferenceGenerator

TOL = 1e-12


def per_time(ref: FlatReferenceGenerator | ReferenceGenerator, times: np.ndarray
             ) -> np.ndarray:
    """The rows ``CompiledLoop`` built step by step before ``rows``."""
    out = []
    for t in times:
        pos, vel, acc = ref.sample(float(t))
        if isinstance(ref, FlatReferenceGenerator):
            th, thd, thdd = ref.swing(float(t))
            out.append(pos + vel + acc + th + thd + thdd)
        else:
            out.append(pos + vel + acc + [0.0] * 9)
    return np.array(out)


def assert_rows_match(ref: FlatReferenceGenerator | ReferenceGenerator, t0: float,
                      t1: float) -> None:
    """``rows`` equals the per-time path to ``TOL`` times each column's magnitude over a grid
    of ``[t0, t1]``, on its ends and just after them (a plan's start and end: ``t0 + 0.5``,
    ``t1 - 0.5``), and on the 1 ms steps the compiled loop samples around the start."""
    edges = np.array([t0, t1, t0 + 0.5, t1 - 0.5])
    steps = np.round(t0 * 1e3) * 1e-3 + np.arange(-5, 600) * 1e-3
    times = np.unique(np.concatenate((np.linspace(t0, t1, 301), edges,
                                      np.nextafter(edges, np.inf), steps)))
    got, want = ref.rows(times), per_time(ref, times)
    assert got.shape == (times.size, 18)
    scale = np.maximum(1.0, np.abs(want).max(axis=0))
    err = np.abs(got - want) / scale
    assert err.max() <= TOL, (np.unravel_index(err.argmax(), err.shape), err.max())


def flat_generator(replan: bool) -> FlatReferenceGenerator:
    ref = make_controller('bhsmc').reference
    assert isinstance(ref, FlatReferenceGenerator)
    ref.replan_moving = replan
    return ref


target = st.fixed_dictionaries({}, optional={
    0: st.floats(-15.0, 25.0), 1: st.floats(-15.0, 25.0), 2: st.floats(0.0, 40.0)})
small = st.floats(-0.08, 0.08)
measured = st.tuples(st.floats(-5.0, 20.0), st.floats(-5.0, 20.0), st.floats(0.0, 30.0),
                     small, small, st.floats(-0.01, 0.01), st.floats(-3.0, 3.0),
                     st.floats(-3.0, 3.0), st.floats(-3.0, 3.0), small, small,
                     st.floats(-0.05, 0.05))
event = st.one_of(st.tuples(st.just('target'), st.floats(0.0, 6.0), target),
                  st.tuples(st.just('restart'), st.floats(0.0, 6.0), measured))


@settings(max_examples=30, deadline=None)
@given(start=st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(0.0, 30.0)),
       stretch=st.sampled_from([0.0, -0.01, 0.02]), replan=st.booleans(),
       events=st.lists(event, min_size=1, max_size=4))
def test_flat_rows_equal_the_per_time_reference(start, stretch, replan, events):
    """After every event the plan's rows over its whole horizon (before the event too: a
    brake's or a re-plan's start, the components that begin later) equal the per-time path."""
    ref = flat_generator(replan)
    ref.reset(0.0, list(start), stretch=stretch)
    t = 0.0
    assert_rows_match(ref, -0.5, ref.moving_until(0.0) + 0.5)
    for kind, dt, value in events:
        t += dt
        if kind == 'target':
            ref.set_targets(t, value)
        else:
            state = list(value)
            ref.restart(t, state[:3], state[6:9], state=state)
        assert_rows_match(ref, t - 0.5, ref.moving_until(t) + 0.5)


def test_flat_rows_at_rest_and_of_one_time():
    """Before any move, one time or none: the rows are the rest position's."""
    ref = flat_generator(True)
    ref.reset(0.0, [1.0, 2.0, 30.0])
    assert ref.rows(np.array([])).shape == (0, 18)
    assert_rows_match(ref, 0.0, 1.0)
    ref.set_targets(0.2, {0: 4.0})
    assert_rows_match(ref, 3.0, 3.0)


@pytest.mark.parametrize('mode', ['scurve', 'trapezoid', 'step'])
@settings(max_examples=20, deadline=None)
@given(start=st.tuples(st.floats(-5.0, 5.0), st.floats(-5.0, 5.0), st.floats(0.0, 30.0)),
       events=st.lists(st.tuples(st.floats(0.0, 4.0), target), min_size=1, max_size=4),
       restart=st.none() | st.tuples(st.floats(0.0, 4.0), measured))
def test_profile_rows_equal_the_per_time_reference(mode, start, events, restart):
    """The s-curve, trapezoid and step generators: re-targets mid-move, a restart."""
    ref = make_controller('bhsmc', trajectory=mode).reference
    assert isinstance(ref, ReferenceGenerator)
    ref.reset(0.0, list(start))
    t = 0.0
    for dt, value in events:
        t += dt
        ref.set_targets(t, value)
        assert_rows_match(ref, t - 0.5, t + 30.0)
    if restart is not None:
        t += restart[0]
        state = list(restart[1])
        ref.restart(t, state[:3], state[6:9], state=state)
        assert_rows_match(ref, t - 0.5, t + 30.0)
