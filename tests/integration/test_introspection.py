"""wpmec node list|info and wpmec topic list|info|echo|hz|bw against a running node graph.

One graph runs for the whole module (paced at RATE slots per second, T = 1 s), after a
`wpmec topic echo --once --csv` process has subscribed (it prints one of the first states). Every
other command runs in this process as `wpmec ...` would, on one shared rclpy context
(``introspect.shared_context``), but one that runs `wpmec node list` as a fresh process.
"""
import io
import os
import re
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import StateMsg
from wpmec_msgs_py.schema import DEVICE_DECISION_FIELDS, METRICS_LABELS, STATE_FIELDS
from wpmec_bringup import introspect as I
from wpmec_bringup.cli import build_parser, main as wpmec
from wpmec_bringup.graph import NODES, Graph, RunOptions, graph_environment
from wpmec_sim.config import make_config
from wpmec_sim.messages import state_to_msg

pytestmark = pytest.mark.ros

#: slots per second. A 2-core machine shared with other work keeps 5/s (a slot's decisions and
#: publishing take 15-60 ms under load); at 20/s the simulator's pacer drops ticks when loaded.
RATE = 5.0
SPIN = ["--spin-time", "0.5"]  # list/info, on the shared context (already discovered)
FAST = ["--spin-time", "0.3"]  # echo/hz/bw wait for the topic and its messages anyway
CFG = make_config(overrides=["world.num_devices=20", "world.seed=5"])
RUNNING = [s.name for s in NODES]


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    domain = 10 + (os.getpid() * 7 + 61) % 90  # apart from conftest.unique_domain_id's first ones
    tmp = tmp_path_factory.mktemp("introspection")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("ROS_DOMAIN_ID", str(domain))
        mp.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        echo = subprocess.Popen(
            [sys.executable, "-m", "wpmec_bringup.cli", "topic", "echo", T.STATE,
             T.topic(T.STATE).type_name, "--qos-reliability", "reliable",  # subscribe at once
             "--once", "--csv", "--timeout", "90", *FAST], env=graph_environment(domain),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        g = Graph(CFG, RunOptions(algorithm="greedy", rate=RATE, slots=100000,
                                  summary_path=str(tmp / "summary.json")),
                  tmp, domain)
        # One rclpy context for every in-process command (re-creating participants in one
        # process can cost Fast DDS seconds of rediscovery); the CLI processes start bare.
        shared = I.shared_context()
        shared.__enter__()
        try:
            with I.GraphNode(spin_time=0) as probe:  # the echo subscribes before slot 0
                end = time.monotonic() + 60
                while probe.node.count_subscribers(T.STATE) < 1:
                    assert echo.poll() is None and time.monotonic() < end, echo.stderr.read()
                    probe.spin(0.1)
            g.start()
            out, err = echo.communicate(timeout=90)
            assert echo.returncode == 0, err
            g.first_state_csv = out
            yield g
        finally:
            shared.__exit__(None, None, None)
            if echo.poll() is None:
                echo.kill()
            g.stop()
            assert not g.failed(), {n: g.log_tail(n) for n in g.failed()}


def cli(capsys, *argv):
    rc = wpmec(list(argv))
    out = capsys.readouterr().out
    assert rc == 0, (argv, out)
    return out


def call(fn, *argv, **kw):
    """Run a verb function in this process; (result, stdout text)."""
    args = build_parser().parse_args(list(argv))
    out = io.StringIO()
    result = fn(args, out, io.StringIO(), **kw)
    return result, out.getvalue()


def echo_messages(*argv):
    """(messages, printed text) of `wpmec topic echo --once ...`."""
    got = []
    _, text = call(I.topic_echo, "topic", "echo", *argv, "--once", "--timeout", "30", *FAST,
                   on_message=got.append)
    return got, text


def yaml_doc(text):
    return yaml.safe_load(text.split("\n---\n")[0])


# ---------------------------------------------------------------------------------------------
# node list | info


def test_node_list(graph, capsys):
    # Discovery is eventual: a participant the shared context has not met yet shows up on a
    # later call (the policy's, once, in a fresh-clone run), so wait for it, bounded.
    want, end = sorted(f"/{n}" for n in RUNNING), time.monotonic() + 30
    while (got := cli(capsys, "node", "list", *SPIN).split()) != want and time.monotonic() < end:
        pass
    assert got == want
    assert cli(capsys, "node", "list", "-c", *SPIN).strip() == str(len(RUNNING))
    hidden = cli(capsys, "node", "list", "-a", *SPIN).split()
    assert any(n.startswith("/_wpmec_cli_") for n in hidden)  # this command's own node


def parse_node_info(text):
    sections, current = {}, None
    lines = text.splitlines()
    for line in lines[1:]:
        if line.startswith("  ") and line.endswith(":") and not line.startswith("    "):
            current = sections.setdefault(line.strip()[:-1], {})
        elif line.startswith("    "):
            name, types = line.strip().split(": ", 1)
            current[name] = types
    return lines[0], sections


def test_node_info_matches_the_topic_registry(graph, capsys):
    registry = T.all_topics(CFG.world.num_uavs)
    ambient = {"/parameter_events", "/rosout", T.CLOCK, T.DIAGNOSTICS}   # every node's health
    for node in RUNNING:
        name, s = parse_node_info(cli(capsys, "node", "info", f"/{node}", *SPIN))
        assert name == f"/{node}"
        assert list(s) == ["Subscribers", "Publishers", "Service Servers", "Service Clients",
                           "Action Servers", "Action Clients"]
        pubs = {t.name: t.type_name for t in registry if t.publisher == node}
        subs = {t.name: t.type_name for t in registry if node in t.subscribers}
        assert pubs.items() <= s["Publishers"].items()
        assert subs.items() <= s["Subscribers"].items()
        assert set(s["Publishers"]) - set(pubs) <= ambient
        assert set(s["Subscribers"]) - set(subs) <= ambient
        assert s["Service Servers"][f"/{node}/get_parameters"] == "rcl_interfaces/srv/GetParameters"


# ---------------------------------------------------------------------------------------------
# topic list | info


def test_topic_list_is_the_registry(graph, capsys):
    want = {t.name: t.type_name for t in T.all_topics(CFG.world.num_uavs)}
    want.update({"/parameter_events": "rcl_interfaces/msg/ParameterEvent",
                 "/rosout": "rcl_interfaces/msg/Log",
                 T.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray"})
    lines = cli(capsys, "topic", "list", "-t", *SPIN).splitlines()
    assert dict(re.fullmatch(r"(\S+) \[(\S+)\]", ln).groups() for ln in lines) == want
    assert lines == sorted(lines)
    assert cli(capsys, "topic", "list", *SPIN).split() == sorted(want)
    assert cli(capsys, "topic", "list", "-c", *SPIN).strip() == str(len(want))


def test_topic_list_verbose_counts_every_endpoint(graph, capsys):
    text = cli(capsys, "topic", "list", "-v", *SPIN)
    published, subscribed = text.split("Subscribed topics:")
    for t in T.all_topics(CFG.world.num_uavs):
        assert f" * {t.name} [{t.type_name}] 1 publisher\n" in published
        n = len([s for s in t.subscribers if s in RUNNING])
        if n:
            assert f" * {t.name} [{t.type_name}] {n} subscriber{'s' if n > 1 else ''}\n" \
                in subscribed
        else:
            assert f" * {t.name} [" not in subscribed


def test_topic_info_counts_and_qos(graph, capsys):
    for name in (T.STATE, T.CLOCK, T.MARKERS):
        t = T.topic(name)
        subs = [s for s in t.subscribers if s in RUNNING]
        assert cli(capsys, "topic", "info", name, *SPIN) == (
            f"Type: {t.type_name}\nPublisher count: 1\nSubscription count: {len(subs)}\n")
    text = cli(capsys, "topic", "info", T.STATE, "-v", *SPIN)
    head, pubs_part = text.split("Publisher count: 1\n\n", 1)
    assert head == f"Type: {T.topic(T.STATE).type_name}\n\n"
    pubs, subs = pubs_part.split("Subscription count: 2\n\n")
    assert pubs.count("Node name: ") == 1 and "Node name: simulator\n" in pubs
    assert "Endpoint type: PUBLISHER" in pubs
    assert [ln.split(": ")[1] for ln in subs.splitlines() if ln.startswith("Node name: ")] == \
        ["device_scheduler", "policy"]
    # Publishers keep a history for late joiners (transient_local); the nodes subscribe volatile.
    for block, durability in ((pubs, "TRANSIENT_LOCAL"), (subs, "VOLATILE")):
        assert block.count("  Reliability: RELIABLE\n") == block.count("Node name: ")
        assert block.count(f"  Durability: {durability}\n") == block.count("Node name: ")
        assert "Node namespace: /\n" in block and "Topic type hash: RIHS01_" in block


# ---------------------------------------------------------------------------------------------
# topic echo


def parse_table(text):
    body = text.split("rows:\n", 1)[1].split("\n---\n")[0]
    lines = [ln.split() for ln in body.splitlines() if ln.strip()]
    return lines[0], lines[1:]


_replay = {}


def headless_state_table(slot):
    """The state the headless environment (greedy, as the graph) is in at the start of ``slot``."""
    from wpmec_scheduler.algorithms import make_algorithm
    from wpmec_scheduler.alternation import decide_slot
    from wpmec_sim.env import WpmecEnv
    if not _replay or _replay["env"].state.slot > slot:
        policy, side = make_algorithm("greedy", CFG)
        env = WpmecEnv(CFG, 1, device_scheduler=side)
        env.reset(seed=CFG.world.seed)
        policy.reset(1, CFG.world.seed)
        _replay.update(env=env, policy=policy, side=side)
    env, policy, side = _replay["env"], _replay["policy"], _replay["side"]
    while env.state.slot < slot:
        d = decide_slot(env.state, policy, side, CFG)
        env.step(d.uav, d.devices)
    return state_to_msg(env.state, CFG).to_table()


def skip_if_deadlines_were_missed():
    """The graph equals the headless run only while every slot applied its own decisions."""
    (metrics,), _ = echo_messages(T.METRICS)
    misses = metrics.data[METRICS_LABELS.index("deadline_misses")]
    if misses:
        pytest.skip(f"{misses:.0f} deadline misses (machine overloaded): states diverge")


def test_echo_first_state_is_the_headless_state(graph):
    """What `wpmec topic echo --csv` printed (a process subscribed before the graph started) is,
    value for value, the state of the headless environment at that slot. It is slot 0 when the
    echo's reader matched before the simulator's 0.5 s settle ended; later on a loaded machine
    (discovery here takes up to 2 s)."""
    lines = graph.first_state_csv.splitlines()
    assert lines[0] == "stamp," + ",".join(f.name for f in STATE_FIELDS)
    rows = [ln.split(",") for ln in lines[1:]]
    slot = float(rows[0][0])
    assert slot.is_integer() and {r[0] for r in rows} == {rows[0][0]}  # one stamp: slot * T
    skip_if_deadlines_were_missed()
    expected = headless_state_table(int(slot))
    assert len(rows) == len(expected) == CFG.world.num_devices + CFG.world.num_uavs
    for row, exp in zip(rows, expected):
        for cell, name in zip(row[1:], expected.dtype.names):
            assert float(cell) == exp[name], (slot, name, cell, exp[name])  # repr round-trips


def test_echo_state_table_is_the_published_table(graph):
    (msg,), text = echo_messages(T.STATE)
    decoded = StateMsg.from_msg(msg, CFG.world.slot_length).to_table()  # the contract's codec
    cols, rows = parse_table(text)
    assert cols == [f.name for f in STATE_FIELDS]
    assert len(rows) == len(decoded)
    for row, exp in zip(rows, decoded):
        for cell, name in zip(row, cols):
            assert float(cell) == pytest.approx(float(exp[name]), rel=1e-9, abs=1e-300)
    head = yaml_doc(text.split("rows:")[0] + "\n---\n")
    assert head["width"] == len(decoded) and head["header"]["frame_id"] == "map"
    assert head["header"]["stamp"]["nanosec"] == 0  # slot * T, T = 1 s
    skip_if_deadlines_were_missed()
    expected = headless_state_table(msg.header.stamp.sec)
    got = I.cloud_rows(msg)
    for name in expected.dtype.names:
        np.testing.assert_array_equal(got[name], expected[name], err_msg=name)


def test_echo_other_types_as_yaml(graph):
    (m,), text = echo_messages(T.METRICS)
    doc = yaml_doc(text)
    [dim] = doc["layout"]["dim"]            # one dimension, labelled with every name
    assert dim["size"] == dim["stride"] == len(METRICS_LABELS)
    # like ros2 topic echo, the label is cut at 128 characters; --full-length shows it whole
    assert len(dim["label"]) == 128 + len("...") and dim["label"].endswith("...")
    _, text = echo_messages(T.METRICS, "--full-length")
    assert yaml_doc(text)["layout"]["dim"][0]["label"].split(",") == list(METRICS_LABELS)
    assert doc["data"] == list(m.data) and len(doc["data"]) == len(METRICS_LABELS)
    _, text = echo_messages(T.METRICS, "--field", "data[0]")
    assert float(text.split("\n")[0]).is_integer()  # the slot index
    _, text = echo_messages(T.CLOCK)
    clock = yaml_doc(text)["clock"]
    assert set(clock) == {"sec", "nanosec"} and clock["nanosec"] == 0
    _, text = echo_messages(T.MARKERS)
    markers = yaml_doc(text)["markers"]
    assert {mk["ns"] for mk in markers} <= {"devices", "uavs", "uav_labels", "aps", "laser"}
    assert all(mk["header"]["frame_id"] == "map" for mk in markers)
    _, text = echo_messages(T.MARKERS, "--no-arr")
    assert re.fullmatch(r"<sequence type: visualization_msgs/msg/Marker, length: \d+>",
                        yaml_doc(text)["markers"])
    _, text = echo_messages(T.uav_path_topic(0).name, "--field", "header")
    assert yaml_doc(text)["frame_id"] == "map"
    _, text = echo_messages(T.STATE, "--field", "header.stamp")
    assert yaml_doc(text)["nanosec"] == 0
    (msg,), text = echo_messages(T.STATE, "--no-arr")
    assert yaml_doc(text)["data"] == f"<sequence type: uint8, length: {len(msg.data)}>"


def test_echo_decision_tables(graph):
    (msg,), text = echo_messages(T.DEVICE_DECISION)
    cols, rows = parse_table(text)
    assert cols == [f.name for f in DEVICE_DECISION_FIELDS]
    assert len(rows) == CFG.world.num_devices
    assert [int(r[0]) for r in rows] == list(range(CFG.world.num_devices))
    assert len({r[cols.index("tau")] for r in rows}) == 1  # one tau per slot


# ---------------------------------------------------------------------------------------------
# topic hz | bw


def test_hz_is_the_slot_rate(graph):
    stats, text = call(I.topic_hz, "topic", "hz", T.STATE, "--duration", "3.5", *FAST)
    assert stats, text
    last = stats[-1]
    assert last["rate"] == pytest.approx(RATE, rel=0.1), text
    assert last["min"] <= 1 / RATE <= last["max"] and last["window"] >= 10
    assert last["std_dev"] < 0.5 / RATE
    for block in text.strip().split("average rate: ")[1:]:
        assert re.fullmatch(r"\d+\.\d{3}\n\tmin: \d+\.\d{3}s max: \d+\.\d{3}s std dev: "
                            r"\d+\.\d{5}s window: \d+\n?", block), block


def test_bw_is_rate_times_message_size(graph):
    from rclpy.serialization import serialize_message
    (msg,), _ = echo_messages(T.STATE)
    size = len(serialize_message(msg))  # every state of a run has the same size
    size += -size % 4  # what arrives is the CDR payload padded to 4 bytes (ros2 bw counts it)
    stats, text = call(I.topic_bw, "topic", "bw", T.STATE, "--duration", "3.5", *FAST)
    assert text.startswith(f"Subscribed to [{T.STATE}]\n")
    assert stats, text
    last = stats[-1]
    assert last["mean"] == last["min"] == last["max"] == size
    assert last["bytes_per_s"] == pytest.approx(RATE * size, rel=0.25)
    assert re.search(r"\d+\.\d\d KB/s from \d+ messages\n\tMessage size mean: \d+\.\d\d KB "
                     r"min: \d+\.\d\d KB max: \d+\.\d\d KB", text)


def test_node_list_from_a_fresh_process(graph):
    """The real command, discovering the graph from scratch (a new participant: up to 2.5 s on a
    loaded machine, hence a --spin-time above the default)."""
    out = subprocess.run([sys.executable, "-m", "wpmec_bringup.cli", "node", "list",
                          "--spin-time", "5"],
                         env=graph_environment(graph.domain_id), capture_output=True, text=True,
                         timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == sorted(f"/{n}" for n in RUNNING)


def test_unknown_names_fail_cleanly(graph, capsys):
    assert wpmec(["topic", "info", "/nope", *FAST]) == 1
    assert wpmec(["node", "info", "/nope", *FAST]) == 1
    assert wpmec(["topic", "echo", "/nope", "--once", "--timeout", "0.5", *FAST]) == 1
    err = capsys.readouterr().err
    assert "Unknown topic '/nope'" in err and "Unable to find node '/nope'" in err
