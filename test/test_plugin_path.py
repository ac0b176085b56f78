"""The plugin path of the closed loop (a user's Python law, no compiled loop) pinned.

``ClosedLoop.step`` with a file plugin runs the controller pipeline, the law runner and the
compiled plant kernel step by step in Python; its per-step bookkeeping is written for speed
(references built without the dataclass constructor, the runner's checks and saturation on
three scalars, the command handed to the plant without a second copy). The values below are
a recorded run of that path (``float.hex``): the same run must give the same states and
commands to 1e-9 (relative; a numba build on another CPU may differ in the last bits), the
same saturation counts and the same fault. A deliberate change of the control behaviour
(the reference, the payload estimate, the cable floor) changes them: record them again
from a run of this test's scenario and say why in the commit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from crane_ros.control.interface import Reference, SwingReference
from crane_ros.control.reference_build import make_reference, make_swing
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

EXAMPLE = Path(__file__).resolve().parents[1] / 'examples' / 'pd_antisway.py'
PARAMS = {'flat': '{}', 'step': '{}', 'scurve': '{sway_gain: 0.0, omega: 3.0}'}
ROWS = (1, 30, 700, 1300, 2000)       # rows compared (clipped to the run's length)

RECORDED = {'flat': {'n': 2001,
          'saturated': [0, 0, 0],
          'fault': None,
          'x': [['0x0.0p+0',
                 '0x0.0p+0',
                 '0x1.3665b6a739c32p-14',
                 '0x0.0p+0',
                 '0x0.0p+0',
                 '0x1.46eb1f165e8cdp-7',
                 '0x0.0p+0',
                 '0x0.0p+0',
                 '0x1.2f104001a756cp-3',
                 '0x0.0p+0',
                 '0x0.0p+0',
                 '-0x1.7cb3407a6ce2ap-5'],
                ['0x1.957175cf3c1e3p-15',
                 '0x1.968324e6ff6e9p-15',
                 '0x1.3222aee93f3b3p-5',
                 '-0x1.23d958a3b9911p-12',
                 '-0x1.24b19864ecb23p-12',
                 '-0x1.d26f230cb435cp-10',
                 '0x1.4de6a0f7e2bf6p-8',
                 '0x1.4fb593e3ba90dp-8',
                 '0x1.b60d582294a4bp+0',
                 '-0x1.e05289b7d353ep-6',
                 '-0x1.e32bf9c5b456ep-6',
                 '-0x1.143e4bbc9e209p-1'],
                ['0x1.bb37853716f80p-4',
                 '0x1.ad9ca593e6c4dp-4',
                 '0x1.fb11697bf1fa4p-3',
                 '-0x1.1c4994a873ee0p-4',
                 '-0x1.06ec018ee5ab6p-4',
                 '-0x1.335ebccef53dcp-7',
                 '0x1.71be419482441p-2',
                 '0x1.68b0141c89287p-2',
                 '0x1.2942f58e3725ap-1',
                 '0x1.1c4d01c69d38ep-6',
                 '-0x1.250e8af537d1bp-11',
                 '-0x1.a2a71d22e9f36p-6'],
                ['0x1.c74fcba3e7e5ep-2',
                 '0x1.c5b44785e8678p-2',
                 '0x1.dd15c759d2224p-1',
                 '-0x1.b76ae8d4efa64p-5',
                 '-0x1.0eec71bf03217p-4',
                 '-0x1.5fbda7caabb67p-8',
                 '0x1.4a8f74126f56fp-1',
                 '0x1.8e1a0efc684c3p-1',
                 '0x1.86a4ed6f9b08cp+0',
                 '0x1.19ba45377e229p-2',
                 '0x1.bfd21d64d97c0p-19',
                 '0x1.121e68eed4111p-4'],
                ['0x1.02c2456384163p+0',
                 '0x1.35954b05a1a31p+0',
                 '0x1.4eea53c6482cdp+1',
                 '-0x1.739e5546a7f6ap-6',
                 '-0x1.9a7e5ee38742ap-4',
                 '-0x1.1a82e1c023ad1p-7',
                 '0x1.cf6343fa95808p-1',
                 '0x1.5e335d97e064fp+0',
                 '0x1.977e509b75a27p+1',
                 '0x1.094ec89cb9c45p-7',
                 '0x1.51048c602db23p-5',
                 '0x1.a62a22803e8aap-8']],
          'u': [['0x0.0p+0', '0x0.0p+0', '0x1.17d4966276c52p+13'],
                ['0x1.259cf63f61c9dp+7', '0x1.e4eb3695d974ep+9', '-0x1.f8455a208c602p+13'],
                ['0x1.c40ab4f102534p+11', '0x1.5075edc4cd085p+12', '-0x1.b594a4be64b4dp+13'],
                ['0x1.3694c2c52485cp+11', '0x1.6a02d0fe71b58p+12', '-0x1.bf893d6b1fb4cp+13'],
                ['0x1.8fd04985ea525p+10', '0x1.d677293247a40p+12', '-0x1.a559d7619e25ep+13']]},
 'scurve': {'n': 2001,
            'saturated': [0, 0, 0],
            'fault': None,
            'x': [['0x0.0p+0',
                   '0x0.0p+0',
                   '0x1.5a9772da019adp-19',
                   '0x0.0p+0',
                   '0x0.0p+0',
                   '0x1.47a4d93181121p-7',
                   '0x0.0p+0',
                   '0x0.0p+0',
                   '0x1.5265eb0b68abbp-8',
                   '0x0.0p+0',
                   '0x0.0p+0',
                   '-0x1.20708cb80fe81p-9'],
                  ['0x1.076d73c7531adp-14',
                   '0x1.35f2bb28c34eap-16',
                   '0x1.d53507832300dp-10',
                   '-0x1.7b465e0908566p-12',
                   '-0x1.be8bdbd95543ap-14',
                   '0x1.2ccbfc93f2670p-7',
                   '0x1.7f0019145d2b6p-8',
                   '0x1.013608bfd3243p-9',
                   '0x1.a70d5c2421018p-4',
                   '-0x1.137e8464fe961p-5',
                   '-0x1.7287ee1042fa9p-7',
                   '-0x1.9524d75f91273p-5'],
                  ['0x1.cfa43ae97db53p-4',
                   '0x1.c5c80c8dcfb61p-4',
                   '0x1.c79d7ca658815p-3',
                   '-0x1.85a746f5f8543p-4',
                   '-0x1.7c5bdb7169080p-4',
                   '-0x1.3bfebf3ba9ecap-7',
                   '0x1.c820dfc6e47ebp-2',
                   '0x1.c197b7a4684c7p-2',
                   '0x1.cf28e2535625dp-1',
                   '0x1.7f476b541637fp-7',
                   '0x1.90531fed811a4p-5',
                   '0x1.037b9a235b27bp-6'],
                  ['0x1.1f99cb52058b3p-1',
                   '0x1.1e9b1e4e81d31p-1',
                   '0x1.2113246cab89fp+0',
                   '-0x1.7c7ab1bda3dafp-4',
                   '-0x1.8691265118098p-4',
                   '-0x1.1abdb784172d4p-7',
                   '0x1.0c1fee4eec389p+0',
                   '0x1.0c1f5c8e214dfp+0',
                   '0x1.0a36ec3a3305cp+1',
                   '-0x1.9c3dc850b3e9ap-7',
                   '-0x1.0a84d4bd03c7ap-7',
                   '-0x1.a2f10e84d9b7ep-9'],
                  ['0x1.86ff663f143d9p+0',
                   '0x1.8965ba5afbefbp+0',
                   '0x1.88f5c084d1328p+1',
                   '-0x1.6ca93a83143c8p-4',
                   '-0x1.91e731e5847c9p-4',
                   '-0x1.2c1c3eff2bd31p-7',
                   '0x1.a41729cce2105p+0',
                   '0x1.bead64e192a60p+0',
                   '0x1.bb55f5118eb56p+1',
                   '0x1.3201a36733d5dp-4',
                   '-0x1.706246bed68c7p-10',
                   '-0x1.ecb4222a715b0p-9']],
            'u': [['0x0.0p+0', '0x0.0p+0', '-0x1.dbf14567b3c9fp+13'],
                  ['0x1.0e1a4e5847bebp+7', '0x1.77668199292bep+8', '-0x1.ea09a7956b89ap+13'],
                  ['0x1.4d9559c8a592cp+12', '0x1.fa35e0e8f7a6bp+12', '-0x1.ae2df3c81f604p+13'],
                  ['0x1.4a8886808042fp+12', '0x1.e1763f51757d3p+12', '-0x1.ac4b5ccce303dp+13'],
                  ['0x1.328487787879cp+12',
                   '0x1.eff1b41d519c1p+12',
                   '-0x1.a34fd013dac3ap+13']]},
 'step': {'n': 59,
          'saturated': [57, 57, 59],
          'fault': 'crane_plant: cable_too_short: cable length 0.099068 m < min_cable_length '
                   '0.1 m',
          'x': [['0x0.0p+0',
                 '0x0.0p+0',
                 '0x1.0ca8755634b95p-13',
                 '0x0.0p+0',
                 '0x0.0p+0',
                 '0x1.465e6f588c0f7p-7',
                 '0x0.0p+0',
                 '0x0.0p+0',
                 '0x1.064f78ca114cbp-2',
                 '0x0.0p+0',
                 '0x0.0p+0',
                 '-0x1.47b5f3245c4f9p-4'],
                ['0x1.464254e1994f6p-7',
                 '0x1.1c511246f782cp-9',
                 '0x1.cdc37ce3da8fdp-4',
                 '-0x1.eeb0c993a1303p-5',
                 '-0x1.c9a4cbe2c66e3p-7',
                 '-0x1.95287d458b59fp-6',
                 '0x1.5a047c1435ea9p-1',
                 '0x1.3ad78bb253e9cp-3',
                 '0x1.d8aa3f5c39b97p+2',
                 '-0x1.143ead08979cfp+2',
                 '-0x1.1b183180ac954p+0',
                 '-0x1.1ee34180002b8p+1'],
                ['0x1.21d5f8de31d18p-5',
                 '0x1.15fc7314ad25cp-7',
                 '0x1.9da5e43c141cdp-2',
                 '-0x1.00b8795bc76d2p-2',
                 '-0x1.5ba53b6c00059p-4',
                 '-0x1.bfbed31010eb0p-4',
                 '0x1.1cf3be4db7f78p+0',
                 '0x1.2d680aa0e45b0p-2',
                 '0x1.a5d52b46636acp+3',
                 '-0x1.3ba093ab83e0dp+3',
                 '-0x1.52b54503f67fbp+2',
                 '-0x1.d00acd3addf1ap+1']],
          'u': [['0x0.0p+0', '0x0.0p+0', '0x1.d4c0000000000p+14'],
                ['0x1.3880000000000p+13', '0x1.d4c0000000000p+13', '0x1.d4c0000000000p+14'],
                ['0x1.3880000000000p+13', '0x1.d4c0000000000p+13', '0x1.d4c0000000000p+14']]}}


@pytest.mark.parametrize('trajectory', sorted(RECORDED))
def test_the_plugin_path_gives_the_recorded_run(trajectory):
    """2 s of the 5.1 step with a re-plan at 1.2 s and a disturbance pulse (0.5-0.7 s);
    ``step``: the law saturates on every axis until the plant faults."""
    ctl = make_controller(f'{EXAMPLE}:PdAntiSway', trajectory=trajectory,
                          controller_params=PARAMS[trajectory])
    res = simulate(ctl, paper_initial_state().tolist(), 2.0,
                   setpoints=[(0.0, {0: 10.0, 1: 10.0, 2: 15.0}), (1.2, {0: 4.0})],
                   disturbance_edges=[(500_000_000, (300.0, -200.0, 0.0)),
                                      (700_000_000, (0.0, 0.0, 0.0))])
    want = RECORDED[trajectory]
    assert len(res.t) == want['n']
    assert res.fault == want['fault']
    assert ctl.runner is not None and ctl.runner.saturated_steps == want['saturated']
    rows = sorted({min(k, len(res.t) - 1) for k in ROWS})
    for got, recorded in ((res.x, want['x']), (res.u, want['u'])):
        expected = np.array([[float.fromhex(v) for v in row] for row in recorded])
        np.testing.assert_allclose(np.asarray(got)[rows], expected, rtol=1e-9, atol=1e-12)


def test_built_references_are_the_dataclasses():
    """What the pipeline hands a law is the interface's frozen dataclass, field for field."""
    swing = make_swing((0.1, 0.2, 0.3), (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    ref = make_reference((1.0, 2.0, 3.0), (4.0, 5.0, 6.0), (7.0, 8.0, 9.0),
                         (0.5, 0.25, 0.125), swing, 1e-3)
    want_swing = SwingReference(pos=(0.1, 0.2, 0.3), vel=(1.0, 2.0, 3.0), acc=(4.0, 5.0, 6.0))
    want = Reference(target=(1.0, 2.0, 3.0), pos=(4.0, 5.0, 6.0), vel=(7.0, 8.0, 9.0),
                     acc=(0.5, 0.25, 0.125), swing=want_swing, dt=1e-3)
    assert type(ref) is Reference and type(ref.swing) is SwingReference
    assert ref == want and hash(ref) == hash(want) and repr(ref) == repr(want)
    with pytest.raises(AttributeError):
        ref.pos = (0.0, 0.0, 0.0)  # type: ignore[misc]
    with pytest.raises(AttributeError):
        swing.vel = (0.0, 0.0, 0.0)  # type: ignore[misc]
