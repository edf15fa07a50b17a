"""``wpmec bag play``: publish the recorded CDR bytes with their recorded timing scaled by a rate
(0 = as fast as possible) and the QoS stored in the bag, /clock included; ``lockstep`` sends slot
t+1 only after the live nodes' final decisions of slot t (for what-if replays).
"""
from __future__ import annotations

import os
import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Iterator


from wpmec_msgs_py import topics
from wpmec_msgs_py.contract import ContractError, DeviceDecisionMsg, UavDecisionMsg
from wpmec_msgs_py.tables import slot_to_stamp
from wpmec_msgs_py.topics import qos_from_rosbag2
from wpmec_sim.bag import Bag, BagError, message_slot, open_bag

from .run_data import scenario_of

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
        if opt.clock and topics.CLOCK not in names:
            if topics.CLOCK in have:
                names.append(topics.CLOCK)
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
        info = self.infos.get(name)
        if info is not None and info.qos:
            return qos_from_rosbag2(info.qos[0])
        try:
            return topics.topic(name).qos
        except KeyError:
            return QoSProfile(depth=topics.QOS_DEPTH)

    def _setup(self):
        import rclpy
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
                cls = topics.message_class(self.infos[name].type)
            except (ImportError, AttributeError, ValueError):
                raise BagError(f'{self.bag.path}: topic {name} has type '
                               f'{self.infos[name].type!r}, which is not installed here') from None
            self.pubs[name] = self.node.create_publisher(cls, out, self._qos(name))
        if self.synth_clock:
            from rosgraph_msgs.msg import Clock
            out = self.opt.remap.get(topics.CLOCK, topics.CLOCK)
            self.pubs[topics.CLOCK] = self.node.create_publisher(Clock, out, topics.topic(topics.CLOCK).qos)
        self.dev_rounds: dict[int, set] = {}
        self.final_round: dict[int, int] = {}
        if self.opt.lockstep:
            for name, cb in ((topics.DEVICE_DECISION, self._on_devices), (topics.UAV_DECISION, self._on_uavs)):
                t = topics.topic(name)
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
        try:
            d = DeviceDecisionMsg.from_msg(msg, self.period)
        except ContractError:
            return
        self.dev_rounds.setdefault(d.slot, set()).add(d.round)

    def _on_uavs(self, msg):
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
            for name in (topics.DEVICE_DECISION, topics.UAV_DECISION):
                rec = {i.node_name for i in self.node.get_subscriptions_info_by_topic(name)
                       if i.node_name == topics.RECORDER or i.node_name.startswith(topics.RECORDER + '_')}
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
                    self.pubs[topics.CLOCK].publish(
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
                if self.opt.lockstep and topic == topics.STATE and slot is not None:
                    pending = (slot, data)
                    stats.slots += 1
            if pending is not None:
                self._wait_decisions(*pending, stats)
            if not self.opt.loop:
                return

    def _wait_decisions(self, slot: int, state: bytes, stats: PlayStats) -> None:
        start = sent = time.monotonic()
        while not self._decided(slot):
            now = time.monotonic()
            if now - start > self.opt.deadline or self._stopped():
                stats.missed += 1
                if stats.missed <= 3:
                    self.log(f'slot {slot}: no final decisions within {self.opt.deadline} s')
                return
            if self.opt.resend > 0 and now - sent > self.opt.resend:
                self.pubs[topics.STATE].publish(state)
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


