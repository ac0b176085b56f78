"""Full ros2msg definitions and type hashes built from the installed interface files."""

from __future__ import annotations

import json

import pytest

from crane_ros.bag import msgdefs
from crane_ros.bag.msgdefs import DELIMITER, MessageDefinitionError
from crane_ros.contract import names


@pytest.mark.parametrize('msgtype', sorted(set(names.TOPIC_TYPES.values())))
def test_definition_parses_with_mcap_ros2(msgtype):
    from mcap_ros2._dynamic import generate_dynamic

    text = msgdefs.message_definition(msgtype)
    root = msgdefs.find_interface_file(msgtype).read_text()
    assert text.startswith(root)
    assert msgtype in generate_dynamic(msgtype, text)
    headers = [ln for ln in text.splitlines() if ln.startswith('MSG: ')]
    assert len(headers) == len(set(headers))
    assert all('/msg/' not in h and h.count('/') == 1 for h in headers)
    assert text.count(DELIMITER) == len(headers)


def test_joint_state_dependencies_spelled_like_rosbag2():
    text = msgdefs.message_definition('sensor_msgs/msg/JointState')
    header = msgdefs.find_interface_file('std_msgs/msg/Header').read_text()
    time_ = msgdefs.find_interface_file('builtin_interfaces/msg/Time').read_text()
    root = msgdefs.find_interface_file('sensor_msgs/msg/JointState').read_text()
    assert text == (root + '\n' + '=' * 80 + '\nMSG: std_msgs/Header\n' + header
                    + '\n' + '=' * 80 + '\nMSG: builtin_interfaces/Time\n' + time_)


def test_float64_multi_array_nested_dependencies():
    text = msgdefs.message_definition('std_msgs/Float64MultiArray')
    i1 = text.index('MSG: std_msgs/MultiArrayLayout')
    i2 = text.index('MSG: std_msgs/MultiArrayDimension')
    assert i1 < i2


@pytest.mark.parametrize('line,package,expected', [
    ('Header header', 'sensor_msgs', ['std_msgs/Header']),
    ('std_msgs/Header header  # comment', 'x', ['std_msgs/Header']),
    ('geometry_msgs/Point[] points', 'x', ['geometry_msgs/Point']),
    ('Point[<=3] points', 'geometry_msgs', ['geometry_msgs/Point']),
    ('float64[3] a', 'x', []),
    ('string<=5 s', 'x', []),
    ('int32 X=5', 'x', []),
    ('# builtin_interfaces/Time t', 'x', []),
    ('builtin_interfaces/msg/Time stamp', 'x', ['builtin_interfaces/Time']),
    ('', 'x', []),
])
def test_dependency_parsing(line, package, expected):
    assert msgdefs.dependencies(line, package) == expected


def test_type_hash_from_json():
    path = msgdefs.find_interface_file('sensor_msgs/msg/JointState', '.json')
    data = json.loads(path.read_text())
    want = next(h['hash_string'] for h in data['type_hashes']
                if h['type_name'] == 'sensor_msgs/msg/JointState')
    assert msgdefs.type_hash('sensor_msgs/msg/JointState') == want
    assert want.startswith('RIHS01_')
    assert msgdefs.type_hash('no_such_pkg/msg/Nothing') == ''


@pytest.mark.parametrize('bad', ['no_such_pkg/msg/Nothing', 'std_msgs/msg/NoSuchType'])
def test_missing_definition_is_a_clear_error(bad):
    with pytest.raises(MessageDefinitionError, match=r'no \.msg file'):
        msgdefs.message_definition(bad)


@pytest.mark.parametrize('bad', ['JointState', 'a/b/c/d', 'a/srv/B'])
def test_bad_type_names(bad):
    with pytest.raises(MessageDefinitionError):
        msgdefs.normalize_type(bad)
