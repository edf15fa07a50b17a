"""The graph as ROS 2 users see it (issue 15), with real processes, each test on its own
ROS_DOMAIN_ID in 60..79:

* parameters: typed, read-only unless the node applies them at run time; a refused set leaves
  the value as it was, an accepted one changes what the node does (rclpy's parameter client,
  the services ``ros2 param set`` calls);
* the run's identity: two worlds back to back against the same decision nodes, no slot lost;
* node health on /diagnostics gathered into summary.json, the summary printed without
  ``sim.summary_path``, every node ending with the run (exit 0), the recorder's bag holding the
  last slot;
* the paths' per-pose stamps.
"""
import json
import os
import statistics
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient

from wpmec_bringup.graph import Graph, RunOptions
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import MetricsMsg
from wpmec_msgs_py.health import health_from_status
from wpmec_msgs_py.tables import stamp_to_slot
from wpmec_sim.bag import open_bag
from wpmec_sim.config import make_config
from wpmec_sim.faults import FaultParams
from wpmec_sim.messages import state_to_msg
from wpmec_sim.physics import initial_state

from graph_helpers import assert_matches_headless, wait_for

pytestmark = pytest.mark.ros

CFG = make_config(overrides=["world.num_devices=10", "world.num_uavs=2"])
_DOMAINS = iter(range(60, 80))


def domain_id() -> int:
    """Domains 60..79, this file's; offset by pid so concurrent pytest processes rarely meet."""
    return 60 + (next(_DOMAINS) - 60 + os.getpid()) % 20


@pytest.fixture
def domain(monkeypatch):
    d = domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(d))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return d


class Probe:
    """The test's own node: parameter clients, and what arrives on /wpmec/metrics (receive
    time, slot, missed) and /wpmec/path/uav_0 (receive time, message)."""

    def __init__(self, domain: int, *, state: bool = False):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("issue15_probe", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.metrics: list[tuple[float, int, int]] = []
        self.paths: list[tuple[float, object]] = []
        self._clients: dict[str, AsyncParameterClient] = {}
        t = T.topic(T.METRICS)
        self.node.create_subscription(t.msg_class, t.name, self._on_metrics, t.qos)
        p = T.uav_path_topic(0)
        self.node.create_subscription(p.msg_class, p.name,
                                      lambda m, info: self.paths.append((published(info), m)),
                                      p.qos)
        self.health: dict[str, dict] = {}   # node -> its last counters on /diagnostics
        d = T.DIAGNOSTICS_TOPIC
        self.node.create_subscription(d.msg_class, d.name, self._on_diagnostics, d.qos)
        if state:
            self.subscribe_state()

    def subscribe_state(self):
        """Subscribe to the state: a run that waits for this probe
        (RunOptions.extra_state_subscribers) starts once it has."""
        s = T.topic(T.STATE)
        self.node.create_subscription(s.msg_class, s.name, lambda m: None, s.subscriber_qos)

    def _on_diagnostics(self, msg):
        for status in msg.status:
            self.health[status.name] = health_from_status(status)

    def _on_metrics(self, msg, info):
        m = MetricsMsg.from_msg(msg)
        self.metrics.append((published(info), m.slot, int(m["missed"])))

    def until(self, pred, timeout: float) -> bool:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            self.executor.spin_once(timeout_sec=0.02)
        return bool(pred())

    def _client(self, node: str) -> AsyncParameterClient:
        if node not in self._clients:
            c = AsyncParameterClient(self.node, node)
            assert self.until(c.services_are_ready, 30), f"no parameter services of {node}"
            self._clients[node] = c
        return self._clients[node]

    def _result(self, future, timeout=10.0):
        assert self.until(future.done, timeout), "no answer from the parameter service"
        return future.result()

    def set(self, node: str, name: str, value):
        """rclpy's SetParametersResult of setting ``name`` on ``node``."""
        [r] = self._result(self._client(node).set_parameters([Parameter(name, value=value)])).results
        return r

    def get(self, node: str, name: str):
        [v] = self._result(self._client(node).get_parameters([name])).values
        return parameter_value_to_python(v)

    def describe(self, node: str, name: str):
        [d] = self._result(self._client(node).describe_parameters([name])).descriptors
        return d

    def slots_after(self, t0: float) -> list[tuple[float, int, int]]:
        return [m for m in self.metrics if m[0] > t0]

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def published(info: dict) -> float:
    """When the writer sent the message (its DDS source timestamp, the system clock in s): the
    pace of the slots as the simulator kept it, not as this probe's executor got round to the
    callbacks (under load those come in bursts). Compare with ``time.time()``."""
    return info["source_timestamp"] / 1e9


def median_interval(seen) -> float:
    times = [t for t, _, _ in seen]
    return statistics.median(b - a for a, b in zip(times, times[1:]))


# ---------------------------------------------------------------------------------------------
# 1. parameters


def test_parameters_are_typed_read_only_or_applied_at_once(tmp_path, domain):
    opt = RunOptions(algorithm="greedy", slots=100_000, rate=20.0, decision_timeout=2.0,
                     summary_path=str(tmp_path / "summary.json"))
    probe = Probe(domain)
    try:
        with Graph(CFG, opt, tmp_path, domain) as g:
            g.start()
            assert probe.until(lambda: len(probe.metrics) >= 12, 60), g.log_tail("simulator")

            # refused: each leaves the value as it was
            bad = [("simulator", "sim.rate", -1.0, "out of range"),          # rclpy's range
                   ("simulator", "sim.rate", "fast", "Wrong parameter type"),
                   ("simulator", "sim.rate", 2, "Wrong parameter type"),     # an int for a float
                   ("simulator", "sim.slots", 10, "read-only"),
                   ("simulator", "world.num_devices", 50, "read-only"),
                   ("policy", "policy.algorithm", "bogus", "read-only"),
                   ("device_scheduler", "world.num_devices", 50, "read-only"),
                   # strict bound, the validator's (ROS ranges are inclusive): names the field
                   ("simulator", "sim.decision_timeout", 0.0,
                    "sim.decision_timeout = 0.0: out of range, allowed")]
            for node, name, value, why in bad:
                before = probe.get(node, name)
                r = probe.set(node, name, value)
                assert not r.successful and why in r.reason, (node, name, value, r.reason)
                assert probe.get(node, name) == before, (node, name)
            assert probe.describe("simulator", "sim.slots").read_only
            assert not probe.describe("simulator", "sim.rate").read_only

            # accepted: sim.rate changes the pace of the slots at once
            t0 = time.time()
            assert probe.until(lambda: len(probe.slots_after(t0)) >= 10, 30)
            fast = median_interval(probe.slots_after(t0))
            r = probe.set("simulator", "sim.rate", 4.0)
            assert r.successful, r.reason
            assert probe.get("simulator", "sim.rate") == 4.0
            t1 = time.time()
            assert probe.until(lambda: len(probe.slots_after(t1)) >= 6, 30)
            slow = median_interval(probe.slots_after(t1)[1:])
            # slot length 1 s: 20 slots/s -> 0.05 s a slot; 4 slots/s -> 0.25 s
            assert fast < 0.12 and 0.2 < slow < 0.35, (fast, slow)

            # accepted: sim.visualization off stops the paths from the next slot on
            assert probe.paths
            r = probe.set("simulator", "sim.visualization", False)
            assert r.successful, r.reason
            t2 = time.time()
            assert probe.until(lambda: len(probe.slots_after(t2)) >= 4, 30)
            after = [p for p in probe.paths if p[0] > probe.slots_after(t2)[1][0]]
            assert after == []
            r = probe.set("simulator", "sim.visualization", True)
            assert r.successful, r.reason
            t3 = time.time()
            assert probe.until(lambda: any(p[0] > t3 for p in probe.paths), 30)
            assert g.failed() == {}
    finally:
        probe.close()


def test_fault_injector_rates_apply_at_once(tmp_path, domain):
    # 2 slots/s, deadline 0.4 s: a clean link meets it, a link that drops everything cannot
    opt = RunOptions(algorithm="greedy", slots=100_000, rate=2.0, decision_timeout=0.4,
                     faults=FaultParams(), summary_path=str(tmp_path / "summary.json"))
    probe = Probe(domain)
    try:
        with Graph(CFG, opt, tmp_path, domain) as g:
            g.start()
            assert probe.until(lambda: len(probe.metrics) >= 5, 60), g.log_tail("simulator")
            r = probe.set("fault_injector", "drop", 1.5)
            assert not r.successful and probe.get("fault_injector", "drop") == 0.0
            assert not probe.set("fault_injector", "seed", 3).successful     # read-only
            t0 = time.time()
            assert probe.until(lambda: len(probe.slots_after(t0)) >= 5, 30)
            assert sum(m[2] for m in probe.slots_after(t0)) == 0   # a clean link: no miss
            r = probe.set("fault_injector", "drop", 1.0)           # every decision dropped
            assert r.successful, r.reason
            t1 = time.time()
            assert probe.until(lambda: len(probe.slots_after(t1)) >= 6, 30)
            missed = [m[2] for m in probe.slots_after(t1)[1:]]    # the first may be underway
            assert all(missed), missed
            assert probe.set("fault_injector", "drop", 0.0).successful
            t2 = time.time()
            assert probe.until(lambda: len(probe.slots_after(t2)) >= 6, 30)
            assert not any(m[2] for m in probe.slots_after(t2)[2:])
    finally:
        probe.close()


# ---------------------------------------------------------------------------------------------
# 2. the run's identity


def test_two_worlds_back_to_back_lose_no_slot(tmp_path, domain):
    """World A (no summary_path: the summary is printed anyway), then world B from slot 0,
    against the same device_scheduler and policy (stay_up): B equals the headless run."""
    slots = 30
    dir_a, dir_b = tmp_path / "a", tmp_path / "b"
    opt_a = RunOptions(algorithm="greedy", slots=slots, rate=0.0, stay_up=True,
                       visualization=False, summary_path="")
    opt_b = RunOptions(algorithm="greedy", slots=slots, rate=0.0, stay_up=True,
                       visualization=False, summary_path=str(dir_b / "summary.json"))
    with Graph(CFG, opt_a, dir_a, domain) as a:
        a.start()
        assert a.wait("simulator", 120) == 0, a.log_tail("simulator")
        log_a = a.logs["simulator"].read_text()
        assert "average efficiency" in log_a and f"slots                      {slots}" in log_a
        # the decision nodes stay up for the next world
        time.sleep(1.0)
        assert a.procs["device_scheduler"].poll() is None
        assert a.procs["policy"].poll() is None
        with Graph(CFG, opt_b, dir_b, domain) as b:
            b.start(["simulator"])
            assert b.wait("simulator", 120) == 0, b.log_tail("simulator")
        doc = json.loads((dir_b / "summary.json").read_text())
        assert doc["summary"]["missed_total"] == 0
        assert [s["missed"] for s in doc["per_slot"]] == [0] * slots
        assert_matches_headless(doc, CFG, "greedy", slots)
        for node in ("device_scheduler", "policy"):
            c = doc["nodes"][node]
            assert c["run_id"] == doc["run_id"] and c["restarts"] == 1, c
            assert c["dropped"] == {}, c
            log = a.logs[node].read_text()
            assert log.count("new world") == 1, log
    assert a.failed() == {}


# ---------------------------------------------------------------------------------------------
# 3. health, the summary, the end of the run


def test_health_is_gathered_and_every_node_ends_with_the_run(tmp_path, domain):
    # The simulator holds slot 0 until the probe subscribes to the state, and the probe does so
    # only once both decision nodes have said on /diagnostics that they dropped the malformed
    # messages: a run at rate 0 once ended (60 slots) before they had been sent.
    slots = 60
    bag_dir = tmp_path / "bag"
    opt = RunOptions(algorithm="greedy", slots=slots, rate=0.0, record=True,
                     bag_dir=str(bag_dir), summary_path=str(tmp_path / "summary.json"),
                     extra_state_subscribers=1)
    probe = Probe(domain)
    deciders = ("device_scheduler", "policy")
    expected_drops = {T.STATE: {"header.frame_id:frame": 3}}
    try:
        t = T.topic(T.STATE)
        bad_pub = probe.node.create_publisher(t.msg_class, t.name, t.qos)
        state, _ = initial_state(CFG, [CFG.world.seed])
        bad = state_to_msg(state, CFG).to_msg(CFG.world.slot_length)
        bad.header.frame_id = "bogus"          # malformed: the decision nodes must count it
        with Graph(CFG, opt, tmp_path, domain) as g:
            g.start()
            # the two decision nodes (and the recorder, which does not decode) subscribed, and
            # the decision nodes are up (their first status)
            assert probe.until(lambda: bad_pub.get_subscription_count() >= 3, 60)
            assert probe.until(lambda: all(n in probe.health for n in deciders), 60), probe.health
            for _ in range(3):
                bad_pub.publish(bad)
            assert probe.until(lambda: all(probe.health[n]["dropped"] == expected_drops
                                           for n in deciders), 30), probe.health
            assert probe.metrics == [], g.log_tail("simulator")   # the run waits for the probe
            probe.subscribe_state()
            assert g.wait("simulator", 120) == 0, g.log_tail("simulator")
            t_end = time.monotonic()
            # every node ends by itself with the run, exit 0 (no signal from the test)
            for name in ("device_scheduler", "policy", "recorder"):
                assert g.wait(name, 15) == 0, (name, g.log_tail(name))
            assert time.monotonic() - t_end < 15
    finally:
        probe.close()
    doc = json.loads((tmp_path / "summary.json").read_text())
    nodes = doc["nodes"]
    assert set(nodes) == {"simulator", "device_scheduler", "policy", "recorder"}
    for name in ("device_scheduler", "policy"):
        assert nodes[name]["dropped"] == expected_drops, nodes[name]
        assert nodes[name]["ended_run"] == doc["run_id"]
        assert nodes[name]["latency_s"]["count"] > 0
    assert nodes["device_scheduler"]["published"][T.DEVICE_DECISION] == \
        sum(s["rounds"] for s in doc["per_slot"])
    assert nodes["simulator"]["deadline_misses"] == doc["summary"]["missed_total"]
    assert nodes["simulator"]["published"][T.STATE] == slots
    # the simulator ended the run only after the recorder had its last slot and closed the bag
    assert nodes["recorder"]["last_metrics_slot"] == slots - 1
    bag = open_bag(bag_dir)
    counts = {t.name: t.count for t in bag.topics}
    assert counts[T.METRICS] == slots and counts[T.RUN] == 2


# ---------------------------------------------------------------------------------------------
# 4. readable topics


def test_path_poses_carry_the_time_of_their_slot(tmp_path, domain):
    # the simulator waits for the probe before slot 0 (a fresh-clone run ended its 12 slots
    # before the probe had matched the path topic), and 40 slots leave it time to see 8 paths
    opt = RunOptions(algorithm="greedy", slots=40, rate=10.0, extra_state_subscribers=1,
                     summary_path=str(tmp_path / "summary.json"))
    probe = Probe(domain, state=True)
    try:
        with Graph(CFG, opt, tmp_path, domain) as g:
            g.start()
            assert probe.until(lambda: len(probe.paths) >= 8, 60), g.log_tail("simulator")
            assert g.wait("simulator", 60) == 0
    finally:
        probe.close()
    T_ = CFG.world.slot_length
    for _, path in probe.paths:
        header_slot = stamp_to_slot(path.header.stamp, T_)
        pose_slots = [stamp_to_slot(p.header.stamp, T_) for p in path.poses]
        # one pose per slot so far, each stamped with its own slot; the last is the message's
        assert pose_slots == list(range(header_slot - len(pose_slots) + 1, header_slot + 1))
        assert path.poses[-1].header.stamp == path.header.stamp
