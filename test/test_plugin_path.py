"""The plugin path of the closed loop (a user's Python law, no compiled loop) pinned bit for bit.

``ClosedLoop.step`` with a file plugin runs the controller pipeline, the law runner and the
compiled plant kernel step by step in Python. Its per-step bookkeeping was rewritten for
speed (references built without the dataclass constructor, the runner's checks and
saturation on three scalars, the command handed to the plant without a second copy); the
values below were recorded with the implementation before that, on this project's numba
build: the same run must give the same states and commands, bit for bit (``float.hex``),
the same saturation counts and the same fault.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from crane_ros.control.interface import Reference, SwingReference
from crane_ros.control.reference_build import make_reference, make_swing
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate

EXAMPLE = Path(__file__).resolve().parents[1] / 'examples' / 'pd_antisway.py'
PARAMS = {'flat': '{}', 'step': '{}', 'scurve': '{sway_gain: 0.0, omega: 3.0}'}
ROWS = (1, 30, 700, 1300, 2000)       # rows compared (clipped to the run's length)

RECORDED = {
    'flat': {
        'n': 2001, 'saturated': [0, 0, 0], 'fault': None,
        'x': [
            ['0x0.0p+0', '0x0.0p+0', '0x1.3665b6a739c32p-14',
             '0x0.0p+0', '0x0.0p+0', '0x1.46eb1f165e8cdp-7',
             '0x0.0p+0', '0x0.0p+0', '0x1.2f104001a756cp-3',
             '0x0.0p+0', '0x0.0p+0', '-0x1.7cb3407a6ce2ap-5'],
            ['0x1.f044f14b6a53dp-15', '0x1.f16928f34ca4cp-15', '0x1.33aaf9f4e2a58p-5',
             '-0x1.651f4a3fcb1bfp-12', '-0x1.660e479798807p-12', '-0x1.e18ddad475d36p-10',
             '0x1.7c41a48aaeafap-8', '0x1.7e03e95db6ed4p-8', '0x1.b8cfd82184514p+0',
             '-0x1.116184e076ce0p-5', '-0x1.12d1310685c97p-5', '-0x1.15ef0c7b7debcp-1'],
            ['0x1.be00e45f945e1p-4', '0x1.b06f07aadf3aep-4', '0x1.fb0e1109bb110p-3',
             '-0x1.1c4a1a018c1f4p-4', '-0x1.07302274a334dp-4', '-0x1.352f3fcf7b626p-7',
             '0x1.7306325c3a83bp-2', '0x1.69da042dd4599p-2', '0x1.28a05b4719e3bp-1',
             '0x1.21157d5ee9b3fp-6', '0x1.5a375341108b3p-11', '-0x1.9b00d0b5f2cbdp-6'],
            ['0x1.c60f2df17fde5p-2', '0x1.c6f9455adc7bdp-2', '0x1.d96d2f0650c53p-1',
             '-0x1.853802d3c45edp-5', '-0x1.0bc3fec9e6941p-4', '-0x1.bbd673be5c339p-9',
             '0x1.25da2bcdd75b4p-1', '0x1.8b2ea73122616p-1', '0x1.5d7cf55567cd3p+0',
             '0x1.b9d186b731ee8p-2', '0x1.63a347bf0b102p-6', '0x1.c0d03b54b22a7p-4'],
            ['0x1.bf26abe975e12p-1', '0x1.2861d41d8d508p+0', '0x1.4717765c23f1bp+1',
             '0x1.4407eacc7ea71p-6', '-0x1.3b86defa76305p-4', '-0x1.ba725d9f5b797p-8',
             '0x1.1f013427ed3e4p-1', '0x1.3cf00ec4ae8aep+0', '0x1.9c24e52492940p+1',
             '0x1.95770b0cb3574p-7', '0x1.c059b6b9cfcc5p-6', '0x1.43a59f9e23c6ap-6'],
        ],
        'u': [
            ['0x1.706a76a3caa85p+2', '0x1.4a0fe9d331d7fp+5', '0x1.19a8bc90d6deep+13'],
            ['0x1.3b3f36562c5fep+7', '0x1.004306877abccp+10', '-0x1.f72a3ebfccbeep+13'],
            ['0x1.c417ac0aedc72p+11', '0x1.50920070447b8p+12', '-0x1.b55f2725982dap+13'],
            ['0x1.bd136b4c86fb3p+10', '0x1.508ae4bb56b84p+12', '-0x1.ce782f7a596e5p+13'],
            ['-0x1.71d247e79f0c3p+9', '0x1.5f40b7d30d673p+12', '-0x1.a8c706df142a2p+13'],
        ],
    },
    'step': {
        'n': 57, 'saturated': [57, 57, 57],
        'fault': 'crane_plant: cable_too_short: cable length 0.0994697 m < min_cable_length '
                 '0.1 m',
        'x': [
            ['0x1.c2d849f6d44cfp-17', '0x1.7678c0df47083p-19', '0x1.0ca87557a1c54p-13',
             '-0x1.44d66d9a54335p-14', '-0x1.0dd42887b209bp-16', '0x1.465e7082f5029p-7',
             '0x1.b82fffe8f0dc6p-6', '0x1.6daf0574596c8p-8', '0x1.064f78cf0bc51p-2',
             '-0x1.3d2e05d3569fep-3', '-0x1.078835292e07fp-5', '-0x1.47b3ac8c88ac6p-4'],
            ['0x1.73670baa3c173p-7', '0x1.45f4384fe123fp-9', '0x1.cdc614536b38cp-4',
             '-0x1.1ba77d6faa9e7p-4', '-0x1.0ae1090e3dec2p-6', '-0x1.939f7b33b0796p-6',
             '0x1.6ca8796f2304bp-1', '0x1.506c0444be6dfp-3', '0x1.d8b0dfdefc0f6p+2',
             '-0x1.2798a3a47393dp+2', '-0x1.39250cefebb60p+0', '-0x1.1dbc16439e069p+1'],
            ['0x1.1fb4c9bad48e8p-5', '0x1.1599e7c230490p-7', '0x1.8313328f721cfp-2',
             '-0x1.fd276d3760fb3p-3', '-0x1.597fe4b9e05fdp-4', '-0x1.a00085cd45b0dp-4',
             '0x1.17224bff002dcp+0', '0x1.2c27c7a73b606p-2', '0x1.9a4820732204dp+3',
             '-0x1.349a2bd33edb3p+3', '-0x1.4c814b0f18b4ap+2', '-0x1.c4adc6662c843p+1'],
        ],
        'u': [
            ['0x1.3880000000000p+13', '0x1.d4c0000000000p+13', '0x1.d4c0000000000p+14'],
            ['0x1.3880000000000p+13', '0x1.d4c0000000000p+13', '0x1.d4c0000000000p+14'],
            ['0x1.3880000000000p+13', '0x1.d4c0000000000p+13', '0x1.d4c0000000000p+14'],
        ],
    },
    'scurve': {
        'n': 2001, 'saturated': [0, 0, 0], 'fault': None,
        'x': [
            ['0x0.0p+0', '0x0.0p+0', '0x1.5a9772da019adp-19',
             '0x0.0p+0', '0x0.0p+0', '0x1.47a4d93181121p-7',
             '0x0.0p+0', '0x0.0p+0', '0x1.5265eb0b68abbp-8',
             '0x0.0p+0', '0x0.0p+0', '-0x1.20708cb80fe81p-9'],
            ['0x1.3b044a0057116p-14', '0x1.7c6edf346a3afp-16', '0x1.d53509b9bf31ep-10',
             '-0x1.c5629ecf3007cp-12', '-0x1.11fc049431815p-13', '0x1.2ccc07fccc6dfp-7',
             '0x1.a71c6055a54a3p-8', '0x1.25b76c61e8539p-9', '0x1.a70d637951a80p-4',
             '-0x1.3029b45dbf3e6p-5', '-0x1.a6fd8a0c9bcd7p-7', '-0x1.9523461aff358p-5'],
            ['0x1.d330eac9d0ab7p-4', '0x1.c9583c1e1ce30p-4', '0x1.c7c170270db4cp-3',
             '-0x1.857f9e5120627p-4', '-0x1.7bd8b38d7e339p-4', '-0x1.3b9f822b3d2dcp-7',
             '0x1.ca50cdd92c4e2p-2', '0x1.c3c04f01c755ep-2', '0x1.cf2b1b8936b7cp-1',
             '0x1.8119eb7229cedp-7', '0x1.917555a48e120p-5', '0x1.03b4403a56086p-6'],
            ['0x1.20ac15861f8cep-1', '0x1.1fada1e61a7ffp-1', '0x1.21139248c05a7p+0',
             '-0x1.7c7504a17f673p-4', '-0x1.86a1c9c9282bfp-4', '-0x1.1add44e40b03ap-7',
             '0x1.0ca2d94eeee2ep+0', '0x1.0ca0d4d66798dp+0', '0x1.0a33c76f85e54p+1',
             '-0x1.9d104b1f42075p-7', '-0x1.09c2e7213e082p-7', '-0x1.9f33809270a16p-9'],
            ['0x1.87d6bb2a5d6bcp+0', '0x1.8a4a5de423ee5p+0', '0x1.88f5436ee851ep+1',
             '-0x1.6bf5185c90c6dp-4', '-0x1.91e1d6096ef31p-4', '-0x1.2c56c8e7e30f4p-7',
             '0x1.a44d7e4149f3ap+0', '0x1.bf3128ce945e5p+0', '0x1.bb516c8da800ap+1',
             '0x1.34fc9829f958fp-4', '-0x1.6ecfed259c35bp-10', '-0x1.ea972240216f6p-9'],
        ],
        'u': [
            ['0x1.58d70649f9a6dp+3', '0x1.ed8242f2bb405p+3', '-0x1.dbf14567b3c9fp+13'],
            ['0x1.181359a5db549p+7', '0x1.8e7b5019272b4p+8', '-0x1.ea09a6eb3ebdcp+13'],
            ['0x1.4d6787896a193p+12', '0x1.fa05452e1d573p+12', '-0x1.ae364e25f84cep+13'],
            ['0x1.4a8ddd32f913bp+12', '0x1.e18c4d6de76fbp+12', '-0x1.ac47bd0752614p+13'],
            ['0x1.31f6fe6386b82p+12', '0x1.eff422612e270p+12', '-0x1.a34a9caa31b0cp+13'],
        ],
    },
}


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
    assert [[v.hex() for v in res.x[k]] for k in rows] == want['x']
    assert [[v.hex() for v in res.u[k]] for k in rows] == want['u']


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
