"""``ros2 run wpmec_sim fault_injector``: a lossy, slow link between the decision nodes and the
rest of the graph, to test that the slot loop survives message loss and delay.

The decision nodes publish to ``injected_topic(name)`` instead of ``name`` (a ROS remapping of
their publisher, ``graph.node_arguments`` writes it); this node takes each message there (raw
CDR bytes, nothing is decoded on the way) and, per ``FaultParams``, drops it or republishes it
on ``name`` after its delay. Delayed messages wait in a heap served by one thread, so a delay
costs no executor wake-ups, and their order can change under jitter, as on a real network.

``drop``, ``delay`` and ``jitter`` can be set on the running node (``ros2 param set``): they
apply to the next message. It follows the run (/wpmec/run): it exits 0 when the run ends,
unless ``stay_up``.

At exit it prints, per topic, what it relayed, dropped and delayed, and what was still waiting
out its delay (undelivered), and writes the slots of the dropped messages to ``summary_path``
(JSON) for the tests to compare with the simulator's misses.

    ros2 run wpmec_sim fault_injector --ros-args -p drop:=0.1 -p delay:=0.02
"""
from __future__ import annotations

import heapq
import json
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

from rclpy.serialization import deserialize_message
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.tables import stamp_to_slot

from .config import ConfigError, param, validate
from .faults import FaultModel, FaultParams
from .node_main import WpmecNode, run_node
from .ros_params import declare_dataclass, read_dataclass, watch_parameters

DECISION_TOPICS = (T.DEVICE_DECISION, T.UAV_DECISION)
#: FaultParams that can be set on a running injector (the others are read-only).
DYNAMIC_PARAMS = frozenset({"drop", "delay", "jitter"})


@dataclass(frozen=True)
class InjectorParams:
    """The injector's own parameters (what it does to each message: FaultParams)."""
    topics: str = param(",".join(DECISION_TOPICS), "comma-separated topics to pass through the "
                        "lossy link (their publishers must be remapped to injected_topic(name))")
    slot_length: float = param(1.0, "slot length T of the run (to name the slot of a dropped "
                               "message)", gt=0, unit="s")
    summary_path: str = param("", "write what was relayed, dropped and delayed here at exit")


class FaultInjectorNode(WpmecNode):
    def __init__(self):
        super().__init__("fault_injector")
        declare_dataclass(self, FaultParams, dynamic=DYNAMIC_PARAMS)
        declare_dataclass(self, InjectorParams)
        self.faults: FaultParams = read_dataclass(self, FaultParams)
        self.params: InjectorParams = read_dataclass(self, InjectorParams)
        validate(self.faults)
        validate(self.params)
        names = [n.strip() for n in self.params.topics.split(",") if n.strip()]
        for name in names:
            if name not in DECISION_TOPICS:
                raise ConfigError(f"topics: {name!r} is not a decision topic "
                                  f"({', '.join(DECISION_TOPICS)})")
        self.model = FaultModel(self.faults)
        self.relayed, self.dropped, self.delayed = Counter(), Counter(), Counter()
        self.dropped_slots: list[tuple[str, int]] = []
        self._heap: list[tuple[float, int, str, bytes]] = []  # (due, seq, topic, data)
        self._seq = 0
        self._wake = threading.Condition()
        self._stop = False
        self.pubs = {}
        for name in names:
            t = T.topic(name)
            self.pubs[name] = self.create_publisher(t.msg_class, name, t.qos)
            self.create_subscription(t.msg_class, injected_topic(name), self._relay(name),
                                     t.subscriber_qos, raw=True)
        self._sender = threading.Thread(target=self._send_due, daemon=True)
        self._sender.start()
        watch_parameters(self, FaultParams, "", lambda: self.faults, self._apply_faults)
        self.follow_run()
        self.get_logger().info(f"fault_injector: {names}: drop {self.faults.drop}, delay "
                               f"{self.faults.delay} s + U(0, {self.faults.jitter}) s")

    def _apply_faults(self, new: FaultParams) -> None:
        """New drop / delay / jitter: from the next message on (the draws' RNG goes on)."""
        self.faults = self.model.params = new
        self.get_logger().info(f"now: drop {new.drop}, delay {new.delay} s + U(0, "
                               f"{new.jitter}) s")

    def counters(self) -> dict:
        c = super().counters()
        c["relayed"] = dict(self.relayed)
        c["dropped"] = {name: {"injected_drop": n} for name, n in self.dropped.items()}
        c["delayed"] = sum(self.delayed.values())
        return c

    def _relay(self, name):
        def on_message(data: bytes) -> None:
            delay = self.model.draw()
            if delay is None:
                self.dropped[name] += 1
                self.dropped_slots.append((name, self._slot_of(name, data)))
            elif delay == 0:
                self.pubs[name].publish(data)
                self.relayed[name] += 1
            else:
                with self._wake:
                    heapq.heappush(self._heap, (time.monotonic() + delay, self._seq, name, data))
                    self._seq += 1
                    self._wake.notify()
        return on_message

    def _slot_of(self, name: str, data: bytes) -> int:
        msg = deserialize_message(data, T.topic(name).msg_class)
        try:
            return stamp_to_slot(msg.header.stamp, self.params.slot_length)
        except ValueError:
            return -1

    def _send_due(self) -> None:
        with self._wake:
            while not self._stop:
                now = time.monotonic()
                if self._heap and self._heap[0][0] <= now:
                    _, _, name, data = heapq.heappop(self._heap)
                    self.pubs[name].publish(data)
                    self.relayed[name] += 1
                    self.delayed[name] += 1
                    continue
                self._wake.wait(self._heap[0][0] - now if self._heap else None)

    def at_exit(self) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self._sender.join(timeout=1)
        # still waiting out their delay when the node stopped: taken, never sent
        undelivered = Counter(name for _, _, name, _ in self._heap)
        for name in self.pubs:
            print(f"[fault_injector] {name}: relayed {self.relayed[name]} (delayed "
                  f"{self.delayed[name]}), dropped {self.dropped[name]}, undelivered at exit "
                  f"{undelivered[name]}", flush=True)
        if self.params.summary_path:
            Path(self.params.summary_path).write_text(json.dumps({
                "relayed": dict(self.relayed), "delayed": dict(self.delayed),
                "dropped": dict(self.dropped), "undelivered": dict(undelivered),
                "dropped_slots": self.dropped_slots}))


def injected_topic(name: str) -> str:
    """Where a decision node publishes ``name`` when the fault injector sits in between."""
    return "/wpmec/injected" + name


def main(args=None):
    run_node(FaultInjectorNode, "fault_injector", args)


if __name__ == "__main__":
    main()
