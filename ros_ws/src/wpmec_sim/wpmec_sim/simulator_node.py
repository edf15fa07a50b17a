"""``ros2 run wpmec_sim simulator``: owns the world and paces the slots (a thin adapter).

Per slot: publish /clock and /wpmec/state, collect the decisions of the slot
(``SlotCoordinator``), apply the final pair as soon as it is complete — or the fallback when the
wall-time deadline passes — step the physics, publish /wpmec/metrics and the visualization.
``rate`` > 0 paces slots at T / rate of wall time (the deadline stays inside the slot);
``rate`` = 0 starts the next slot as soon as the last one is applied.
"""
from __future__ import annotations

import json
import os
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rclpy.task
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, InputGuard, UavDecisionMsg
from wpmec_msgs_py.sizes import PATH_POSES, MessageTooLarge, check_config
from wpmec_msgs_py.tables import slot_to_stamp
from wpmec_msgs_py.viz import scene_markers_cdr, uav_path_cdr

from .checkpoint import CheckpointError, CheckpointWriter, iter_slot_journal, load_checkpoint
from .config import ConfigError, WpmecConfig, param, to_dict, validate
from .messages import devices_from_msg, metrics_to_msg, state_to_msg, uav_from_msg
from .metrics import summarize
from .node_main import CountingPublisher, WpmecNode, run_node
from .ros_params import declare_dataclass, read_dataclass
from .slot_coordinator import SlotCoordinator


@dataclass(frozen=True)
class SimulatorParams:
    """The simulator node's own parameters (the scenario is WpmecConfig's)."""
    rate: float = param(0.0, "slots per slot-length of wall time; 0 = as fast as decisions come",
                        ge=0, le=1e6)
    decision_timeout: float = param(2.0, "wall-time deadline for a slot's final decisions",
                                    gt=0, le=3600, unit="s")
    slots: int = param(0, "slots to run, then exit; 0 = run until stopped", ge=0, le=10**9)
    expect_nodes: int = param(2, "subscribers of /wpmec/state to wait for before slot 0", ge=0,
                              le=100)
    expect_recorders: int = param(0, "recorders (nodes named recorder or recorder_*) that must "
                                  "subscribe to every topic of the run, and be matched, before "
                                  "slot 0", ge=0, le=100)
    startup_timeout: float = param(30.0, "longest wait for those subscribers", ge=0, unit="s")
    summary_path: str = param("", "write the run summary and per-slot metrics here at exit")
    checkpoint: str = param("", "save the world here after every completed slot; a simulator "
                            "started with an existing checkpoint resumes from it ('' = off)")
    visualization: bool = param(True, "publish /wpmec/markers and /wpmec/path/uav_<u>")


class SimulatorNode(WpmecNode):
    def __init__(self):
        super().__init__("simulator")
        declare_dataclass(self, WpmecConfig)
        declare_dataclass(self, SimulatorParams, "sim.")
        self.cfg: WpmecConfig = read_dataclass(self, WpmecConfig)
        self.params: SimulatorParams = read_dataclass(self, SimulatorParams, "sim.")
        validate(self.params)
        # every message this scenario publishes must be of a size known to arrive (sizes.py)
        try:
            check_config(self.cfg, visualization=self.params.visualization)
        except MessageTooLarge as exc:
            raise ConfigError(str(exc)) from None
        self.slot_length = self.cfg.world.slot_length
        self.core = SlotCoordinator(self.cfg, self.cfg.world.seed)
        self.guard = InputGuard(self.get_logger())
        # Per-slot metrics for the summary at exit: in memory, or, with a checkpoint, only in
        # its slot journal on disk (a long or unlimited run must not grow, ~1.4 KB a slot).
        self.slot_metrics: list[dict] = []
        self.slots_done = 0
        self.done = rclpy.task.Future()
        self.checkpoint = self._resume() if self.params.checkpoint else None
        self._counted: dict[str, CountingPublisher] = {}   # by registry topic name

        def pub(name):
            self._counted[name] = p = self.publisher(name)
            return p
        self.state_pub = pub(T.STATE)
        self.metrics_pub = pub(T.METRICS)
        self.clock_pub = pub(T.CLOCK)
        if self.params.visualization:
            self.marker_pub = pub(T.MARKERS)
            self.path_pubs = [pub(T.uav_path_topic(u).name) for u in range(self.cfg.world.num_uavs)]
            # the last PATH_POSES positions of each UAV (bounded: a long run must not grow)
            self.paths = [deque(maxlen=PATH_POSES) for _ in range(self.cfg.world.num_uavs)]
        for name, cb in ((T.DEVICE_DECISION, self._on_devices), (T.UAV_DECISION, self._on_uavs)):
            t = T.topic(name)
            self.create_subscription(t.msg_class, t.name, cb, t.subscriber_qos)

        period = self.slot_length / self.params.rate if self.params.rate > 0 else None
        self.deadline = self.params.decision_timeout if period is None else min(
            self.params.decision_timeout, 0.9 * period)
        self.running = False        # slots run (the start-up wait is over)
        self.slot_open = False
        self.slot_started = 0.0
        self._startup_begin = time.monotonic()
        self._settled = None
        self._startup = self.create_timer(0.05, self._wait_for_graph)
        self._watchdog = self.create_timer(min(0.01, self.deadline / 4), self._check_deadline)
        self._pacer = self.create_timer(period, self._on_pace) if period else None
        self.get_logger().info(
            f"simulator: M={self.cfg.world.num_devices} U={self.cfg.world.num_uavs} "
            f"APs={self.cfg.world.num_aps} seed={self.cfg.world.seed} rate={self.params.rate} "
            f"deadline={self.deadline:.3f}s slots={self.params.slots or 'unlimited'}")

    # -- start-up ------------------------------------------------------------------------------
    def _resume(self) -> CheckpointWriter:
        """Continue the world of an existing checkpoint (a restart after a crash), then save
        every completed slot to it."""
        try:
            cp = load_checkpoint(self.params.checkpoint, self.cfg)
        except CheckpointError as exc:
            raise ConfigError(f"sim.checkpoint: {exc}") from None
        if cp is not None:
            self.core.resume(cp.state, cp.rngs, cp.deadline_misses)
            self.slots_done = len(cp.slot_metrics)
            self.get_logger().warning(
                f"resumed from checkpoint {self.params.checkpoint}: slot {cp.state.slot}, "
                f"{cp.deadline_misses} deadline misses so far")
            if self.params.slots and self.slots_done >= self.params.slots:
                self.done.set_result(True)
        return CheckpointWriter(self.params.checkpoint, self.cfg)

    def _wait_for_graph(self):
        # Wait for the subscribers of the state and for publishers of both decisions, then a
        # short settle time: a publisher sees a match before its subscriber does, and volatile
        # messages sent in between are lost.
        have = self.state_pub.get_subscription_count()
        deciders = min(self.count_publishers(T.DEVICE_DECISION), self.count_publishers(T.UAV_DECISION))
        waited = time.monotonic() - self._startup_begin
        ready = have >= self.params.expect_nodes and (deciders >= 1 or not self.params.expect_nodes)
        ready = ready and self._recorders_ready()
        if ready and self._settled is None:
            self._settled = time.monotonic()
        if waited < self.params.startup_timeout and (
                not ready or time.monotonic() - self._settled < 0.5):
            return
        if have < self.params.expect_nodes:
            self.get_logger().warning(f"starting with {have} of {self.params.expect_nodes} "
                                      "expected state subscribers; missing decisions fall back")
        self._startup.cancel()
        self.running = True
        if self._pacer is None:
            self._begin_slot()

    def _recorders_ready(self) -> bool:
        """expect_recorders recorders subscribe to every topic of the run (this node's and the
        decisions), and every subscription known on this node's topics is matched."""
        n = self.params.expect_recorders
        if not n:
            return True
        topics = list(self._counted) + [T.DEVICE_DECISION, T.UAV_DECISION]
        for name in topics:
            infos = self.get_subscriptions_info_by_topic(name)
            recorders = {i.node_name for i in infos
                         if i.node_name == T.RECORDER or i.node_name.startswith(T.RECORDER + "_")}
            if len(recorders) < n:
                return False
            p = self._counted.get(name)
            if p is not None and p.get_subscription_count() < len(infos):
                return False
        return True

    # -- the slot loop ------------------------------------------------------------------------
    def _on_pace(self):
        if self.running and not self.slot_open and not self.done.done():
            self._begin_slot()

    def _begin_slot(self):
        state = self.core.begin_slot()
        stamp = slot_to_stamp(state.slot, self.slot_length)
        self.clock_pub.publish(Clock(clock=stamp))
        self.state_pub.publish(state_to_msg(state, self.cfg).to_msg(self.slot_length))
        self.slot_open = True
        self.slot_started = time.monotonic()

    def _on_devices(self, msg):
        m = self.guard.accept(T.DEVICE_DECISION, DeviceDecisionMsg.from_msg, msg, self.slot_length,
                              M=self.cfg.world.num_devices)
        if m is None:
            return
        reason = self.core.offer_devices(m.slot, m.round, devices_from_msg(m))
        self._after_offer(T.DEVICE_DECISION, reason)

    def _on_uavs(self, msg):
        m = self.guard.accept(T.UAV_DECISION, UavDecisionMsg.from_msg, msg, self.slot_length,
                              U=self.cfg.world.num_uavs)
        if m is None:
            return
        reason = self.core.offer_uav(m.slot, m.round, m.final, uav_from_msg(m))
        self._after_offer(T.UAV_DECISION, reason)

    def _after_offer(self, topic, reason):
        if reason is not None:
            self.guard.count(topic, reason)
        elif self.slot_open and self.core.ready:
            self._finish_slot()

    def _check_deadline(self):
        if self.slot_open and time.monotonic() - self.slot_started > self.deadline:
            self._finish_slot()

    def _finish_slot(self):
        self.slot_open = False
        out = self.core.finish()
        self.slots_done += 1
        if self.checkpoint is None:
            self.slot_metrics.append(out.metrics)
        self.metrics_pub.publish(metrics_to_msg(out.metrics).to_msg())
        if self.params.visualization:
            self._publish_visualization(out)
        if self.checkpoint is not None:
            # After the metrics went out: a crash in between re-runs this slot (same state,
            # same decisions), it cannot lose one.
            self.checkpoint.save(self.core.state, self.core.rngs, self.core.deadline_misses,
                                 out.metrics)
        if out.missed and self.core.deadline_misses <= 3:
            self.get_logger().warning(f"slot {out.record.slot}: decision deadline missed, "
                                      "fallback applied")
        if self.params.slots and self.slots_done >= self.params.slots:
            self.done.set_result(True)
            return
        if self._pacer is None:
            self._begin_slot()

    def _publish_visualization(self, out):
        # The scene and the paths are written as CDR bytes with numpy (viz.*_cdr): built as
        # message objects they cost more than the physics at large M or U.
        state = self.core.state
        stamp = slot_to_stamp(out.record.slot, self.slot_length)
        H = self.cfg.world.uav_altitude
        uav_xyz = np.column_stack([state.uav_xy[0], np.full(state.uav_xy.shape[1], H)])
        self.marker_pub.publish(scene_markers_cdr(
            stamp, device_xyz=np.column_stack([state.device_xy[0], np.zeros(state.device_xy.shape[1])]),
            device_energy=state.device_energy[0], device_capacity=self.cfg.device.battery_capacity,
            uav_xyz=uav_xyz, uav_beta=out.record.beta[0], ap_xyz=state.ap_xyz[0],
            laser_xyz=np.array(self.cfg.world.laser_position)))
        for u, p in enumerate(self.path_pubs):
            self.paths[u].append(uav_xyz[u])
            p.publish(uav_path_cdr(np.array(self.paths[u]), stamp))

    # -- exit ------------------------------------------------------------------------------------
    def flush(self, timeout: float = 0.3) -> None:
        """Give what was just published (the last slot's metrics and scene) to every subscriber,
        a recorder included, before the writers go: wait for their acknowledgements, for
        ``timeout`` at most. (Fast DDS acknowledges a keep_last(1000) writer at its periodic
        heartbeat, every 3 s: waiting for that would add 3 s to every run; locally the transport
        has handed the samples over long before.)"""
        end = time.monotonic() + timeout
        for p in self._counted.values():
            p.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))

    def at_exit(self):
        if self.checkpoint is not None:
            self.checkpoint.close()
        self.write_summary()

    def write_summary(self):
        if not self.params.summary_path:
            return
        if self.checkpoint is None:
            per_slot = self.slot_metrics
        else:   # the journal has every slot, those before a restart included
            per_slot = [json.loads(line) for line in iter_slot_journal(self.params.checkpoint)]
        doc = {"mode": "graph", "config": to_dict(self.cfg), "summary": summarize(per_slot),
               "dropped_messages": self.guard.summary(), "published": dict(self.published),
               "per_slot": per_slot}
        path = Path(self.params.summary_path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".tmp")
        # unindented, json.dumps runs in C: 20,000 slots in 2 s here, indented (Python) in 10 s
        tmp.write_text(json.dumps(doc), encoding="utf-8")
        os.replace(tmp, path)


def main(args=None):
    run_node(SimulatorNode, "simulator", args)


if __name__ == "__main__":
    main()
