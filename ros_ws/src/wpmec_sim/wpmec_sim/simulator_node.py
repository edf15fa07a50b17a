"""``ros2 run wpmec_sim simulator``: owns the world and paces the slots (a thin adapter).

Per slot: publish /clock and /wpmec/state, collect the decisions of the slot
(``SlotCoordinator``), apply the final pair as soon as it is complete — or the fallback when the
wall-time deadline passes — step the physics, publish /wpmec/metrics and the visualization.
``rate`` > 0 paces slots at T / rate of wall time (the deadline stays inside the slot);
``rate`` = 0 starts the next slot as soon as the last one is applied. ``rate``,
``decision_timeout`` and ``visualization`` can be set on the running node (``ros2 param set``);
they apply from the next slot on. Every other parameter is read-only.

The run: a new world gets a run id (random, 64 bits), kept in the checkpoint (a resumed
simulator keeps it), announced on /wpmec/run at start and again, ended, after the last slot.
The simulator then waits (``end_timeout`` at most) until every node that follows the run and
is still reporting on /diagnostics, and every recorder subscribed to the state, has reported
the end (``ended_run``; the recorder does once its bag has the last slot and is closed), writes
the summary with every node's counters (``nodes``), prints it and exits 0.
"""
from __future__ import annotations

import json
import os
import secrets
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
from wpmec_msgs_py.health import ENDED, RunInfo, health_from_status, run_to_msg
from wpmec_msgs_py.sizes import PATH_POSES, MessageTooLarge, check_config
from wpmec_msgs_py.tables import period_ns, slot_to_stamp
from wpmec_msgs_py.viz import scene_markers_cdr, uav_path_cdr

from .checkpoint import CheckpointError, CheckpointWriter, iter_slot_journal, load_checkpoint
from .config import ConfigError, WpmecConfig, param, to_dict, validate
from .messages import devices_from_msg, metrics_to_msg, state_to_msg, uav_from_msg
from .metrics import format_summary, summarize
from .node_main import (POLL_S, CountingPublisher, StopRequest, WpmecNode, make_executor,
                        readers_matched, run_node)
from .ros_params import declare_dataclass, read_dataclass, watch_parameters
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
    end_timeout: float = param(10.0, "after the last slot, the longest wait for the nodes that "
                               "follow the run to report its end (the recorder: its bag "
                               "closed)", ge=0, le=3600, unit="s")


#: SimulatorParams that can be set on a running simulator (the others are read-only).
DYNAMIC_PARAMS = frozenset({"sim.rate", "sim.decision_timeout", "sim.visualization"})
#: A node that has not reported on /diagnostics for this long is gone (killed): not waited for.
SILENT_S = 2.5
#: Start-up: how long the matches seen here must have held before slot 0 when not every node
#: has announced its own (``_graph_announced``).
SETTLE_S = 0.5


def _is_recorder(node_name: str) -> bool:
    return node_name == T.RECORDER or node_name.startswith(T.RECORDER + "_")


class SimulatorNode(WpmecNode):
    def __init__(self):
        super().__init__("simulator")
        declare_dataclass(self, WpmecConfig)
        declare_dataclass(self, SimulatorParams, "sim.", DYNAMIC_PARAMS)
        self.cfg: WpmecConfig = read_dataclass(self, WpmecConfig)
        self.params: SimulatorParams = read_dataclass(self, SimulatorParams, "sim.")
        validate(self.params, "sim.")
        self._check_sizes(self.params)
        self.slot_length = self.cfg.world.slot_length
        self.core = SlotCoordinator(self.cfg, self.cfg.world.seed)
        self.guard = InputGuard(self.get_logger())
        # Per-slot metrics for the summary at exit: in memory, or, with a checkpoint, only in
        # its slot journal on disk (a long or unlimited run must not grow, ~1.4 KB a slot).
        self.slot_metrics: list[dict] = []
        self.slots_done = 0
        self.done = rclpy.task.Future()
        self.run_id = secrets.token_hex(8)     # a new world's; a resumed one keeps its own
        self.resumed = False
        self.checkpoint = self._resume() if self.params.checkpoint else None
        self._counted: dict[str, CountingPublisher] = {}   # by registry topic name
        self.state_pub = self._pub(T.STATE)
        self.metrics_pub = self._pub(T.METRICS)
        self.clock_pub = self._pub(T.CLOCK)
        self.run_pub = self._pub(T.RUN)
        self.marker_pub = None
        self.path_pubs: list[CountingPublisher] = []
        if self.params.visualization:
            self._start_visualization()
        self._decision_subs = []
        for name, cb in ((T.DEVICE_DECISION, self._on_devices), (T.UAV_DECISION, self._on_uavs)):
            t = T.topic(name)
            self._decision_subs.append(
                self.create_subscription(t.msg_class, t.name, cb, t.subscriber_qos))
        # every node's health: its latest counters, when they came (monotonic)
        self.nodes: dict[str, tuple[dict, float]] = {}
        t = T.topic(T.DIAGNOSTICS)
        self.create_subscription(t.msg_class, t.name, self._on_health, t.qos)

        self.running = False        # slots run (the start-up wait is over)
        self.slot_open = False
        self.slot_started = 0.0
        self._startup_begin = time.monotonic()
        self._settled = None
        self._startup = self.create_timer(0.05, self._wait_for_graph)
        self._watchdog = None
        self._pacer = None
        self._pace(self.params)
        watch_parameters(self, SimulatorParams, "sim.", lambda: self.params, self._apply_params)
        self.run_pub.publish(run_to_msg(self.run_info_now()))
        self.get_logger().info(
            f"simulator: M={self.cfg.world.num_devices} U={self.cfg.world.num_uavs} "
            f"APs={self.cfg.world.num_aps} seed={self.cfg.world.seed} rate={self.params.rate} "
            f"deadline={self.deadline:.3f}s slots={self.params.slots or 'unlimited'} "
            f"run {self.run_id}{' (resumed)' if self.resumed else ''}")

    def _pub(self, name: str) -> CountingPublisher:
        self._counted[name] = p = self.publisher(name)
        return p

    def run_info_now(self, state: str = "running") -> RunInfo:
        return RunInfo(run_id=self.run_id, state=state, seed=self.cfg.world.seed,
                       slots=self.params.slots, resumed=self.resumed,
                       last_slot=self.core.slot - 1)

    # -- parameters that change on the running node ---------------------------------------------
    def _check_sizes(self, params: SimulatorParams) -> None:
        # every message this scenario publishes must be of a size known to arrive (sizes.py)
        try:
            check_config(self.cfg, visualization=params.visualization)
        except MessageTooLarge as exc:
            raise ConfigError(f"sim.visualization: {exc}") from None

    def _pace(self, params: SimulatorParams) -> None:
        """(Re)make the pacing timer and the deadline watchdog for ``params``' rate and
        decision_timeout."""
        period = self.slot_length / params.rate if params.rate > 0 else None
        self.deadline = params.decision_timeout if period is None else min(
            params.decision_timeout, 0.9 * period)
        for timer in (self._watchdog, self._pacer):
            if timer is not None:
                self.destroy_timer(timer)
        self._watchdog = self.create_timer(min(0.01, self.deadline / 4), self._check_deadline)
        self._pacer = self.create_timer(period, self._on_pace) if period else None

    def _apply_params(self, new: SimulatorParams) -> None:
        """A valid set of the dynamic parameters (ros_params.watch_parameters): the pace and
        the deadline apply from the next slot (the open one keeps its start), visualization
        from the next slot's end."""
        old = self.params
        if new.visualization and not old.visualization:
            self._check_sizes(new)          # ConfigError: refused with the reason
        self.params = new
        if (new.rate, new.decision_timeout) != (old.rate, old.decision_timeout):
            self._pace(new)
            if self._pacer is None and self.running and not self.slot_open \
                    and not self.done.done():
                self._begin_slot()          # rate 0 now: no pacer will start the next slot
        if new.visualization and self.marker_pub is None:
            self._start_visualization()
        self.get_logger().info(f"parameters now: rate={new.rate} decision_timeout="
                               f"{new.decision_timeout} (deadline {self.deadline:.3f}s) "
                               f"visualization={new.visualization}")

    def _start_visualization(self) -> None:
        self.marker_pub = self._pub(T.MARKERS)
        self.path_pubs = [self._pub(T.uav_path_topic(u).name)
                          for u in range(self.cfg.world.num_uavs)]
        # the last PATH_POSES positions of each UAV and their slots (bounded: a long run
        # must not grow)
        self.paths = [deque(maxlen=PATH_POSES) for _ in range(self.cfg.world.num_uavs)]
        self.path_slots = [deque(maxlen=PATH_POSES) for _ in range(self.cfg.world.num_uavs)]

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
            self.resumed = True
            self.restarts = 1
            if cp.run_id:
                self.run_id = cp.run_id
            self.get_logger().warning(
                f"resumed from checkpoint {self.params.checkpoint}: slot {cp.state.slot}, "
                f"{cp.deadline_misses} deadline misses so far")
            if self.params.slots and self.slots_done >= self.params.slots:
                self.done.set_result(True)
        return CheckpointWriter(self.params.checkpoint, self.cfg, self.run_id)

    def _wait_for_graph(self):
        # Wait for the subscribers of the state and for publishers of both decisions, then for
        # the other side of each match: a publisher sees a match before its subscriber does,
        # and volatile messages sent in between are lost. The other side is the decision nodes'
        # announcement (_graph_announced) or, without it, a settle time.
        have = self.state_pub.get_subscription_count()
        deciders = min(self.count_publishers(T.DEVICE_DECISION), self.count_publishers(T.UAV_DECISION))
        waited = time.monotonic() - self._startup_begin
        ready = have >= self.params.expect_nodes and (deciders >= 1 or not self.params.expect_nodes)
        ready = ready and self._recorders_ready()
        if ready and self._settled is None:
            self._settled = time.monotonic()
        announced = ready and self._graph_announced()
        if waited < self.params.startup_timeout and (
                not ready or (time.monotonic() - self._settled < SETTLE_S and not announced)):
            return
        if have < self.params.expect_nodes:
            self.get_logger().warning(f"starting with {have} of {self.params.expect_nodes} "
                                      "expected state subscribers; missing decisions fall back")
        else:
            how = ("every node announced its matches" if announced else
                   f"matched here for {SETTLE_S} s" if ready else "at the startup_timeout")
            self.get_logger().info(f"start-up: slot 0 after {waited:.2f} s, {how}")
        self._startup.cancel()
        self.running = True
        if self._pacer is None and not self.done.done():
            self._begin_slot()

    def _graph_announced(self) -> bool:
        """Every node that takes the state or sends a decision, recorders aside (they take the
        topics' history), has announced that its matches were complete while it followed this
        run (``node_common.DecisionNode``), and this node's decision readers have matched every
        writer discovered. Not for a resumed run: its id is the old simulator's, under which an
        announcement may have been made before this simulator existed."""
        if self.resumed:
            return False
        names = {i.node_name for i in self.get_subscriptions_info_by_topic(T.STATE)}
        for topic in (T.DEVICE_DECISION, T.UAV_DECISION):
            names |= {i.node_name for i in self.get_publishers_info_by_topic(topic)}
        names = {n for n in names if not _is_recorder(n)}
        if not names or not all(n in self.nodes and
                                self.nodes[n][0].get("matched_run") == self.run_id
                                for n in names):
            return False
        return readers_matched(self, self._decision_subs)

    def _recorders_ready(self) -> bool:
        """expect_recorders recorders subscribe to every topic of the run (this node's and the
        decisions), and every subscription known on this node's topics is matched."""
        n = self.params.expect_recorders
        if not n:
            return True
        topics = list(self._counted) + [T.DEVICE_DECISION, T.UAV_DECISION]
        for name in topics:
            infos = self.get_subscriptions_info_by_topic(name)
            recorders = {i.node_name for i in infos if _is_recorder(i.node_name)}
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
        self.latency.add(out.metrics["decision_latency_s"])
        if self.checkpoint is None:
            self.slot_metrics.append(out.metrics)
        self.metrics_pub.publish(metrics_to_msg(out.metrics).to_msg())
        if self.params.visualization and self.marker_pub is not None:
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
        slot_ns = period_ns(self.slot_length)
        for u, p in enumerate(self.path_pubs):
            self.paths[u].append(uav_xyz[u])
            self.path_slots[u].append(out.record.slot)
            p.publish(uav_path_cdr(np.array(self.paths[u]), stamp, pose_times_ns=np.array(
                self.path_slots[u], dtype=np.int64) * slot_ns))

    # -- health of the graph -------------------------------------------------------------------
    def counters(self) -> dict:
        c = super().counters()
        c["run_id"] = self.run_id
        c["slots"] = self.slots_done
        c["deadline_misses"] = self.core.deadline_misses
        c["fallbacks"] = self.core.deadline_misses   # a missed deadline applies the fallback
        return c

    def _on_health(self, msg) -> None:
        for status in msg.status:
            if status.hardware_id == "wpmec" and status.name != self.get_name():
                self.nodes[status.name] = (health_from_status(status), time.monotonic())

    def _waiting_for(self) -> list[str]:
        """The nodes that follow this run, still report, and have not reported its end; and
        every recorder subscribed to the state that has not reported the end: a short run can
        end before a recorder's first status (once a second) has come, and the recorder always
        reports the end of the run it records."""
        now = time.monotonic()
        recorders = {i.node_name for i in self.get_subscriptions_info_by_topic(T.STATE)
                     if _is_recorder(i.node_name)}

        def waits_for(name: str) -> bool:
            c, seen = self.nodes.get(name, ({}, now))   # a recorder not heard of yet: seen now
            return ((c.get("run_id") == self.run_id or name in recorders)
                    and c.get("ended_run") != self.run_id and c.get("message") != "exited"
                    and now - seen < SILENT_S)
        return sorted(n for n in self.nodes.keys() | recorders if waits_for(n))

    # -- the main loop and exit -------------------------------------------------------------------
    def run(self, stop: StopRequest) -> None:
        """The slots, until done (or a stop signal); then the run's end: announce it, wait
        for the followers' reports of it (``end_timeout`` at most)."""
        executor = make_executor()
        executor.add_node(self)
        try:
            while not stop.requested.is_set() and rclpy.ok() and not self.done.done():
                executor.spin_once(timeout_sec=POLL_S)
            if not self.done.done():
                return
            self.flush()
            self.run_pub.publish(run_to_msg(self.run_info_now(ENDED)))
            end = time.monotonic() + self.params.end_timeout
            while not stop.requested.is_set() and rclpy.ok() and time.monotonic() < end \
                    and self._waiting_for():
                executor.spin_once(timeout_sec=0.05)
            waiting = self._waiting_for()
            if waiting:
                self.get_logger().warning(f"the run ended; no end report within "
                                          f"{self.params.end_timeout} s from {waiting}")
        finally:
            executor.remove_node(self)

    def flush(self, timeout: float = 0.3) -> None:
        """Give what was just published (the last slot's metrics and scene) to every subscriber,
        a recorder included, before the writers go: wait for their acknowledgements, for
        ``timeout`` at most. (Fast DDS acknowledges a keep_last(1000) writer at its periodic
        heartbeat, every 3 s: waiting for that would add 3 s to every run; locally the transport
        has handed the samples over long before.)"""
        end = time.monotonic() + timeout
        for p in self._counted.values():
            p.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic())))
        self.flush_health()

    def at_exit(self):
        if self.checkpoint is not None:
            self.checkpoint.close()
        self.write_summary()

    def write_summary(self):
        """Print the run's summary, and write it with every slot's metrics and every node's
        counters (the last each reported on /diagnostics; this node's own under its name) to
        ``summary_path`` when set."""
        if self.checkpoint is None:
            per_slot = self.slot_metrics
        else:   # the journal has every slot, those before a restart included
            per_slot = [json.loads(line) for line in iter_slot_journal(self.params.checkpoint)]
        summary = summarize(per_slot)
        nodes = {name: c for name, (c, _) in sorted(self.nodes.items())}
        nodes[self.get_name()] = {"message": "exited", **self.counters()}
        w = self.cfg.world
        title = (f"[simulator] run {self.run_id}: M={w.num_devices} U={w.num_uavs} "
                 f"APs={w.num_aps} seed {w.seed}")
        print(format_summary(summary, title) if per_slot else f"{title}: no slot run",
              flush=True)
        for name, c in nodes.items():
            dropped = sum(n for reasons in c.get("dropped", {}).values()
                          for n in reasons.values())
            print(f"[simulator] node {name}: published {sum(c.get('published', {}).values())}"
                  f", dropped {dropped} {c.get('dropped', {})}", flush=True)
        if not self.params.summary_path:
            return
        doc = {"mode": "graph", "run_id": self.run_id, "config": to_dict(self.cfg),
               "summary": summary, "dropped_messages": self.guard.summary(),
               "published": dict(self.published), "nodes": nodes, "per_slot": per_slot}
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
