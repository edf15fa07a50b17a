"""Message loss and delay between the decision nodes and the rest of the graph (fault_injector):
the deadline logic keeps the slot loop going and the metrics count what happened."""
import json
import re

import numpy as np
import pytest

from wpmec_msgs_py import topics as T
from wpmec_sim.config import make_config
from wpmec_sim.fault_injector_node import injected_topic
from wpmec_sim.faults import FaultModel, FaultParams

pytestmark = pytest.mark.ros

CFG = make_config(overrides=["world.num_devices=15", "world.num_uavs=3"])
DECISIONS = (T.DEVICE_DECISION, T.UAV_DECISION)


def run(start_graph, tmp_path, faults, slots=120, rate=10.0, deadline=0.09):
    # rate 10: 100 ms slots, deadline 90 ms inside the slot
    g = start_graph(CFG, algorithm="greedy", slots=slots, rate=rate, decision_timeout=deadline,
                    visualization=False, faults=faults)
    assert g.wait("simulator", 120) == 0, g.log_tail("simulator")
    g.stop()
    for name in ("device_scheduler", "policy", "fault_injector"):
        assert "Traceback" not in g.logs[name].read_text(), g.log_tail(name, 40)
    doc = json.loads((tmp_path / "summary.json").read_text())
    link = json.loads((tmp_path / "faults.json").read_text())
    assert [s["slot"] for s in doc["per_slot"]] == list(range(slots))   # the loop kept going
    published = {}
    for name in ("device_scheduler", "policy"):
        for n, topic in re.findall(r"published (\d+) messages on (\S+)", g.logs[name].read_text()):
            published[topic] = int(n)
    # the injector accounts for every decision that was sent through it (a delayed one can
    # still be waiting when the graph stops: undelivered)
    for topic in DECISIONS:
        sent = published[injected_topic(topic)]   # the decision nodes publish to the link
        assert sum(link[k].get(topic, 0) for k in ("relayed", "dropped", "undelivered")) == sent
    return doc, link


def test_dropped_decisions_become_counted_misses(start_graph, tmp_path):
    # 400 ms slots, deadline 350 ms: a round trip of greedy decisions takes a few ms, so on a
    # busy machine too only a lost decision makes a slot miss (at 90 ms a starved machine
    # missed slots without any loss: the test measured the machine, not the link)
    doc, link = run(start_graph, tmp_path, FaultParams(drop=0.15, seed=7), slots=80, rate=2.5,
                    deadline=0.35)
    per_slot = doc["per_slot"]
    missed = {s["slot"] for s in per_slot if s["missed"]}
    dropped = {slot for _, slot in link["dropped_slots"]}
    assert sum(link["dropped"].values()) > 10
    assert missed, "a 15 % loss of decisions must cost some slots their deadline"
    # a slot misses only when one of its decisions was lost, and the count is the record's
    assert missed <= dropped, sorted(missed - dropped)
    assert per_slot[-1]["deadline_misses"] == len(missed) == doc["summary"]["missed_total"]
    print(f"\nFAULT drop 15 % of decisions: {sum(link['dropped'].values())} of "
          f"{sum(link['dropped'].values()) + sum(link['relayed'].values())} dropped, in "
          f"{len(dropped)} slots; {len(missed)} of {len(per_slot)} slots fell back; slots lost 0")


def test_delayed_decisions_add_their_delay(start_graph, tmp_path):
    delay = 0.005
    doc, link = run(start_graph, tmp_path, FaultParams(delay=delay))
    per_slot = doc["per_slot"]
    assert sum(link["delayed"].values()) == sum(link["relayed"].values()) > 0
    decided = [s for s in per_slot if not s["missed"]]
    assert len(decided) >= 0.9 * len(per_slot)     # 5 ms per hop stays inside the deadline
    # every round is two hops through the link, each at least `delay` late
    for s in decided:
        assert s["decision_latency_s"] >= 2 * s["rounds"] * delay, s
    lat = np.array([s["decision_latency_s"] for s in decided])
    print(f"\nFAULT delay {delay * 1e3:.0f} ms per decision: {len(decided)} of {len(per_slot)} "
          f"slots decided in time, decision latency median {np.median(lat) * 1e3:.1f} ms")


def test_late_decisions_fall_back_and_are_counted_stale(start_graph, tmp_path):
    # 150 ms > the 90 ms deadline: every slot falls back, its decisions arrive in a later slot
    doc, link = run(start_graph, tmp_path, FaultParams(delay=0.15), slots=40)
    per_slot = doc["per_slot"]
    assert all(s["missed"] for s in per_slot)
    stale = sum(n for reasons in doc["dropped_messages"].values()
                for key, n in reasons.items() if key == "stale_slot")
    assert stale >= len(per_slot) - 2, doc["dropped_messages"]
    print(f"\nFAULT delay 150 ms (> 90 ms deadline): {len(per_slot)} of {len(per_slot)} slots fell "
          f"back, {stale} late decisions counted as stale by the simulator")


def test_fault_model_is_seeded_and_bounded():
    a, b = FaultModel(FaultParams(drop=0.3, delay=0.01, jitter=0.02, seed=3)), \
        FaultModel(FaultParams(drop=0.3, delay=0.01, jitter=0.02, seed=3))
    draws = [a.draw() for _ in range(2000)]
    assert draws == [b.draw() for _ in range(2000)]
    kept = [d for d in draws if d is not None]
    assert 0.25 < 1 - len(kept) / len(draws) < 0.35
    assert min(kept) >= 0.01 and max(kept) <= 0.03
