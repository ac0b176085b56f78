"""Setpoint storms: coalesced re-plans, and no valid setpoint sequence faults the law.

Against the pure pipeline (:class:`crane_ros.control.pipeline.Controller` in
:func:`crane_ros.control.simulate.simulate`); the graph-level flood is in ``test_fault_latch.py``.
"""

from __future__ import annotations

import dataclasses

from hypothesis import given, HealthCheck, Phase, settings
from hypothesis import strategies as st
import pytest

from crane_ros.control.bhsmc import TUNED_GAINS
from crane_ros.control.pipeline import Controller, ControllerConfig
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
from crane_ros.parameters.fields import ParameterError
from crane_ros.plant.model import CraneParams

MS = 1_000_000


@pytest.mark.parametrize('value', [0.0, -1.0, float('nan'), float('inf')])
def test_max_replan_rate_is_validated(value):
    with pytest.raises(ParameterError, match='max_replan_rate'):
        dataclasses.replace(ControllerConfig(), max_replan_rate=value)


@pytest.mark.parametrize('trajectory', ['flat', 'scurve'])
@pytest.mark.reliability(
    case='a burst of valid setpoints (a flood of hundreds a second, or random ones 2 ms '
         'apart)')
def test_setpoints_due_within_one_slot_are_coalesced_latest_wins(trajectory):
    ctl = Controller(ControllerConfig(trajectory=trajectory, max_replan_rate=10.0),
                     TUNED_GAINS, CraneParams())
    x = [1.0, 2.0, 3.0] + [0.0] * 9
    ctl.step(0, x)
    ctl.push_setpoint(0, {0: 5.0})
    assert ctl.step(1 * MS, x).applied_setpoints == [(0, {0: 5.0})]   # first: at once
    for k, target in enumerate((6.0, 7.0, 8.0)):
        ctl.push_setpoint(0, {0: target, 1: 3.0 + k})
        assert ctl.step((2 + k) * MS, x).applied_setpoints == []        # inside the slot
    assert ctl.reference.targets[0] == pytest.approx(5.0)
    out = ctl.step(101 * MS, x)                                         # the next slot
    assert [t for _, t in out.applied_setpoints] == [{0: 6.0, 1: 3.0}, {0: 7.0, 1: 4.0},
                                                     {0: 8.0, 1: 5.0}]
    assert ctl.reference.targets == pytest.approx((8.0, 5.0, 3.0))      # the latest won
    assert ctl.accepted_target() == (8.0, 5.0, 3.0)


def _setpoint(draw: st.DrawFn, psi: tuple[float, float]) -> dict[int, float]:
    axes = draw(st.sets(st.sampled_from([0, 1, 2]), min_size=1))
    bounds = {0: (-1.0, 30.0), 1: (-1.0, 60.0), 2: psi}
    return {a: draw(st.floats(*bounds[a])) for a in sorted(axes)}


@st.composite
def storms(draw: st.DrawFn) -> list[tuple[float, dict[int, float]]]:
    """A burst of valid setpoints: 1-60 of them, 1-50 ms apart, from 0.05 s on."""
    psi = ControllerConfig().workspace(CraneParams()).psi
    n = draw(st.integers(1, 60))
    t, out = 0.05, []
    for _ in range(n):
        t += draw(st.integers(1, 50)) * 1e-3
        out.append((t, _setpoint(draw, psi)))
    return out


@pytest.mark.slow
@pytest.mark.parametrize('trajectory', ['flat', 'scurve'])
@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow],
          derandomize=True, phases=(Phase.explicit, Phase.reuse, Phase.generate))
@given(sequence=storms())
@pytest.mark.reliability(
    case='a burst of valid setpoints (a flood of hundreds a second, or random ones 2 ms '
         'apart)',
    behaviour='coalesced: at most max_replan_rate (10/s) re-plans, the latest target per axis '
              'wins; no law fault for any burst the property test draws (1-60 setpoints, 1-50 '
              'ms apart, any axes) nor for a setpoint every 1 ms of wall time against a '
              'lock-step graph (valid and NaN alternating)',
    loss='the superseded targets of a burst (by design: the latest wins)')
def test_no_valid_setpoint_sequence_drives_the_law_to_a_fault(trajectory, sequence):
    # the law never faults (diverged, non_finite, singular). Not asserted: the model's
    # validity; a storm that ends near the shortest cable can undershoot it by a fraction of
    # a millimetre (cable_too_short, the hoist-approach undershoot of the workspace edge)
    ctl = make_controller('bhsmc', trajectory=trajectory)
    res = simulate(ctl, paper_initial_state(), 3.0, setpoints=sequence)
    assert not (res.fault or '').startswith('crane_controller'), (res.fault, sequence)
    limit = ctl.config.divergence_factor * min(ctl.config.u_max)
    assert abs(res.demand).max() < 0.5 * limit


@pytest.mark.parametrize('rate, fault', [(1000.0, None), (10.0, None)])
@pytest.mark.reliability(
    case='a burst of valid setpoints (a flood of hundreds a second, or random ones 2 ms '
         'apart)')
def test_a_staircase_burst_neither_diverges_nor_throws_the_load(rate, fault):
    # 40 setpoints 2 ms apart, x = 0.5, 1.0, ... 20 m: before the overlap bound of the flat
    # reference their moves superposed (accelerations added) and the short start-up cable
    # went slack-short (cable_too_short at 0.22 s); a re-plan rate of 1000/s shows the
    # reference's own bound, 10/s (shipped) the coalescing on top
    ctl = make_controller('bhsmc', max_replan_rate=rate)
    burst = [(0.1 + k * 2e-3, {0: 0.5 * (k + 1)}) for k in range(40)]
    res = simulate(ctl, paper_initial_state(), 2.0, setpoints=burst)
    assert res.fault is fault
    assert abs(res.demand[:, 0]).max() < 2.0 * ctl.config.u_max[0]


@pytest.mark.integration
@pytest.mark.slow
@pytest.mark.reliability(
    case='a burst of valid setpoints (a flood of hundreds a second, or random ones 2 ms '
         'apart)')
def test_a_setpoint_flood_against_the_graph_never_faults_the_law(tmp_path, rosenv):
    """``plant;controller;recorder`` in lock-step, paper 5.1 for 3 s, while a foreign node
    publishes setpoints every 1 ms of wall time (as fast as its timer runs), valid random
    targets and NaN alternating: the run ends normally (exit 0, no ``diverged``), the NaN
    ones refused, the valid ones coalesced."""
    import random
    import re
    import subprocess
    import sys

    from rosgraph import GraphProbe
    from sensor_msgs.msg import JointState

    from crane_ros.contract import names
    from crane_ros.nodes.messages import make_joint_state
    from crane_ros.nodes.qos import QOS_SETPOINT

    rng = random.Random(7)
    out = tmp_path / 'runs'
    with GraphProbe(rosenv) as probe:
        pub = probe.node.create_publisher(JointState, names.TOPIC_SETPOINT, QOS_SETPOINT)
        sent = [0]

        def flood() -> None:
            if sent[0] % 2:
                pos = [float('nan'), 5.0, 12.0]
            else:
                pos = [rng.uniform(0.0, 25.0), rng.uniform(0.0, 40.0), rng.uniform(5.0, 30.0)]
            # stamped 1 ns + a count (in the past once the graph runs: applied at the next
            # state), never 0: the launcher knows its own t = 0 setpoint by that stamp
            pub.publish(make_joint_state(1 + sent[0], names.ACTUATED_JOINTS, position=pos))
            sent[0] += 1
        probe.node.create_timer(0.001, flood)
        proc = subprocess.run(
            [sys.executable, '-m', 'crane_ros.cli.main', 'run', 'paper_5_1_step',
             '--controller', 'bhsmc', '--mode', 'lockstep', '--duration', '3',
             '--layout', 'plant;controller;recorder', '--out', str(out), '--no-analysis',
             '--join-domain'],      # the flooding probe is on the domain on purpose
            env=rosenv, capture_output=True, text=True, timeout=400)
    text = proc.stdout + proc.stderr
    assert sent[0] > 500
    assert 'diverged' not in text and 'LATCHED' not in text, text[-3000:]
    assert proc.returncode == 0, text[-3000:]
    run_dir = next(d for d in out.iterdir() if d.is_dir())
    log = (run_dir / 'logs' / 'controller.log').read_text(errors='replace')
    counts = re.search(r'rejected_setpoints=(\d+).*fault=(\S+)', log)
    assert counts and int(counts.group(1)) > 100 and counts.group(2) == 'None', log[-2000:]
