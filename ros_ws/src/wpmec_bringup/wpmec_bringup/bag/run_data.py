"""What a recorded run holds: the slots of its messages, its scenario, states, decisions,
metrics, and ``info``.

A run recorded by ``wpmec run`` (or ``ros2 run wpmec_sim recorder``) is a rosbag2 bag (MCAP) whose
``custom_data`` holds the scenario (YAML), the algorithm and the device side.
"""
from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml
from wpmec_msgs_py import topics
from wpmec_msgs_py.contract import DeviceDecisionMsg, MetricsMsg, StateMsg, UavDecisionMsg
from wpmec_sim.config import ConfigError, make_config
from wpmec_sim.metrics import summarize
from wpmec_sim.bag import recorded_slots
from wpmec_sim.bag import Bag, BagError, open_bag


# =============================================================================================
# Reading a recorded run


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
        return summarize([self.metrics[s] for s in sorted(self.metrics)])


def scenario_of(bag: Bag):
    """(WpmecConfig or None, why not) from the bag's custom_data 'scenario' YAML."""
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
    for name, on, kind in ((topics.STATE, states, 'sensor_msgs/msg/PointCloud2'),
                           (topics.DEVICE_DECISION, decisions, 'sensor_msgs/msg/PointCloud2'),
                           (topics.UAV_DECISION, decisions, 'sensor_msgs/msg/PointCloud2'),
                           (topics.METRICS, metrics, 'std_msgs/msg/Float64MultiArray')):
        if on and name in have:
            if have[name] != kind:
                raise BagError(f'{bag.path}: topic {name} has type {have[name]}, not {kind}: '
                               f'not a wpmec run')
            wanted[name] = kind
    if not wanted:
        return run
    classes = {n: topics.message_class(k) for n, k in wanted.items()}
    for i, m in enumerate(bag.messages(topics=list(wanted))):
        try:
            msg = deserialize_message(m.data, classes[m.topic])
            if m.topic == topics.STATE:
                s = StateMsg.from_msg(msg, period, M=M, U=U)
                run.states.setdefault(s.slot, s)
            elif m.topic == topics.DEVICE_DECISION:
                d = DeviceDecisionMsg.from_msg(msg, period, M=M)
                run.devices.setdefault(d.slot, {}).setdefault(d.round, d)
            elif m.topic == topics.UAV_DECISION:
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


def format_ns(ns: int | None) -> str:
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
        **recorded_slots(bag, run.T).info(),
        'summary': run.summary() if run.metrics else None,
    }
    return out


