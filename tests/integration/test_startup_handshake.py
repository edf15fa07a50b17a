"""Start-up without the fixed settle time: the decision nodes announce on /diagnostics that
their matches are complete (``matched_run``), and the simulator begins slot 0 on those
announcements; a state subscriber that announces nothing (an observer) brings the settle time
back. Either way no decision of slot 0 is lost (no deadline miss) and the graph still matches
the headless run."""
import json
import time

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor

from wpmec_bringup.graph import Graph, RunOptions
from wpmec_msgs_py import topics as T
from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS

pytestmark = pytest.mark.ros

DOMAIN = 89          # this helper's range, 80..89
SLOTS = 12
CFG = make_config(overrides=["world.num_devices=20", "world.seed=5"])


@pytest.fixture
def domain(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(DOMAIN))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    return DOMAIN


def _slot0_line(graph) -> str:
    lines = [ln for ln in graph.logs["simulator"].read_text().splitlines()
             if "start-up: slot 0" in ln]
    assert len(lines) == 1, graph.log_tail("simulator", 40)
    return lines[0]


def _check_run(doc) -> None:
    assert doc["summary"]["missed_total"] == 0
    assert len(doc["per_slot"]) == SLOTS
    policy, side = make_algorithm("greedy", CFG)
    headless = run_headless(CFG, policy, side, SLOTS)[0]
    for g, h in zip(doc["per_slot"], headless):
        for k in g:
            if k not in set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])


def test_slot_0_starts_on_the_decision_nodes_announcements(tmp_path, domain):
    # The settle time still bounds the wait: on a starved machine an announcement can come
    # after it (then the run is repeated once; twice would be a failure).
    lines = []
    for attempt in range(2):
        run_dir = tmp_path / f"run{attempt}"
        opt = RunOptions(algorithm="greedy", slots=SLOTS,
                         summary_path=str(run_dir / "summary.json"), visualization=False)
        with Graph(CFG, opt, run_dir, domain) as g:
            g.start()
            assert g.wait("simulator", 120) == 0, g.log_tail("simulator")
            lines.append(_slot0_line(g))
        doc = json.loads((run_dir / "summary.json").read_text())
        _check_run(doc)
        for name in ("device_scheduler", "policy"):
            assert str(doc["nodes"][name]["matched_run"]) == str(doc["run_id"]), doc["nodes"]
        if "every node announced its matches" in lines[-1]:
            return
    pytest.fail(f"slot 0 never began on the announcements: {lines}")


def test_a_silent_state_subscriber_brings_back_the_settle_time(tmp_path, domain):
    opt = RunOptions(algorithm="greedy", slots=SLOTS, summary_path=str(tmp_path / "summary.json"),
                     visualization=False, extra_state_subscribers=1)
    rclpy.init()
    node = rclpy.create_node("observer")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    t = T.topic(T.STATE)
    got = []
    try:
        with Graph(CFG, opt, tmp_path, domain) as g:
            g.start()
            node.create_subscription(t.msg_class, t.name, got.append, t.qos)
            end = time.monotonic() + 120
            while g.procs["simulator"].poll() is None and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.1)
            assert g.wait("simulator", 10) == 0, g.log_tail("simulator")
            assert "matched here for 0.5 s" in _slot0_line(g)
    finally:
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    _check_run(json.loads((tmp_path / "summary.json").read_text()))
    assert len(got) >= SLOTS    # the observer (transient_local) has every state
