"""Users' controllers: the registry, the interface's hooks and checks, one law everywhere.

Unit tests of spec resolution and parameter checks (parametrised tables), of the runner's
hooks, saturation and faults; then the claims a user relies on: a law defined here runs in
``simulate``, and a lock-step SIL graph running it by file path records the same states, bit
for bit; an exception in a law ends a real run with exit code 1, naming the law.
"""

from __future__ import annotations

import json
from pathlib import Path
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import yaml

from crane_ros.control import ControllerFault, registry
from crane_ros.control.builtin import AfbhsmcLaw, BhsmcLaw, LqrLaw
from crane_ros.control.pipeline import ControllerConfig
from crane_ros.control.simulate import make_controller, paper_initial_state, simulate
from crane_ros.parameters.fields import ParameterError

MS = 1_000_000
EXAMPLE = Path(__file__).resolve().parents[1] / 'examples' / 'pd_antisway.py'

#: A user's law, as a user writes it: no crane_ros import, hooks by name only.
PLUGIN = textwrap.dedent('''
    import math

    class SlidingPd:
        """PD towards the reference with feed-forward; counts its hook calls."""

        def __init__(self, model, kp: float = 4000.0, kd: float = 6000.0,
                     fail_at: float | None = None, answer: str = 'efforts'):
            self.model, self.kp, self.kd = model, kp, kd
            self.fail_at, self.answer = fail_at, answer
            self.calls = {'reset': 0, 'restart': 0, 'on_target': 0}

        def reset(self, x0, ref):
            self.calls['reset'] += 1

        def restart(self, x, ref):
            self.calls['restart'] += 1

        def on_target(self, target):
            self.calls['on_target'] += 1
            self.last_target = target

        def diagnostics(self):
            return {'kp [N/m]': self.kp}

        def step(self, t, x, ref):
            if self.fail_at is not None and t >= self.fail_at:
                raise ZeroDivisionError('gain schedule ran out')
            if self.answer == 'nan':
                return [math.nan, 0.0, 0.0]
            if self.answer == 'two':
                return [0.0, 0.0]
            m = self.model
            u = [self.kp * (ref.pos[i] - x[i]) + self.kd * (ref.vel[i] - x[6 + i])
                 for i in range(3)]
            u[2] += -m.m_c * m.g * m.r * math.cos(x[3]) * math.cos(x[4])
            return u
''')


@pytest.fixture(scope='module')
def plugin(tmp_path_factory) -> str:
    """The spec of :data:`PLUGIN` written to a file: ``/abs/path/plugin.py:SlidingPd``."""
    path = tmp_path_factory.mktemp('plugin') / 'plugin.py'
    path.write_text(PLUGIN)
    return f'{path}:SlidingPd'


def _controller(spec: str, **params):
    return make_controller(spec, controller_params=json.dumps(params) if params else '')


# ----------------------------------------------------------------------------- registry

@pytest.mark.parametrize('spec, cls', [
    ('bhsmc', BhsmcLaw), ('afbhsmc', AfbhsmcLaw), ('lqr', LqrLaw),
    ('crane_ros.control.builtin:LqrLaw', LqrLaw)])
def test_built_ins_resolve_through_the_entry_points_like_any_spec(spec, cls):
    assert registry.resolve(spec).cls is cls
    assert {'bhsmc', 'afbhsmc', 'lqr', 'external'} <= set(registry.registered())


def test_a_file_spec_loads_the_class(plugin):
    law = registry.resolve(plugin)
    assert law.name == 'SlidingPd' and set(law.parameters) == {'kp', 'kd', 'fail_at', 'answer'}


@pytest.mark.parametrize('spec, reason', [
    ('pid', "no controller registered as 'pid' (registered: afbhsmc, bhsmc, lqr, external"),
    ('no_such_module_xyz:Law', "cannot import 'no_such_module_xyz'"),
    ('crane_ros.control.builtin:NoLaw', "has no 'NoLaw'"),
    ('crane_ros.control.builtin:math', 'is not a class with a step(t, x, ref) method'),
    ('/nonexistent/law.py:Law', "no file '/nonexistent/law.py'"),
    ('external', 'outside the graph'),
])
def test_a_bad_spec_is_refused_naming_the_reason(spec, reason):
    with pytest.raises(ParameterError, match="parameter 'controller_type'") as err:
        registry.resolve(spec)
    assert reason in str(err.value)


def test_a_file_that_fails_to_load_is_refused_with_its_error(tmp_path):
    path = tmp_path / 'broken.py'
    path.write_text('raise ImportError("numpy too old")\n')
    with pytest.raises(ParameterError, match='failed to load: ImportError: numpy too old'):
        registry.resolve(f'{path}:Law')


@pytest.mark.parametrize('params, text', [
    ({'kq': 1.0}, "controller_params.kq': SlidingPd takes no parameter 'kq' (it takes: kp, kd"),
    ({'kp': 'fast'}, "controller_params.kp': SlidingPd expects float, got 'fast'"),
    ({'kp': True}, "controller_params.kp': SlidingPd expects float, got True"),
    ({'answer': 3}, "controller_params.answer': SlidingPd expects str, got 3"),
])
def test_bad_parameters_are_refused_naming_the_key(plugin, params, text):
    with pytest.raises(ParameterError) as err:
        ControllerConfig(controller_type=plugin, controller_params=json.dumps(params))
    assert text in str(err.value)


@pytest.mark.parametrize('params, expected', [
    ({'kp': 3}, {'kp': 3.0}), ({'fail_at': None}, {'fail_at': None}),
    ({'fail_at': 2}, {'fail_at': 2.0})])
def test_parameters_are_converted_to_their_annotation(plugin, params, expected):
    assert registry.check_params(registry.resolve(plugin), params) == expected
    assert isinstance(registry.check_params(registry.resolve(plugin), params).get('kp', 1.0),
                      float)


@pytest.mark.parametrize('text', ['[1, 2]', 'kp: [', '{1: 2}'])
def test_controller_params_must_be_a_mapping(text):
    with pytest.raises(ParameterError, match="parameter 'controller_params'"):
        registry.parse_law_params(text)


def test_a_required_parameter_must_be_given(tmp_path):
    path = tmp_path / 'needs.py'
    path.write_text('class Law:\n    def __init__(self, model, mass):\n        pass\n'
                    '    def step(self, t, x, ref):\n        return [0, 0, 0]\n')
    with pytest.raises(ParameterError, match=r"controller_params\.mass': Law needs it"):
        registry.check_params(registry.resolve(f'{path}:Law'), {})


def test_relative_file_specs_become_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert registry.absolute_spec('laws/pd.py:Pd') == f'{tmp_path / "laws" / "pd.py"}:Pd'
    assert registry.absolute_spec('pkg.mod:Cls') == 'pkg.mod:Cls'
    assert registry.absolute_spec('bhsmc') == 'bhsmc'


def test_only_adaptive_laws_get_the_tuner(plugin):
    assert registry.is_adaptive('afbhsmc')
    assert not registry.is_adaptive('bhsmc') and not registry.is_adaptive(plugin)
    assert not registry.is_adaptive('external')


# ----------------------------------------------------------------------------- runner

def test_hooks_are_called_at_start_target_setpoint_and_gap(plugin):
    ctl = _controller(plugin)
    law = ctl.runner.law
    x = list(paper_initial_state())
    ctl.push_setpoint(5 * MS, {0: 1.0})                  # accepted now, applies at 5 ms
    assert law.calls == {'reset': 0, 'restart': 0, 'on_target': 1}
    for k in range(6):
        ctl.step(k * MS, x)
    assert law.calls == {'reset': 2, 'restart': 0, 'on_target': 1}   # start + setpoint
    ctl.step(400 * MS, x)                                  # past resync_gap: re-planned
    assert law.calls['restart'] == 1
    assert ctl.runner.diagnostics()['kp [N/m]'] == 4000.0
    assert ctl.runner.diagnostics()['law cpu p50 [us]'] > 0.0


@pytest.mark.parametrize('params, code, text', [
    ({'fail_at': 0.002}, 'law_error',
     'SlidingPd.step raised ZeroDivisionError: gain schedule ran out at t = 0.002 s'),
    ({'answer': 'nan'}, 'non_finite', 'SlidingPd.step returned [nan, 0.0, 0.0] at t = 0.000'),
    ({'answer': 'two'}, 'bad_output', 'SlidingPd.step returned 2 values at t = 0.000 s'),
])
def test_a_failing_law_is_a_fault_naming_it(plugin, params, code, text):
    ctl = _controller(plugin, **params)
    x = list(paper_initial_state())
    with pytest.raises(ControllerFault) as err:
        for k in range(5):
            ctl.step(k * MS, x)
    assert err.value.code == code and text in err.value.message


def test_efforts_are_saturated_and_counted(plugin):
    ctl = _controller(plugin, kp=1e9)
    x = list(paper_initial_state())
    ctl.step(0, x)
    x[0] = -1.0                         # 1 m behind its hold position: a huge PD demand
    out = ctl.step(MS, x)
    assert out.u[0] == ctl.config.u_max[0] and out.demand[0] > 1e8
    assert out.saturated[0] and ctl.runner.saturated_steps[0] == 1


def test_the_example_law_moves_the_crane_without_residual_swing():
    """The worked example of docs/controllers.md: 5.1 on target, little swing left."""
    ctl = make_controller(f'{EXAMPLE}:PdAntiSway')
    res = simulate(ctl, paper_initial_state(), 20.0, [(0.0, {0: 10.0, 1: 10.0, 2: 15.0})])
    assert res.fault is None
    assert np.abs(res.x[-1, :3] - [10.0, 10.0, 15.0]).max() < 0.01
    spatial = np.degrees(np.arccos(np.cos(res.x[:, 3]) * np.cos(res.x[:, 4])))
    assert spatial.max() < 8.0 and spatial[-2000:].max() < 0.05


# ----------------------------------------------------------------------------- the SIL

def _scenario(tmp_path: Path, controller: dict, duration: float = 2.0) -> Path:
    data = {'name': 'plugin', 'mode': 'lockstep', 'duration': duration, 'seed': 3,
            'controller': controller, 'initial_state': [0, 0, 5.0, 0, 0, 0],
            'setpoints': [{'t': 0.0, 'trolley_x': 1.0}, {'t': 1.0, 'bridge_y': 0.5}]}
    path = tmp_path / 'plugin.yaml'
    path.write_text(yaml.safe_dump(data))
    return path


def _crane_sil(*args: str, env: dict) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', *args], env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.slow
@pytest.mark.integration
def test_a_lockstep_graph_running_the_plugin_equals_the_pure_loop(tmp_path, plugin):
    from rosgraph import ros_env
    from test_kernel import _by_stamp, _params

    from crane_ros.contract import names
    from crane_ros.contract.cdr import decode_joint_state
    from crane_ros.control.pipeline import Controller

    env = {k: v for k, v in ros_env(tmp_path).items() if k != 'ROS_DOMAIN_ID'}
    out = tmp_path / 'runs'
    proc = _crane_sil('run', str(_scenario(tmp_path, {'type': plugin, 'params': {'kp': 5000}})),
                      '--out', str(out), '--no-analysis', env=env)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    (run_dir,) = [d for d in out.iterdir() if d.is_dir()]
    assert run_dir.name.startswith('plugin-SlidingPd-')
    crane, plant, cfg, gains, ctl_crane, _ = _params(run_dir)
    assert cfg.controller_type == plugin and cfg.law_params == {'kp': 5000}
    bag = run_dir / 'bag'
    setpoints = []
    for stamp, data in sorted(_by_stamp(bag, names.TOPIC_SETPOINT).items()):
        msg = decode_joint_state(data)
        setpoints.append((stamp * 1e-9, {names.ACTUATED_JOINTS.index(n): v
                                         for n, v in zip(msg.name, msg.position)}))
    res = simulate(Controller(cfg, gains, ctl_crane), [*plant.initial_state,
                                                       *plant.initial_velocity],
                   2.0, setpoints=setpoints, crane=crane, plant=plant)
    joints = _by_stamp(bag, names.TOPIC_JOINT_STATES)
    swings = _by_stamp(bag, names.TOPIC_SWING_STATES)
    worst, checked = 0.0, 0
    for k in range(len(res.t)):
        if k * MS in joints and k * MS in swings:
            j, s = decode_joint_state(joints[k * MS]), decode_joint_state(swings[k * MS])
            graph_x = np.array([*j.position, *s.position, *j.velocity, *s.velocity])
            worst = max(worst, float(np.abs(graph_x - res.x[k]).max()))
            checked += 1
    assert checked >= 1900 and worst <= 1e-9, (checked, worst)
    assert 0.3 < res.x[-1, 0] < 1.05          # it moved the trolley towards its 1 m target


@pytest.mark.slow
@pytest.mark.integration
def test_an_exception_in_the_plugin_ends_the_run_naming_it(tmp_path, plugin):
    from rosgraph import ros_env
    env = {k: v for k, v in ros_env(tmp_path).items() if k != 'ROS_DOMAIN_ID'}
    out = tmp_path / 'runs'
    sc = _scenario(tmp_path, {'type': plugin, 'params': {'fail_at': 0.5}})
    proc = _crane_sil('run', str(sc), '--out', str(out), '--no-analysis', env=env)
    assert proc.returncode == 1, proc.stdout[-2000:]
    assert ('law_error: SlidingPd.step raised ZeroDivisionError: gain schedule ran out at '
            't = 0.500 s') in proc.stderr.splitlines()[-1]      # the last line says why
    (run_dir,) = [d for d in out.iterdir() if d.is_dir()]
    assert (run_dir / 'bag' / 'metadata.yaml').is_file()        # the bag was finalised


def test_bad_controller_options_are_refused_before_anything_starts(tmp_path, plugin):
    env = {'PATH': '/usr/bin:/bin', 'HOME': str(tmp_path)}
    proc = _crane_sil('run', 'paper_5_1_step', '--controller', plugin, '--controller-param',
                      'kq=2', '--out', str(tmp_path), env=env)
    assert proc.returncode == 2
    assert "controller.params.kq: SlidingPd takes no parameter 'kq'" in proc.stderr
    proc = _crane_sil('run', 'paper_5_1_step', '--controller-param', 'oops',
                      '--out', str(tmp_path), env=env)
    assert proc.returncode == 2 and 'expected KEY=VALUE' in proc.stderr
    assert not any(tmp_path.glob('paper_5_1_step-*'))
