"""Large M through the node graph (issue 9, load): (1000, 16) runs a few slots through the real
processes, equals the headless run slot for slot, and every message -- the largest included
(/wpmec/state, /wpmec/markers, /wpmec/decision/devices) -- reaches the recorder whole, with the
size sizes.py predicts. (10000, 16) is tests/benchmarks/bench_load.py, outside CI.

UAV side greedy: the learned models exist only for U = 4..8, greedy needs none; its device side
is MURAL's alpha* / tau*.
"""
import json
import signal

import pytest

from wpmec_msgs_py import sizes
from wpmec_msgs_py import topics as T
from wpmec_scheduler.algorithms import ALGORITHMS, make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.bag import open_bag
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS

pytestmark = pytest.mark.ros

SLOTS = 8
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}
TRANSPORTS = {"default": {}, "udp": {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}}


@pytest.mark.parametrize("transport", list(TRANSPORTS))
def test_1000_devices_16_uavs_through_the_graph(start_graph, tmp_path, transport):
    assert ALGORITHMS["greedy"].device_side == "mural"
    cfg = make_config(overrides=["world.num_devices=1000", "world.num_uavs=16"])
    env = TRANSPORTS[transport]
    graph = start_graph(cfg, algorithm="greedy", slots=SLOTS, visualization=True, record=True,
                        bag_dir=str(tmp_path / "bag"), decision_timeout=20.0,
                        node_env={n: env for n in ("simulator", "device_scheduler", "policy",
                                                   "recorder")})
    assert graph.wait("simulator", 60) == 0, graph.log_tail("simulator")
    graph.kill("recorder", signal.SIGINT)      # what `wpmec run` does after the simulator
    assert graph.procs["recorder"].returncode == 0, graph.log_tail("recorder")
    doc = json.loads((tmp_path / "summary.json").read_text())
    assert doc["summary"]["missed_total"] == 0      # no slot fell back: every decision came in
    assert doc["dropped_messages"] == {}

    policy, side = make_algorithm("greedy", cfg)
    headless = run_headless(cfg, policy, side, SLOTS)[0]
    assert len(doc["per_slot"]) == SLOTS
    for g, h in zip(doc["per_slot"], headless):
        for k in g:
            if k not in GRAPH_ONLY:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])

    # Everything the simulator published arrived at the recorder, each at its predicted size
    # (markers: at most; paths: the path so far, growing by one pose a slot).
    predicted = sizes.topic_sizes_for(cfg)
    got: dict[str, list[int]] = {}
    for m in open_bag(tmp_path / "bag").messages():
        got.setdefault(m.topic, []).append(len(m.data))
    for topic, n in doc["published"].items():
        # /wpmec/run: the run's start and end, not one a slot
        assert len(got.get(topic, [])) == n == (2 if topic == T.RUN else SLOTS), topic
    rounds = sum(s["rounds"] for s in doc["per_slot"])
    assert len(got[T.DEVICE_DECISION]) == len(got[T.UAV_DECISION]) == rounds
    for topic in (T.STATE, T.DEVICE_DECISION, T.UAV_DECISION, T.METRICS, T.CLOCK):
        assert set(got[topic]) == {predicted[topic]}, topic
    assert max(got[T.MARKERS]) <= predicted[T.MARKERS] <= max(got[T.MARKERS]) + 16 * 4
    assert got[T.STATE][0] > 46_000 and got[T.MARKERS][0] > 40_000
    assert got["/wpmec/path/uav_0"] == [sizes.path_size(k + 1) for k in range(SLOTS)]
