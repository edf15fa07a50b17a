"""Kill -9 of each node in the middle of a run, then restart it (issue: reliability).

* a decision node (device scheduler, policy): the simulator never stops its slots (the fallback
  covers the gap, each such slot is marked missed) and the restarted node rejoins;
* the simulator: the restarted one resumes from its checkpoint at the last completed slot, so
  the run is the same world as a clean run, slot for slot, and the bag has every slot.

Each test prints one ``FAULT`` line with what it measured (slots lost, recovery time); run with
``pytest -s tests/integration/test_node_restarts.py`` to see them.
"""
import json
import re
import signal
import time

import numpy as np
import pytest
from rclpy.serialization import deserialize_message

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import MetricsMsg
from wpmec_msgs_py.tables import stamp_to_slot
from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.bag import open_bag
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS

from graph_helpers import SlotWatcher

pytestmark = pytest.mark.ros



def ready_time(graph, node, after):
    """When the node logged that it is constructed (its last start line after ``after``)."""
    times = [float(m) for m in re.findall(rf"\[INFO\] \[(\d+\.\d+)\] \[{node}\]: {node}:",
                                          graph.logs[node].read_text())]
    times = [t for t in times if t > after]
    return times[-1] if times else None


def read_summary(tmp_path):
    return json.loads((tmp_path / "summary.json").read_text())


@pytest.mark.parametrize("node", ["policy", "device_scheduler"])
def test_decision_node_killed_then_restarted(start_graph, tmp_path, ros_domain, node):
    cfg = make_config(overrides=["world.num_devices=15"])
    slots_total = 200
    watcher = SlotWatcher(ros_domain)
    try:
        # rate 10: 100 ms slots with the deadline inside the slot (90 ms), so misses are quick
        # but a busy machine does not miss by itself.
        g = start_graph(cfg, algorithm="greedy", slots=slots_total, rate=10.0,
                        decision_timeout=0.09, visualization=False)
        assert watcher.until(lambda: watcher.slots >= 30, 60), watcher.slots
        g.kill(node)                      # SIGKILL: no goodbye
        t_kill = time.time()
        assert watcher.until(lambda: watcher.missed >= 10, 30), watcher.missed
        g.restart(node)
        t_restart = time.time()
        # the restarted process is up when it logs its start line (the killed one's
        # publisher still counts on the graph until its DDS lease runs out)
        assert watcher.until(lambda: ready_time(g, node, after=t_restart) is not None, 60)
        t_up = ready_time(g, node, after=t_restart)
        # It rejoins: 30 slots in a row without a new miss.
        assert watcher.until(lambda: len(watcher.seen) > 30 and watcher.seen[-30][0] > t_up
                             and not any(m for _, _, m in watcher.seen[-30:]), 60), \
            watcher.seen[-40:]
    finally:
        watcher.close()
    assert g.wait("simulator", 120) == 0, g.log_tail("simulator")
    slots = read_summary(tmp_path)["per_slot"]
    assert [s["slot"] for s in slots] == list(range(slots_total))   # never stopped
    missed = np.array([s["missed"] for s in slots])
    # nothing missed while the node was alive, but for a stall of the loaded machine (fresh-
    # clone CI runs missed slot 12, and slots 13-15, of these 100 ms slots)
    assert missed[:25].sum() <= 5, np.flatnonzero(missed)
    assert slots[-1]["deadline_misses"] == missed.sum()
    rejoined = next(s for t, s, _ in watcher.seen if t > t_up)
    late = int(missed[rejoined + 30:].sum())
    # after the rejoin: stalls of the loaded machine at most (a CI run: 3 in a row, 2.5 s later)
    assert late <= 5, np.flatnonzero(missed)
    # Fallback slots still ran the physics with energy causality and closed books.
    assert max(s["audit_error"] for s in slots) < 1e-9
    # the first slot decided again (by the new process: the killed one decides nothing), and
    # the start of the 30 clean slots the watcher waited for
    back = next(t for t, _, m in watcher.seen if t > t_restart and not m)
    steady = next(t for i, (t, _, _) in enumerate(watcher.seen)
                  if t > t_restart and not any(m for _, _, m in watcher.seen[i:i + 30]))
    missed_after_up = sum(m for t, _, m in watcher.seen if t > t_up)
    print(f"\nFAULT kill -9 {node}: slots lost 0 of {slots_total}, missed (fallback) "
          f"{int(missed.sum())}, down {t_restart - t_kill:.2f} s, restart to the node "
          f"constructed {t_up - t_restart:.2f} s, to the first decided slot "
          f"{back - t_restart:.2f} s ({back - t_up:.2f} s after it was constructed), to 30 "
          f"clean slots in a row {steady - t_restart:.2f} s; slots of 100 ms missed after it "
          f"was constructed {missed_after_up}, later misses {late}")
    # "Rejoins within a slot or two" of being up: of a real-time run's slots (T = 1 s). What
    # it waits for is most likely DDS discovery of the new participant (announcements every 0.25 s,
    # wpmec_msgs_py/fastdds.xml): measured 0.1-1.4 s on the loaded 2-core machine (1-14 of
    # these 100 ms slots; 1.5-2.2 s with Fast DDS's default 3 s announcements).
    assert back - t_up <= 2.0, (back - t_up, missed_after_up)


def test_simulator_killed_resumes_from_its_checkpoint(start_graph, tmp_path, ros_domain):
    cfg = make_config(overrides=["world.num_devices=20", "world.seed=3"])
    # long enough (about 10 s at rate 0) that the watcher matches /wpmec/metrics while it runs:
    # two fresh-clone runs here ended a 300-slot run (2 s) before the watcher had matched
    slots_total = 1500
    bag_dir = tmp_path / "bag"
    watcher = SlotWatcher(ros_domain)
    try:
        # rate 0 and a generous deadline: a clean run misses nothing, so the whole run must
        # equal the headless one
        g = start_graph(cfg, algorithm="greedy", slots=slots_total, rate=0.0,
                        decision_timeout=2.0, visualization=False, record=True,
                        bag_dir=str(bag_dir), checkpoint_path=str(tmp_path / "ck.npz"))
        assert watcher.until(lambda: watcher.slots >= 60, 60), watcher.slots
        g.kill("simulator")
        t_kill = time.time()
        last_before = watcher.slots
        g.restart("simulator")
        t_restart = time.time()
        assert watcher.until(lambda: watcher.seen[-1][0] > t_restart, 60)
        t_first = watcher.seen[-1][0]
    finally:
        watcher.close()
    assert g.wait("simulator", 120) == 0, g.log_tail("simulator", 40)
    log = g.logs["simulator"].read_text()
    assert "resumed from checkpoint" in log, log
    doc = read_summary(tmp_path)
    slots = doc["per_slot"]
    assert [s["slot"] for s in slots] == list(range(slots_total))
    policy, side = make_algorithm("greedy", cfg)
    headless = run_headless(cfg, policy, side, slots_total)[0]
    graph_only = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}
    for got, want in zip(slots, headless):
        for k in got:
            if k not in graph_only:
                assert got[k] == want[k], (got["slot"], k, got[k], want[k])
    assert doc["summary"]["missed_total"] == 0
    g.kill("recorder", signal.SIGINT)
    with open_bag(bag_dir) as bag:
        metrics = [MetricsMsg.from_msg(deserialize_message(m.data, T.topic(T.METRICS).msg_class))
                   for m in bag.messages(T.METRICS)]
        states = [stamp_to_slot(deserialize_message(m.data, T.topic(T.STATE).msg_class)
                                .header.stamp, cfg.world.slot_length)
                  for m in bag.messages(T.STATE)]
    # every slot is in the bag; a slot in progress at the kill is there twice (run again)
    assert sorted(set(m.slot for m in metrics)) == list(range(slots_total))
    assert sorted(set(states)) == list(range(slots_total))
    repeated = len(metrics) - slots_total
    assert repeated <= 1 and len(states) - slots_total <= 1
    print(f"\nFAULT kill -9 simulator at slot ~{last_before}: slots lost 0 of {slots_total} "
          f"(resumed at its checkpoint), results equal a clean run, recovery {t_first - t_kill:.2f}"
          f" s from the kill to the next slot's metrics (restart took {t_restart - t_kill:.2f} s), "
          f"metrics repeated in the bag {repeated}")
