"""``wpmec bag info|play|compare|export|recover|whatif``: what a recorded run holds, and replays.

A run recorded by ``wpmec run`` (or ``ros2 run wpmec_sim recorder``) is a rosbag2 bag (MCAP) whose
``custom_data`` holds the scenario (YAML), the algorithm and the device side. From it:

* ``info``: duration, slots, topics (type, count, QoS), scenario, algorithm and the run summary
  computed from the recorded /wpmec/metrics.
* ``play``: publishes the recorded CDR bytes with their recorded timing scaled by ``--rate``
  (0 = as fast as possible) and the QoS stored in the bag, /clock included; ``--lockstep`` sends
  slot t+1 only after the live nodes' final decisions of slot t (for what-if replays).
* ``compare A B``: per-slot differences of the final decisions (alpha, tau, beta, waypoints) and
  the efficiency each bag's decisions give on the recorded states, re-simulated with the physics
  core (one slot from each state; the state carries everything a slot's accounting needs).
* ``export --csv DIR``: per-slot metrics and final decisions as CSV files.
* ``recover``: rebuild a bag whose recorder was killed (every completed chunk).
* ``whatif``: play the recorded states into a live device_scheduler + policy (any algorithm),
  record their decisions into a new bag and compare it with the original.

A bag that is missing, corrupt, truncated or not a rosbag2/MCAP bag gives one line on stderr
and exit code 2.
"""
from __future__ import annotations

import argparse
import csv
import json
import os
import signal
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from wpmec_sim.bag import Bag, BagError, open_bag, recover_bag

__all__ = ['add_bag_parser', 'RunData', 'load_run', 'message_slot', 'PlayOptions', 'PlayStats',
           'Player', 'play_bag', 'compare_runs', 'SlotComparison', 'resimulate', 'whatif']

EXIT_BAD_BAG = 2


# =============================================================================================
# Reading a recorded run


def _T():
    from wpmec_msgs_py import topics
    return topics


def _cdr_stamp_ns(data: bytes, offset: int) -> int | None:
    """sec (int32) / nanosec (uint32) at ``offset`` of a CDR message (after its 4-byte
    encapsulation header), honouring the endianness flag."""
    if len(data) < offset + 8:
        return None
    endian = '<' if data[1] & 1 else '>'
    sec, nsec = struct.unpack_from(endian + 'iI', data, offset)
    return sec * 1_000_000_000 + nsec


# Where a type keeps the stamp that says which slot a message belongs to (slot * T).
_STAMP_AT = {
    'sensor_msgs/msg/PointCloud2': 4,      # header.stamp
    'nav_msgs/msg/Path': 4,                # header.stamp
    'rosgraph_msgs/msg/Clock': 4,          # clock
    'visualization_msgs/msg/MarkerArray': 8,  # markers[0].header.stamp (after the length)
}


def message_slot(type_name: str, data: bytes, T: float) -> int | None:
    """The slot a recorded wpmec message belongs to, from its stamp (slot * T) or, for the
    metrics, its ``slot`` entry; None when the type carries none."""
    try:
        if type_name == 'std_msgs/msg/Float64MultiArray':
            from rclpy.serialization import deserialize_message
            from std_msgs.msg import Float64MultiArray
            from wpmec_msgs_py.schema import METRICS_INDEX
            msg = deserialize_message(data, Float64MultiArray)
            i = METRICS_INDEX['slot']
            return int(msg.data[i]) if len(msg.data) > i else None
        off = _STAMP_AT.get(type_name)
        if off is None:
            return None
        if off == 8 and struct.unpack_from('<I' if data[1] & 1 else '>I', data, 4)[0] == 0:
            return None  # an empty MarkerArray
        ns = _cdr_stamp_ns(data, off)
    except Exception:  # noqa: BLE001 - a damaged payload has no slot
        return None
    if ns is None or ns < 0:
        return None
    period = int(round(T * 1e9))
    return int((2 * ns + period) // (2 * period))


@dataclass
class RunData:
    """What a bag says about a run: scenario, per-slot states, decisions and metrics."""
    bag: Bag
    cfg: Any                      # WpmecConfig or None
    cfg_error: str
    T: float
    algorithm: str
    device_side: str
    states: dict = field(default_factory=dict)      # slot -> StateMsg
    devices: dict = field(default_factory=dict)     # slot -> {round: DeviceDecisionMsg}
    uavs: dict = field(default_factory=dict)        # slot -> {round: UavDecisionMsg}
    metrics: dict = field(default_factory=dict)     # slot -> {label: value}
    topic_slots: dict = field(default_factory=dict)  # topic -> sorted slots seen

    @property
    def slots(self) -> list[int]:
        keys = self.metrics or self.states
        return sorted(keys)

    def final(self, slot: int):
        """(uav decision, device decision, round) applied in ``slot``: the UAV decision marked
        final and the device decision of the same round, as the simulator pairs them; None
        where it is missing."""
        uav = next((u for r, u in sorted(self.uavs.get(slot, {}).items()) if u.final), None)
        if uav is None:
            return None, None, 0
        return uav, self.devices.get(slot, {}).get(uav.round), uav.round

    def summary(self) -> dict:
        from wpmec_sim.metrics import summarize
        return summarize([self.metrics[s] for s in sorted(self.metrics)])


def scenario_of(bag: Bag):
    """(WpmecConfig or None, why not) from the bag's custom_data 'scenario' YAML."""
    import yaml
    from wpmec_sim.config import ConfigError, make_config
    text = bag.custom_data.get('scenario')
    if not text:
        return None, 'no scenario in custom_data (not recorded by wpmec?)'
    try:
        data = yaml.safe_load(text)
        return make_config(data if isinstance(data, dict) else {}), ''
    except (yaml.YAMLError, ConfigError, TypeError) as exc:
        return None, f'the scenario in custom_data is not a valid wpmec scenario: {exc}'


def load_run(bag: Bag | str | os.PathLike, *, states: bool = True, decisions: bool = True,
             metrics: bool = True) -> RunData:
    """Decode the wpmec topics of a bag (validating every message against the contract).
    Raises BagError for a damaged bag or a message that is not what its topic promises."""
    from rclpy.serialization import deserialize_message
    from wpmec_msgs_py.contract import (DeviceDecisionMsg, MetricsMsg, StateMsg,
                                        UavDecisionMsg)
    T = _T()
    if not isinstance(bag, Bag):
        bag = open_bag(bag)
    cfg, why = scenario_of(bag)
    period = cfg.world.slot_length if cfg is not None else 1.0
    M = cfg.world.num_devices if cfg is not None else None
    U = cfg.world.num_uavs if cfg is not None else None
    run = RunData(bag, cfg, why, period, bag.custom_data.get('algorithm', ''),
                  bag.custom_data.get('device_side', ''))
    have = {t.name: t.type for t in bag.topics}
    wanted = {}
    for name, on, kind in ((T.STATE, states, 'sensor_msgs/msg/PointCloud2'),
                           (T.DEVICE_DECISION, decisions, 'sensor_msgs/msg/PointCloud2'),
                           (T.UAV_DECISION, decisions, 'sensor_msgs/msg/PointCloud2'),
                           (T.METRICS, metrics, 'std_msgs/msg/Float64MultiArray')):
        if on and name in have:
            if have[name] != kind:
                raise BagError(f'{bag.path}: topic {name} has type {have[name]}, not {kind}: '
                               f'not a wpmec run')
            wanted[name] = kind
    if not wanted:
        return run
    classes = {n: T.message_class(k) for n, k in wanted.items()}
    for i, m in enumerate(bag.messages(topics=list(wanted))):
        try:
            msg = deserialize_message(m.data, classes[m.topic])
            if m.topic == T.STATE:
                s = StateMsg.from_msg(msg, period, M=M, U=U)
                run.states.setdefault(s.slot, s)
            elif m.topic == T.DEVICE_DECISION:
                d = DeviceDecisionMsg.from_msg(msg, period, M=M)
                run.devices.setdefault(d.slot, {}).setdefault(d.round, d)
            elif m.topic == T.UAV_DECISION:
                u = UavDecisionMsg.from_msg(msg, period, U=U)
                run.uavs.setdefault(u.slot, {}).setdefault(u.round, u)
            else:
                mm = MetricsMsg.from_msg(msg)
                run.metrics.setdefault(mm.slot, mm.to_dict())
        except BagError:
            raise
        except Exception as exc:  # noqa: BLE001 - bad CDR or a contract violation
            raise BagError(f'{bag.path}: message {i} on {m.topic} is not a valid wpmec message '
                           f'({exc})') from None
    return run


# =============================================================================================
# info


def _fmt_ns(ns: int | None) -> str:
    if ns is None:
        return '-'
    return time.strftime('%Y-%m-%d %H:%M:%S', time.localtime(ns / 1e9)) + f'.{ns % 10**9 // 10**6:03d}'


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.iterdir()) if path.is_dir() else path.stat().st_size


def qos_text(profiles: list[dict]) -> str:
    """The offered QoS as recorded, e.g. 'reliable, volatile, keep_last(1000)'; a publisher seen
    by discovery has history 'unknown' (Fast DDS does not announce it)."""
    if not profiles:
        return 'no offered QoS recorded'
    q = profiles[0]
    hist = f"keep_last({q['depth']})" if q['history'] == 'keep_last' else f"history {q['history']}"
    more = f' ({len(profiles)} publishers)' if len(profiles) > 1 else ''
    return f"{q['reliability']}, {q['durability']}, {hist}{more}"


def info_dict(bag_path: str | os.PathLike) -> dict:
    bag = open_bag(bag_path)
    run = load_run(bag, states=False, decisions=False)
    start, end = bag.start_ns, bag.end_ns
    cfg = run.cfg
    out = {
        'path': str(bag.path), 'files': [str(f) for f in bag.files], 'bytes': _size(bag.path),
        'ros_distro': bag.ros_distro, 'message_count': bag.message_count,
        'start_ns': start, 'end_ns': end,
        'duration_s': (end - start) / 1e9 if start is not None else 0.0,
        'topics': [{'name': t.name, 'type': t.type, 'count': t.count,
                    'qos': qos_text(t.qos),
                    'type_hash': t.hash} for t in bag.topics],
        'algorithm': run.algorithm, 'device_side': run.device_side,
        'scenario': None if cfg is None else {
            'num_devices': cfg.world.num_devices, 'num_uavs': cfg.world.num_uavs,
            'num_aps': cfg.world.num_aps, 'seed': cfg.world.seed,
            'slot_length': cfg.world.slot_length},
        'scenario_note': run.cfg_error,
        'slots': len(run.slots),
        'first_slot': run.slots[0] if run.slots else None,
        'last_slot': run.slots[-1] if run.slots else None,
        'summary': run.summary() if run.metrics else None,
    }
    return out


def cmd_info(args) -> int:
    from wpmec_sim.metrics import format_summary
    d = info_dict(args.bag)
    if args.json:
        print(json.dumps(d, indent=1))
        return 0
    if args.scenario:
        print(open_bag(args.bag).custom_data.get('scenario', ''), end='')
        return 0
    lines = [
        f"bag          {d['path']}  ({len(d['files'])} file{'s' * (len(d['files']) != 1)}, "
        f"{d['bytes'] / 1024:.1f} KiB)",
        f"duration     {d['duration_s']:.3f} s  ({_fmt_ns(d['start_ns'])} .. {_fmt_ns(d['end_ns'])})",
        f"messages     {d['message_count']}",
    ]
    if d['slots']:
        lines.append(f"slots        {d['slots']} ({d['first_slot']}..{d['last_slot']})")
    else:
        lines.append('slots        0 (no /wpmec/metrics)')
    sc = d['scenario']
    if sc:
        lines.append(f"scenario     M={sc['num_devices']} U={sc['num_uavs']} APs={sc['num_aps']} "
                     f"seed={sc['seed']} T={sc['slot_length']} s")
    else:
        lines.append(f"scenario     unknown: {d['scenario_note']}")
    lines.append(f"algorithm    {d['algorithm'] or 'unknown'}"
                 + (f" (device side {d['device_side']})" if d['device_side'] else ''))
    lines.append('topics')
    w = max([len(t['name']) for t in d['topics']] + [5])
    wt = max([len(t['type']) for t in d['topics']] + [4])
    for t in d['topics']:
        lines.append(f"  {t['name']:<{w}}  {t['type']:<{wt}}  {t['count']:>7}  {t['qos']}")
    print('\n'.join(lines))
    if d['summary'] and d['summary'].get('slots'):
        print(format_summary(d['summary'], 'summary (from the recorded /wpmec/metrics)'))
    return 0


# =============================================================================================
# play


@dataclass
class PlayOptions:
    rate: float = 1.0                  # 0 = as fast as possible
    topics: list[str] | None = None    # None = every topic of the bag
    start_slot: int | None = None
    end_slot: int | None = None        # inclusive
    loop: bool = False
    remap: dict[str, str] = field(default_factory=dict)
    clock: bool = True                 # publish /clock (recorded, else synthesised slot * T)
    timing: str = 'log'                # 'log': recorded receive times; 'sim': slot * T
    wait: dict[str, int] = field(default_factory=dict)   # topic ('*' = every one) -> subscribers
    wait_recorders: int = 0            # recorders subscribed to the decision topics too
    wait_timeout: float = 30.0
    settle: float = 0.5                # after the matches, this long without a change in the
                                       # graph: the subscribers' side of a match lags
    lockstep: bool = False             # slot t+1 only after slot t's final decisions
    deadline: float = 5.0              # lockstep: longest wait for a slot's decisions
    resend: float = 1.0                # lockstep: send a slot's state again after this long
                                       # without its decisions (a subscriber that matched late
                                       # lost it; the others drop the copy as stale); 0 = never
    ack_timeout: float = 0.3           # at the end: wait this long at most for every
                                       # subscriber's acknowledgement (ros2 bag play
                                       # --wait-for-all-acked). Fast DDS acknowledges a
                                       # keep_last(1000) writer at its heartbeat, every 3 s.
    burst: int = 64 * 1024             # --rate 0: pause 1 ms after this many bytes (or 256
                                       # messages); 0 = never. An unpaced burst overflows the
                                       # transport's buffers on a busy machine: what is dropped
                                       # is repaired only at the next heartbeat (3 s), or lost
                                       # if the player exits first
    domain_id: int | None = None


@dataclass
class PlayStats:
    messages: int = 0
    bytes: int = 0
    wall_s: float = 0.0
    slots: int = 0
    missed: int = 0                    # lockstep slots whose decisions did not come in time
    resent: int = 0                    # lockstep: states sent again (see PlayOptions.resend)
    interrupted: bool = False          # stopped by SIGINT / SIGTERM
    per_topic: dict = field(default_factory=dict)

    def line(self) -> str:
        w = max(self.wall_s, 1e-9)
        return (f'played {self.messages} messages ({self.bytes / 1e6:.2f} MB) in {self.wall_s:.2f} s: '
                f'{self.messages / w:.0f} msg/s, {self.bytes / 1e6 / w:.1f} MB/s'
                + (f'; {self.slots} slots, {self.missed} without decisions in time'
                   + (f', {self.resent} states sent again' if self.resent else '')
                   if self.slots else '')
                + (' (interrupted)' if self.interrupted else ''))


class PlayError(RuntimeError):
    """Playing could not start (e.g. the subscribers never came)."""


class Player:
    """Publishes a bag's messages as rclpy raw publishers (see :class:`PlayOptions`)."""

    def __init__(self, bag: Bag, opt: PlayOptions, *, log: Callable[[str], None] = print):
        self.bag, self.opt, self.log = bag, opt, log
        T = _T()
        cfg, _ = scenario_of(bag)
        self.cfg = cfg
        self.period = cfg.world.slot_length if cfg is not None else 1.0
        have = {t.name: t for t in bag.topics}
        names = list(have) if opt.topics is None else list(opt.topics)
        unknown = [n for n in names if n not in have]
        if unknown:
            raise BagError(f'{bag.path}: no topic(s) {unknown} in this bag '
                           f'(topics: {sorted(have)})')
        self.synth_clock = False
        if opt.clock and T.CLOCK not in names:
            if T.CLOCK in have:
                names.append(T.CLOCK)
            else:
                self.synth_clock = True
        self.names = names
        self.infos = have
        if opt.timing not in ('log', 'sim'):
            raise ValueError(f"timing must be 'log' or 'sim', not {opt.timing!r}")
        self.stop_signal = None
        self.need_slot = (opt.start_slot is not None or opt.end_slot is not None
                          or opt.timing == 'sim' or opt.lockstep or self.synth_clock)

    # -- ROS -----------------------------------------------------------------------------------
    def _qos(self, name: str):
        from rclpy.qos import QoSProfile
        from wpmec_msgs_py.topics import qos_from_rosbag2
        T = _T()
        info = self.infos.get(name)
        if info is not None and info.qos:
            return qos_from_rosbag2(info.qos[0])
        try:
            return T.topic(name).qos
        except KeyError:
            return QoSProfile(depth=T.QOS_DEPTH)

    def _setup(self):
        import rclpy
        T = _T()
        from rclpy.signals import SignalHandlerOptions
        self.ctx = rclpy.Context()
        kw = {} if self.opt.domain_id is None else {'domain_id': self.opt.domain_id}
        # SIGINT / SIGTERM stop the playback between two messages (our handlers: rclpy's would
        # only shut down its default context, not this one).
        self._old_handlers = {}
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old_handlers[sig] = signal.signal(sig, self._on_signal)
        # args=[]: our command line (e.g. --remap A:=B) is not for rcl
        rclpy.init(args=[], context=self.ctx, signal_handler_options=SignalHandlerOptions.NO, **kw)
        self.node = rclpy.create_node('wpmec_bag_player', context=self.ctx)
        from rclpy.executors import SingleThreadedExecutor
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.pubs = {}
        for name in self.names:
            out = self.opt.remap.get(name, name)
            try:
                cls = T.message_class(self.infos[name].type)
            except (ImportError, AttributeError, ValueError):
                raise BagError(f'{self.bag.path}: topic {name} has type '
                               f'{self.infos[name].type!r}, which is not installed here') from None
            self.pubs[name] = self.node.create_publisher(cls, out, self._qos(name))
        if self.synth_clock:
            from rosgraph_msgs.msg import Clock
            out = self.opt.remap.get(T.CLOCK, T.CLOCK)
            self.pubs[T.CLOCK] = self.node.create_publisher(Clock, out, T.topic(T.CLOCK).qos)
        self.dev_rounds: dict[int, set] = {}
        self.final_round: dict[int, int] = {}
        if self.opt.lockstep:
            for name, cb in ((T.DEVICE_DECISION, self._on_devices), (T.UAV_DECISION, self._on_uavs)):
                t = T.topic(name)
                self.node.create_subscription(t.msg_class, t.name, cb, t.subscriber_qos)

    def _on_signal(self, signum, _frame):
        self.stop_signal = signum

    def _stopped(self) -> bool:
        import rclpy
        return self.stop_signal is not None or not rclpy.ok(context=self.ctx)

    def _sleep_until(self, target: float) -> None:
        while not self._stopped():
            delay = target - time.monotonic()
            if delay <= 0:
                return
            time.sleep(min(delay, 0.05))

    def _on_devices(self, msg):
        from wpmec_msgs_py.contract import ContractError, DeviceDecisionMsg
        try:
            d = DeviceDecisionMsg.from_msg(msg, self.period)
        except ContractError:
            return
        self.dev_rounds.setdefault(d.slot, set()).add(d.round)

    def _on_uavs(self, msg):
        from wpmec_msgs_py.contract import ContractError, UavDecisionMsg
        try:
            u = UavDecisionMsg.from_msg(msg, self.period)
        except ContractError:
            return
        if u.final:
            self.final_round.setdefault(u.slot, u.round)

    def _decided(self, slot: int) -> bool:
        r = self.final_round.get(slot)
        return r is not None and r in self.dev_rounds.get(slot, ())

    def _waiting_for(self) -> list[str]:
        """What the start still waits for (empty: ready)."""
        T = _T()
        missing = []
        for name, pub in self.pubs.items():
            want = self.opt.wait.get(self.opt.remap.get(name, name), self.opt.wait.get(name))
            if want is None:
                want = self.opt.wait.get('*', 0)
            have = pub.get_subscription_count()
            if have < want:
                missing.append(f'{self.opt.remap.get(name, name)} has {have} of {want} subscribers')
        if self.opt.lockstep:
            for sub in self.node.subscriptions:
                if sub.get_publisher_count() < 1:
                    missing.append(f'no publisher of {sub.topic_name} (lockstep needs the '
                                   f'decision nodes)')
        if self.opt.wait_recorders:
            for name in (T.DEVICE_DECISION, T.UAV_DECISION):
                rec = {i.node_name for i in self.node.get_subscriptions_info_by_topic(name)
                       if i.node_name == T.RECORDER or i.node_name.startswith(T.RECORDER + '_')}
                if len(rec) < self.opt.wait_recorders:
                    missing.append(f'{len(rec)} of {self.opt.wait_recorders} recorders on {name}')
        return missing

    def _graph_signature(self) -> tuple:
        names = set(self.pubs) | {s.topic_name for s in self.node.subscriptions}
        return (tuple(p.get_subscription_count() for p in self.pubs.values()),
                tuple(s.get_publisher_count() for s in self.node.subscriptions),
                tuple(sorted((n, len(self.node.get_subscriptions_info_by_topic(n)),
                              len(self.node.get_publishers_info_by_topic(n))) for n in names)))

    def _wait_for_subscribers(self) -> None:
        if not (self.opt.wait or self.opt.lockstep or self.opt.wait_recorders):
            return
        end = time.monotonic() + self.opt.wait_timeout
        while True:
            missing = self._waiting_for()
            if not missing:
                break
            if self._stopped():
                raise KeyboardInterrupt
            if time.monotonic() > end:
                raise PlayError('timed out waiting: ' + '; '.join(missing))
            self.executor.spin_once(timeout_sec=0.05)
        # A publisher sees a match before its subscriber does, and volatile messages sent in
        # between are lost: wait until the graph has not changed for `settle` seconds.
        sig, since = self._graph_signature(), time.monotonic()
        while time.monotonic() - since < self.opt.settle and time.monotonic() < end:
            self.executor.spin_once(timeout_sec=0.02)
            now = self._graph_signature()
            if now != sig:
                sig, since = now, time.monotonic()

    # -- the messages --------------------------------------------------------------------------
    def _selection(self) -> Iterator[tuple[str, bytes, int, int | None]]:
        """(topic, data, log_time, slot) of the messages to play, in log-time order."""
        lo, hi = self.opt.start_slot, self.opt.end_slot
        last_slot = None
        for m in self.bag.messages(topics=self.names):
            slot = message_slot(m.type_name, m.data, self.period) if self.need_slot else None
            if slot is None:
                slot = last_slot
            else:
                last_slot = slot
            if lo is not None and (slot is None or slot < lo):
                continue
            if hi is not None and slot is not None and slot > hi:
                continue
            yield m.topic, m.data, m.log_time_ns, slot

    def run(self) -> PlayStats:
        """Wait for the subscribers (as asked), play, wait for their acknowledgements."""
        from rclpy.duration import Duration
        stats = PlayStats()
        t_start = time.monotonic()
        try:
            try:
                self._setup()
                self._wait_for_subscribers()
                t_start = time.monotonic()
                self._play(stats)
            except KeyboardInterrupt:
                if self.stop_signal is None:
                    raise
                stats.interrupted = True
            stats.wall_s = time.monotonic() - t_start
            timeout = min(self.opt.ack_timeout, 1.0) if stats.interrupted else self.opt.ack_timeout
            end = time.monotonic() + timeout
            for pub in self.pubs.values():
                pub.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))
        finally:
            if not stats.wall_s:
                stats.wall_s = time.monotonic() - t_start
            self._teardown()
        return stats

    def _play(self, stats: PlayStats) -> None:
        from rclpy.serialization import serialize_message
        from rosgraph_msgs.msg import Clock
        from wpmec_msgs_py.tables import slot_to_stamp
        T = _T()
        rate = self.opt.rate
        while True:
            first_log = first_slot = None
            iter_start = 0.0
            clock_slot = None
            pending = None   # lockstep: (slot, state) whose decisions we wait for
            burst_bytes = burst_msgs = 0
            for topic, data, log_ns, slot in self._selection():
                if self._stopped():
                    raise KeyboardInterrupt
                if pending is not None and slot is not None and slot > pending[0]:
                    self._wait_decisions(*pending, stats)
                    pending = None
                if rate > 0 and not self.opt.lockstep:
                    if first_log is None:   # the timeline starts at the first played message
                        first_log, first_slot, iter_start = log_ns, slot, time.monotonic()
                    if self.opt.timing == 'log':
                        target = iter_start + (log_ns - first_log) / 1e9 / rate
                    else:
                        target = iter_start + ((slot or 0) - (first_slot or 0)) \
                            * self.period / rate
                    self._sleep_until(target)
                if self.synth_clock and slot is not None and \
                        (clock_slot is None or slot > clock_slot):
                    self.pubs[T.CLOCK].publish(
                        serialize_message(Clock(clock=slot_to_stamp(slot, self.period))))
                    clock_slot = slot
                self.pubs[topic].publish(data)
                stats.messages += 1
                stats.bytes += len(data)
                if rate == 0 and self.opt.burst:
                    burst_bytes += len(data)
                    burst_msgs += 1
                    if burst_bytes >= self.opt.burst or burst_msgs >= 256:
                        time.sleep(0.001)
                        burst_bytes = burst_msgs = 0
                stats.per_topic[topic] = stats.per_topic.get(topic, 0) + 1
                if self.opt.lockstep and topic == T.STATE and slot is not None:
                    pending = (slot, data)
                    stats.slots += 1
            if pending is not None:
                self._wait_decisions(*pending, stats)
            if not self.opt.loop:
                return

    def _wait_decisions(self, slot: int, state: bytes, stats: PlayStats) -> None:
        T = _T()
        start = sent = time.monotonic()
        while not self._decided(slot):
            now = time.monotonic()
            if now - start > self.opt.deadline or self._stopped():
                stats.missed += 1
                if stats.missed <= 3:
                    self.log(f'slot {slot}: no final decisions within {self.opt.deadline} s')
                return
            if self.opt.resend > 0 and now - sent > self.opt.resend:
                self.pubs[T.STATE].publish(state)
                stats.resent += 1
                sent = now
            self.executor.spin_once(timeout_sec=0.01)

    def _teardown(self) -> None:
        import rclpy
        for sig, old in getattr(self, '_old_handlers', {}).items():
            signal.signal(sig, old)
        try:
            if hasattr(self, 'executor'):
                self.executor.shutdown()
            if hasattr(self, 'node'):
                self.node.destroy_node()
        finally:
            if hasattr(self, 'ctx'):
                rclpy.try_shutdown(context=self.ctx)


def play_bag(bag: Bag | str | os.PathLike, opt: PlayOptions, **kw) -> PlayStats:
    if not isinstance(bag, Bag):
        bag = open_bag(bag)
    return Player(bag, opt, **kw).run()


def _parse_remap(items: list[str]) -> dict[str, str]:
    out = {}
    for it in items or []:
        if ':=' not in it:
            raise ValueError(f'--remap {it!r}: expected OLD:=NEW, e.g. /wpmec/markers:=/markers')
        old, new = it.split(':=', 1)
        if not old.startswith('/') or not new.startswith('/'):
            raise ValueError(f'--remap {it!r}: both names must be absolute (start with /)')
        out[old] = new
    return out


def _parse_wait(items: list[str]) -> dict[str, int]:
    out = {}
    for it in items or []:
        topic, _, n = it.rpartition('=') if '=' in it else ('*', '', it)
        try:
            k = int(n)
        except ValueError:
            raise ValueError(f'--wait {it!r}: expected N or TOPIC=N') from None
        if k < 0:
            raise ValueError(f'--wait {it!r}: N must be >= 0')
        out[topic or '*'] = k
    return out


def cmd_play(args) -> int:
    opt = PlayOptions(rate=args.rate, topics=args.topics or None, start_slot=args.start_slot,
                      end_slot=args.end_slot, loop=args.loop, remap=_parse_remap(args.remap),
                      clock=not args.no_clock, timing=args.timing, wait=_parse_wait(args.wait),
                      wait_timeout=args.wait_timeout, lockstep=args.lockstep,
                      deadline=args.deadline, resend=args.resend,
                      ack_timeout=args.wait_for_all_acked)
    if opt.rate < 0:
        raise ValueError(f'--rate {opt.rate}: must be >= 0 (0 = as fast as possible)')
    bag = open_bag(args.bag)
    try:
        stats = Player(bag, opt, log=lambda s: print(f'wpmec bag play: {s}', file=sys.stderr)).run()
    except PlayError as exc:
        print(f'wpmec bag play: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('wpmec bag play: interrupted', file=sys.stderr)
        return 130
    print(stats.line())
    return 0


# =============================================================================================
# compare


def resimulate(cfg, state, uav=None, devices=None) -> tuple[dict, bool]:
    """The metrics of one slot run from a recorded state with the given final decisions
    (contract messages); the simulator's fallback where one is missing. (metrics, fallback)."""
    from wpmec_sim.env import fallback_device_schedule, loiter_decision
    from wpmec_sim.messages import devices_from_msg, state_from_msg, uav_from_msg
    from wpmec_sim.metrics import slot_metrics
    from wpmec_sim.physics import apply_slot, plan_slot
    ws = state_from_msg(state)
    u = uav_from_msg(uav) if uav is not None else loiter_decision(ws)
    plan = plan_slot(ws, u, cfg)
    d = devices_from_msg(devices) if devices is not None else \
        fallback_device_schedule(ws, plan, cfg)
    # Only the accounting matters here: device mobility after the slot draws from a throwaway
    # generator, and the AP layout (for the next slot's gains) is not needed.
    _, record = apply_slot(ws, plan, d, cfg, [np.random.default_rng(0)])
    return slot_metrics(record, cfg.world.slot_length), (uav is None or devices is None)


@dataclass
class SlotComparison:
    slot: int
    rounds_a: int
    rounds_b: int
    alpha_diff: int | None      # devices whose alpha differs (None: a side lacks a decision)
    tau_a: float | None
    tau_b: float | None
    beta_diff: int | None
    waypoint_max_m: float | None
    eta_a: float | None          # re-simulated efficiency, bit/J
    eta_b: float | None
    fallback_a: bool = False
    fallback_b: bool = False
    eta_a_recorded: float | None = None
    eta_b_recorded: float | None = None

    @property
    def same(self) -> bool:
        return (self.alpha_diff == 0 and self.beta_diff == 0 and self.tau_a == self.tau_b
                and self.waypoint_max_m == 0.0)

    def row(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d['same'] = self.same
        return d


def compare_runs(a: RunData, b: RunData) -> tuple[list[SlotComparison], dict]:
    """Per-slot comparison of the final decisions of two runs on the recorded states (A's, or
    B's where A has none), and a summary."""
    cfg = a.cfg or b.cfg
    notes = []
    if cfg is None:
        notes.append(f'no scenario in either bag ({a.cfg_error}); efficiencies not computed')
    elif a.cfg is not None and b.cfg is not None and a.cfg != b.cfg:
        sizes = [(c.world.num_devices, c.world.num_uavs) for c in (a.cfg, b.cfg)]
        if sizes[0] != sizes[1]:
            raise BagError(f'{a.bag.path} and {b.bag.path} are runs of different sizes '
                           f'(M, U) = {sizes[0]} and {sizes[1]}: their decisions do not compare')
        notes.append("the bags' scenarios differ; re-simulating with A's")
    slots = sorted(set(a.states) | set(b.states))
    slots = [s for s in slots if a.uavs.get(s) or b.uavs.get(s) or s in a.metrics or s in b.metrics]
    rows = []
    state_mismatch = 0
    for s in slots:
        state = a.states.get(s, b.states.get(s))
        if s in a.states and s in b.states and a.states[s] != b.states[s]:
            state_mismatch += 1
        ua, da, ra = a.final(s)
        ub, db, rb = b.final(s)
        alpha_diff = tau_a = tau_b = beta_diff = wp = None
        if da is not None:
            tau_a = da.tau
        if db is not None:
            tau_b = db.tau
        if da is not None and db is not None and da.M == db.M:
            alpha_diff = int((da.alpha != db.alpha).sum())
        if ua is not None and ub is not None and ua.U == ub.U:
            beta_diff = int((ua.beta != ub.beta).sum())
            wp = float(np.sqrt(((ua.xyz - ub.xyz) ** 2).sum(axis=1)).max())
        eta_a = eta_b = None
        fa = fb = False
        if cfg is not None and state is not None:
            ma, fa = resimulate(cfg, state, ua, da)
            mb, fb = resimulate(cfg, state, ub, db)
            eta_a, eta_b = ma['efficiency'], mb['efficiency']
        rows.append(SlotComparison(
            s, ra, rb, alpha_diff, tau_a, tau_b, beta_diff, wp, eta_a, eta_b, fa, fb,
            a.metrics.get(s, {}).get('efficiency'), b.metrics.get(s, {}).get('efficiency')))
    if state_mismatch:
        notes.append(f'{state_mismatch} slots have different recorded states in A and B; '
                     f"re-simulated on A's")

    def mean(xs):
        xs = [x for x in xs if x is not None]
        return float(np.mean(xs)) if xs else None

    def max_rel(pairs):
        errs = [abs(x - y) / max(abs(y), 1e-300) for x, y in pairs
                if x is not None and y is not None]
        return float(max(errs)) if errs else None

    ea, eb = mean(r.eta_a for r in rows), mean(r.eta_b for r in rows)
    summary = {
        'a': str(a.bag.path), 'b': str(b.bag.path),
        'algorithm_a': a.algorithm, 'algorithm_b': b.algorithm,
        'slots': len(rows),
        'same_decisions': sum(r.same for r in rows),
        'different_decisions': sum(not r.same for r in rows),
        'alpha_differences': sum(r.alpha_diff or 0 for r in rows),
        'beta_differences': sum(r.beta_diff or 0 for r in rows),
        'missing_a': sum(r.fallback_a for r in rows) if cfg else None,
        'missing_b': sum(r.fallback_b for r in rows) if cfg else None,
        'mean_efficiency_a_mbit_per_j': None if ea is None else ea / 1e6,
        'mean_efficiency_b_mbit_per_j': None if eb is None else eb / 1e6,
        'efficiency_change': None if not ea or eb is None else (eb - ea) / ea,
        # the re-simulation against what each run's simulator recorded (0 when faithful)
        'resim_vs_recorded_a': max_rel((r.eta_a, r.eta_a_recorded) for r in rows),
        'resim_vs_recorded_b': max_rel((r.eta_b, r.eta_b_recorded) for r in rows),
        'notes': notes,
    }
    return rows, summary


def _f(x, fmt='.4g'):
    return '-' if x is None else format(x, fmt)


def print_comparison(rows: list[SlotComparison], summary: dict, *, all_slots: bool = False,
                     out=None) -> None:
    p = lambda s='': print(s, file=out or sys.stdout)  # noqa: E731
    p(f"A  {summary['a']}  ({summary['algorithm_a'] or 'unknown algorithm'})")
    p(f"B  {summary['b']}  ({summary['algorithm_b'] or 'unknown algorithm'})")
    p(f"slots compared             {summary['slots']}")
    p(f"identical final decisions  {summary['same_decisions']} "
      f"(different {summary['different_decisions']}; alpha differs in "
      f"{summary['alpha_differences']} device-slots, beta in {summary['beta_differences']} "
      f"UAV-slots)")
    if summary['mean_efficiency_a_mbit_per_j'] is not None:
        ch = summary['efficiency_change']
        p(f"mean efficiency on the recorded states: A {summary['mean_efficiency_a_mbit_per_j']:.4f}"
          f" Mbit/J, B {summary['mean_efficiency_b_mbit_per_j']:.4f} Mbit/J"
          + (f' ({ch * 100:+.2f} %)' if ch is not None else ''))
        p(f"slots without final decisions (fallback applied): A {summary['missing_a']}, "
          f"B {summary['missing_b']}")
        for side in 'ab':
            v = summary[f'resim_vs_recorded_{side}']
            if v is not None:
                p(f"re-simulated vs recorded efficiency, {side.upper()}: max relative "
                  f"difference {v:.3g}")
    for n in summary['notes']:
        p(f'note: {n}')
    shown = [r for r in rows if all_slots or not r.same]
    if shown:
        p()
        p(f"{'slot':>5} {'rnd':>5} {'alpha≠':>6} {'tau A':>9} {'tau B':>9} {'beta≠':>5} "
          f"{'wp Δ m':>8} {'eta A Mbit/J':>13} {'eta B Mbit/J':>13}")
        for r in shown:
            p(f"{r.slot:>5} {f'{r.rounds_a}/{r.rounds_b}':>5} {_f(r.alpha_diff, 'd'):>6} "
              f"{_f(r.tau_a, '.5f'):>9} {_f(r.tau_b, '.5f'):>9} {_f(r.beta_diff, 'd'):>5} "
              f"{_f(r.waypoint_max_m, '.2f'):>8} "
              f"{_f(None if r.eta_a is None else r.eta_a / 1e6, '.4f'):>13}"
              f"{'*' if r.fallback_a else ' '}"
              f"{_f(None if r.eta_b is None else r.eta_b / 1e6, '.4f'):>13}"
              f"{'*' if r.fallback_b else ' '}")
        if any(r.fallback_a or r.fallback_b for r in shown):
            p('  * no final decisions recorded for that slot: the simulator fallback')


def _write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def cmd_compare(args) -> int:
    a, b = load_run(args.a, metrics=True), load_run(args.b, metrics=True)
    for run, which in ((a, 'A'), (b, 'B')):
        if not run.states and not run.uavs:
            raise BagError(f'{run.bag.path} ({which}): no /wpmec/state and no decisions: '
                           f'nothing to compare')
    rows, summary = compare_runs(a, b)
    if args.csv:
        _write_csv(Path(args.csv), [r.row() for r in rows])
    if args.json:
        print(json.dumps({'summary': summary, 'slots': [r.row() for r in rows]}, indent=1))
    else:
        print_comparison(rows, summary, all_slots=args.all)
    return 0


# =============================================================================================
# export


def export_csv(run: RunData, out_dir: Path, *, all_rounds: bool = False) -> dict[str, int]:
    """metrics.csv, decisions_devices.csv and decisions_uavs.csv in ``out_dir``; returns the
    number of rows of each."""
    from wpmec_msgs_py.schema import METRICS_LABELS
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = [{k: run.metrics[s][k] for k in METRICS_LABELS} for s in sorted(run.metrics)]
    for m in metrics:
        for k in ('slot', 'rounds', 'missed', 'deadline_misses', 'n_starved', 'infeasible',
                  'uav_violations', 'device_shortfalls', 'n_type1_devices', 'n_type2_devices',
                  'n_type1_uavs', 'n_type2_uavs'):
            if k in m and float(m[k]).is_integer():
                m[k] = int(m[k])
    dev_rows, uav_rows = [], []
    for s in sorted(set(run.devices) | set(run.uavs)):
        if all_rounds:
            devs = sorted(run.devices.get(s, {}).values(), key=lambda d: d.round)
            uavs = sorted(run.uavs.get(s, {}).values(), key=lambda u: u.round)
            final_round = run.final(s)[2]
        else:
            u, d, final_round = run.final(s)
            devs, uavs = [x for x in (d,) if x is not None], [x for x in (u,) if x is not None]
        for d in devs:
            for i in range(d.M):
                dev_rows.append({'slot': s, 'round': d.round, 'applied': int(d.round == final_round),
                                 'device': i, 'alpha': int(d.alpha[i]), 'tau': d.tau,
                                 'local': int(d.local), 'starved': d.starved,
                                 'infeasible': int(d.infeasible)})
        for u in uavs:
            for i in range(u.U):
                uav_rows.append({'slot': s, 'round': u.round, 'applied': int(u.final),
                                 'uav': i, 'beta': int(u.beta[i]), 'x': float(u.x[i]),
                                 'y': float(u.y[i]), 'z': float(u.z[i])})
    _write_csv(out_dir / 'metrics.csv', metrics)
    _write_csv(out_dir / 'decisions_devices.csv', dev_rows)
    _write_csv(out_dir / 'decisions_uavs.csv', uav_rows)
    return {'metrics.csv': len(metrics), 'decisions_devices.csv': len(dev_rows),
            'decisions_uavs.csv': len(uav_rows)}


def cmd_export(args) -> int:
    run = load_run(args.bag, states=False)
    counts = export_csv(run, Path(args.csv), all_rounds=args.all_rounds)
    for name, n in counts.items():
        print(f'  {Path(args.csv) / name}: {n} rows')
    return 0


# =============================================================================================
# recover


def cmd_recover(args) -> int:
    report = recover_bag(args.bag, args.out, keep_original=not args.delete_original)
    print(report)
    print('  the source was ' + ('complete (closed)' if report.source_complete else
                                 'not closed: its unfinished tail (the chunk in progress) is lost'))
    if not args.out:
        kept = '' if args.delete_original else ' (originals kept as *.orig)'
        print(f'  repaired in place{kept}')
    try:
        d = info_dict(report.out_dir)
        print(f"  readable: {d['message_count']} messages, {d['slots']} slots with metrics")
    except BagError as exc:
        print(f'  the recovered bag does not open: {exc}')
        return 1
    return 0


# =============================================================================================
# whatif


def whatif(bag_path: str | os.PathLike, out_dir: str | os.PathLike, *, algorithm: str = '',
           device_side: str = '', model_dir: str = '', start_slot: int | None = None,
           end_slot: int | None = None, deadline: float = 5.0, wait_timeout: float = 60.0,
           log: Callable[[str], None] = print) -> tuple[RunData, RunData, PlayStats]:
    """Play the recorded states of a bag in lockstep into a live device_scheduler and policy
    (``algorithm``, default: the bag's), record their decisions into ``out_dir/bag``. Returns
    (run A, run B, play stats)."""
    from .graph import Graph, RunOptions, free_domain_id
    T = _T()
    bag = open_bag(bag_path)
    cfg, why = scenario_of(bag)
    if cfg is None:
        raise BagError(f'{bag.path}: {why}; a what-if replay needs the scenario')
    if T.STATE not in {t.name for t in bag.topics}:
        raise BagError(f'{bag.path}: no {T.STATE} recorded: nothing to replay')
    algorithm = algorithm or bag.custom_data.get('algorithm') or 'greedy'
    device_side = device_side or bag.custom_data.get('device_side') or 'mural'
    out = Path(out_dir)
    if (out / 'bag').exists():
        raise BagError(f'{out / "bag"} already exists; give a new --out')
    # The new bag holds the live decisions only: the states are A's (and a state sent again by
    # the lockstep player would otherwise be recorded twice).
    opt = RunOptions(algorithm=algorithm, device_side=device_side, model_dir=model_dir,
                     record=True, bag_dir=str(out / 'bag'), visualization=False,
                     record_topics=f'{T.DEVICE_DECISION},{T.UAV_DECISION}')
    domain = free_domain_id()
    with Graph(cfg, opt, out, domain) as graph:
        graph.start(['device_scheduler', 'policy', 'recorder'])
        popt = PlayOptions(rate=0.0, topics=[T.STATE], start_slot=start_slot, end_slot=end_slot,
                           clock=True, wait={T.STATE: 2}, wait_recorders=1,
                           wait_timeout=wait_timeout, lockstep=True, deadline=deadline,
                           domain_id=domain)
        try:
            stats = Player(bag, popt, log=log).run()
        except PlayError as exc:
            failed = graph.failed()
            tails = ''.join(f'\n{n} exited with {c}: {graph.log_tail(n, 5)}' for n, c in failed.items())
            raise PlayError(f'{exc}{tails}') from None
        graph.kill('recorder', signal.SIGINT)
        rc = graph.procs['recorder'].returncode
        if rc != 0:
            raise PlayError(f'the recorder exited with {rc}: {graph.log_tail("recorder", 5)}')
    return load_run(bag), load_run(out / 'bag'), stats


def cmd_whatif(args) -> int:
    src = Path(args.bag).resolve()
    name = src.parent.name if src.name == 'bag' else src.name   # runs/<name>/bag -> <name>
    out = args.out or str(Path('runs') / f'{name}-whatif-{args.algorithm or "same"}')
    try:
        a, b, stats = whatif(args.bag, out, algorithm=args.algorithm or '',
                             device_side=args.device_side or '', model_dir=args.model or '',
                             start_slot=args.start_slot, end_slot=args.end_slot,
                             deadline=args.deadline,
                             log=lambda s: print(f'wpmec bag whatif: {s}', file=sys.stderr))
    except PlayError as exc:
        print(f'wpmec bag whatif: {exc}', file=sys.stderr)
        return 1
    print(stats.line())
    print(f'  recorded the live decisions into {b.bag.path}')
    rows, summary = compare_runs(a, b)
    _write_csv(Path(out) / 'compare.csv', [r.row() for r in rows])
    (Path(out) / 'compare.json').write_text(json.dumps(
        {'summary': summary, 'slots': [r.row() for r in rows]}, indent=1))
    print_comparison(rows, summary, all_slots=False)
    print(f"  written {Path(out) / 'compare.csv'}, {Path(out) / 'compare.json'}")
    return 0


# =============================================================================================
# The command line


def _run(func: Callable[[Any], int], args) -> int:
    """One-line errors (exit 2) for bad bags and bad options, never a traceback."""
    from wpmec_sim.config import ConfigError
    try:
        return func(args)
    except BrokenPipeError:   # e.g. `wpmec bag compare A B | head`: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except (BagError, ConfigError) as exc:
        print(f'wpmec bag {args.bag_command}: {exc}', file=sys.stderr)
        return EXIT_BAD_BAG
    except (ValueError, OSError, struct.error, UnicodeDecodeError, KeyError) as exc:
        if os.environ.get('WPMEC_DEBUG'):
            raise
        print(f'wpmec bag {args.bag_command}: {type(exc).__name__}: {exc}', file=sys.stderr)
        return EXIT_BAD_BAG


def add_bag_parser(sub) -> None:
    """Register ``wpmec bag ...`` (and ``--no-record`` on ``wpmec run``, which records by
    default into runs/<name>/bag)."""
    run = sub.choices.get('run')
    if run is not None:
        run.add_argument('--no-record', action='store_true',
                         help='graph: do not record the run (default: every topic into '
                         'runs/<name>/bag, a rosbag2 MCAP bag; see `wpmec bag`)')
    b = sub.add_parser('bag', help='recorded runs: info, play, compare, export, recover, whatif',
                       description='What a recorded run holds, and replays of it.',
                       formatter_class=argparse.RawDescriptionHelpFormatter,
                       epilog='Bags are rosbag2 (Jazzy, MCAP) directories: runs/<name>/bag.')
    bs = b.add_subparsers(dest='bag_command', required=True)

    def add(name, func, help_, **kw):
        p = bs.add_parser(name, help=help_, description=help_, **kw)
        p.set_defaults(func=lambda args, f=func: _run(f, args))
        return p

    p = add('info', cmd_info, 'duration, slots, topics, scenario, algorithm and run summary')
    p.add_argument('bag', help='bag directory (or a .mcap file)')
    p.add_argument('--json', action='store_true', help='print it as JSON')
    p.add_argument('--scenario', action='store_true', help='print the recorded scenario YAML')

    p = add('play', cmd_play, 'publish the recorded messages, with their timing scaled by --rate')
    p.add_argument('bag')
    p.add_argument('--rate', type=float, default=1.0,
                   help='playback speed: 1 = as recorded, 2 = twice as fast, 0 = as fast as '
                   'possible (default: %(default)s)')
    p.add_argument('--timing', choices=('log', 'sim'), default='log',
                   help="'log': the recorded receive times (ros2 bag play); 'sim': one slot per "
                   "T/rate of wall time, whatever speed the run was recorded at "
                   "(default: %(default)s)")
    p.add_argument('--topics', nargs='+', metavar='TOPIC', help='play only these topics')
    p.add_argument('--start-slot', type=int, metavar='T', help='first slot to play')
    p.add_argument('--end-slot', type=int, metavar='T', help='last slot to play (inclusive)')
    p.add_argument('--loop', action='store_true', help='start over at the end, until Ctrl-C')
    p.add_argument('--remap', action='append', default=[], metavar='OLD:=NEW',
                   help='publish topic OLD as NEW (repeatable)')
    p.add_argument('--no-clock', action='store_true',
                   help='do not publish /clock (default: the recorded /clock, or slot * T '
                   'synthesised at each slot when the bag has none)')
    p.add_argument('--wait', action='append', default=[], metavar='N|TOPIC=N',
                   help='before sending, wait until every played topic (or TOPIC) has N matched '
                   'subscribers, then 0.5 s for their side of the match (repeatable)')
    p.add_argument('--wait-timeout', type=float, default=30.0, metavar='S',
                   help='give up waiting after S seconds (exit 1) (default: %(default)s)')
    p.add_argument('--wait-for-all-acked', type=float, default=0.3, metavar='S',
                   help='at the end, wait up to S seconds for every subscriber to acknowledge '
                   '(Fast DDS acknowledges at its 3 s heartbeat) (default: %(default)s)')
    p.add_argument('--lockstep', action='store_true',
                   help='send slot t+1 only after the final decisions of slot t were published '
                   '(live device_scheduler and policy); ignores --rate')
    p.add_argument('--deadline', type=float, default=5.0, metavar='S',
                   help='--lockstep: longest wait for a slot\'s decisions (default: %(default)s)')
    p.add_argument('--resend', type=float, default=1.0, metavar='S',
                   help='--lockstep: send a slot\'s state again after S seconds without its '
                   'decisions (a node that matched late lost it; the others drop the copy); '
                   '0 = never (default: %(default)s)')

    p = add('compare', cmd_compare, 'per-slot differences of the final decisions of two bags and '
            'the efficiency each gives on the recorded states')
    p.add_argument('a', help='bag A (e.g. the original run)')
    p.add_argument('b', help='bag B (e.g. a what-if replay)')
    p.add_argument('--all', action='store_true', help='list every slot, not only differing ones')
    p.add_argument('--csv', metavar='FILE', help='also write the per-slot table here')
    p.add_argument('--json', action='store_true', help='print summary and table as JSON')

    p = add('export', cmd_export, 'per-slot metrics and final decisions as CSV files')
    p.add_argument('bag')
    p.add_argument('--csv', required=True, metavar='DIR',
                   help='directory for metrics.csv, decisions_devices.csv, decisions_uavs.csv')
    p.add_argument('--all-rounds', action='store_true',
                   help='every alternation round, not only the applied one')

    p = add('recover', cmd_recover, 'rebuild a bag whose recorder was killed (every completed '
            'chunk)')
    p.add_argument('bag')
    p.add_argument('--out', metavar='DIR', help='write the recovered bag here (default: repair '
                   'in place, keeping the originals as *.orig)')
    p.add_argument('--delete-original', action='store_true',
                   help='in place: delete the damaged originals instead of keeping *.orig')

    from .algorithms import algorithm_names
    from .device_side import DEVICE_SIDES
    p = add('whatif', cmd_whatif, "replay the recorded states into a live device_scheduler and "
            "policy, record their decisions into a new bag and compare it with this one")
    p.add_argument('bag')
    p.add_argument('--algorithm', choices=algorithm_names(),
                   help="UAV policy of the live nodes (default: the bag's)")
    p.add_argument('--device-side', choices=DEVICE_SIDES,
                   help="device-side algorithm (default: the bag's)")
    p.add_argument('--model', metavar='DIR', help='model directory of a learned algorithm')
    p.add_argument('--out', metavar='DIR',
                   help='output: DIR/bag, DIR/compare.csv, DIR/compare.json and node logs '
                   '(default: runs/<name>-whatif-<algorithm> for runs/<name>/bag)')
    p.add_argument('--start-slot', type=int, metavar='T')
    p.add_argument('--end-slot', type=int, metavar='T')
    p.add_argument('--deadline', type=float, default=5.0, metavar='S',
                   help="longest wait for a slot's decisions (default: %(default)s)")
