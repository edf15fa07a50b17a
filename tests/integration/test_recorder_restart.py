"""The recorder is SIGKILLed in the middle of a recorded run and restarted on the same bag_dir:
the bag still has every slot, exactly once, and every message the nodes published on the topics
with a history (the volatile visualization misses the restart window only).

The restarted recorder continues the bag as a rosbag2 split (bag_0.mcap rebuilt from its
completed chunks, bag_1.mcap new); what the killed one lost (its chunk in progress and what was
published while no recorder ran) comes back from the publishers' transient_local history, and
what of that history bag_0 already holds is not written twice.
"""
import json
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.qos import DurabilityPolicy
from rclpy.serialization import deserialize_message
from mcap_ros2.reader import read_ros2_messages
from rosbags.rosbag2 import Reader as RosbagsReader
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Float64MultiArray

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import MetricsMsg
from wpmec_msgs_py.tables import stamp_to_slot
from wpmec_sim.bag import open_bag
from wpmec_sim.config import make_config

from graph_helpers import SlotWatcher
from test_recording import published_by_nodes

pytestmark = pytest.mark.ros

SLOTS = 300


def diagnose(bag_dir, counts, published) -> dict:
    """For a count mismatch: per topic (bag, published, per-file counts, messages that are in
    the bag more than once with the file of each copy)."""
    out = {}
    for name in sorted(set(counts) | set(published)):
        if counts.get(name) == published.get(name):
            continue
        copies: dict[bytes, list[str]] = {}
        per_file = {}
        for f in sorted(bag_dir.glob("*.mcap")):
            b, n = open_bag(f), 0
            for m in b.messages([name]) if name in {t.name for t in b.topics} else ():
                copies.setdefault(m.data, []).append(f"{f.name}@{m.log_time_ns}")
                n += 1
            per_file[f.name] = n
        twice = [v for v in copies.values() if len(v) > 1]
        out[name] = (counts.get(name), published.get(name), per_file, twice[:5])
    return out


def viz_stamp(msg):
    """The slot stamp of a visualization message: a Path's header, a MarkerArray's markers'."""
    return msg.header.stamp if hasattr(msg, "header") else msg.markers[0].header.stamp


def test_recorder_killed_and_restarted_bag_has_every_slot(start_graph, tmp_path, ros_domain,
                                                          capsys):
    t_test = time.monotonic()
    cfg = make_config(overrides=["world.num_devices=15", "world.num_uavs=2"])
    Tslot = cfg.world.slot_length
    bag_dir = tmp_path / "bag"
    watcher = SlotWatcher(ros_domain)
    try:
        g = start_graph(cfg, algorithm="greedy", slots=SLOTS, rate=20.0, decision_timeout=0.04,
                        visualization=True, record=True, bag_dir=str(bag_dir))
        assert watcher.until(lambda: watcher.slots > 40, 60), (watcher.slots,
                                                               g.log_tail("simulator"))
        killed_at = time.time_ns()
        g.kill("recorder")                                  # SIGKILL: no goodbye
        assert watcher.until(lambda: watcher.slot_at(killed_at) < watcher.slots - 21, 10)
        kill_slot = watcher.slot_at(killed_at)              # 1 s without it, by send times
        restarted_at = time.time_ns()
        g.restart("recorder")
        assert watcher.until(lambda: watcher.slot_at(restarted_at) < watcher.slots - 1, 10)
        restart_slot = watcher.slot_at(restarted_at)
    finally:
        watcher.close()
    assert 30 <= kill_slot <= 100, kill_slot   # the restarted recorder still has slots to record
    assert g.wait("simulator", 60) == 0, g.log_tail("simulator")
    g.kill("recorder", signal.SIGINT)                 # what `wpmec run` does after the simulator
    assert g.procs["recorder"].returncode == 0, g.log_tail("recorder", 40)
    g.stop()
    summary = json.loads((tmp_path / "summary.json").read_text())
    published = published_by_nodes(g, summary)
    log = g.logs["recorder"].read_text()
    assert "Traceback" not in log, log
    assert "continuing" in log and "recovered bag_0.mcap" in log, log

    # -- the bag: two files, every message published, nothing twice ------------------------------
    bag = open_bag(bag_dir)
    assert [p.name for p in bag.files] == ["bag_0.mcap", "bag_1.mcap"]
    counts = {t.name: t.count for t in bag.topics}
    # Topics with a history (transient_local): every message. The visualization (volatile, drawn
    # from the state) misses what was published while no recorder ran, and nothing more.
    kept = {n for n in published if T.topic(n).qos.durability == DurabilityPolicy.TRANSIENT_LOCAL}
    assert {n: counts.get(n) for n in kept} == {n: published[n] for n in kept}, \
        (diagnose(bag_dir, counts, published), log[-3000:])
    # What each misses starts at most a chunk (flush_period 1 s = 20 slots) before the kill
    # (the killed recorder had not written it) and runs to the restarted recorder's match of
    # the topic (its start-up, a rebuild of bag_0 and discovery: 2-7 s measured). Volatile
    # topics get no repair of that: one fresh-clone CI run also missed a second run of slots
    # about 6 s after the kill (when the killed reader's 5 s lease ran out), so only the start
    # of the loss is asserted, and that the restarted recorder records them again.
    viz_gaps = {}
    for name in set(published) - kept:
        msg_class = T.topic(name).msg_class
        have = sorted(stamp_to_slot(viz_stamp(deserialize_message(m.data, msg_class)), Tslot)
                      for m in bag.messages(name))
        assert len(have) == len(set(have)) == counts[name] < published[name], (name, have)
        gap = sorted(set(range(SLOTS)) - set(have))
        assert kill_slot - 25 <= gap[0] <= kill_slot + 5, (name, gap[0], kill_slot)
        assert any(slot > restart_slot for slot in have), name  # the new recorder took it up
        runs = [[gap[0], gap[0]]]
        for slot in gap[1:]:
            if slot == runs[-1][1] + 1:
                runs[-1][1] = slot
            else:
                runs.append([slot, slot])
        viz_gaps[name] = tuple(map(tuple, runs))
    state_slots, metric_rows = [], {}
    for m in bag.messages([T.STATE, T.METRICS]):
        if m.topic == T.STATE:
            state_slots.append(stamp_to_slot(deserialize_message(m.data, PointCloud2).header.stamp,
                                             Tslot))
        else:
            mm = MetricsMsg.from_msg(deserialize_message(m.data, Float64MultiArray))
            assert mm.slot not in metric_rows, f"slot {mm.slot} twice"
            metric_rows[mm.slot] = mm
    lost_state = sorted(set(range(SLOTS)) - set(state_slots))
    lost_metrics = sorted(set(range(SLOTS)) - set(metric_rows))
    assert sorted(state_slots) == list(range(SLOTS)), (lost_state, len(state_slots))
    assert sorted(metric_rows) == list(range(SLOTS)), lost_metrics
    # The metrics in the bag are the simulator's, misses included ("missed" marks them).
    per_slot = summary["per_slot"]
    missed = np.array([metric_rows[s]["missed"] for s in range(SLOTS)])
    assert list(missed) == [p["missed"] for p in per_slot]
    assert missed.sum() == per_slot[-1]["deadline_misses"] \
        == metric_rows[SLOTS - 1]["deadline_misses"]
    # Other readers agree: rosbags (the directory) and mcap_ros2 (file by file).
    total = sum(counts.values())
    with RosbagsReader(bag_dir) as r:
        assert r.message_count == total
        assert {c.topic: c.msgcount for c in r.connections} == counts
    decoded = sum(len(list(read_ros2_messages(str(f)))) for f in bag.files)
    assert decoded == total

    # -- what it cost --------------------------------------------------------------------------
    first_new = min(m.log_time_ns for m in open_bag(bag_dir / "bag_1.mcap").messages())
    in_first = open_bag(bag_dir / "bag_0.mcap").message_count
    dropped = int(re.findall(r"(\d+) already recorded were dropped", log)[-1])
    with capsys.disabled():
        print(f"\n[recorder restart] killed at slot {kill_slot}, restarted at slot "
              f"{restart_slot}; slots lost from the bag: {len(lost_state)} state, "
              f"{len(lost_metrics)} metrics; kill -> first new message written "
              f"{(first_new - killed_at) / 1e9:.2f} s (restart -> first "
              f"{(first_new - restarted_at) / 1e9:.2f} s); "
              f"bag_0 kept {in_first} messages, {dropped} resent ones dropped as duplicates; "
              f"visualization topics missing slots {sorted(set(viz_gaps.values()))}; "
              f"test {time.monotonic() - t_test:.1f} s")
    assert dropped > 0      # the history overlapped bag_0: the dedupe was exercised

    # -- a third recorder on the finished bag is refused, with one line ---------------------------
    proc = subprocess.run([sys.executable, "-m", "wpmec_sim.recorder_node", "--ros-args", "-p",
                           f"bag_dir:={bag_dir}"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "bag_dir: bag directory already exists" in proc.stderr
    assert "closed cleanly" in proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    assert [p.name for p in open_bag(bag_dir).files] == ["bag_0.mcap", "bag_1.mcap"]
