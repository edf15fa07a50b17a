"""Topic registry, QoS rendering for rosbag2, the generated README, and one real pub/sub burst."""

import os
import random
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from rclpy.qos import DurabilityPolicy, HistoryPolicy, LivelinessPolicy, ReliabilityPolicy

from wpmec_msgs_py import topics as tp
from wpmec_msgs_py.contract import DeviceDecisionMsg

README = Path(tp.__file__).resolve().parents[1] / 'README_TOPICS.md'
QOS_KEYS = ['history', 'depth', 'reliability', 'durability', 'deadline', 'lifespan', 'liveliness',
            'liveliness_lease_duration', 'avoid_ros_namespace_conventions']
INF = {'sec': 9223372036, 'nsec': 854775807}


def test_registry_names_and_types():
    assert set(tp.TOPICS) == {'/wpmec/state', '/wpmec/decision/devices', '/wpmec/decision/uavs',
                              '/wpmec/metrics', '/clock', '/wpmec/markers', '/wpmec/path/uav_<u>',
                              '/wpmec/run'}
    expected = {tp.STATE: 'sensor_msgs/msg/PointCloud2',
                tp.DEVICE_DECISION: 'sensor_msgs/msg/PointCloud2',
                tp.UAV_DECISION: 'sensor_msgs/msg/PointCloud2',
                tp.METRICS: 'std_msgs/msg/Float64MultiArray', tp.CLOCK: 'rosgraph_msgs/msg/Clock',
                tp.MARKERS: 'visualization_msgs/msg/MarkerArray', tp.UAV_PATH: 'nav_msgs/msg/Path',
                tp.RUN: 'diagnostic_msgs/msg/DiagnosticStatus'}
    for name, t in tp.TOPICS.items():
        assert t.name == name and t.type_name == expected[name]
        cls = t.msg_class
        pkg, _, typ = t.type_name.split('/')
        assert cls.__name__ == typ and cls.__module__.startswith(f'{pkg}.msg')
        assert t.publisher and t.subscribers and t.description
        assert tp.RECORDER in t.subscribers


def test_uav_path_topics():
    t = tp.uav_path_topic(3)
    assert t.name == '/wpmec/path/uav_3' and t.type_name == 'nav_msgs/msg/Path'
    assert tp.topic('/wpmec/path/uav_3') == t
    assert tp.topic(tp.STATE) is tp.TOPICS[tp.STATE]
    for bad in ('/wpmec/path/uav_<u>', '/wpmec/path/uav_x', '/nope'):
        with pytest.raises(KeyError):
            tp.topic(bad)
    with pytest.raises(ValueError):
        tp.uav_path_topic(-1)
    names = [t.name for t in tp.all_topics(2)]
    assert names[-2:] == ['/wpmec/path/uav_0', '/wpmec/path/uav_1'] and tp.UAV_PATH not in names
    assert len(names) == len(set(names)) == 9
    # /diagnostics is found by name but is not one of the run's recorded topics
    assert tp.topic('/diagnostics').type_name == 'diagnostic_msgs/msg/DiagnosticArray'
    assert '/diagnostics' not in names


def test_qos_profiles():
    for name, t in tp.TOPICS.items():
        q = t.qos
        assert q.reliability == ReliabilityPolicy.RELIABLE
        if name in (tp.MARKERS, tp.UAV_PATH):   # drawn from the state: no history
            assert q.durability == DurabilityPolicy.VOLATILE
        elif name == tp.RUN:    # latched: the latest announcement, however late a node joins
            assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL and q.depth == 1
            assert q.lifespan.nanoseconds == 0
            continue
        else:
            # transient_local with a lifespan: a restarted recorder gets the last HISTORY_S s
            assert q.durability == DurabilityPolicy.TRANSIENT_LOCAL
            assert q.lifespan.nanoseconds == tp.HISTORY_S * 10**9
        assert q.history == HistoryPolicy.KEEP_LAST
        assert q.liveliness == LivelinessPolicy.AUTOMATIC
        assert q.depth == tp.QOS_DEPTH
        sq = t.subscriber_qos
        assert sq.durability == DurabilityPolicy.VOLATILE
        assert (sq.depth, sq.reliability, sq.history) == (q.depth, q.reliability, q.history)
    assert tp.QOS_DEPTH >= 100 and tp.HISTORY_S >= 5
    # distinct objects, so that one node changing its copy changes no other topic
    assert len({id(t.qos) for t in tp.TOPICS.values()}) == len(tp.TOPICS)


def test_qos_rosbag2_dict_shape():
    d = tp.qos_to_rosbag2(tp.TOPICS[tp.STATE].qos)
    assert list(d) == QOS_KEYS
    assert d == {'history': 'keep_last', 'depth': tp.QOS_DEPTH, 'reliability': 'reliable',
                 'durability': 'transient_local', 'deadline': INF,
                 'lifespan': {'sec': tp.HISTORY_S, 'nsec': 0},
                 'liveliness': 'automatic', 'liveliness_lease_duration': INF,
                 'avoid_ros_namespace_conventions': False}
    assert tp.TOPICS[tp.CLOCK].offered_qos['depth'] == tp.CLOCK_DEPTH
    disc = tp.qos_to_rosbag2(tp.TOPICS[tp.STATE].qos, as_discovered=True)
    assert (disc['history'], disc['depth']) == ('unknown', 0)
    assert {k: v for k, v in disc.items() if k not in ('history', 'depth')} == \
        {k: v for k, v in d.items() if k not in ('history', 'depth')}


def test_qos_rosbag2_finite_durations_and_defaults():
    from rclpy.duration import Duration
    from rclpy.qos import QoSProfile
    q = QoSProfile(depth=5, deadline=Duration(seconds=1, nanoseconds=500), lifespan=Duration(seconds=2))
    d = tp.qos_to_rosbag2(q)
    assert d['deadline'] == {'sec': 1, 'nsec': 500} and d['lifespan'] == {'sec': 2, 'nsec': 0}
    assert d['liveliness'] == 'system_default'
    assert tp.qos_to_rosbag2(q, as_discovered=True)['liveliness'] == 'automatic'
    back = tp.qos_from_rosbag2(d)
    assert back.deadline.nanoseconds == 1_000_000_500 and back.depth == 5


def test_qos_dict_is_what_rosbags_reads():
    from rosbags.interfaces import QosDurability, QosHistory, QosReliability
    from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
    d = tp.TOPICS[tp.METRICS].offered_qos
    [q] = parse_qos(yaml.safe_dump([d]))  # as a YAML string, the way the MCAP channel has it
    assert q.history == QosHistory.KEEP_LAST and q.depth == tp.QOS_DEPTH
    assert q.reliability == QosReliability.RELIABLE
    assert q.durability == QosDurability.TRANSIENT_LOCAL
    assert dump_qos_v9([q]) == [d]  # rosbags writes back exactly our dict
    [q] = parse_qos([tp.qos_to_rosbag2(tp.TOPICS[tp.METRICS].qos, as_discovered=True)])
    assert q.history == QosHistory.UNKNOWN


def test_qos_from_rosbag2_round_trip():
    for t in tp.TOPICS.values():
        back = tp.qos_from_rosbag2(t.offered_qos)
        assert tp.qos_to_rosbag2(back) == t.offered_qos
        disc = tp.qos_from_rosbag2(tp.qos_to_rosbag2(t.qos, as_discovered=True))
        assert disc.history == HistoryPolicy.KEEP_LAST and disc.depth == tp.QOS_DEPTH
        assert disc.reliability == t.qos.reliability and disc.durability == t.qos.durability


def test_readme_is_generated_from_registry():
    text = tp.topics_markdown()
    assert README.read_text() == text, (
        'README_TOPICS.md is stale; regenerate with '
        '`python -m wpmec_msgs_py.topics > ros_ws/src/wpmec_msgs_py/README_TOPICS.md`')
    assert '| topic | type | QoS | publisher | subscribers | fields |' in text
    for t in tp.TOPICS.values():
        assert f'`{t.name}`' in text and f'`{t.type_name}`' in text
    assert '`/wpmec/metrics/data[8]`' in text


# ------------------------------------------------------------------------------- real pub/sub

SUBSCRIBER = textwrap.dedent('''
    import sys, time, rclpy
    from wpmec_msgs_py import topics as tp
    from wpmec_msgs_py.contract import DeviceDecisionMsg
    N = int(sys.argv[1])
    rclpy.init()
    node = rclpy.create_node('burst_sub')
    t = tp.TOPICS[tp.DEVICE_DECISION]
    got = []
    sub = node.create_subscription(t.msg_class, t.name,
                                   lambda m: got.append(DeviceDecisionMsg.from_msg(m, 1.0).round), t.qos)
    t0 = time.monotonic()
    while sub.get_publisher_count() < 1 and time.monotonic() - t0 < 10:
        rclpy.spin_once(node, timeout_sec=0.01)
    print('matched', flush=True)
    while len(got) < N and time.monotonic() - t0 < 20:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(' '.join(map(str, got)), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
''')


@pytest.mark.ros
def test_burst_of_1000_decisions_loses_nothing(monkeypatch):
    """An unpaced burst of 1000 decisions (M = 100) to a subscriber in another process arrives
    whole and in order with the registry's QoS, once both sides have matched."""
    import rclpy
    from rclpy.context import Context

    monkeypatch.setenv('ROS_DOMAIN_ID', str(random.randint(100, 200)))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    N, M = 1000, 100
    msgs = [DeviceDecisionMsg(5, i + 1, False, np.arange(M), np.ones(M), 0.5).to_msg(1.0)
            for i in range(N)]
    proc = subprocess.Popen([sys.executable, '-c', SUBSCRIBER, str(N)], stdout=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    ctx = Context()
    rclpy.init(context=ctx)
    node = None
    try:
        node = rclpy.create_node('burst_pub', context=ctx)
        t = tp.TOPICS[tp.DEVICE_DECISION]
        pub = node.create_publisher(t.msg_class, t.name, t.qos)
        assert proc.stdout.readline().strip() == 'matched'
        t0 = time.monotonic()
        while pub.get_subscription_count() < 1 and time.monotonic() - t0 < 10:
            time.sleep(0.01)
        assert pub.get_subscription_count() == 1
        # what discovery reports is what qos_to_rosbag2(as_discovered=True) renders
        [info] = node.get_publishers_info_by_topic(t.name)
        assert tp.qos_to_rosbag2(info.qos_profile) == tp.qos_to_rosbag2(t.qos, as_discovered=True)
        for m in msgs:
            pub.publish(m)
        out, _ = proc.communicate(timeout=30)
        got = [int(x) for x in out.split()]
        assert got == list(range(1, N + 1)), f'received {len(got)} of {N}'
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


LATE_SUBSCRIBERS = textwrap.dedent('''
    import sys, time, rclpy
    from wpmec_msgs_py import topics as tp
    from wpmec_msgs_py.contract import DeviceDecisionMsg
    rclpy.init()
    node = rclpy.create_node('late_subs')
    t = tp.TOPICS[tp.DEVICE_DECISION]
    got = {'history': [], 'volatile': []}
    for key, qos in (('history', t.qos), ('volatile', t.subscriber_qos)):
        node.create_subscription(t.msg_class, t.name,
                                 lambda m, k=key: got[k].append(DeviceDecisionMsg.from_msg(m, 1.0).round), qos)
    end = time.monotonic() + 5
    while time.monotonic() < end and len(got['history']) < 10:
        rclpy.spin_once(node, timeout_sec=0.05)
    end = time.monotonic() + 0.5
    while time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(' '.join(map(str, got['history'])), '|', ' '.join(map(str, got['volatile'])), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
''')


@pytest.mark.ros
def test_late_subscriber_gets_the_history_only_with_the_registry_qos(monkeypatch):
    """A subscriber started after 10 messages were published: with ``qos`` (transient_local, what
    the recorder uses) it gets all 10; with ``subscriber_qos`` (volatile) none."""
    import rclpy
    from rclpy.context import Context

    monkeypatch.setenv('ROS_DOMAIN_ID', str(random.randint(100, 200)))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    ctx = Context()
    rclpy.init(context=ctx)
    node = proc = None
    try:
        node = rclpy.create_node('early_pub', context=ctx)
        t = tp.TOPICS[tp.DEVICE_DECISION]
        pub = node.create_publisher(t.msg_class, t.name, t.qos)
        for i in range(10):
            pub.publish(DeviceDecisionMsg(5, i + 1, False, np.arange(3), np.ones(3), 0.5).to_msg(1.0))
        proc = subprocess.run([sys.executable, '-c', LATE_SUBSCRIBERS], capture_output=True,
                              text=True, env=dict(os.environ), timeout=60)
        history, volatile = proc.stdout.strip().split('|')
        assert [int(x) for x in history.split()] == list(range(1, 11)), proc.stderr
        assert volatile.split() == []
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
