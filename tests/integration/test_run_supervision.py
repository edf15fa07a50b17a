"""``wpmec run`` keeps a run going while every node in turn is killed with SIGKILL: it restarts
each one (the simulator resumes from its checkpoint, the recorder continues its bag) and the
run ends with every slot, in the summary and in the bag."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.serialization import deserialize_message

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import MetricsMsg
from wpmec_sim.bag import open_bag

from graph_helpers import wait_for

pytestmark = pytest.mark.ros

MODULES = {"simulator": "wpmec_sim.simulator_node",
           "device_scheduler": "wpmec_scheduler.device_scheduler_node",
           "policy": "wpmec_scheduler.policy_node", "recorder": "wpmec_sim.recorder_node"}


def node_pid(module: str, cwd: Path) -> int | None:
    """The pid of the live process running ``module`` for this run (started in ``cwd``)."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
            if module.encode() in cmd and (proc / "cwd").resolve() == cwd:
                return int(proc.name)
        except OSError:
            continue
    return None


def journal_slots(run_dir: Path) -> int:
    try:
        return (run_dir / "checkpoint.npz.slots.jsonl").read_bytes().count(b"\n")
    except OSError:
        return 0


def test_wpmec_run_restarts_every_killed_node(tmp_path, ros_domain):
    slots = 240
    run_dir = (tmp_path / "runs" / "supervised").resolve()
    proc = subprocess.Popen(
        [sys.executable, "-m", "wpmec_bringup.cli", "run", "--algorithm", "greedy",
         "--devices", "15", "--slots", str(slots), "--rate", "20", "--name", "supervised"],
        cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        env={**os.environ, "ROS_DOMAIN_ID": str(ros_domain)})
    try:
        killed = []
        for i, node in enumerate(MODULES):
            # kill each one in turn, a few slots apart, once it runs
            assert wait_for(lambda: journal_slots(run_dir) >= 30 + 35 * i, 90), (node, i)
            assert wait_for(lambda: node_pid(MODULES[node], tmp_path.resolve()) is not None, 30), node
            os.kill(node_pid(MODULES[node], tmp_path.resolve()), signal.SIGKILL)
            killed.append((node, journal_slots(run_dir)))
            time.sleep(0.5)
        out, _ = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    doc = json.loads((run_dir / "summary.json").read_text())
    assert doc["restarts"] == {name: 1 for name in MODULES}, out
    assert [s["slot"] for s in doc["per_slot"]] == list(range(slots))
    with open_bag(run_dir / "bag") as bag:
        cls = T.topic(T.METRICS).msg_class
        recorded = [MetricsMsg.from_msg(deserialize_message(m.data, cls))
                    for m in bag.messages(T.METRICS)]
    assert sorted({m.slot for m in recorded}) == list(range(slots))     # every slot
    # the misses the bag marks are the run's
    assert sum(m["missed"] for m in {m.slot: m for m in recorded}.values()) == \
        doc["summary"]["missed_total"]
    print(f"\nFAULT wpmec run, kill -9 in turn at slots {killed}: {slots} of {slots} slots run "
          f"and recorded, {doc['summary']['missed_total']} missed (fallback), "
          f"{doc['wall_time_s']:.1f} s")
