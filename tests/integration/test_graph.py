"""The node graph as real processes: it runs, it matches the headless environment slot for slot."""
import json

import pytest

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS

pytestmark = pytest.mark.ros

# Loop bookkeeping that the headless loop does not have (no deadlines there).
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}


def graph_slots(graph, tmp_path, timeout=120):
    code = graph.wait("simulator", timeout)
    assert code == 0, graph.log_tail("simulator")
    return json.loads((tmp_path / "summary.json").read_text())


@pytest.mark.parametrize("algorithm, overrides", [
    ("mural", []),                        # the default scenario with the committed model
    ("oo", ["world.num_devices=20", "world.seed=3"]),
    ("greedy", ["world.num_devices=20", "world.seed=3"]),
    ("random", ["world.num_devices=20", "world.seed=3"]),
])
def test_graph_matches_headless_slot_for_slot(start_graph, tmp_path, algorithm, overrides):
    cfg = make_config(overrides=overrides)
    graph = start_graph(cfg, algorithm=algorithm, slots=40, visualization=False)
    doc = graph_slots(graph, tmp_path)
    assert doc["summary"]["missed_total"] == 0
    policy, side = make_algorithm(algorithm, cfg)
    headless = run_headless(cfg, policy, side, 40)[0]
    assert len(doc["per_slot"]) == 40
    for g, h in zip(doc["per_slot"], headless):
        for k in g:
            if k not in GRAPH_ONLY:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])
