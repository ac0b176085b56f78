"""Pure closed loop (model + controller, 1 kHz, ZOH): the paper's 5.1 and 5.2 acceptance.

Each scenario is simulated once per module (fixtures) and shared by its assertions.
"""

from __future__ import annotations

import numpy as np
import pytest

from crane_ros.control.bhsmc import PAPER_GAINS
from crane_ros.control.simulate import make_controller, metrics, paper_initial_state, simulate

pytestmark = pytest.mark.slow

TARGET = (10.0, 10.0, 15.0)
STEP_51 = [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})]
# the first two reference changes of config/scenarios/paper_5_2_trapezoid.yaml (shorter moves)
SETPOINTS_52 = [(0.0, {0: 10.0, 1: 5.0, 2: 15.0}), (20.0, {0: 15.0, 1: 10.0})]


def run_51(controller_type):
    ctl = make_controller(controller_type)
    res = simulate(ctl, paper_initial_state(), 20.0, setpoints=STEP_51)
    return res, metrics(res, TARGET, start=(0.0, 0.0, 0.0))


@pytest.fixture(scope='module')
def bhsmc_51():
    return run_51('bhsmc')


@pytest.fixture(scope='module')
def lqr_51():
    return run_51('lqr')


@pytest.fixture(scope='module')
def bhsmc_52():
    ctl = make_controller('bhsmc', trajectory='trapezoid', ramp_speed=(0.5, 0.5, 1.0))
    return simulate(ctl, paper_initial_state(), 40.0, setpoints=SETPOINTS_52)


@pytest.mark.parametrize('fixture', ['bhsmc_51', 'lqr_51'])
def test_51_step_converges_inside_band_by_10s(fixture, request):
    res, m = request.getfixturevalue(fixture)
    assert res.fault is None
    assert len(res.t) == 20001
    assert max(m['settling_time']) <= 10.0, m
    assert m['final_swing_deg'] < 0.1 if fixture == 'bhsmc_51' else m['final_swing_deg'] < 0.5
    assert m['final_abs_delta'] < 1e-3
    assert np.all(np.abs(res.x[-1, :3] - TARGET) <= 0.02 * np.abs(TARGET))


@pytest.mark.parametrize('fixture', ['bhsmc_51', 'lqr_51'])
def test_51_limits_respected(fixture, request):
    res, _m = request.getfixturevalue(fixture)
    assert np.all(np.abs(res.u) <= np.asarray(res.u_max) + 1e-9)
    assert np.all(np.isfinite(res.x))


def test_51_bhsmc_reference_and_surfaces(bhsmc_51):
    res, m = bhsmc_51
    # the (flat) reference starts at the initial position and ends on the target (the drum
    # to round-off: the start from chi0's stretch adds delta / r to the cable plan and takes
    # it off again as the stretch reference)
    assert np.allclose(res.ref_pos[0], [0.0, 0.0, 0.0], rtol=0.0, atol=1e-12)
    assert np.allclose(res.ref_pos[-1], TARGET, rtol=0.0, atol=1e-12)
    # the run starts on the sliding surface (xi = 0) and ends near it
    assert np.allclose(res.surfaces[0], 0.0, atol=1e-12)
    assert np.abs(res.surfaces[-1, 6:]).max() < 1e-3
    assert m['max_abs_delta'] < 0.03


def test_52_trapezoid_tracks_and_ends_at_rest(bhsmc_52):
    res = bhsmc_52
    assert res.fault is None
    err = np.abs(res.x[:, :3] - res.ref_pos)
    assert err[:, :2].max() < 0.5 and err[:, 2].max() < 0.5
    assert np.all(np.abs(res.u) <= np.asarray(res.u_max) + 1e-9)
    end = res.t >= 39.0
    assert np.abs(res.x[end][:, :3] - [15.0, 10.0, 15.0]).max() < 0.1
    assert np.degrees(np.abs(res.x[end][:, 3:5])).max() < 0.5
    assert np.abs(res.x[end][:, 5]).max() < 1e-3


def test_paper_gains_end_in_explicit_fault_not_nan():
    ctl = make_controller('bhsmc', PAPER_GAINS, trajectory='step')
    res = simulate(ctl, paper_initial_state(), 1.0, setpoints=STEP_51)
    assert res.fault is not None and res.fault.startswith('crane_controller: diverged')
    assert res.fault_time < 0.011
    assert np.all(np.isfinite(res.x)) and np.all(np.isfinite(res.u))


def test_disturbance_is_applied():
    ctl = make_controller('bhsmc')
    x0 = np.zeros(12)
    x0[2] = 5.0
    res = simulate(ctl, x0, 2.0, disturbance=lambda t: (2000.0, 0.0, 0.0) if t < 1.0
                   else (0.0, 0.0, 0.0))
    assert res.fault is None
    assert res.x[:, 0].max() > 1e-4            # pushed away (0.5 mm: the tuned gains are stiff)
    assert res.u[500, 0] < 0.0                  # and the controller pushes back


def _run_with_outage(resync_gap: float, outage: tuple[float, float], t_end: float = 25.0,
                     trajectory: str = 'scurve', *, outages: tuple[tuple[float, float], ...] = (),
                     command_timeout: float = 0.0, hold_gap: float = 0.02,
                     setpoints: tuple[tuple[float, dict[int, float]], ...] = ()):
    """Paper 5.1 with the controller absent during ``outage`` (and ``outages``) [s], as when
    CPU starvation stops it: the plant applies the last command for ``command_timeout``,
    then its safe hold (zero trolley/bridge force, drum holding torque), as the plant does
    (a command at most ``command_timeout`` old counts, in whole steps); ``setpoints``
    follow the 5.1 one."""
    from crane_ros.control.pipeline import ControllerFault
    from crane_ros.plant import model

    crane = model.CraneParams()
    ctl = make_controller('bhsmc', resync_gap=resync_gap, hold_gap=hold_gap,
                          trajectory=trajectory)
    for t_sp, targets in (*STEP_51, *setpoints):
        ctl.push_setpoint(round(t_sp * 1e9), targets)
    x = np.asarray(paper_initial_state(), dtype=float)
    peak = np.zeros(3)
    late_swing = 0.0
    u: tuple[float, float, float] = (0.0, 0.0, 0.0)
    answered = 0
    gaps = (outage, *outages)
    timeout_steps = round(command_timeout * 1000)

    def result(fault: str | None) -> dict:
        return dict(fault=fault, peak=peak, x=x, swing=late_swing, resyncs=ctl.resyncs,
                    reanchors=ctl.reanchors)
    for k in range(round(t_end * 1000)):
        t = k * 1e-3
        if not any(a <= t < b for a, b in gaps):
            try:
                out = ctl.step(k * 1_000_000, x)
            except ControllerFault as exc:
                return result(exc.code)
            u, answered = out.u, k
            peak = np.maximum(peak, np.abs(out.demand))
        elif k - answered > timeout_steps:
            u = (0.0, 0.0, model.holding_torque(x[:6], crane))
        x = model.step(x, u, 1e-3, crane)
        model.check_state(x, crane)
        if t >= t_end - 2.0:
            late_swing = max(late_swing, float(np.degrees(np.abs(x[3:5])).max()))
    return result(None)


@pytest.mark.parametrize('trajectory, outage', [
    ('scurve', (1.0, 2.0)), ('scurve', (2.6, 3.4)), ('scurve', (4.0, 4.8)), ('scurve', (6.0, 7.0)),
    ('flat', (1.0, 2.0)), ('flat', (2.6, 3.4)), ('flat', (4.0, 4.8)), ('flat', (6.0, 6.5)),
    ('flat', (6.0, 7.0))])
def test_controller_outage_is_followed_by_a_bumpless_restart(trajectory, outage):
    """A 0.8-1 s controller outage mid-travel (seen in real time on a starved 2-core machine:
    the first command after it asked 3e5 N and ended the run as ``diverged``). The s-curve at
    (6.0, 7.0): re-planned from the trolley's own speed (a snapshot of its swinging to and fro
    under the load in the hold), the swing grew beyond what the trolley's force holds and the
    demand ended the run as ``diverged`` 1.09 s after the restart (2e5 N); from the load's
    speed it peaks at 7.7 kN."""
    res = _run_with_outage(0.1, outage, trajectory=trajectory)
    assert res['fault'] is None and res['resyncs'] == 1
    u_max = np.array([10e3, 15e3, 30e3])
    assert np.all(res['peak'] <= 1.5 * u_max), res['peak']
    if trajectory == 'flat':
        # re-planned from the measured load (its speed, the acceleration and jerk of its
        # swing), braked within the swing bound and the effort share: no saturation
        # (2.4 m/s at 4 s: peak 4.5 kN, 12.4 kN, 16.9 kN m; before: 53 kN)
        assert np.all(res['peak'] <= u_max), res['peak']
    assert np.allclose(res['x'][:3], TARGET, atol=0.1), res['x'][:3]
    assert res['swing'] < 0.5


def test_without_the_restart_an_outage_asks_for_an_order_of_magnitude_too_much():
    """The contrast that makes the restart necessary (resync off)."""
    res = _run_with_outage(1e6, (1.0, 2.0))
    assert res['resyncs'] == 0
    assert res['fault'] == 'diverged' or res['peak'][:2].max() > 10 * 15e3, res['peak']


#: 95 ms without the controller every 0.5 s of the move (a slow real-time run's stalls)
STALLS = tuple((a, a + 0.095) for a in np.arange(1.5, 7.01, 0.5))


@pytest.mark.parametrize('trajectory, setpoints', [
    ('flat', ()), ('scurve', ()),
    ('scurve', ((3.2, {0: 14.0}),)), ('flat', ((4.2, {1: 6.0, 2: 10.0}),))])
def test_gaps_the_plant_held_through_re_anchor_the_law(trajectory, setpoints):
    """Gaps longer than the plant's command timeout (20 ms: the plant held) and shorter
    than ``resync_gap``: re-anchored (integrals and observer re-initialised, the reference
    kept), and re-planned once the held time adds up to what one ``resync_gap`` holds (the
    crane lags a reference that ran on: a second setpoint mid-move ended the s-curve
    ``diverged`` 4 s after the last gap with re-anchoring alone). Measured: 6 re-anchors
    and 6 re-plans, the demand within u_max (0.82 x flat, 0.67 x s-curve; with a second
    setpoint 0.83 x and 2.7 x), on target. The contrast (never re-anchored) asks 7.7 x u_max
    (flat) and ends the s-curve ``diverged`` (15.3 x before it): the fault a slow CI
    machine's real-time run ended with (the flat reference there); with a second
    setpoint it ended 11 of 12 s-curve cases ``diverged`` and asked up to 19.5 x (flat)."""
    kw = dict(outages=STALLS, command_timeout=0.02, t_end=18.0, trajectory=trajectory,
              setpoints=setpoints)
    res = _run_with_outage(0.1, STALLS[0], **kw)
    assert res['fault'] is None
    assert res['reanchors'] + res['resyncs'] == len(STALLS) and res['resyncs'] >= 1, res
    u_max = np.array([10e3, 15e3, 30e3])
    assert np.all(res['peak'] <= (3.0 if setpoints else 1.0) * u_max), res['peak']
    target = dict(enumerate(TARGET)) | (setpoints[0][1] if setpoints else {})
    assert np.allclose(res['x'][:3], [target[i] for i in range(3)], atol=0.1), res['x'][:3]
    if not setpoints:
        off = _run_with_outage(0.1, STALLS[0], hold_gap=1e6, **kw)
        assert off['reanchors'] == 0
        assert off['fault'] == 'diverged' or off['peak'][:2].max() > 5 * 15e3, off['peak']


def test_a_gap_the_plant_applied_the_command_through_is_integrated_not_re_anchored():
    """The plant applies a command while it is at most ``command_timeout`` (= ``hold_gap``)
    old, from the step it arrived in: a gap of hold_gap + 1 ms between answered states is
    integrated over (the law gets ``elapsed``), one more ms is the first it held in
    (re-anchored: one period, the law reset); beyond ``resync_gap`` the reference is
    re-planned instead."""
    ctl = make_controller('bhsmc', hold_gap=0.02, resync_gap=0.1)
    law = ctl.runner.law          # the built-in BhsmcLaw; its Bhsmc is law.law
    seen: list[tuple[int, float]] = []
    step, reset = law.step, law.reset
    resets: list[int] = []

    def spy(t, x, ref):
        seen.append((t_ms, ref.dt))
        return step(t, x, ref)
    law.step = spy   # type: ignore[method-assign]
    law.reset = lambda *a, **kw: (resets.append(t_ms), reset(*a, **kw))[1]  # type: ignore
    restarts: list[int] = []
    restart = law.law.restart_observer
    law.law.restart_observer = lambda: (restarts.append(t_ms), restart())[1]  # type: ignore
    # a setpoint stamped inside the held gap is due at its end: still re-anchored (the
    # observer restarted too), not only reset as at a setpoint
    ctl.push_setpoint(30_000_000, {0: 1.0})
    x = list(paper_initial_state())
    for t_ms in (0, 1, 2, 23, 45, 200):
        ctl.step(t_ms * 1_000_000, x)
    elapsed = dict(seen)
    assert elapsed[23] == pytest.approx(0.021)        # 21 ms: applied throughout
    assert elapsed[45] == ctl.dt and 45 in resets     # 22 ms: held 1 ms, re-anchored
    assert 45 in restarts and 23 not in restarts
    assert (ctl.reanchors, ctl.resyncs) == (1, 1)     # 198 ms: re-planned


def test_held_time_adds_up_to_a_re_plan():
    """Re-anchored gaps whose held parts add up to more than ``resync_gap - hold_gap``
    (what one gap of ``resync_gap`` holds) re-plan the reference; the count starts anew."""
    ctl = make_controller('bhsmc', hold_gap=0.02, resync_gap=0.1)
    x = list(paper_initial_state())
    t = 0
    for gap in (1, 50, 50, 50, 50):     # held 29 ms each: 29, 58, 87 -> re-plan, 29
        t += gap
        ctl.step(t * 1_000_000, x)
    assert (ctl.reanchors, ctl.resyncs) == (3, 1)


def test_a_non_flat_restart_starts_from_the_load_speed():
    """After an outage the s-curve (and trapezoid, step) reference of trolley and bridge
    starts from the load's horizontal speed (trolley speed plus what the swing and the cable
    add), the drum's from its own; the flat reference plans the load itself from the state."""
    from crane_ros.plant import model
    x = np.zeros(12)
    x[2], x[3], x[4] = 15.0, 0.1, -0.05                 # drum 15 rad, swung load
    x[6], x[7], x[8], x[9], x[10] = 2.4, -0.3, 1.0, -0.6, 0.2
    ctl = make_controller('bhsmc', trajectory='scurve')
    v_load = model.payload_jacobian(x[:6], ctl.crane) @ x[6:]
    got = ctl._restart_speeds(x)
    assert got == pytest.approx([v_load[0], v_load[1], 1.0])
    assert abs(got[0] - 2.4) > 0.5                     # not the trolley's own speed
    assert make_controller('bhsmc')._restart_speeds(x) == pytest.approx([2.4, -0.3, 1.0])
