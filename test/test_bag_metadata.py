"""metadata.yaml, QoS text and the recorder's parameters / shipped config."""

from __future__ import annotations

import dataclasses

from hypothesis import given, settings
from hypothesis import strategies as st
import pytest
import yaml

from crane_ros.bag import metadata as md
from crane_ros.bag.recording import contract_qos, load_run_info, RecorderParams
from crane_ros.contract import names
from crane_ros.parameters.fields import from_dict, ParameterError
from crane_ros.runconfig.paths import config_dir

durations = st.one_of(st.none(), st.integers(0, 10**15))
qos_specs = st.builds(
    md.QosSpec, history=st.sampled_from(['keep_last', 'keep_all']),
    depth=st.integers(0, 10000), reliability=st.sampled_from(['reliable', 'best_effort']),
    durability=st.sampled_from(['volatile', 'transient_local']),
    liveliness=st.sampled_from(['automatic', 'manual_by_topic']), deadline_ns=durations,
    lifespan_ns=durations, liveliness_lease_duration_ns=durations,
    avoid_ros_namespace_conventions=st.booleans())


@pytest.mark.slow
@settings(deadline=None)  # YAML emission can exceed 200 ms on a loaded 2-core machine
@given(st.lists(qos_specs, max_size=3))
def test_qos_text_round_trip(profiles):
    text = md.qos_to_yaml(profiles)
    assert md.qos_from_yaml(text) == profiles


def test_qos_text_is_what_rosbags_expects():
    from rosbags.interfaces import QosDurability, QosReliability
    from rosbags.rosbag2.metadata import parse_qos

    text = md.qos_to_yaml([contract_qos(names.TOPIC_SETPOINT)])
    (q,) = parse_qos(text)
    assert q.depth == 1 and q.durability == QosDurability.TRANSIENT_LOCAL
    assert q.reliability == QosReliability.RELIABLE
    assert q.deadline.sec == md.INFINITE_SEC and q.deadline.nsec == md.INFINITE_NSEC
    # the v9 list form (lower-case names) parses to the same profile
    v9 = [{'history': 'keep_last', 'depth': 1, 'reliability': 'reliable',
           'durability': 'transient_local', 'deadline': {'sec': 0, 'nsec': 0},
           'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'automatic',
           'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
           'avoid_ros_namespace_conventions': False}]
    assert md.qos_from_yaml(v9)[0].durability == 'transient_local'


@pytest.mark.parametrize('bad', ['[1, 2', '- {history: 1}', 'just text', '- history: 99\n'
                                 '  depth: 1\n  reliability: 1\n  durability: 1\n'
                                 '  deadline: {sec: 0, nsec: 0}\n'
                                 '  lifespan: {sec: 0, nsec: 0}\n'
                                 '  liveliness_lease_duration: {sec: 0, nsec: 0}'])
def test_bad_qos_text(bad):
    with pytest.raises(md.BagFormatError):
        md.qos_from_yaml(bad)


def test_build_and_read_metadata(tmp_path):
    topics = [md.TopicInfo('/a', 'std_msgs/msg/String', 'q', 'RIHS01_x', 3),
              md.TopicInfo('/b', 'std_msgs/msg/String', '', '', 0)]
    meta = md.build_metadata('bag_0.mcap', topics, 100, 250, custom_data={'k': 'v'})
    md.write_metadata(tmp_path, meta)
    info = md.read_metadata(tmp_path)
    assert info['version'] <= 9 and info['storage_identifier'] == 'mcap'
    assert info['message_count'] == 3 and info['duration']['nanoseconds'] == 150
    assert info['starting_time']['nanoseconds_since_epoch'] == 100
    assert info['relative_file_paths'] == ['bag_0.mcap']
    assert info['files'][0]['message_count'] == 3
    assert [t['message_count'] for t in info['topics_with_message_count']] == [3, 0]
    assert info['topics_with_message_count'][0]['topic_metadata']['offered_qos_profiles'] == 'q'
    assert info['custom_data'] == {'k': 'v'}
    empty = md.build_metadata('x.mcap', [], 5, 9)['rosbag2_bagfile_information']
    assert empty['duration']['nanoseconds'] == 0 and empty['message_count'] == 0


@pytest.mark.parametrize('text,match', [
    (None, 'missing'),
    ('{', 'YAML'),
    ('other: 1\n', 'rosbag2_bagfile_information'),
    ('rosbag2_bagfile_information: {storage_identifier: sqlite3, version: 8, '
     'relative_file_paths: [a]}\n', 'sqlite3'),
    ('rosbag2_bagfile_information: {storage_identifier: mcap, version: 10, '
     'relative_file_paths: [a]}\n', 'version 10'),
    ('rosbag2_bagfile_information: {storage_identifier: mcap}\n', 'malformed'),
])
def test_read_metadata_errors(tmp_path, text, match):
    if text is not None:
        (tmp_path / 'metadata.yaml').write_text(text)
    with pytest.raises(md.BagFormatError, match=match):
        md.read_metadata(tmp_path)


def test_recorder_yaml_equals_dataclass_defaults():
    data = yaml.safe_load((config_dir() / 'recorder.yaml').read_text())
    values = data['crane_recorder']['ros__parameters']
    assert from_dict(RecorderParams, values) == RecorderParams()
    assert set(values) == {f.name for f in dataclasses.fields(RecorderParams)}
    assert tuple(values['topics']) == names.ALL_TOPICS


@pytest.mark.parametrize('kw,match', [
    ({'compression': 'gzip'}, 'compression'),
    ({'chunk_size': 0}, 'chunk_size'),
    ({'flush_interval': 2.0}, 'flush_interval'),
    ({'flush_interval': -1.0}, 'flush_interval'),
    ({'topics': ()}, 'topics'),
    ({'topics': ('/crane/nope',)}, 'topics'),
    ({'topics': ('/clock', '/clock')}, 'topics'),
    ({'expected_publishers': ('/crane/lambda1',)}, 'expected_publishers'),
    ({'expected_publishers': ('/crane/lambda1=0',)}, 'expected_publishers'),
    ({'expected_publishers': ('/crane/lambda1=x',)}, 'expected_publishers'),
    ({'expected_publishers': ('/crane/nope=1',)}, 'expected_publishers'),
    ({'expected_publishers': ('/crane/joint_states=1',)}, 'expected_publishers'),
    ({'expected_publishers': ('/crane/fault=1', '/crane/fault=2')}, 'expected_publishers'),
    ({'topics': ('/crane/joint_states',), 'expected_publishers': ('/crane/lambda1=1',)},
     'expected_publishers'),
    ({'match_timeout': 0.0}, 'match_timeout'),
])
def test_recorder_params_validation(kw, match):
    with pytest.raises(ParameterError, match=match):
        RecorderParams(**kw)


def test_expected_publishers_are_counts_per_topic():
    p = RecorderParams(expected_publishers=('/crane/fault=2', '/crane/lambda1=1'))
    assert p.publisher_counts() == {'/crane/fault': 2, '/crane/lambda1': 1}
    assert RecorderParams().publisher_counts() == {}


def test_run_info_file(tmp_path):
    p = tmp_path / 'run.yaml'
    p.write_text('scenario: {name: s}\n')
    info = load_run_info(str(p), RecorderParams())
    assert info['scenario'] == {'name': 's'} and info['crane_ros_version']
    assert info['recorder']['compression'] == 'zstd'
    assert load_run_info('')['crane_ros_version']
    for bad in ('[1, 2]\n', '{'):
        p.write_text(bad)
        with pytest.raises(ParameterError, match='run_info_file'):
            load_run_info(str(p))
    with pytest.raises(ParameterError, match='run_info_file'):
        load_run_info(str(tmp_path / 'missing.yaml'))
