"""The cable floor: every start above the shortest cable runs, on off-nominal plants too."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.control.cable_floor import CableFloor
from crane_ros.control.simulate import make_controller, simulate
from crane_ros.plant.model import cable_length, CraneParams

NOMINAL = CraneParams()
TARGET = {0: 8.0, 1: 6.0, 2: 10.0}


def _start_above_minimum(plant: CraneParams, above: float) -> np.ndarray:
    """At rest with the plant's cable ``above`` [m] over its minimum."""
    x0 = np.zeros(12)
    x0[2] = (plant.min_cable_length + above - plant.dd) / plant.r
    return x0


def _run(law: str, plant: CraneParams, above: float, t_end: float,
         targets: dict[int, float] = TARGET) -> tuple[str | None, float]:
    ctl = make_controller(law)
    res = simulate(ctl, _start_above_minimum(plant, above), t_end, setpoints=[(0.0, targets)],
                   crane=plant)
    shortest = min(cable_length(row[:6], plant) for row in res.x)
    return res.fault, shortest


@pytest.mark.parametrize('law', ['bhsmc', 'lqr'])
def test_short_start_on_a_light_stiff_plant_runs(law):
    """The battery's short_cable_start: payload -30 %, stiffness +30 %, 0.4 mm above the
    minimum; before the floor every law faulted cable_too_short within 50 ms."""
    plant = CraneParams(m_c=3500.0, rho=390000.0)
    fault, shortest = _run(law, plant, 4e-4, 1.0)
    assert fault is None
    assert shortest >= plant.min_cable_length


@pytest.mark.slow
@pytest.mark.parametrize('mass_ratio', [0.7, 1.0, 1.3])
@pytest.mark.parametrize('stiffness_ratio', [0.7, 1.0, 1.3])
def test_short_start_over_the_robustness_box(mass_ratio, stiffness_ratio):
    plant = CraneParams(m_c=NOMINAL.m_c * mass_ratio, rho=NOMINAL.rho * stiffness_ratio)
    fault, shortest = _run('bhsmc', plant, 4e-4, 1.5)
    assert fault is None
    assert shortest >= plant.min_cable_length


@pytest.mark.slow
@settings(max_examples=6, deadline=None, derandomize=True)   # known gaps: controllers.md
@given(st.floats(0.7, 1.3), st.floats(0.7, 1.3), st.floats(1e-4, 0.05),
       st.sampled_from([{0: 8.0, 1: 6.0}, {0: 3.0, 1: 2.0, 2: 5.0}, TARGET]))
def test_any_start_above_the_minimum_runs(mass_ratio, stiffness_ratio, above, targets):
    plant = CraneParams(m_c=NOMINAL.m_c * mass_ratio, rho=NOMINAL.rho * stiffness_ratio)
    fault, shortest = _run('bhsmc', plant, above, 1.0, targets)
    assert fault is None
    assert shortest >= plant.min_cable_length


def test_floor_holds_trolley_and_bridge_until_the_cable_has_room():
    floor = CableFloor(NOMINAL, swing_limit=0.1, cable_margin=0.2)
    x = _start_above_minimum(NOMINAL, 4e-4).tolist()
    floor.start(x, NOMINAL)
    assert floor.active
    assert floor.split(TARGET) == {2: 10.0}
    assert floor.released(x, NOMINAL) == {}
    room = floor.room(x, NOMINAL)
    x[2] += 0.9 * (floor.clearance - room) / NOMINAL.r
    assert floor.released(x, NOMINAL) == {}
    x[2] += 0.2 * (floor.clearance - room) / NOMINAL.r
    assert floor.released(x, NOMINAL) == {0: 8.0, 1: 6.0}
    assert not floor.active
    assert floor.split({0: 1.0}) == {0: 1.0}


def test_room_counts_a_stiffer_cable_and_the_estimated_payload():
    """The room is the cable above the minimum less the static stretch a cable 30 % stiffer
    would not have; with a lighter payload estimate the static stretch is shorter too."""
    floor = CableFloor(NOMINAL, swing_limit=0.1, cable_margin=0.2, stiffness_margin=0.3)
    x = _start_above_minimum(NOMINAL, 0.05).tolist()
    assert floor.room(x, NOMINAL) == pytest.approx(0.05 - NOMINAL.dd * 0.3 / 1.3)
    light = CraneParams(m_c=3500.0)
    assert floor.room(x, light) == pytest.approx(0.05 - (NOMINAL.dd - light.dd)
                                                 - light.dd * 0.3 / 1.3)


def test_floor_adds_a_drum_move_when_the_move_names_none():
    floor = CableFloor(NOMINAL, swing_limit=0.1, cable_margin=0.2)
    x = _start_above_minimum(NOMINAL, 1e-3).tolist()
    floor.start(x, NOMINAL)
    now = floor.split({0: 8.0})
    assert list(now) == [2] and np.isnan(now[2])      # the pipeline fills it in
    paid_out = NOMINAL.r * (floor.payout_target(x[2]) - x[2])
    assert paid_out == pytest.approx(2.0 * floor.clearance)


def test_floor_is_inactive_above_the_workspace():
    floor = CableFloor(NOMINAL, swing_limit=0.1, cable_margin=0.2)
    x = _start_above_minimum(NOMINAL, 0.25).tolist()
    floor.start(x, NOMINAL)
    assert not floor.active
    assert floor.split(TARGET) == TARGET


def test_paper_start_is_released_at_once():
    """The paper's chi0 (delta 1 cm, psi 0) has room enough: its move is not held."""
    ctl = make_controller('bhsmc')
    x0 = np.zeros(12)
    x0[5] = 0.01
    res = simulate(ctl, x0, 0.01, setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})])
    assert res.fault is None
    assert not ctl.cable_floor.active
    assert ctl.reference.targets[:2] == (10.0, 10.0)


def test_a_stretched_start_with_a_light_payload_is_released_early():
    """5.1 with payload -30 %: by the mass alone the room is short of the clearance on a
    possibly stiffer cable; the stretch's ringing gives the stiffness, and the move starts
    within 50 ms instead of after the drum has paid out the clearance."""
    plant = CraneParams(m_c=3500.0)
    ctl = make_controller('bhsmc')
    x0 = np.zeros(12)
    x0[5] = 0.01
    res = simulate(ctl, x0, 0.05, setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0})],
                   crane=plant)
    assert res.fault is None
    assert not ctl.cable_floor.active
    assert ctl.reference.targets[:2] == (10.0, 10.0)
