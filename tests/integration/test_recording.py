"""Recording real runs to MCAP and replaying them (real processes, own ROS_DOMAIN_ID each).

One recorded run (random policy, so that a what-if replay must reproduce its RNG draws too) is
shared by most tests: its bag is read by three independent readers, its counts are checked
against what every node says it published, it is replayed byte for byte into a second recorder,
replayed into live decision nodes (what-if), inspected, exported, compared and damaged.
"""
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from mcap.records import Message
from mcap_ros2.reader import read_ros2_messages
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import Reader as RosbagsReader

from wpmec_msgs_py import topics as T
from wpmec_bringup import bag as bag_tools
from wpmec_bringup.cli import bag as bag_command
from wpmec_bringup.cli import main as wpmec_main
from wpmec_bringup.graph import Graph, RunOptions
from wpmec_sim.bag import open_bag
from wpmec_sim.config import make_config

from graph_helpers import wait_for

pytestmark = pytest.mark.ros

SLOTS = 30
CFG = make_config(overrides=["world.num_devices=20", "world.seed=5"])
_domains = iter(range(200, 232))


def domain_id() -> int:
    """Domains 200..231 (the fixtures of conftest use 10..99, `wpmec run` 100..199), offset by
    pid so that concurrent pytest processes rarely meet."""
    return 200 + (next(_domains) + os.getpid()) % 32


def published_by_nodes(graph: Graph, summary: dict) -> dict[str, int]:
    """What each node says it published: the simulator's summary, the decision nodes' exit line."""
    counts = dict(summary["published"])
    for name in ("device_scheduler", "policy"):
        m = re.findall(r"published (\d+) messages on (\S+)", graph.logs[name].read_text())
        assert m, graph.log_tail(name)
        n, topic = m[-1]
        counts[topic] = int(n)
    return counts


def per_topic(bag_dir) -> dict[str, list[bytes]]:
    out: dict[str, list[bytes]] = {}
    for m in open_bag(bag_dir).messages():
        out.setdefault(m.topic, []).append(m.data)
    return out


def cli(*argv, capsys=None):
    code = wpmec_main(["bag", *map(str, argv)])
    if capsys is None:
        return code
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A recorded 30-slot run (M=20, U=4, random policy, visualization on)."""
    run_dir = tmp_path_factory.mktemp("run")
    opt = RunOptions(algorithm="random", slots=SLOTS, summary_path=str(run_dir / "summary.json"),
                     record=True, bag_dir=str(run_dir / "bag"))
    with pytest.MonkeyPatch.context() as mp:
        domain = domain_id()
        mp.setenv("ROS_DOMAIN_ID", str(domain))
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        with Graph(CFG, opt, run_dir, domain) as g:
            g.start()
            assert g.wait("simulator", 90) == 0, g.log_tail("simulator")
            # the recorder ends with the run (`wpmec run` waits for it, then SIGINTs)
            assert g.wait("recorder", 15) == 0, g.log_tail("recorder")
        summary = json.loads((run_dir / "summary.json").read_text())
        return {"dir": run_dir, "bag": run_dir / "bag", "summary": summary,
                "published": published_by_nodes(g, summary)}


# ---------------------------------------------------------------------------------------------
# The recorded bag


def test_bag_holds_everything_published_and_three_readers_agree(recorded):
    bag_dir, published = recorded["bag"], recorded["published"]
    expected_topics = {t.name for t in T.all_topics(CFG.world.num_uavs)}
    assert set(published) == expected_topics
    assert all(published[n] == SLOTS for n in published
               if n not in (T.DEVICE_DECISION, T.UAV_DECISION, T.RUN))
    assert published[T.RUN] == 2            # the run's start and its end
    assert published[T.DEVICE_DECISION] == sum(s["rounds"] for s in recorded["summary"]["per_slot"])

    bag = open_bag(bag_dir)
    assert {t.name: t.count for t in bag.topics} == published       # nothing lost, nothing extra
    assert (bag_dir / "metadata.yaml").is_file() and (bag_dir / "bag_0.mcap").is_file()
    # The publishers' QoS and hashes as discovery reports them (what ros2 bag record stores).
    for t in bag.topics:
        assert t.qos and t.qos[0]["reliability"] == "reliable" and t.hash.startswith("RIHS01_")
    cd = bag.custom_data
    assert cd["algorithm"] == "random" and cd["device_side"] == "mural"
    assert make_config(__import__("yaml").safe_load(cd["scenario"])) == CFG

    raw = per_topic(bag_dir)
    total = sum(published.values())
    with RosbagsReader(bag_dir) as r:                    # rosbag2 directory reader
        assert r.message_count == total
        assert {c.topic: c.msgcount for c in r.connections} == published
        got: dict[str, list[bytes]] = {}
        for c, _, data in r.messages():
            got.setdefault(c.topic, []).append(bytes(data))
    assert got == raw
    with AnyReader([bag_dir]) as r:                      # types from the bag's own schemas
        n = 0
        for c, _, data in r.messages():
            msg = r.deserialize(data, c.msgtype)
            n += 1
            if c.topic == T.METRICS:
                assert len(msg.data) == len(T.METRICS_LABELS)
        assert n == total
    decoded = list(read_ros2_messages(str(bag_dir / "bag_0.mcap")))   # mcap_ros2, schemas only
    assert len(decoded) == total
    assert {d.channel.topic for d in decoded} == expected_topics
    paths = [d.ros_msg for d in decoded if d.channel.topic == "/wpmec/path/uav_0"]
    assert [len(p.poses) for p in paths] == list(range(1, SLOTS + 1))


def test_info_export_and_self_compare(recorded, tmp_path, capsys):
    bag_dir, summary = recorded["bag"], recorded["summary"]
    code, out, _ = cli("info", bag_dir, capsys=capsys)
    assert code == 0
    assert f"slots        {SLOTS} (0..{SLOTS - 1})" in out
    assert "scenario     M=20 U=4 APs=4 seed=5 T=1.0 s" in out
    assert "algorithm    random (device side mural)" in out
    for t in T.all_topics(4):
        assert re.search(rf"^  {re.escape(t.name)}\s+{re.escape(t.type_name)}\s+"
                         rf"{recorded['published'][t.name]}\s", out, re.M), t.name
    eff = summary["summary"]["efficiency_mbit_per_j"]
    assert f"average efficiency         {eff:.3f} Mbit/J" in out
    code, out, _ = cli("info", bag_dir, "--json", capsys=capsys)
    info = json.loads(out)
    assert info["summary"] == summary["summary"] and info["slots"] == SLOTS

    code, out, _ = cli("export", bag_dir, "--csv", tmp_path / "csv", capsys=capsys)
    assert code == 0
    import csv
    rows = list(csv.DictReader(open(tmp_path / "csv" / "metrics.csv")))
    assert [float(r["efficiency"]) for r in rows] == [s["efficiency"] for s in summary["per_slot"]]
    assert [float(r["tau"]) for r in rows] == [s["tau"] for s in summary["per_slot"]]
    uavs = list(csv.DictReader(open(tmp_path / "csv" / "decisions_uavs.csv")))
    devs = list(csv.DictReader(open(tmp_path / "csv" / "decisions_devices.csv")))
    assert len(uavs) == SLOTS * 4 and len(devs) == SLOTS * 20
    n1 = {}
    for d in devs:
        n1[int(d["slot"])] = n1.get(int(d["slot"]), 0) + int(d["alpha"])
    assert [n1[s] for s in range(SLOTS)] == [s["n_type1_devices"] for s in summary["per_slot"]]
    assert {int(u["round"]) for u in uavs} <= {1, 2, 3}

    code, out, _ = cli("compare", bag_dir, bag_dir, "--json", capsys=capsys)
    doc = json.loads(out)
    s = doc["summary"]
    assert s["slots"] == SLOTS and s["same_decisions"] == SLOTS
    # The physics core re-run from each recorded state with the recorded decisions gives back
    # exactly what the simulator recorded.
    assert s["resim_vs_recorded_a"] == 0.0
    assert [r["eta_a"] for r in doc["slots"]] == [m["efficiency"] for m in summary["per_slot"]]


def test_replay_into_a_second_recorder_is_byte_for_byte(recorded, tmp_path, monkeypatch):
    domain = domain_id()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
    opt = RunOptions(record=True, bag_dir=str(tmp_path / "copy"))
    with Graph(CFG, opt, tmp_path, domain) as g:
        g.start(["recorder"])
        stats = bag_tools.play_bag(recorded["bag"], bag_tools.PlayOptions(
            rate=0.0, wait={"*": 1}, domain_id=domain))
        g.kill("recorder", signal.SIGINT)
        assert g.procs["recorder"].returncode == 0, g.log_tail("recorder")
    assert stats.messages == sum(recorded["published"].values())
    assert per_topic(tmp_path / "copy") == per_topic(recorded["bag"])


def test_whatif_with_the_same_algorithm_reproduces_every_decision(recorded, tmp_path, monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id()))
    a, b, stats = bag_tools.whatif(recorded["bag"], tmp_path / "wi")     # the bag's algorithm
    assert stats.slots == SLOTS and stats.missed == 0
    assert b.algorithm == "random"
    rows, summary = bag_tools.compare_runs(a, b)
    assert summary["same_decisions"] == SLOTS and summary["missing_b"] == 0
    assert summary["mean_efficiency_b_mbit_per_j"] == summary["mean_efficiency_a_mbit_per_j"]
    # Not just the final ones: every round of every slot, byte for byte.
    orig, new = per_topic(recorded["bag"]), per_topic(tmp_path / "wi" / "bag")
    assert set(new) == {T.DEVICE_DECISION, T.UAV_DECISION}
    for topic in new:
        assert new[topic] == orig[topic], topic


def test_whatif_with_another_algorithm_from_the_command_line(recorded, tmp_path, monkeypatch,
                                                             capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id()))
    out_dir = tmp_path / "greedy"
    code, out, err = cli("whatif", recorded["bag"], "--algorithm", "greedy", "--out", out_dir,
                         capsys=capsys)
    assert code == 0, err
    doc = json.loads((out_dir / "compare.json").read_text())
    s = doc["summary"]
    assert (s["algorithm_a"], s["algorithm_b"]) == ("random", "greedy")
    assert s["slots"] == SLOTS and s["missing_b"] == 0 and s["different_decisions"] > 0
    assert f"slots compared             {SLOTS}" in out
    assert "mean efficiency on the recorded states: A" in out
    assert (out_dir / "compare.csv").read_text().startswith("slot,rounds_a,rounds_b")


# ---------------------------------------------------------------------------------------------
# A recorder killed mid-run


def messages_in_complete_chunks(mcap_path: Path) -> int:
    """Messages of every complete chunk of a truncated MCAP, read by the mcap library."""
    n = 0
    with open(mcap_path, "rb") as f:
        try:
            for rec in StreamReader(f, validate_crcs=True).records:
                n += isinstance(rec, Message)
        except (McapError, EOFError, ValueError):
            pass   # the unfinished tail
    return n


def test_sigkilled_recorder_is_recovered(start_graph, tmp_path, capsys):
    bag_dir = tmp_path / "bag"
    g = start_graph(CFG, algorithm="greedy", slots=40, rate=20.0, record=True,
                    bag_dir=str(bag_dir), bag_chunk_size=4096)
    mcap = bag_dir / "bag_0.mcap"
    assert wait_for(lambda: mcap.exists() and mcap.stat().st_size > 20_000, 30), \
        g.log_tail("recorder")
    assert g.procs["simulator"].poll() is None           # mid-run
    g.kill("recorder")                                    # SIGKILL
    assert g.wait("simulator", 60) == 0
    assert not (bag_dir / "metadata.yaml").exists()
    in_chunks = messages_in_complete_chunks(mcap)
    assert in_chunks > 0

    code, _, err = cli("info", bag_dir, capsys=capsys)
    assert code == 2 and "wpmec bag recover" in err and len(err.strip().splitlines()) == 1
    code, out, err = cli("recover", bag_dir, capsys=capsys)
    assert code == 0, err
    assert f"recovered {in_chunks} messages" in out and "not closed" in out
    assert (bag_dir / "bag_0.mcap.orig").exists()
    code, out, _ = cli("info", bag_dir, capsys=capsys)
    assert code == 0 and "algorithm    greedy" in out
    # Everything up to the last completed chunk: per topic, slots 0, 1, 2, ... with no hole.
    run = bag_tools.load_run(bag_dir)
    assert run.slots == list(range(len(run.slots))) and 0 < len(run.slots) < 40
    assert sorted(run.states) == list(range(len(run.states)))
    with RosbagsReader(bag_dir) as r:
        assert r.message_count == in_chunks


# ---------------------------------------------------------------------------------------------
# Bad bags


def test_corrupt_truncated_and_foreign_bags_give_one_line_errors(recorded, tmp_path, capsys):
    good = recorded["bag"]

    def copy(name):
        dst = tmp_path / name
        shutil.copytree(good, dst)
        (dst / "bag_0.mcap").rename(dst / f"{name}_0.mcap")
        md = dst / "metadata.yaml"
        md.write_text(md.read_text().replace("bag_0.mcap", f"{name}_0.mcap"))
        return dst

    truncated = copy("truncated")
    data = (truncated / "truncated_0.mcap").read_bytes()
    (truncated / "truncated_0.mcap").write_bytes(data[: len(data) // 2])
    flipped = copy("flipped")
    data = bytearray((flipped / "flipped_0.mcap").read_bytes())
    # inside a chunk's data (the middle chunk: with flush_period a bag has many small chunks,
    # and a byte a third into the file could land in a message index, which no reader checks)
    with (good / "bag_0.mcap").open("rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]
    data[middle.chunk_start_offset + middle.chunk_length // 2] ^= 0xFF
    (flipped / "flipped_0.mcap").write_bytes(bytes(data))
    sqlite = tmp_path / "sqlite"
    sqlite.mkdir()
    (sqlite / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: 5\n"
                                          "  storage_identifier: sqlite3\n")
    (tmp_path / "foreign").mkdir()
    garbage = tmp_path / "foreign" / "garbage.mcap"
    garbage.write_bytes(b"PK\x03\x04 not an mcap at all" * 10)
    cases = {truncated: "truncated", flipped: "damaged", sqlite: "version",
             garbage: "not an MCAP file", tmp_path / "missing": "no such bag",
             tmp_path: "not a rosbag2 bag directory"}
    for bag, words in cases.items():
        for argv in (["info", bag], ["compare", good, bag], ["export", bag, "--csv", tmp_path / "x"],
                     ["play", bag, "--rate", "0"]):
            code, out, err = cli(*argv, capsys=capsys)
            assert code == 2, (argv, out, err)
            assert len(err.strip().splitlines()) == 1 and words in err, (argv, err)
    # The real command: exit status 2, one line, no traceback.
    p = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "bag", "info", str(flipped)],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert len(p.stderr.strip().splitlines()) == 1 and "damaged" in p.stderr


# ---------------------------------------------------------------------------------------------
# wpmec run


def test_wpmec_run_records_into_the_run_directory(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("ROS_DOMAIN_ID", str(domain_id()))
    monkeypatch.chdir(tmp_path)
    code = wpmec_main(["run", "--slots", "20", "--devices", "10", "--name", "rec", "--no-viz"])
    out, err = capsys.readouterr()
    assert code == 0, err
    bag_dir = Path("runs") / "rec" / "bag"
    assert f"recorded                   {bag_dir}" in out and (bag_dir / "metadata.yaml").is_file()
    counts = {t.name: t.count for t in open_bag(bag_dir).topics}
    assert counts[T.STATE] == counts[T.METRICS] == counts[T.CLOCK] == 20
    assert T.MARKERS not in counts                       # --no-viz: never published
    summary = json.loads((Path("runs") / "rec" / "summary.json").read_text())
    assert counts[T.UAV_DECISION] == sum(s["rounds"] for s in summary["per_slot"])
