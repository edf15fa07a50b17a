"""The one place for topic names, message types and QoS profiles.

Every node, the recorder and the player take names, types and QoS from ``TOPICS`` (or the
constants below); nothing else in the project spells a topic name. ``README_TOPICS.md`` is
generated from this registry by ``topics_markdown()``:

    python -m wpmec_msgs_py.topics > ros_ws/src/wpmec_msgs_py/README_TOPICS.md
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np
from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy, HistoryPolicy, LivelinessPolicy, QoSProfile, ReliabilityPolicy,
)

from .schema import (
    DEVICE_DECISION_FIELDS, METRICS_FIELDS, METRICS_LABELS, STATE_FIELDS, UAV_DECISION_FIELDS,
    FieldSpec,
)

__all__ = [
    'Topic', 'TOPICS', 'topic', 'all_topics', 'message_class', 'uav_path_topic',
    'STATE', 'DEVICE_DECISION', 'UAV_DECISION', 'METRICS', 'CLOCK', 'MARKERS', 'UAV_PATH', 'RUN',
    'DIAGNOSTICS', 'DIAGNOSTICS_TOPIC', 'FAULT_INJECTOR',
    'SIMULATOR', 'DEVICE_SCHEDULER', 'POLICY', 'RECORDER', 'RVIZ',
    'QOS_DEPTH', 'CLOCK_DEPTH', 'HISTORY_S', 'qos_to_rosbag2', 'qos_from_rosbag2', 'qos_summary',
    'RMW_DURATION_INFINITE', 'METRICS_LABELS', 'topics_markdown',
]

# Node names (the publisher / subscriber columns of the registry).
SIMULATOR = 'simulator'
DEVICE_SCHEDULER = 'device_scheduler'
POLICY = 'policy'
RECORDER = 'recorder'
RVIZ = 'rviz2'
FAULT_INJECTOR = 'fault_injector'
#: The publisher column of /diagnostics: every wpmec node publishes its own health there.
EVERY_NODE = 'every wpmec node'

#: keep_last depth of the data topics. Reliable keep_last loses a sample only when a reader
#: falls more than ``depth`` samples behind (its history overwrites the oldest), so a burst of
#: up to this many messages arrives whole however slow the reader. Measured on a 2-core machine
#: (Fast DDS, subscriber in another process): at depth 100 a 1 kHz burst of 1000 10k-row clouds
#: lost 12 % and an unpaced burst of 1000 small decisions 83 %; at depth 1000 none. Readers that
#: keep up cost no memory for it (samples are allocated as they queue).
#: tests/unit/test_msgs_topics.py checks an unpaced 1000-message burst.
QOS_DEPTH = 1000
#: /clock's depth: the data topics' (12-byte messages). It was 10 (a clock is a latest value),
#: but a recorder that rejoins must get back every slot's clock like every other topic's message.
CLOCK_DEPTH = QOS_DEPTH
#: Seconds of history a publisher keeps for a subscriber that (re)joins late: the lifespan of
#: the samples of its transient_local history (see :func:`_reliable`).
HISTORY_S = 10


def _reliable(depth: int) -> QoSProfile:
    """The publishers' profile: reliable, keep_last(depth), transient_local, lifespan HISTORY_S.

    Why transient_local: a recorder killed and restarted (or started late) must still get every
    slot. A transient_local writer keeps its last samples and sends them to a transient_local
    reader when it matches, so a restarted recorder receives what it missed (and what its killed
    predecessor had not yet written out) and the bag has every slot. Volatile readers (the
    decision nodes' subscriptions: ``Topic.subscriber_qos``, RViz) match it too and get no
    history: they want the current slot, not the past.

    Why the lifespan: a volatile writer frees a sample once every reader acknowledged it; a
    transient_local one keeps ``depth`` samples whatever happens, and at M = 10000 devices a
    state is 460 KB and a marker array 400 KB. Measured (peak RSS, greedy, 300 unpaced slots,
    2-core shared machine): at M = 10000 volatile gives simulator 88-91 MB, device scheduler
    75 MB; transient_local keep_last(1000) 349 / 222 MB after 300 slots and growing with the run
    (~900 MB at 1000 slots). A lifespan bounds the history in *time*, the unit of what it must
    cover (a recorder's restart, 1 to 3 s measured, plus its unflushed chunk, ``flush_period``
    1 s): memory is about HISTORY_S x the publisher's byte rate, whatever the run's length, M, U
    and rate. With HISTORY_S = 10: M = 10000 at 15-17 slots/s, simulator 285-310 MB, device
    scheduler 187-201 MB (at 3-7 slots/s: 141-191 / 104-131 MB); M = 40, simulator 82 -> 95 MB,
    the others unchanged. ``depth`` still caps it in messages (and keeps the burst tolerance
    above); a per-topic depth would not help at M = 10000, where the rate is low and each
    message large. Lower HISTORY_S to save memory, at the price of a shorter restart window.
    The lifespan also applies in the readers' queues: a sample not taken within HISTORY_S of
    being sent is dropped, which only a reader stalled for that long would see.
    """
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      lifespan=Duration(seconds=HISTORY_S),
                      liveliness=LivelinessPolicy.AUTOMATIC)


def _latched() -> QoSProfile:
    """/wpmec/run's profile: reliable, transient_local, keep_last(1), no lifespan: the latest
    announcement of the world reaches every node that joins while the simulator runs, however
    late (ROS's "latched" topic, as /tf_static)."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL,
                      liveliness=LivelinessPolicy.AUTOMATIC)


def _live(depth: int) -> QoSProfile:
    """The visualization topics' profile: reliable, keep_last(depth), volatile, no history.

    Why not transient_local like the data: the scene and the paths are drawn from the state (a
    bag has every slot's state, so nothing of a slot is lost with them), a viewer that joins
    wants the current picture, and they are the heaviest topics: the last 500 poses of every
    UAV each slot (32 KB a UAV) and one marker per device (400 KB at M = 10000). Their history
    held most of the simulator's memory: soak at (40, 4), 20-40 slots/s, RSS 82 -> 130-155 MB
    with it; a restarted recorder misses the slots of its restart on these two topics only."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE,
                      liveliness=LivelinessPolicy.AUTOMATIC)


@lru_cache(maxsize=None)
def message_class(type_name: str) -> type:
    """The Python class of a message type name, imported on first use: 'pkg/msg/Type',
    'pkg/Type', service and action message types ('pkg/srv/Name_Event',
    'pkg/action/Name_FeedbackMessage', ...) included. ValueError names what is wrong."""
    parts = type_name.split('/')
    if len(parts) == 2:
        parts = [parts[0], 'msg', parts[1]]
    if len(parts) != 3 or not all(parts):
        raise ValueError(f'the message type {type_name!r} is invalid (expected pkg/msg/Type)')
    pkg, kind, name = parts
    try:
        module = importlib.import_module(f'{pkg}.{kind}')
    except ImportError as exc:
        raise ValueError(f'cannot load message type {type_name!r}: {exc} (is its package '
                         'installed and sourced here?)') from None
    cls = getattr(module, name, None)
    if cls is None and '_' in name:  # 'Fibonacci_FeedbackMessage' -> Fibonacci.Impl.FeedbackMessage
        base, _, member = name.rpartition('_')
        owner = getattr(module, base, None)
        cls = getattr(owner, member, None) or getattr(getattr(owner, 'Impl', None), member, None)
    if cls is None or not hasattr(cls, 'get_fields_and_field_types'):
        raise ValueError(f'cannot load message type {type_name!r}: no {name} in {pkg}.{kind}')
    return cls


@dataclass(frozen=True)
class Topic:
    """One topic of the contract. ``qos`` is shared: copy it (``QoSProfile(**...)``) before
    changing it. ``fields`` is the table schema for PointCloud2 topics; ``layout`` describes the
    other types' content."""

    name: str
    type_name: str
    qos: QoSProfile
    publisher: str
    subscribers: tuple[str, ...]
    description: str
    fields: tuple[FieldSpec, ...] = ()
    layout: str = ''

    @property
    def msg_class(self) -> type:
        return message_class(self.type_name)

    @property
    def subscriber_qos(self) -> QoSProfile:
        """``qos`` with volatile durability: what a node subscribes with when it wants live
        messages only (no history when it starts late or restarts). The recorder subscribes
        with ``qos`` itself (transient_local) to get the history."""
        q = self.qos
        return QoSProfile(history=q.history, depth=q.depth, reliability=q.reliability,
                          durability=DurabilityPolicy.VOLATILE, deadline=q.deadline,
                          lifespan=q.lifespan, liveliness=q.liveliness,
                          liveliness_lease_duration=q.liveliness_lease_duration,
                          avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)

    @property
    def offered_qos(self) -> dict[str, Any]:
        """The QoS as rosbag2 (metadata version 9) writes it in offered_qos_profiles."""
        return qos_to_rosbag2(self.qos)


STATE = '/wpmec/state'
DEVICE_DECISION = '/wpmec/decision/devices'
UAV_DECISION = '/wpmec/decision/uavs'
METRICS = '/wpmec/metrics'
CLOCK = '/clock'
MARKERS = '/wpmec/markers'
#: Template of the per-UAV path topics; ``uav_path_topic(u)`` gives a concrete one.
UAV_PATH = '/wpmec/path/uav_<u>'
RUN = '/wpmec/run'
DIAGNOSTICS = '/diagnostics'

_TABLE_LAYOUT = ('PointCloud2 table: height 1, width = rows, packed little-endian fields, '
                 'header.stamp = slot * T, frame map')

TOPICS: dict[str, Topic] = {t.name: t for t in (
    Topic(STATE, 'sensor_msgs/msg/PointCloud2', _reliable(QOS_DEPTH), SIMULATOR,
          (DEVICE_SCHEDULER, POLICY, RECORDER),
          'State at the start of the slot: one row per device (kind 0), then one per UAV (kind 1).',
          fields=STATE_FIELDS, layout=_TABLE_LAYOUT),
    Topic(DEVICE_DECISION, 'sensor_msgs/msg/PointCloud2', _reliable(QOS_DEPTH), DEVICE_SCHEDULER,
          (POLICY, SIMULATOR, RECORDER),
          'Device side of alternation round i: alpha per device, the common tau and what the '
          'scheduler found (starved, infeasible); '
          'final = 1 only at round I_max (scheduling.max_rounds): the applied device decision '
          'is the one of the round whose UAV decision has final = 1.',
          fields=DEVICE_DECISION_FIELDS, layout=_TABLE_LAYOUT),
    Topic(UAV_DECISION, 'sensor_msgs/msg/PointCloud2', _reliable(QOS_DEPTH), POLICY,
          (DEVICE_SCHEDULER, SIMULATOR, RECORDER),
          'UAV side of alternation round i: beta and waypoint per UAV; '
          'final = 1 on the round the simulator applies. A waypoint is a request: the simulator '
          'flies each UAV toward it, clamped to the area [0, area_side]^2 and to the reach of '
          'one slot (uav.max_speed * T from where the UAV is; physics.clamp_waypoints); the '
          'position reached is the next state\'s UAV row (and the last pose of '
          '/wpmec/path/uav_<u>).',
          fields=UAV_DECISION_FIELDS, layout=_TABLE_LAYOUT),
    Topic(METRICS, 'std_msgs/msg/Float64MultiArray', _reliable(QOS_DEPTH), SIMULATOR,
          (RECORDER,),
          'Per-slot metrics after the physics step; data[i] is METRICS_LABELS[i].',
          layout=f'one layout.dim: label = the {len(METRICS_LABELS)} metric names joined by '
                 f'commas (name i labels data[i]), size = stride = {len(METRICS_LABELS)}; '
                 'data_offset 0'),
    Topic(CLOCK, 'rosgraph_msgs/msg/Clock', _reliable(CLOCK_DEPTH), SIMULATOR,
          (DEVICE_SCHEDULER, POLICY, RECORDER),
          'Simulation time slot * T, for nodes with use_sim_time (rclpy subscribes best effort, '
          'which matches a reliable publisher).',
          layout='clock = slot * T'),
    Topic(MARKERS, 'visualization_msgs/msg/MarkerArray', _live(QOS_DEPTH), SIMULATOR,
          (RECORDER, RVIZ),
          'Scene for RViz: devices coloured by energy, UAVs by beta with labels, APs, laser.',
          layout='namespaces devices, uavs, uav_labels, aps, laser; frame map'),
    Topic(UAV_PATH, 'nav_msgs/msg/Path', _live(QOS_DEPTH), SIMULATOR,
          (RECORDER, RVIZ),
          'Trajectory flown so far by UAV u (its last sizes.PATH_POSES positions), one topic '
          'per UAV: the positions reached, not the waypoints requested.',
          layout='poses[k].pose.position = where UAV u was at the end of a slot, '
                 'poses[k].header.stamp = that slot * T (the last pose: header.stamp); frame map'),
    Topic(RUN, 'diagnostic_msgs/msg/DiagnosticStatus', _latched(), SIMULATOR,
          (DEVICE_SCHEDULER, POLICY, RECORDER, FAULT_INJECTOR),
          'The world the simulator runs: an id chosen when it starts a new world (kept in its '
          'checkpoint: a resumed simulator keeps it), sent at start and again, state ended, '
          'after its last slot. On a new id the decision nodes start over (a new world, not '
          'stale slots); on ended every node but the simulator ends (unless its parameter '
          'stay_up is true), the recorder once it has recorded the last slot.',
          layout='name "wpmec run", hardware_id = run id (16 hex digits), message = state; '
                 'values run_id, state (running|ended), seed, slots, resumed, last_slot '
                 '(ended only)'),
)}

#: /diagnostics is the ROS convention's topic, not a topic of the run's data: every wpmec
#: node publishes on it (not recorded by default: ``topic`` finds it, ``all_topics`` does not
#: list it). ``wpmec_msgs_py.health`` says what a status holds.
DIAGNOSTICS_TOPIC = Topic(
    DIAGNOSTICS, 'diagnostic_msgs/msg/DiagnosticArray', _live(100), EVERY_NODE, (SIMULATOR,),
    'Node health: each node\'s counters (published, dropped by topic and reason, deadline '
    'misses, fallbacks, restarts, latency) once a second, when a run ends and at exit; the '
    'simulator gathers them into summary.json ("nodes").',
    layout='status[0]: name = node, hardware_id wpmec, message running|run ended|exited, '
           'values = counters (wpmec_msgs_py.health)')


def uav_path_topic(u: int) -> Topic:
    """The path topic of UAV ``u`` ('/wpmec/path/uav_<u>')."""
    if isinstance(u, bool) or int(u) != u or u < 0:
        raise ValueError(f'UAV index must be a non-negative integer, got {u!r}')
    return replace(TOPICS[UAV_PATH], name=UAV_PATH.replace('<u>', str(int(u))))


def topic(name: str) -> Topic:
    """The registry entry of a concrete topic name, per-UAV path topics included."""
    if name in TOPICS and name != UAV_PATH:
        return TOPICS[name]
    if name == DIAGNOSTICS:
        return DIAGNOSTICS_TOPIC
    prefix = UAV_PATH.split('<u>')[0]
    if name.startswith(prefix) and name[len(prefix):].isdigit():
        return uav_path_topic(int(name[len(prefix):]))
    raise KeyError(f'{name!r} is not a wpmec topic')


def all_topics(n_uavs: int) -> list[Topic]:
    """Every concrete topic of a run with ``n_uavs`` UAVs (what the recorder subscribes to)."""
    return ([t for t in TOPICS.values() if t.name != UAV_PATH]
            + [uav_path_topic(u) for u in range(n_uavs)])


# ---------------------------------------------------------------------------------------------
# QoS as rosbag2 writes it

#: RMW_DURATION_INFINITE (INT64_MAX ns) as rosbag2 writes it: {sec: 9223372036, nsec: 854775807}.
RMW_DURATION_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_INFINITE_NS = 2**63 - 1


def _duration_dict(d: Duration) -> dict[str, int]:
    ns = d.nanoseconds
    if ns <= 0 or ns >= _INFINITE_NS:  # 0 = unspecified, which every RMW treats as infinite
        return dict(RMW_DURATION_INFINITE)
    sec, nsec = divmod(ns, 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_to_rosbag2(qos: QoSProfile, *, as_discovered: bool = False) -> dict[str, Any]:
    """One entry of rosbag2's (metadata version 9) ``offered_qos_profiles``: history, depth,
    reliability, durability, deadline, lifespan, liveliness, liveliness_lease_duration,
    avoid_ros_namespace_conventions; lower-case enum names; unspecified (0) and infinite
    durations as {sec: 9223372036, nsec: 854775807}.

    By default it renders the declared profile. ``as_discovered=True`` renders what
    ``ros2 bag record`` itself writes for a Fast DDS publisher: discovery does not carry the
    history, so history 'unknown' and depth 0, and system defaults resolved (liveliness
    automatic). Use one or the other consistently: rosbags yields no messages when the QoS in
    metadata.yaml and in the MCAP channel differ.
    """
    history, depth = qos.history.name.lower(), int(qos.depth)
    liveliness = qos.liveliness.name.lower()
    reliability = qos.reliability.name.lower()
    durability = qos.durability.name.lower()
    if as_discovered:
        history, depth = 'unknown', 0
        if liveliness == 'system_default':
            liveliness = 'automatic'
        if reliability == 'system_default':
            reliability = 'reliable'
        if durability == 'system_default':
            durability = 'volatile'
    return {
        'history': history,
        'depth': depth,
        'reliability': reliability,
        'durability': durability,
        'deadline': _duration_dict(qos.deadline),
        'lifespan': _duration_dict(qos.lifespan),
        'liveliness': liveliness,
        'liveliness_lease_duration': _duration_dict(qos.liveliness_lease_duration),
        'avoid_ros_namespace_conventions': bool(qos.avoid_ros_namespace_conventions),
    }


def qos_from_rosbag2(d: dict[str, Any], *, default_depth: int = QOS_DEPTH) -> QoSProfile:
    """The QoSProfile a player should offer for a recorded ``offered_qos_profiles`` entry.
    History 'unknown' (what discovery reports) or a depth of 0 becomes keep_last(default_depth);
    infinite durations become unspecified (0), which means the same."""
    def enum(cls: Any, key: str, fallback: Any) -> Any:
        value = d.get(key)
        if isinstance(value, int):
            member = cls(value)
        else:
            member = cls.__members__.get(str(value).upper())
        return fallback if member in (None, cls.UNKNOWN) else member

    def duration(key: str) -> Duration:
        v = d.get(key) or RMW_DURATION_INFINITE
        ns = int(v['sec']) * 1_000_000_000 + int(v['nsec'])
        return Duration(nanoseconds=0 if ns >= _INFINITE_NS else ns)

    history = enum(HistoryPolicy, 'history', HistoryPolicy.KEEP_LAST)
    depth = int(d.get('depth') or 0)
    if history in (HistoryPolicy.KEEP_LAST, HistoryPolicy.SYSTEM_DEFAULT) and depth <= 0:
        history, depth = HistoryPolicy.KEEP_LAST, default_depth
    return QoSProfile(
        history=history, depth=depth,
        reliability=enum(ReliabilityPolicy, 'reliability', ReliabilityPolicy.RELIABLE),
        durability=enum(DurabilityPolicy, 'durability', DurabilityPolicy.VOLATILE),
        deadline=duration('deadline'), lifespan=duration('lifespan'),
        liveliness=enum(LivelinessPolicy, 'liveliness', LivelinessPolicy.AUTOMATIC),
        liveliness_lease_duration=duration('liveliness_lease_duration'),
        avoid_ros_namespace_conventions=bool(d.get('avoid_ros_namespace_conventions', False)))


def qos_summary(qos: QoSProfile) -> str:
    """A short human form, e.g. 'reliable, volatile, keep_last(100)'."""
    hist = qos.history.name.lower()
    if qos.history == HistoryPolicy.KEEP_LAST:
        hist = f'keep_last({qos.depth})'
    return f'{qos.reliability.name.lower()}, {qos.durability.name.lower()}, {hist}'


# ---------------------------------------------------------------------------------------------
# Documentation generated from the registry


def _cell(text: str) -> str:
    return text.replace('|', '\\|').replace('\n', ' ')


def _fields_cell(t: Topic) -> str:
    if t.fields:
        cols = '; '.join(f'`{f.name}` {_np_name(f.dtype)}: {f.doc}' for f in t.fields)
        return _cell(cols)
    if t.name == METRICS:
        return _cell(', '.join(f'[{i}] `{label}`' for i, label in enumerate(METRICS_LABELS)))
    return _cell(t.layout)


def _np_name(dtype: str) -> str:
    return np.dtype(dtype).name


def topics_markdown() -> str:
    """README_TOPICS.md, generated from the registry."""
    lines = [
        '# wpmec topics',
        '',
        'Generated from `wpmec_msgs_py/topics.py` by `topics_markdown()`; do not edit by hand.',
        'Regenerate with `python -m wpmec_msgs_py.topics > ros_ws/src/wpmec_msgs_py/README_TOPICS.md`.',
        '',
        'All types are standard common_interfaces messages, so any ROS 2 Jazzy install can echo,',
        'record and replay them. Tables travel as `sensor_msgs/msg/PointCloud2` '
        '(height 1, width = rows, packed little-endian fields, `header.stamp` = slot * T exactly, '
        'frame `map`).',
        '',
        '| topic | type | QoS | publisher | subscribers | fields |',
        '|---|---|---|---|---|---|',
    ]
    for t in (*TOPICS.values(), DIAGNOSTICS_TOPIC):
        lines.append('| ' + ' | '.join((
            f'`{t.name}`', f'`{t.type_name}`', qos_summary(t.qos), t.publisher,
            ', '.join(t.subscribers), _fields_cell(t))) + ' |')
    lines += ['', '## What each topic carries', '']
    for t in (*TOPICS.values(), DIAGNOSTICS_TOPIC):
        lines.append(f'- `{t.name}`: {t.description}')
    lines += [
        '',
        '## Metrics',
        '',
        f'`{METRICS}` is a `std_msgs/msg/Float64MultiArray` of one dimension: `layout.dim[0]` has '
        f'size and stride {len(METRICS_LABELS)} and its `label` is the metric names in order, '
        "joined by commas (`slot,sim_time,...`): name i labels `data[i]`. A plotting tool "
        f'reaches a metric at `{METRICS}/data[i]`.',
        '',
        '| i | label | plot path | meaning |',
        '|---|---|---|---|',
    ]
    for i, (label, doc) in enumerate(METRICS_FIELDS):
        lines.append(f'| {i} | `{label}` | `{METRICS}/data[{i}]` | {_cell(doc)} |')
    lines += [
        '',
        '## QoS',
        '',
        f'The data topics (state, decisions, metrics, /clock) are reliable, transient_local, '
        f'keep_last({QOS_DEPTH}), lifespan {HISTORY_S} s; the visualization topics (markers, '
        f'paths) reliable, volatile, keep_last({QOS_DEPTH}), no history (they are drawn from the '
        'state and are the heaviest topics). A reliable reader loses a sample '
        f'only when it falls more than `depth` samples behind, so a burst of up to {QOS_DEPTH} '
        'messages arrives whole however slow the reader. Transient_local: each publisher keeps '
        f'the messages of its last {HISTORY_S} s (the lifespan; at most `depth`) and sends them to '
        'a transient_local subscriber that matches later, so a recorder restarted after a kill '
        'gets back what it missed (it drops what its bag already holds). The decision nodes '
        'subscribe volatile (`Topic.subscriber_qos`): a late volatile subscriber sees only what is '
        'published after it matched. With Fast DDS a publisher '
        'can see the match (`get_subscription_count()`) before the subscriber has matched it '
        '(`get_publisher_count()`), and what it publishes in between can be lost (measured: the '
        'first 1 to 20 messages) to a volatile subscriber: a protocol that must not lose its first '
        'message waits for both sides, or repeats it until answered. Deadline and liveliness '
        'lease are left unspecified (infinite); liveliness is automatic.',
        '',
    ]
    return '\n'.join(lines)


if __name__ == '__main__':
    print(topics_markdown(), end='')
