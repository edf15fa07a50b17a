"""ros2msg schema text as rosbag2 builds it, RIHS01 type hashes, QoS normalisation."""
import sys
from pathlib import Path

import pytest
from mcap_ros2._dynamic import generate_dynamic
from rclpy.duration import Duration
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy,
                       qos_profile_sensor_data)
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from sensor_msgs.msg import PointCloud2

from wpmec_sim.bag import BagError, message_definition, normalize_qos, type_hash
from wpmec_sim.bag.metadata import parse_qos_profiles, serialize_qos_profiles
from wpmec_sim.bag.schema import (_hash_from_json, _hash_from_typesupport, find_share_dir,
                                  parse_dependencies)

SEP = '=' * 80 + '\n'
SHARE = Path(sys.prefix) / 'share'


def msg_file(t):
    pkg, _, name = t.split('/')
    return (SHARE / pkg / 'msg' / f'{name}.msg').read_text()


def test_pointcloud2_exact_text():
    enc, text = message_definition('sensor_msgs/msg/PointCloud2')
    assert enc == 'ros2msg'
    # root verbatim, then dependencies depth first in std::set order, named as in the .msg
    assert text == (msg_file('sensor_msgs/msg/PointCloud2')
                    + '\n' + SEP + 'MSG: sensor_msgs/PointField\n'
                    + msg_file('sensor_msgs/msg/PointField')
                    + '\n' + SEP + 'MSG: std_msgs/Header\n' + msg_file('std_msgs/msg/Header')
                    + '\n' + SEP + 'MSG: builtin_interfaces/Time\n'
                    + msg_file('builtin_interfaces/msg/Time'))
    assert message_definition('sensor_msgs/PointCloud2').text == text


def test_each_dependency_once():
    text = message_definition('visualization_msgs/msg/MarkerArray').text
    names = [line[5:] for line in text.splitlines() if line.startswith('MSG: ')]
    assert len(names) == len(set(names))
    assert {'visualization_msgs/Marker', 'std_msgs/Header', 'builtin_interfaces/Time',
            'builtin_interfaces/Duration', 'geometry_msgs/Pose', 'std_msgs/ColorRGBA',
            'visualization_msgs/MeshFile', 'sensor_msgs/CompressedImage',
            'visualization_msgs/UVCoordinate'} <= set(names)
    assert text.count(SEP) == len(names)


# Types used by this project; rosbags recomputes RIHS01 from our text, which must equal rosidl's.
# (rosbags hashes `char` fields differently from rosidl, so types with char are not listed.)
HASHED = ['std_msgs/msg/String', 'sensor_msgs/msg/PointCloud2', 'rosgraph_msgs/msg/Clock',
          'visualization_msgs/msg/MarkerArray', 'nav_msgs/msg/Path', 'nav_msgs/msg/Odometry',
          'std_msgs/msg/Float64MultiArray', 'diagnostic_msgs/msg/DiagnosticArray',
          'geometry_msgs/msg/TransformStamped', 'sensor_msgs/msg/Image']


@pytest.mark.parametrize('t', HASHED)
def test_schema_reproduces_type_hash(t):
    text = message_definition(t).text
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, t))
    assert store.hash_rihs01(t) == type_hash(t)
    assert t in generate_dynamic(t, text)  # mcap_ros2 builds a decoder from it


def test_type_hash_sources_agree():
    for t in HASHED:
        pkg, _, name = t.split('/')
        cls = getattr(__import__(f'{pkg}.msg', fromlist=[name]), name)
        assert _hash_from_typesupport(cls) == _hash_from_json(t) == type_hash(cls)
    assert type_hash(PointCloud2()) == type_hash('sensor_msgs/PointCloud2') == \
        'RIHS01_9198cabf7da3796ae6fe19c4cb3bdd3525492988c70522628af5daa124bae2b5'
    with pytest.raises(BagError, match='type name'):
        type_hash('PointCloud2')


def make_pkg(root, pkg, files):
    d = root / 'share' / pkg / 'msg'
    d.mkdir(parents=True)
    for name, text in files.items():
        (d / name).write_text(text)


OUTER = '''# A comment line; "Inner x" in a comment is not a dependency
uint8 FOO=1
string BAR="a # b"
int32 defaulted 5
string<=10 bounded_name   # bounded string
int32[<=5] bounded_ints
Inner[3] fixed            # same-package type, no prefix
zz_fake_msgs/Inner[] full
builtin_interfaces/Time stamp
float64[] plain
'''


def test_msg_features_and_prefix_path(tmp_path, monkeypatch):
    make_pkg(tmp_path, 'zz_fake_msgs', {'Outer.msg': OUTER, 'Inner.msg': 'float32 v\n'})
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    assert find_share_dir('zz_fake_msgs') == tmp_path / 'share' / 'zz_fake_msgs'
    assert find_share_dir('std_msgs') == SHARE / 'std_msgs'  # sys.prefix fallback
    assert parse_dependencies(OUTER, 'zz_fake_msgs') == ['builtin_interfaces/Time',
                                                          'zz_fake_msgs/Inner']
    # rosbag2's regex also takes indented lines and skips primitives / comments
    assert parse_dependencies('  Inner x\n#Foo y\nuint8[] z\n', 'p') == ['p/Inner']
    enc, text = message_definition('zz_fake_msgs/msg/Outer')
    assert enc == 'ros2msg'
    assert text == (OUTER + '\n' + SEP + 'MSG: builtin_interfaces/Time\n'
                    + msg_file('builtin_interfaces/msg/Time')
                    + '\n' + SEP + 'MSG: zz_fake_msgs/Inner\nfloat32 v\n')
    store = get_typestore(Stores.EMPTY)
    store.register(get_types_from_msg(text, 'zz_fake_msgs/msg/Outer'))
    assert 'zz_fake_msgs/msg/Inner' in store.fielddefs
    assert 'zz_fake_msgs/msg/Outer' in generate_dynamic('zz_fake_msgs/msg/Outer', text)
    with pytest.raises(BagError, match='no type hash'):
        type_hash('zz_fake_msgs/msg/Outer')
    with pytest.raises(BagError, match='no .msg or .idl'):
        message_definition('zz_fake_msgs/msg/Missing')
    with pytest.raises(BagError, match='not found'):
        message_definition('zz_no_such_pkg/msg/X')


def test_idl_fallback(tmp_path, monkeypatch):
    idl = '#include "zz_idl_msgs/msg/B.idl"\nmodule zz_idl_msgs { module msg { struct A {};};};\n'
    make_pkg(tmp_path, 'zz_idl_msgs', {'A.idl': idl, 'B.idl': 'module x {};\n'})
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    enc, text = message_definition('zz_idl_msgs/msg/A')
    assert enc == 'ros2idl'
    assert text == (SEP + 'IDL: zz_idl_msgs/msg/A\n' + idl + '\n' + SEP
                    + 'IDL: zz_idl_msgs/msg/B\nmodule x {};\n')


def test_qos_normalisation():
    q = normalize_qos(QoSProfile(depth=5, durability=DurabilityPolicy.TRANSIENT_LOCAL,
                                 reliability=ReliabilityPolicy.BEST_EFFORT,
                                 history=HistoryPolicy.KEEP_LAST,
                                 deadline=Duration(seconds=1, nanoseconds=5)))
    assert q == {'history': 'keep_last', 'depth': 5, 'reliability': 'best_effort',
                 'durability': 'transient_local', 'deadline': {'sec': 1, 'nsec': 5},
                 'lifespan': {'sec': 0, 'nsec': 0}, 'liveliness': 'system_default',
                 'liveliness_lease_duration': {'sec': 0, 'nsec': 0},
                 'avoid_ros_namespace_conventions': False}
    assert normalize_qos(qos_profile_sensor_data)['reliability'] == 'best_effort'
    # rosbag2 <= v8 integers, rmw names, infinite durations
    old = normalize_qos({'history': 3, 'depth': 0, 'reliability': 1, 'durability': 2,
                         'liveliness': 1, 'deadline': {'sec': 9223372036, 'nsec': 854775807}})
    assert (old['history'], old['reliability'], old['durability'], old['liveliness']) == \
        ('unknown', 'reliable', 'volatile', 'automatic')
    assert normalize_qos({'reliability': 'RMW_QOS_POLICY_RELIABILITY_RELIABLE'})[
        'reliability'] == 'reliable'
    text = serialize_qos_profiles([q, old])
    assert text.startswith('- history: keep_last\n  depth: 5\n  reliability: best_effort\n')
    assert '\n- history: unknown\n' in text and not text.endswith('\n')
    assert parse_qos_profiles(text) == [q, old]
    with pytest.raises(BagError, match='unknown keys'):
        normalize_qos({'durablity': 'volatile'})
