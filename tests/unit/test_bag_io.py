"""BagWriter / open_bag round trips, checked against rosbags and mcap_ros2 (independent readers)."""
import random

import pytest
import yaml
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, Pose, PoseStamped
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.reader import read_ros2_messages
from nav_msgs.msg import Path as NavPath
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as RosbagsReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import PointCloud2, PointField
from std_msgs.msg import Float64MultiArray, Header, MultiArrayDimension, MultiArrayLayout, String
from visualization_msgs.msg import Marker, MarkerArray

from wpmec_sim.bag import BagError, BagWriter, default_qos_profile, open_bag
from wpmec_sim.bag.metadata import serialize_qos_profiles

CLASSES = {
    '/chatter': String, '/cloud': PointCloud2, '/clock': Clock, '/markers': MarkerArray,
    '/path': NavPath, '/array': Float64MultiArray,
}
TYPES = {t: f'{c.__module__.split(".")[0]}/msg/{c.__name__}' for t, c in CLASSES.items()}


def _cloud(i, rows=44):
    fields = [PointField(name=n, offset=4 * k, datatype=PointField.FLOAT32, count=1)
              for k, n in enumerate('xyz')] + [
              PointField(name='intensity', offset=12, datatype=PointField.FLOAT32, count=1)]
    data = bytes(random.Random(i).getrandbits(8) for _ in range(16 * rows))
    return PointCloud2(header=Header(stamp=Time(sec=i, nanosec=7), frame_id='map'), height=rows,
                       width=1, fields=fields, is_bigendian=False, point_step=16, row_step=16,
                       data=data, is_dense=True)


def sample(topic, i):
    if topic == '/chatter':
        return String(data=f'hello {i} \u00e9\u4e2d')
    if topic == '/cloud':
        return _cloud(i)
    if topic == '/clock':
        return Clock(clock=Time(sec=i // 10, nanosec=(i % 10) * 100_000_000))
    if topic == '/markers':
        return MarkerArray(markers=[
            Marker(header=Header(frame_id='map'), ns='ues', id=k, type=Marker.SPHERE,
                   pose=Pose(position=Point(x=float(k), y=float(i), z=0.5)), text=f'ue{k}',
                   points=[Point(x=1.0 * j) for j in range(k)])
            for k in range(3)])
    if topic == '/path':
        return NavPath(header=Header(frame_id='map'), poses=[
            PoseStamped(header=Header(frame_id='map'), pose=Pose(position=Point(x=j * 0.5)))
            for j in range(i % 4)])
    return Float64MultiArray(layout=MultiArrayLayout(dim=[MultiArrayDimension(
        label='ue', size=3, stride=3)], data_offset=0), data=[i * 0.5, -1.0, 3.25])


def write_sample_bag(bag_dir, n=40, compression='zstd', chunk_size=4096, custom_data=None,
                     shuffle_times=False):
    """Every topic gets n messages; returns [(topic, rclpy msg, bytes, log_time)] in write order."""
    written = []
    with BagWriter(bag_dir, compression=compression, chunk_size=chunk_size,
                   custom_data=custom_data) as w:
        for k, topic in enumerate(CLASSES):
            qos = [default_qos_profile(depth=k + 1,
                                       durability='transient_local' if k % 2 else 'volatile')]
            w.add_topic(topic, TYPES[topic], qos)
        times = list(range(n * len(CLASSES)))
        if shuffle_times:
            random.Random(1).shuffle(times)
        for i in range(n):
            for k, topic in enumerate(CLASSES):
                msg = sample(topic, i)
                data = serialize_message(msg)
                t = 1_700_000_000_000_000_000 + 1_000_000 * times[i * len(CLASSES) + k]
                w.write(topic, data, t, t - 5)
                written.append((topic, msg, data, t))
    return written


def by_time(written):
    # log-time order; ties keep write order
    return sorted(written, key=lambda x: x[3])


@pytest.mark.parametrize('compression', ['zstd', 'lz4', 'none'])
def test_roundtrip_all_readers(tmp_path, compression):
    bag = tmp_path / 'run1'
    written = write_sample_bag(bag, compression=compression)
    expect = by_time(written)
    n_per_topic = len(written) // len(CLASSES)

    # Our reader.
    b = open_bag(bag)
    assert {t.name: (t.type, t.count) for t in b.topics} == \
        {t: (TYPES[t], n_per_topic) for t in CLASSES}
    got = list(b.messages())
    assert [(m.topic, m.data, m.log_time_ns) for m in got] == \
        [(t, d, ts) for t, _, d, ts in expect]
    assert all(m.type_name == TYPES[m.topic] for m in got)

    # rosbags, directory reader: raw bytes equal.
    with RosbagsReader(bag) as r:
        assert r.message_count == len(written)
        assert {c.topic: c.msgcount for c in r.connections} == {t: n_per_topic for t in CLASSES}
        raw = [(c.topic, bytes(d), ts) for c, ts, d in r.messages()]
    assert sorted(raw, key=lambda x: x[2]) == [(t, d, ts) for t, _, d, ts in expect]

    # rosbags AnyReader: types only from the bag's schemas (it also checks the RIHS01 hashes
    # recomputed from those schemas against metadata.yaml); decode, re-encode, compare in rclpy.
    with AnyReader([bag]) as r:
        assert {c.topic for c in r.connections} == set(CLASSES)
        count = 0
        for (c, ts, d), (topic, msg, _, wts) in zip(
                sorted(r.messages(), key=lambda x: x[1]), expect):
            assert (c.topic, ts) == (topic, wts)
            obj = r.deserialize(d, c.msgtype)
            back = bytes(r.typestore.serialize_cdr(obj, c.msgtype))
            assert deserialize_message(back, CLASSES[topic]) == msg
            count += 1
        assert count == len(written)

    # mcap_ros2: decodes from the schemas alone; re-encode with the same schema, compare.
    mcap_file = bag / 'run1_0.mcap'
    decoded = list(read_ros2_messages(str(mcap_file)))
    assert len(decoded) == len(written)
    encoders = {}
    for dm, (topic, msg, _, ts) in zip(decoded, expect):
        assert (dm.channel.topic, dm.log_time_ns) == (topic, ts)
        key = dm.schema.name
        if key not in encoders:
            encoders[key] = serialize_dynamic(key, dm.schema.data.decode())[key]
        assert deserialize_message(encoders[key](dm.ros_msg), CLASSES[topic]) == msg


def test_mcap_layout_matches_rosbag2(tmp_path):
    bag = tmp_path / 'lay'
    write_sample_bag(bag, n=5, compression='zstd', custom_data={'seed': '42', 'a b': 'c: d'})
    with open(bag / 'lay_0.mcap', 'rb') as f:
        r = make_reader(f, validate_crcs=True)
        header = r.get_header()
        s = r.get_summary()
        metas = list(r.iter_metadata())
    assert header.profile == 'ros2'
    assert {x.name for x in s.schemas.values()} == set(TYPES.values())
    assert all(x.encoding == 'ros2msg' for x in s.schemas.values())
    assert s.chunk_indexes and all(c.compression == 'zstd' for c in s.chunk_indexes)
    assert all(c.message_index_offsets for c in s.chunk_indexes)
    md = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    for ch in s.channels.values():
        assert ch.message_encoding == 'cdr'
        assert set(ch.metadata) == {'offered_qos_profiles', 'topic_type_hash'}
        entry = next(t['topic_metadata'] for t in md['topics_with_message_count']
                     if t['topic_metadata']['name'] == ch.topic)
        # the same QoS in both places (rosbags yields nothing for a topic otherwise)
        assert yaml.safe_load(ch.metadata['offered_qos_profiles']) == \
            entry['offered_qos_profiles']
        assert ch.metadata['topic_type_hash'] == entry['type_description_hash']
        assert entry['type_description_hash'].startswith('RIHS01_')
    # rosbag2 metadata records: one at open (empty), one at close (final), no top-level key.
    assert [m.name for m in metas] == ['rosbag2', 'rosbag2']
    first, last = (yaml.safe_load(m.metadata['serialized_metadata']) for m in metas)
    assert first['message_count'] == 0 and first['starting_time'] == {
        'nanoseconds_since_epoch': 2**63 - 1}
    assert last == md
    assert md['custom_data'] == {'seed': '42', 'a b': 'c: d'}


def test_metadata_yaml_text_is_rosbag2_style(tmp_path):
    bag = tmp_path / 'golden'
    with BagWriter(bag) as w:
        w.add_topic('/number_count', 'std_msgs/msg/String', [{
            'history': 'unknown', 'depth': 0, 'reliability': 'reliable',
            'durability': 'volatile', 'deadline': 2**63 - 1, 'lifespan': 2**63 - 1,
            'liveliness': 'automatic', 'liveliness_lease_duration': 2**63 - 1}])
        w.write('/number_count', serialize_message(String(data='x')), 1791340443504644767)
        w.write('/number_count', serialize_message(String(data='y')), 1791340471504862743)
    text = (bag / 'metadata.yaml').read_text()
    # Layout of a metadata.yaml written by `ros2 bag record` on Jazzy (yaml-cpp emitter).
    assert text == """rosbag2_bagfile_information:
  version: 9
  storage_identifier: mcap
  duration:
    nanoseconds: 28000217976
  starting_time:
    nanoseconds_since_epoch: 1791340443504644767
  message_count: 2
  topics_with_message_count:
    - topic_metadata:
        name: /number_count
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles:
          - history: unknown
            depth: 0
            reliability: reliable
            durability: volatile
            deadline:
              sec: 9223372036
              nsec: 854775807
            lifespan:
              sec: 9223372036
              nsec: 854775807
            liveliness: automatic
            liveliness_lease_duration:
              sec: 9223372036
              nsec: 854775807
            avoid_ros_namespace_conventions: false
        type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
      message_count: 2
  compression_format: ""
  compression_mode: ""
  relative_file_paths:
    - golden_0.mcap
  files:
    - path: golden_0.mcap
      starting_time:
        nanoseconds_since_epoch: 1791340443504644767
      duration:
        nanoseconds: 28000217976
      message_count: 2
  custom_data: ~
  ros_distro: jazzy"""
    assert '&id' not in text and '*id' not in text


def test_repeated_qos_dicts_have_no_anchors(tmp_path):
    q = default_qos_profile()
    bag = tmp_path / 'anch'
    with BagWriter(bag, compression='none') as w:
        for k in range(3):
            w.add_topic(f'/t{k}', 'std_msgs/msg/String', [q, q])
    text = (bag / 'metadata.yaml').read_text()
    assert '&' not in text and '*' not in text
    assert serialize_qos_profiles([]) == '[]'
    with RosbagsReader(bag) as r:
        assert len(r.connections) == 3 and r.message_count == 0
    b = open_bag(bag)
    assert b.message_count == 0 and b.start_ns is None and list(b.messages()) == []
    assert all(len(t.qos) == 2 for t in b.topics)


def test_filters_order_and_custom_data(tmp_path):
    bag = tmp_path / 'filt'
    written = write_sample_bag(bag, n=30, chunk_size=2048, shuffle_times=True,
                               custom_data={'scenario': 'manhattan'})
    b = open_bag(bag)
    assert b.custom_data == {'scenario': 'manhattan'}
    times = [m.log_time_ns for m in b.messages()]
    assert times == sorted(times) and len(times) == len(written)
    t0 = sorted(times)[50]
    t1 = sorted(times)[120]
    sel = list(b.messages(topics=['/clock', '/cloud'], start_ns=t0, end_ns=t1))
    assert sel == [m for m in b.messages() if m.topic in ('/clock', '/cloud')
                   and t0 <= m.log_time_ns < t1]
    assert {m.topic for m in sel} == {'/clock', '/cloud'}
    assert list(b.messages('/path')) == [m for m in b.messages() if m.topic == '/path']
    with pytest.raises(BagError, match='no topic'):
        list(b.messages(topics=['/nope']))
    assert b.start_ns == min(times) and b.end_ns == max(times)
    # A lone .mcap opens too; its metadata comes from the MCAP summary + rosbag2 record.
    single = open_bag(bag / 'filt_0.mcap')
    assert single.custom_data == {'scenario': 'manhattan'}
    assert list(single.messages()) == list(b.messages())
    assert {(t.name, t.count) for t in single.topics} == {(t.name, t.count) for t in b.topics}


def test_writer_rejects_bad_use(tmp_path):
    bag = tmp_path / 'bad'
    w = BagWriter(bag)
    with pytest.raises(BagError, match='add_topic'):
        w.write('/x', b'\x00\x01\x00\x00', 1)
    w.add_topic('/x', 'std_msgs/msg/String', [])
    assert w.add_topic('/x', 'std_msgs/msg/String', []) == 1  # idempotent, as rosbag2
    with pytest.raises(BagError, match='already added'):
        w.add_topic('/x', 'std_msgs/msg/Float64', [])
    with pytest.raises(BagError, match='bytes'):
        w.write('/x', 'text', 1)
    with pytest.raises(BagError, match='log_time_ns'):
        w.write('/x', b'\x00\x01\x00\x00', -1)
    with pytest.raises(BagError, match='RIHS01'):
        w.add_topic('/y', 'std_msgs/msg/String', [], type_hash='md5:1234')
    with pytest.raises(BagError, match='reliability'):
        w.add_topic('/z', 'std_msgs/msg/String', [{'reliability': 'sometimes'}])
    with pytest.raises(BagError, match='absolute'):
        w.add_topic('chatter', 'std_msgs/msg/String', [])
    w.close()
    w.close()
    with pytest.raises(BagError, match='closed'):
        w.write('/x', b'\x00\x01\x00\x00', 1)
    with pytest.raises(BagError, match='already exists'):
        BagWriter(bag)
    with pytest.raises(BagError, match='compression'):
        BagWriter(tmp_path / 'c', compression='gzip')


def test_reads_bag_written_by_rosbags(tmp_path):
    """A foreign but valid Jazzy-format bag (rosbags' writer, version 9) opens."""
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, \
        QosReliability, QosTime
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore
    store = get_typestore(Stores.ROS2_JAZZY)
    bag = tmp_path / 'foreign'
    qos = Qos(QosHistory.KEEP_LAST, 7, QosReliability.RELIABLE, QosDurability.VOLATILE,
              QosTime(0, 0), QosTime(0, 0), QosLiveliness.AUTOMATIC, QosTime(0, 0), False)
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection('/chatter', 'std_msgs/msg/String', typestore=store,
                                offered_qos_profiles=[qos])
        for i in range(5):
            msg = store.types['std_msgs/msg/String'](data=f'm{i}')
            w.write(conn, 10 + i, store.serialize_cdr(msg, 'std_msgs/msg/String'))
    b = open_bag(bag)
    assert [deserialize_message(m.data, String).data for m in b.messages()] == \
        [f'm{i}' for i in range(5)]
    assert b.topic('/chatter').qos[0]['depth'] == 7
