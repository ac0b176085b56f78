"""Runs you can see: scene geometry and node, load_bag API, animate, plots, Foxglove layout."""

from __future__ import annotations

import json
import math
from pathlib import Path
import subprocess
import sys

from bag_synth import SETPOINT, signals, write_synthetic_bag
from hypothesis import given, settings
from hypothesis import strategies as st
import numpy as np
import pytest

from crane_ros.analysis.scene import (
    CONTRACT_TO_CRANE,
    crane_segments,
    scene_from_cdr,
    scene_markers,
    SceneParams,
    SceneSampler,
    to_crane_frame,
)
from crane_ros.bag import BagFormatError, load_bag, RunArrays
from crane_ros.bag.dataset import (
    controller_name,
    disturbance_windows,
    effort_limits,
    initial_target,
    STATE_COLUMNS,
)
from crane_ros.contract import cdr, names
from crane_ros.parameters.fields import ParameterError

REPO = Path(__file__).resolve().parent.parent

RUN_INFO = {
    'scenario': {'name': 'synthetic_5_1', 'setpoints': [
        {'t': 0.0, 'trolley_x': 2.0, 'bridge_y': 1.5, 'drum_psi': 0.8}],
        'initial_state': [0, 0, 0, 0, 0, 0]},
    'parameters': {
        'crane_plant': {'ros__parameters': {'effort_limit': [12e3, 15e3, 30e3]}},
        'crane_controller': {'ros__parameters': {
            'controller_type': 'afbhsmc', 'gain_set': 'tuned', 'u_max': [10e3, 16e3, 30e3],
            'initial_target': [2.0, 1.5, 0.8]}}},
}


@pytest.fixture(scope='module')
def bag(tmp_path_factory):
    d = tmp_path_factory.mktemp('visual')
    write_synthetic_bag(d / 'run' / 'bag', 1.0, disturbance=0.2, run_info=RUN_INFO)
    return d / 'run' / 'bag'


# ----------------------------------------------------------------------------- scene (pure)

def test_scene_markers_geometry():
    p = SceneParams()
    specs = scene_markers(3.0, 4.0, (3.5, 4.2, 6.0), p)
    assert [s.ns for s in specs] == ['rails', 'bridge', 'trolley', 'cable', 'payload']
    assert len({s.id for s in specs}) == len(specs)
    by = {s.ns: s for s in specs}
    assert by['cable'].points == ((3.0, 4.0, 0.0), (3.5, 4.2, 6.0))
    assert by['payload'].points == ((3.5, 4.2, 6.0),)
    assert by['trolley'].points == ((3.0, 4.0, 0.0),)
    assert all(pt[1] == 4.0 and pt[2] == 0.0 for pt in by['bridge'].points)
    rails = by['rails'].points
    assert len(rails) == 4 and {pt[0] for pt in rails} == set(p.x_range)
    # drawn z up in frame crane: the payload is below the bridge
    assert to_crane_frame((3.5, 4.2, 6.0))[2] < to_crane_frame((3.0, 4.0, 0.0))[2]
    assert CONTRACT_TO_CRANE == (1.0, 0.0, 0.0, 0.0)


def test_scene_extends_to_a_crane_outside_the_drawn_range():
    seg = crane_segments(40.0, -5.0, (40.0, -5.0, 3.0), SceneParams())
    bridge = next(s for s in seg if s.part == 'bridge')
    assert max(bridge.a[0], bridge.b[0]) >= 40.0
    assert min(s.a[1] for s in seg if s.part == 'rail') <= -5.0


@pytest.mark.parametrize('x,y,payload', [
    (math.nan, 0.0, (0, 0, 1)), (0.0, math.inf, (0, 0, 1)), (0.0, 0.0, (0, math.nan, 1)),
    (0.0, 0.0, (0, 1)),
])
def test_scene_refuses_non_finite_state(x, y, payload):
    with pytest.raises(ValueError):
        scene_markers(x, y, payload)


@pytest.mark.parametrize('kw,name', [
    ({'rate': 0.0}, 'rate'), ({'rate': math.nan}, 'rate'), ({'x_range': (5.0, 1.0)}, 'x_range'),
    ({'y_range': (0.0,)}, 'y_range'), ({'payload_size': -1.0}, 'payload_size'),
    ({'queue_depth': 1}, 'queue_depth'), ({'rail_depth': math.inf}, 'rail_depth'),
])
def test_scene_params_refused_naming_the_parameter(kw, name):
    with pytest.raises(ParameterError, match=f"'{name}"):
        SceneParams(**kw)


def test_scene_from_cdr_round_trip():
    js = cdr.joint_state(7, names.ACTUATED_JOINTS, [1.5, 2.5, 3.5], [0, 0, 0], [0, 0, 0])
    pl = cdr.point_stamped(7, (1.6, 2.4, 5.0))
    assert scene_from_cdr(js, pl) == (1.5, 2.5, (1.6, 2.4, 5.0))
    with pytest.raises(ValueError, match='trolley_x'):
        scene_from_cdr(cdr.joint_state(7, ['a'], [1.0]), pl)
    with pytest.raises(ValueError):
        scene_from_cdr(b'\x00\x01', pl)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(1, 60), min_size=1, max_size=40), st.integers(0, 5))
def test_sampler_draws_one_scene_per_period_of_graph_time(batches, lag):
    """Whatever the batching of the taken messages (and a payload that lags), the scenes are
    exactly one per period of the stamps, each joined with its own payload."""
    period = 25_000_000
    s = SceneSampler(period)
    k, drawn = 0, []
    pending: list[int] = []
    for n in batches:
        for _ in range(n):
            stamp = k * 1_000_000
            s.add_state(stamp, b'js%d' % k)
            pending.append(k)
            k += 1
        for j in pending[:max(0, len(pending) - lag)]:
            s.add_payload(j * 1_000_000, b'pl%d' % j)
        pending = pending[max(0, len(pending) - lag):]
        drawn += s.due()
    stamps = [d[0] for d in drawn]
    assert stamps == list(range(0, stamps[-1] + 1, period)) if stamps else True
    assert all(d[1] == b'js%d' % (d[0] // 1_000_000) and d[2] == b'pl%d' % (d[0] // 1_000_000)
               for d in drawn)


# ----------------------------------------------------------------------------- load_bag

def test_load_bag_joins_on_state_stamps(bag):
    run = load_bag(bag.parent)                     # a run directory works too
    s = signals(1.0, disturbance=0.2)
    assert isinstance(run, RunArrays) and len(run) == len(s['t'])
    assert run.x.shape == (len(run), 12) and len(STATE_COLUMNS) == 12
    np.testing.assert_allclose(run.t, s['t'])
    np.testing.assert_allclose(run.x[:, :3], s['pos'])
    np.testing.assert_allclose(run.x[:, 3:6], s['swing'])
    np.testing.assert_allclose(run.u, s['u'])
    np.testing.assert_allclose(run.reference, s['ref'])
    np.testing.assert_allclose(run.lambda1, np.tile([1.0, 2.0, 3.0], (len(run), 1)))
    np.testing.assert_allclose(run.surfaces, s['surf'])
    np.testing.assert_allclose(run.payload[:, 2], 10.0)
    # the setpoint from t = 0: the run info's initial target, then the bag's message
    np.testing.assert_allclose(run.setpoint[0], SETPOINT)
    np.testing.assert_allclose(run.setpoint[-1], SETPOINT)
    # disturbance held from its edge (half-way) on
    assert run.disturbance[0, 1] == 0.0 and run.disturbance[-1, 1] == 500.0
    assert run.scenario == 'synthetic_5_1' and run.controller == 'afbhsmc'
    assert run.effort_limit == (10e3, 15e3, 30e3)
    assert run.faults and 'synthetic fault' in run.faults[0][1]
    assert run[names.TOPIC_JOINT_STATES] is run.topics[names.TOPIC_JOINT_STATES]


def test_load_bag_missing_command_is_nan(tmp_path):
    write_synthetic_bag(tmp_path / 'b', 0.1, missed=[3, 7])
    run = load_bag(tmp_path / 'b')
    assert np.isnan(run.u[[3, 7]]).all() and np.isfinite(run.u[[0, 4, 8]]).all()


@pytest.mark.slow
def test_pandas_frames(bag):
    import pandas as pd
    run = load_bag(bag)
    frames = run.frames()
    js = frames[names.TOPIC_JOINT_STATES]
    assert isinstance(js, pd.DataFrame) and len(js) == len(run)
    assert {'t', 'stamp_ns', 'position_trolley_x', 'effort_drum_psi'} <= set(js.columns)
    assert 'text' in frames[names.TOPIC_FAULT]
    df = run.dataframe()
    assert df.index.name == 't' and len(df) == len(run)
    np.testing.assert_allclose(df['trolley_x'].to_numpy(), run.x[:, 0])
    assert {'u_bridge_y', 'lambda1_a', 'setpoint_drum_psi', 'payload_z'} <= set(df.columns)


def test_load_bag_without_states_is_a_clear_error(tmp_path):
    from crane_ros.bag.recording import contract_qos
    from crane_ros.bag.writer import BagWriter
    w = BagWriter(tmp_path / 'nostates')
    w.add_topic(names.TOPIC_FAULT, names.TOPIC_TYPES[names.TOPIC_FAULT],
                contract_qos(names.TOPIC_FAULT))
    w.write(names.TOPIC_FAULT, cdr.string('x: y: z'), 1)
    w.close()
    with pytest.raises(BagFormatError, match='no /crane/joint_states'):
        load_bag(tmp_path / 'nostates')


@pytest.mark.parametrize('info,limits,target,ctrl', [
    ({}, None, None, ''),
    (RUN_INFO, (10e3, 15e3, 30e3), (2.0, 1.5, 0.8), 'afbhsmc'),
    ({'parameters': {'crane_controller': {'ros__parameters': {
        'controller_type': 'bhsmc', 'gain_set': 'paper', 'u_max': [1, 'x', 3]}}}},
     None, None, 'bhsmc/paper'),
    ({'scenario': {'controller': {'type': 'lqr'}, 'initial_state': [1, 2, 3, 0, 0, 0],
                   'setpoints': [{'t': 0.0, 'trolley': 5.0}]}}, None, (5.0, 2.0, 3.0), 'lqr'),
    ({'scenario': {'setpoints': [{'t': 3.0, 'trolley_x': 5.0}]}}, None, None, ''),
])
def test_run_info_helpers(info, limits, target, ctrl):
    assert effort_limits(info) == limits
    assert initial_target(info) == target
    assert controller_name(info) == ctrl


def test_disturbance_windows(bag):
    from crane_ros.bag.reader import read_bag
    win = disturbance_windows(read_bag(bag))
    assert win['trolley_x'] == [] and win['drum_psi'] == []
    (t_on, t_off), = win['bridge_y']
    assert t_on == pytest.approx(0.5) and t_off == pytest.approx(0.999)


@pytest.mark.slow
def test_example_script_rebuilds_fig_5_1(bag, tmp_path):
    out = tmp_path / 'fig.png'
    r = subprocess.run([sys.executable, str(REPO / 'scripts' / 'fig_5_1_from_bag.py'),
                        str(bag), '--out', str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    from matplotlib.image import imread
    img = imread(out)
    assert img.shape[0] >= 400 and img[..., :3].std() > 0.01
    r = subprocess.run([sys.executable, str(REPO / 'scripts' / 'fig_5_1_from_bag.py'),
                        str(tmp_path / 'nothing')], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and 'no such bag' in r.stderr


# ----------------------------------------------------------------------------- plots

@pytest.mark.slow
def test_plots_name_controller_show_limits_and_skip_surfaces_for_lqr(bag, tmp_path):
    """A law without sliding surfaces (the LQR, most users' laws) publishes zeros there: no
    phase or norm plots, n/a in the table, whatever the controller's name."""
    from crane_ros.analysis.plots import FIGURES, plot_runs
    from crane_ros.bag.reader import read_bag
    from crane_ros.contract import names
    data = read_bag(bag)
    paths = plot_runs({'bag': data}, tmp_path / 'a')
    assert [p.stem for p in paths] == list(FIGURES)
    data.get(names.TOPIC_SURFACES).fields['data'][:] = 0.0
    paths = plot_runs({'bag': data}, tmp_path / 'b')
    assert 'phase' not in [p.stem for p in paths] and 'norms' not in [p.stem for p in paths]
    from crane_ros.metrics import metric_table, run_metrics
    table = metric_table({'lqr': run_metrics(data)})
    surface_rows = [ln for ln in table.splitlines() if '| s1 1-norm ' in ln]
    assert surface_rows and all(ln.rstrip(' |').endswith('n/a') for ln in surface_rows)


def test_plot_titles_and_legends(bag):
    from crane_ros.analysis.plots import _run_label, _title
    from crane_ros.bag.reader import read_bag
    data = read_bag(bag)
    assert _run_label('bag', data) == 'afbhsmc'
    assert _run_label('run2', data) == 'run2 (afbhsmc)'
    assert _title('states', {'bag': data}).endswith('synthetic_5_1 - afbhsmc')


# ----------------------------------------------------------------------------- animate

@pytest.mark.slow
def test_animate_gif(bag, tmp_path):
    from PIL import Image

    from crane_ros.analysis.animate import animate
    res = animate(load_bag(bag), tmp_path / 'a.gif', speed=0.5, fps=10, size=(4, 2), dpi=50)
    assert res.frames == 21 and res.path.stat().st_size == res.size_bytes > 0
    with Image.open(res.path) as im:
        assert im.n_frames == 21 and im.size == (200, 100)


@pytest.mark.parametrize('speed,fps', [(0.0, 10), (-1.0, 10), (math.nan, 10), (math.inf, 10),
                                       (1.0, 0), (1.0, 61)])
def test_frame_times_refuse_bad_options(speed, fps):
    from crane_ros.analysis.animate import AnimationError, frame_times
    with pytest.raises(AnimationError, match='--speed' if fps == 10 else '--fps'):
        frame_times(0.0, 1.0, speed, fps)


def test_mp4_without_ffmpeg_is_a_clear_error(bag, tmp_path, monkeypatch):
    import shutil

    from crane_ros.analysis import animate as anim
    monkeypatch.setattr(shutil, 'which', lambda name: None)
    with pytest.raises(anim.AnimationError, match='ffmpeg'):
        anim.animate(load_bag(bag), tmp_path / 'a.mp4')
    with pytest.raises(anim.AnimationError, match=r'\.gif or \.mp4'):
        anim.animate(load_bag(bag), tmp_path / 'a.avi')


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, '-m', 'crane_ros.cli.main', *args],
                          capture_output=True, text=True, timeout=120)


@pytest.mark.slow
def test_animate_cli(bag, tmp_path):
    out = tmp_path / 'cli.gif'
    r = _cli('animate', str(bag), '--out', str(out), '--speed', '1', '--fps', '4')
    assert r.returncode == 0, r.stderr
    assert out.is_file() and 'animation:' in r.stdout and '5 frames' in r.stdout


@pytest.mark.slow
@pytest.mark.parametrize('case', ['missing', 'plain file', 'no states', 'speed 0',
                                  'speed nan', 'speed text', 'bad suffix'])
def test_animate_cli_bad_input_exit_2(case, bag, tmp_path):
    target, extra = str(bag), []
    if case == 'missing':
        target = str(tmp_path / 'nope')
    elif case == 'plain file':
        (tmp_path / 'f.txt').write_text('not a bag')
        target = str(tmp_path / 'f.txt')
    elif case == 'no states':
        test_load_bag_without_states_is_a_clear_error(tmp_path)
        target = str(tmp_path / 'nostates')
    elif case.startswith('speed'):
        extra = ['--speed', {'speed 0': '0', 'speed nan': 'nan', 'speed text': 'fast'}[case]]
    out = str(tmp_path / ('x.avi' if case == 'bad suffix' else 'x.gif'))
    r = _cli('animate', target, '--out', out, *extra)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert 'error' in r.stderr and 'Traceback' not in r.stderr
    assert not Path(out).exists()


# ----------------------------------------------------------------------------- Foxglove

def _layout_topics(layout: dict) -> set[str]:
    topics: set[str] = set()
    for panel in layout['configById'].values():
        for path in panel.get('paths', []):
            topics.add(path['value'].split('.', 1)[0])
        topics.update(panel.get('topics', {}))
    return topics


def test_foxglove_layout_names_only_recorded_topics(bag):
    from crane_ros.bag.reader import bag_info
    layout = json.loads((REPO / 'config' / 'foxglove' / 'crane_layout.json').read_text())
    topics = _layout_topics(layout)
    assert {names.TOPIC_SCENE, names.TOPIC_JOINT_STATES, names.TOPIC_LAMBDA1,
            names.TOPIC_REFERENCE, names.TOPIC_SWING_STATES} <= topics
    assert topics <= set(names.ALL_TOPICS)
    assert topics <= set(bag_info(bag).topics)
    # every panel of the tree is configured and vice versa
    def leaves(node):
        return [node] if isinstance(node, str) else leaves(node['first']) + leaves(
            node['second'])
    assert sorted(leaves(layout['layout'])) == sorted(layout['configById'])


def test_recorder_records_the_scene_by_default():
    import yaml

    from crane_ros.bag.recording import RecorderParams
    assert names.TOPIC_SCENE in RecorderParams().topics
    shipped = yaml.safe_load((REPO / 'config' / 'recorder.yaml').read_text())
    assert names.TOPIC_SCENE in shipped['crane_recorder']['ros__parameters']['topics']
    shipped = yaml.safe_load((REPO / 'config' / 'scene.yaml').read_text())
    from crane_ros.parameters.fields import from_dict
    assert from_dict(SceneParams, shipped['crane_scene']['ros__parameters']) == SceneParams()


def test_launcher_starts_the_scene_when_recording_and_counts_it():
    from crane_ros.launcher import graph, runner
    from crane_ros.runconfig.scenario import load_scenario
    sc = load_scenario(REPO / 'config' / 'scenarios' / 'paper_5_1_step.yaml')
    assert 'scene' in runner._nodes_for(sc, True)
    assert 'scene' not in runner._nodes_for(sc, False)
    assert graph.JOINT_STATE_SUBSCRIPTIONS['scene'] == 1
    wanted = runner._nodes_for(sc, True)
    params = graph.build_params(sc, min_subscribers=0)
    exp, nodes = runner._expectations(wanted, params)
    assert exp[names.TOPIC_SCENE] == (1, 1) and 'crane_scene' in nodes
    assert graph.parse_layout('plant,controller;recorder,scene')[1] == ('recorder', 'scene')


# ----------------------------------------------------------------------------- the node

@pytest.mark.integration
def test_scene_node_draws_the_published_states_at_its_rate(rosenv, procs, tmp_path):
    from geometry_msgs.msg import PointStamped
    from rosgraph import GraphProbe, python_cmd, wait_for
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    from crane_ros.nodes.qos import QOS_PUBLISH_DEEP

    with GraphProbe(rosenv) as probe:
        got = probe.collect(MarkerArray, names.TOPIC_SCENE)
        pub_js = probe.node.create_publisher(JointState, names.TOPIC_JOINT_STATES,
                                             QOS_PUBLISH_DEEP)
        pub_pl = probe.node.create_publisher(PointStamped, names.TOPIC_PAYLOAD,
                                             QOS_PUBLISH_DEEP)
        node = procs.start(python_cmd('crane_ros.nodes.scene_node', '--ros-args', '-p',
                                      'rate:=50.0'), rosenv, 'scene')
        assert wait_for(lambda: pub_js.get_subscription_count() > 0
                        and pub_pl.get_subscription_count() > 0
                        and probe.node.count_publishers(names.TOPIC_SCENE) > 0, 20.0), \
            node.output()
        n = 500          # 0.5 s of stamps, published in 10 bursts
        for burst in range(10):
            for k in range(burst * 50, burst * 50 + 50):
                x = 0.01 * k
                pub_js.publish(cdr.joint_state(k * 1_000_000, names.ACTUATED_JOINTS,
                                               [x, 2 * x, 5.0], [0] * 3, [0] * 3))
                pub_pl.publish(cdr.point_stamped(k * 1_000_000, (x, 2 * x, 1.5)))
            # the scenes of this burst's stamps before the next (never more than 50 queued)
            due = (burst * 50 + 49) // 20 + 1
            assert wait_for(lambda d=due: len(got) >= d, 20.0), (len(got), node.output())
    stamps = [m.markers[0].header.stamp.nanosec for m in got]
    assert stamps == list(range(0, stamps[-1] + 1, 20_000_000))[:len(stamps)]
    last = got[-1]
    k = stamps[-1] // 1_000_000
    payload = next(m for m in last.markers if m.ns == 'payload')
    assert payload.header.frame_id == 'crane'
    assert (payload.points[0].x, payload.points[0].y, payload.points[0].z) == pytest.approx(
        (0.01 * k, 0.02 * k, 1.5))
    assert len(stamps) == n // 20


def test_scene_in_a_bag_reads_with_independent_readers(tmp_path):
    from bag_publisher import expected
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    from crane_ros.bag.reader import read_raw
    from crane_ros.bag.recording import contract_qos
    from crane_ros.bag.writer import BagWriter

    bag = tmp_path / 'scene'
    with BagWriter(bag) as w:
        w.add_topic(names.TOPIC_SCENE, names.TOPIC_TYPES[names.TOPIC_SCENE],
                    contract_qos(names.TOPIC_SCENE))
        for k in range(5):
            w.write(names.TOPIC_SCENE, expected(names.TOPIC_SCENE, 25 * k), 10**18 + k)
    # publish time = the first marker's stamp (a MarkerArray has no header of its own)
    assert [m.publish_time for m in read_raw(bag)] == [25_000_000 * k for k in range(5)]
    with open(bag / 'scene_0.mcap', 'rb') as f:
        decoded = [d for _, _, _, d in make_reader(
            f, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
    assert [m.ns for m in decoded[-1].markers] == ['rails', 'bridge', 'trolley', 'cable',
                                                   'payload']
    assert decoded[-1].markers[4].points[0].z == pytest.approx(10.1)
    assert decoded[-1].markers[0].header.frame_id == 'crane'
    with AnyReader([bag]) as reader:
        msgs = [reader.deserialize(raw, con.msgtype) for con, _, raw in reader.messages()]
    assert len(msgs) == 5 and msgs[-1].markers[3].points[1].x == pytest.approx(0.1)


def test_crane_graph_knows_the_scene_node():
    from crane_ros.nodes.container import factories
    from crane_ros.nodes.scene_node import SceneNode
    assert factories(['scene']) == [SceneNode]


def test_packed_marker_array_equals_rclpy_message():
    from rclpy.serialization import deserialize_message, serialize_message
    from visualization_msgs.msg import MarkerArray

    from crane_ros.analysis.scene import encode_marker_array
    from crane_ros.nodes.scene_node import marker_array
    specs = scene_markers(1.5, -2.5, (1.6, -2.4, 5.0))
    packed = encode_marker_array(specs, 12_345_678_901)
    ref = bytes(serialize_message(marker_array(specs, 12_345_678_901)))
    assert len(packed) == len(ref)            # same layout (rclpy leaves padding unset)
    msg = deserialize_message(packed, MarkerArray)
    assert msg == deserialize_message(ref, MarkerArray)
    assert msg.markers[4].points[0].z == 5.0 and msg.markers[2].pose.orientation.x == 1.0
    assert msg.markers[0].header.stamp.sec == 12 and msg.markers[0].header.frame_id == 'crane'
    assert deserialize_message(encode_marker_array([], 0), MarkerArray).markers == []


def test_marker_array_definition_is_complete():
    from crane_ros.bag.msgdefs import message_definition
    text = message_definition(names.TOPIC_TYPES[names.TOPIC_SCENE])
    for dep in ('visualization_msgs/Marker', 'visualization_msgs/MeshFile',
                'visualization_msgs/UVCoordinate', 'sensor_msgs/CompressedImage',
                'geometry_msgs/Pose', 'std_msgs/ColorRGBA', 'builtin_interfaces/Duration'):
        assert f'MSG: {dep}\n' in text, dep


def test_without_visualization_msgs_the_scene_is_left_out(monkeypatch):
    import importlib.util

    from crane_ros.launcher import graph
    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, 'find_spec',
                        lambda name, *a: None if name == 'visualization_msgs' else real(name, *a))
    assert 'scene' not in graph.available_nodes() and 'recorder' in graph.available_nodes()
    params = {'crane_recorder': {'ros__parameters': {'topics': list(names.ALL_TOPICS)}}}
    graph.prune_recorded_topics(params, {'plant', 'controller', 'recorder', 'scene'})
    assert names.TOPIC_SCENE in params['crane_recorder']['ros__parameters']['topics']
    graph.prune_recorded_topics(params, {'plant', 'controller', 'recorder'})
    topics = params['crane_recorder']['ros__parameters']['topics']
    assert names.TOPIC_SCENE not in topics and len(topics) == len(names.ALL_TOPICS) - 1
    params = {'crane_recorder': {'ros__parameters': {}}}
    graph.prune_recorded_topics(params, {'recorder'})
    assert names.TOPIC_SCENE not in params['crane_recorder']['ros__parameters']['topics']
