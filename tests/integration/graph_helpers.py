"""Small helpers shared by the tests that start ROS 2 processes."""
import json
import time
from pathlib import Path

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.metrics import WALL_TIME_KEYS

# Per-slot keys of the graph that the headless loop does not have (wall time, deadlines).
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}


def wait_for(pred, timeout, step=0.02):
    """Poll ``pred`` until it is true or ``timeout`` seconds pass; returns its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


def graph_summary(graph, summary_path, timeout=120):
    """Wait for the simulator to finish its slots; its summary.json (fails with its log tail)."""
    code = graph.wait("simulator", timeout)
    assert code == 0, f"simulator exit {code}:\n{graph.log_tail('simulator')}"
    return json.loads(Path(summary_path).read_text())


def assert_matches_headless(doc, cfg, algorithm, slots):
    """The graph's per-slot metrics (``doc``: its summary.json) equal the headless run's, slot
    for slot and key for key (exact equality, as in test_graph.py)."""
    policy, side = make_algorithm(algorithm, cfg)
    headless = run_headless(cfg, policy, side, slots)[0]
    assert len(doc["per_slot"]) == slots
    for g, h in zip(doc["per_slot"], headless):
        for k in g:
            if k not in GRAPH_ONLY:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])
