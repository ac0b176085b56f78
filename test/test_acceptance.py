"""Acceptance on the pure closed loop: paper 5.1 with the default controller on the
robustness set (plant payload mass and cable stiffness +-30 %, controller nominal).

Targets: nominal x, y settle (2 %) <= 8.0 s, spatial swing <= 6 deg, overshoot
<= 1 %, residual swing from 1 s after settling <= 0.1 deg, abs(delta) <= 2 cm, psi overshoot
<= 6 %; off-nominal plants <= 9.5 s without fault, <= 7 deg, <= 2 %, <= 0.2 deg, <= 3 cm,
<= 8 %; efforts within 10 kN / 15 kN / 30 kN m. The asserted bounds are the targets; the
measured values (docs/controller.md) leave the margins shown in the comments.
"""

from __future__ import annotations

import pytest

from crane_ros.analysis.acceptance import move_figures, plant, ROBUSTNESS_CASES, SCENARIO_51
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

pytestmark = pytest.mark.slow

TARGET = (10.0, 10.0, 15.0)
NOMINAL = {'settle': 8.0, 'max_swing': 6.0, 'overshoot': 1.0, 'residual_swing': 0.1,
           'max_delta': 0.02, 'psi_overshoot': 6.0}
OFF_NOMINAL = {'settle': 9.5, 'max_swing': 7.0, 'overshoot': 2.0, 'residual_swing': 0.2,
               'max_delta': 0.03, 'psi_overshoot': 8.0}
@pytest.fixture(scope='module')
def runs() -> dict[str, dict[str, float]]:
    out = {}
    for name in ROBUSTNESS_CASES:
        # 12 s: settled by 8 s, residual swing over the 3 s after settling + 1 s
        res = simulate(make_controller('bhsmc'), paper_initial_state(), 12.0, SCENARIO_51,
                       crane=plant(name))
        out[name] = move_figures(res, TARGET, (0.0, 0.0, 0.0))
    return out


@pytest.mark.parametrize('name', list(ROBUSTNESS_CASES))
def test_51_default_controller_meets_the_targets(runs, name):
    fig = runs[name]
    bounds = NOMINAL if name == 'nominal' else OFF_NOMINAL
    assert fig['fault'] == 0.0
    for key, bound in bounds.items():
        assert fig[key] <= bound, (key, fig)
    assert fig['peak_u0'] <= 10e3 and fig['peak_u1'] <= 15e3 and fig['peak_u2'] <= 30e3


def test_the_flat_reference_is_what_makes_the_difference():
    """The S-curve with the same gains: beyond the swing and overshoot targets."""
    res = simulate(make_controller('bhsmc', trajectory='scurve'), paper_initial_state(), 12.0,
                   SCENARIO_51)
    fig = move_figures(res, TARGET, (0.0, 0.0, 0.0))
    assert fig['max_swing'] > 6.0 and fig['overshoot'] > 1.0


@pytest.mark.parametrize('psi0', [0.0, 5.0, 15.0])
@pytest.mark.parametrize('m_c', [3500.0, 4250.0, 5750.0, 6500.0])
def test_51_move_from_other_cables_with_other_payloads(m_c, psi0):
    """The family around 5.1: payload mass -30 %..+30 % in the plant (controller nominal),
    from the shortest start-up cable (psi0 = 0: 12.4 cm with m_c -30 % and chi0's 1 cm
    stretch, 8 mm above the floor at its lowest) and from 1.7 m and 4.8 m; off-nominal
    targets (measured: settle 7.98-8.02 s, swing <= 5.71 deg, residual <= 0.051 deg)."""
    x0 = paper_initial_state()
    x0[2] = psi0
    res = simulate(make_controller('bhsmc'), x0, 12.0, SCENARIO_51, crane=plant({'m_c': m_c}))
    fig = move_figures(res, TARGET, (0.0, 0.0, psi0))
    assert fig['fault'] == 0.0, res.fault
    for key, bound in OFF_NOMINAL.items():
        assert fig[key] <= bound, (key, fig)
    assert fig['peak_u0'] <= 10e3 and fig['peak_u1'] <= 15e3 and fig['peak_u2'] <= 30e3
