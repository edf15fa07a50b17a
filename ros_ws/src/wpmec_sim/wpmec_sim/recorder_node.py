"""``ros2 run wpmec_sim recorder``: record wpmec topics into a rosbag2 bag (MCAP), as
``ros2 bag record`` would.

It subscribes *raw* (the serialized CDR bytes, nothing is deserialized) to every topic it records,
with the topic's QoS from the registry (``wpmec_msgs_py.topics``; history at least QOS_DEPTH),
and writes each message with :class:`wpmec_sim.bag.BagWriter`: log time = the middleware's
receive timestamp, publish time = the DDS source timestamp.

It does not wake an rclpy executor per message (about 0.5 ms of CPU each time, more than
recording a message costs): every ``poll_period`` it takes what has arrived on every topic
directly (a few microseconds per empty topic), and it spins the executor only a few times a
second, for its parameter services. Reliable delivery is unaffected: the middleware acknowledges
and queues (history QOS_DEPTH) in its own threads; and since the log time is the receive
timestamp, not the take time, polling costs the bag no time accuracy. A topic's bag entry (MCAP channel + metadata.yaml) is created when its first publisher
is discovered or its first message arrives, with the offered QoS profiles and the type hash the
publishers announce (``get_publishers_info_by_topic``), as rosbag2 stores them; a topic that never
had a publisher is not in the bag. ``custom_data`` carries the run's scenario (YAML), algorithm
and device side, for ``wpmec bag info|compare|whatif``.

SIGINT / SIGTERM: the recorder keeps taking what has already arrived until nothing came for
``drain_s``, then closes the bag (last chunk, summary, ``metadata.yaml``) and exits 0.

The run's end (/wpmec/run, state ended, which it records like any topic): the recorder keeps
recording until it has the metrics of the run's last slot (when it records /wpmec/metrics) and
nothing came for ``drain_s`` (``END_WAIT_S`` at most), closes the bag, reports the end on
/diagnostics (the simulator waits for that before it exits) and exits 0; with ``stay_up`` it
reports and records the next world into the same bag.

SIGKILL, then a restart on the same ``bag_dir``: the new recorder continues the bag
(:func:`wpmec_sim.bag.resume.resume_bag`): it rebuilds the killed one's unfinished file from its
completed chunks and records into the next file of the same bag (a rosbag2 split,
``<bag>_<k+1>.mcap``; metadata.yaml at close lists every file). What the killed recorder lost
(its chunk in progress, at most ``flush_period`` of messages, and what was published while no
recorder ran) comes back from the publishers: they are transient_local with a history of
``HISTORY_S`` seconds (``wpmec_msgs_py.topics``), and this recorder subscribes transient_local,
so at matching they send it their history again. Of that history, what the earlier files already
hold (same topic, same CDR bytes, among their last ``depth`` messages) is dropped, once per copy,
during the first ``dedupe_s`` after a topic's first message. Limits: what was sent more than
``HISTORY_S`` before the restarted recorder matched is gone from the history (a restart must
come within about HISTORY_S - flush_period of the kill); a resent message's log time is when the
restarted recorder received it (its publish time is still the send time). A bag that was
closed cleanly is refused (record into a new directory); one that cannot be continued is refused
with the reason.
Without a restart, ``wpmec bag recover <bag_dir>`` gets back every completed chunk.

    ros2 run wpmec_sim recorder --ros-args -p bag_dir:=runs/x/bag -p num_uavs:=4
"""
from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.health import run_from_msg
from wpmec_msgs_py.topics import QOS_DEPTH

from .bag import BagError, qos_from_endpoints, type_hash
from .bag.resume import digest, resume_bag
from .config import ConfigError, param
from .node_main import NodeFailure, StopRequest, WpmecNode, run_node
from .ros_params import declare_dataclass, read_dataclass

__all__ = ['RecorderParams', 'RecorderNode', 'resolve_topics', 'reader_qos', 'main']

#: After the run's end, the longest the recorder waits for the last slot's metrics.
END_WAIT_S = 10.0


@dataclass(frozen=True)
class RecorderParams:
    """The recorder node's parameters."""
    bag_dir: str = param("", "bag directory to create, or the unfinished bag of a killed "
                         "recorder to continue; '' = rosbag2_<date>-<time> in the working "
                         "directory, as ros2 bag record")
    topics: str = param("all", "'all' (every wpmec topic of a run with num_uavs UAVs) or a "
                        "comma-separated list of wpmec topic names")
    num_uavs: int = param(4, "UAVs of the run: 'all' includes /wpmec/path/uav_0..num_uavs-1",
                          ge=0, le=64)
    compression: str = param("zstd", "MCAP chunk compression", choices=("zstd", "lz4", "none"))
    chunk_size: int = param(768 * 1024, "MCAP chunk size; a SIGKILL loses at most the chunk in "
                            "progress", ge=512, le=2**30, unit="bytes")
    fsync: bool = param(False, "fsync every completed chunk (survives a machine crash, slower)")
    algorithm: str = param("", "the run's algorithm, stored in custom_data")
    device_side: str = param("", "the run's device-side algorithm, stored in custom_data")
    scenario: str = param("", "the run's scenario as YAML (wpmec config --show), stored in "
                          "custom_data")
    drain_s: float = param(0.3, "at SIGINT/SIGTERM, keep recording until nothing arrived for "
                           "this long (bounded by 10x), then close", ge=0, le=60, unit="s")
    flush_period: float = param(1.0, "end the chunk in progress after this long at most: a "
                                "SIGKILL loses no more (the publishers' history, HISTORY_S, must "
                                "cover it and the restart); 0 = only when chunk_size is reached",
                                ge=0, le=3600, unit="s")
    dedupe_s: float = param(30.0, "after continuing a bag: for this long after a topic's first "
                            "message, drop a message the earlier files already hold (the "
                            "publishers' history sent again)", ge=0, le=3600, unit="s")
    poll_period: float = param(0.005, "how often to take what has arrived (log times are the "
                               "middleware's receive times either way)", gt=0, le=1, unit="s")


def resolve_topics(spec: str, num_uavs: int) -> list[T.Topic]:
    """The registry entries a ``topics`` parameter names (ConfigError for an unknown name)."""
    text = spec.strip()
    if text in ("", "all"):
        return T.all_topics(num_uavs)
    out: list[T.Topic] = []
    for name in (n.strip() for n in text.replace(" ", ",").split(",")):
        if not name:
            continue
        try:
            t = T.topic(name)
        except KeyError:
            known = ", ".join(x.name for x in T.all_topics(num_uavs))
            raise ConfigError(f"topics: {name!r} is not a wpmec topic (known: {known})") from None
        if t.name not in {x.name for x in out}:
            out.append(t)
    if not out:
        raise ConfigError("topics: no topic given")
    return out


def reader_qos(t: T.Topic) -> QoSProfile:
    """The registry's profile of the topic (the publishers' own, transient_local: a recorder
    started late or restarted gets their history), with a history of at least QOS_DEPTH: the
    depth is the reader's own (it does not enter matching), and a recorder must not overwrite
    samples that a burst (a replay at --rate 0, the history at matching) queues faster than it
    takes them."""
    q = t.qos
    return QoSProfile(history=q.history, depth=max(q.depth, T.QOS_DEPTH),
                      reliability=q.reliability, durability=q.durability, deadline=q.deadline,
                      lifespan=q.lifespan, liveliness=q.liveliness,
                      liveliness_lease_duration=q.liveliness_lease_duration,
                      avoid_ros_namespace_conventions=q.avoid_ros_namespace_conventions)


def default_bag_dir() -> str:
    return time.strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


class RecorderNode(WpmecNode):
    def __init__(self):
        super().__init__(T.RECORDER)
        declare_dataclass(self, RecorderParams)
        self.params: RecorderParams = read_dataclass(self, RecorderParams)
        self.follow_run(subscribe=False)     # /wpmec/run comes raw, like every topic
        self.last_metrics_slot = -1
        self._ending = None                  # the RunInfo of a run that ended, until handled
        self.topics = resolve_topics(self.params.topics, self.params.num_uavs)
        custom = {"recorder": "wpmec_sim.recorder_node"}
        for key in ("algorithm", "device_side", "scenario"):
            if getattr(self.params, key):
                custom[key] = getattr(self.params, key)
        bag_dir = self.params.bag_dir or default_bag_dir()
        try:
            opened = resume_bag(bag_dir, compression=self.params.compression,
                                chunk_size=self.params.chunk_size, custom_data=custom,
                                fsync=self.params.fsync,
                                history={t.name: t.qos.depth for t in self.topics})
        except BagError as exc:
            raise ConfigError(f"bag_dir: {exc}") from None
        except OSError as exc:
            raise ConfigError(f"bag_dir: {bag_dir}: {exc.strerror or exc}") from None
        self.writer = opened.writer
        if opened.resumed:
            self.get_logger().info(opened.summary())
        # topic -> digests of the earlier files' last messages (see the module docstring)
        self._known: dict[str, Counter] = opened.seen
        self._dedupe_until: dict[str, float] = {}
        self.duplicates = 0
        self.last_flush = time.monotonic()
        self.received = 0
        self.last_receive = time.monotonic()
        self._registered: set[str] = set()
        self.subscriptions_by_topic = {}
        for t in self.topics:
            self.subscriptions_by_topic[t.name] = self.create_subscription(
                t.msg_class, t.name, self._callback(t), reader_qos(t), raw=True)
        self.get_logger().info(f"recording {len(self.topics)} topics into {self.writer.bag_dir}")

    # -- topics ---------------------------------------------------------------------------------
    def _discover(self):
        for t in self.topics:
            if t.name not in self._registered and self.count_publishers(t.name):
                self._register(t)

    def _register(self, t: T.Topic) -> None:
        infos = [i for i in self.get_publishers_info_by_topic(t.name)
                 if i.topic_type == t.type_name]
        if infos:
            qos = qos_from_endpoints(infos)
            try:
                th = type_hash(infos[0].topic_type_hash)
            except BagError:
                th = type_hash(t.type_name)
        else:  # a message came before discovery did: the registry's profile
            qos, th = [t.offered_qos], type_hash(t.type_name)
        self.writer.add_topic(t.name, t.type_name, qos, th)
        self._registered.add(t.name)

    def _duplicate(self, t: T.Topic, data: bytes) -> bool:
        """A message of the publishers' history that the earlier files of the bag hold."""
        known = self._known.get(t.name)
        if not known:
            return False
        now = time.monotonic()
        if now > self._dedupe_until.setdefault(t.name, now + self.params.dedupe_s):
            del self._known[t.name]
            return False
        key = digest(data)
        if known[key] <= 0:
            return False
        known[key] -= 1
        if not known[key]:
            del known[key]
        self.duplicates += 1
        return True

    def _record(self, t: T.Topic, data: bytes, info: dict) -> None:
        received = info.get("received_timestamp") or time.time_ns()
        self.last_receive = time.monotonic()
        if self._duplicate(t, data):
            return
        if t.name not in self._registered:
            self._register(t)
        self.writer.write(t.name, data, received, info.get("source_timestamp") or received)
        self.received += 1
        if t.name == T.METRICS:
            m = deserialize_message(data, Float64MultiArray)
            if len(m.data):
                self.last_metrics_slot = max(self.last_metrics_slot, int(m.data[0]))
        elif t.name == T.RUN:
            run = run_from_msg(deserialize_message(data, DiagnosticStatus))
            if run is not None:
                self.take_run(run)

    def on_run_end(self, info) -> None:
        self._ending = info        # the main loop drains, closes, reports

    def counters(self) -> dict:
        c = super().counters()
        c.update(recorded=self.received, duplicates_dropped=self.duplicates,
                 last_metrics_slot=self.last_metrics_slot)
        return c

    def _callback(self, t: T.Topic):
        # Messages the executor takes (when it spins for the parameter services) are recorded
        # like the polled ones.
        def on_message(data: bytes, info: dict) -> None:
            self._record(t, data, info)
        return on_message

    def poll(self, most: int = QOS_DEPTH) -> int:
        """Take and record what has arrived on every topic (up to ``most`` each); returns how
        many messages that was."""
        n = 0
        for t in self.topics:
            sub = self.subscriptions_by_topic[t.name]
            for _ in range(most):
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, True)
                if got is None:
                    break
                self._record(t, *got)
                n += 1
        return n

    def flush_if_due(self, now: float) -> None:
        """End the chunk in progress once it is ``flush_period`` old (bounds a SIGKILL's loss)."""
        period = self.params.flush_period
        if period and now - self.last_flush >= period:
            self.last_flush = now
            if self.writer.pending_message_count:
                self.writer.flush()

    # -- the main loop and closing --------------------------------------------------------------
    def run(self, stop: StopRequest) -> None:
        """Poll every topic until a stop signal, then drain what is still arriving (not timed:
        StopRequest.left_loop). rclpy's own SIGINT handling would shut the context down at once,
        and what has arrived but not been taken yet would be lost."""
        executor = SingleThreadedExecutor()
        executor.add_node(self)
        period = self.params.poll_period
        next_spin = 0.0
        try:
            while not stop.requested.is_set() and rclpy.ok():
                if not self.poll():
                    time.sleep(period)
                now = time.monotonic()
                self.flush_if_due(now)
                if now >= next_spin:     # discovery of new publishers, parameter services
                    self._discover()
                    executor.spin_once(timeout_sec=0)
                    next_spin = now + 0.1
                if self._ending is not None:
                    if self._end_run(executor):
                        return
            stop.left_loop()
            drain, stopped = self.params.drain_s, time.monotonic()
            end = stopped + 10 * drain
            while time.monotonic() < end and \
                    time.monotonic() - max(stopped, self.last_receive) < drain:
                if not self.poll():
                    time.sleep(min(period, drain))
            self.poll()
        except BagError as exc:
            raise NodeFailure(str(exc)) from None

    def _end_run(self, executor) -> bool:
        """The run ended: record up to its last slot and until quiet, close the bag (unless
        stay_up), report the end. True when the recorder is done."""
        info, self._ending = self._ending, None
        drain, begin = self.params.drain_s, time.monotonic()
        wants_metrics = T.METRICS in {t.name for t in self.topics}
        while time.monotonic() - begin < END_WAIT_S:
            if not self.poll():
                time.sleep(self.params.poll_period)
            have_last = not wants_metrics or self.last_metrics_slot >= info.last_slot
            if have_last and time.monotonic() - max(begin, self.last_receive) >= drain:
                break
        if self.last_metrics_slot < info.last_slot and wants_metrics:
            self.get_logger().warning(f"the run ended at slot {info.last_slot}; the last "
                                      f"metrics recorded are of slot {self.last_metrics_slot}")
        if not self.stay_up:
            self.close()
        self.reported_end = info.run_id      # only now: the simulator waits for this
        self.publish_health("run ended")
        executor.spin_once(timeout_sec=0)
        self.flush_health()
        return not self.stay_up

    def at_exit(self) -> None:
        """Close the bag, however the loop ended."""
        try:
            self.close()
        except BagError as exc:
            raise NodeFailure(f"closing the bag failed: {exc}") from None

    def close(self) -> None:
        if not self.writer.closed:
            self.writer.close()
            counts = ", ".join(f"{n}: {v['count']}" for n, v in self.writer.topics.items())
            dup = f"; {self.duplicates} already recorded were dropped" if self.duplicates else ""
            self.get_logger().info(f"closed {self.writer.bag_dir}: "
                                   f"{self.writer.message_count} messages ({counts}){dup}")


def main(args=None):
    run_node(RecorderNode, "recorder", args)


if __name__ == "__main__":
    main()
