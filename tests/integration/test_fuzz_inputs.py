"""Fuzz of the running graph's inputs: hostile messages on every input topic while a run goes on.

Each hypothesis example is one graph run (greedy, M=10, U=2, 120 slots, as fast as the decisions
come). A hostile node publishes a drawn schedule of bad messages (tests/hostile_messages.py) on
/wpmec/state, /wpmec/decision/devices and /wpmec/decision/uavs, each when the run has finished
the slot it is scheduled after (followed on /wpmec/metrics): malformed ones (every lie the
decoder refuses), valid ones of earlier slots, exact copies of decisions the real senders
published earlier (duplicate rounds), valid ones of slots beyond the run. None of them names the
slot a node is on, so none may change anything. Then:

* no node crashes, every node exits 0 and the run completes every slot without a miss;
* every subscriber that decodes a topic counts every bad message sent on it, exactly, under the
  reason the kind implies (the contract's ``field:reason`` for malformed, ``stale_slot``,
  ``future_slot``), and nothing else;
* each (topic, reason) is logged exactly once per node;
* the per-slot results equal the headless run's, slot for slot: a clean run's.

Messages of the slot a node is on are indistinguishable from the real sender's;
``test_current_slot_messages_do_not_break_the_run`` sends those and requires only that the run
goes on.
"""
import ast
import json
import os
import time
from collections import Counter
from functools import lru_cache
from pathlib import Path

import numpy as np
import pytest
import rclpy
from hypothesis import HealthCheck, Phase, given, settings, strategies as st
from rclpy.executors import SingleThreadedExecutor
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import PointCloud2

from hostile_messages import INPUT_TOPICS, SUBSCRIBERS, decode, recipes, valid_message
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import ContractError, MetricsMsg
from wpmec_msgs_py.tables import stamp_to_slot
from wpmec_scheduler.algorithms import make_algorithm
from wpmec_bringup.graph import Graph, RunOptions
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS

from graph_helpers import wait_for

pytestmark = pytest.mark.ros

M, U, SLOTS = 10, 2, 120
LAST_SEND = 45            # every bad message goes out after a slot <= this one
CFG = make_config(overrides=[f"world.num_devices={M}", f"world.num_uavs={U}"])
TSLOT = CFG.world.slot_length
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}
NODES = ("simulator", "device_scheduler", "policy")
TRIED: Counter = Counter()   # (topic, kind) over every example, printed at the end


def _domain_is_quiet(domain: int, wait: float = 1.0) -> bool:
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("fuzz_probe", context=ctx)
    try:
        time.sleep(wait)
        return [n for n, _ in node.get_node_names_and_namespaces() if n != "fuzz_probe"] == []
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def quiet_domain(monkeypatch):
    """A ROS domain with nobody else on it (the exact counts would take in another run's
    messages: the machine is shared), from 150..229, away from the tests' 10..99."""
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    start = os.getpid() * 13
    for k in range(20):
        domain = 150 + (start + 7 * k) % 80
        if _domain_is_quiet(domain):
            monkeypatch.setenv("ROS_DOMAIN_ID", str(domain))
            return domain
    pytest.fail("no quiet ROS domain in 150..229")


@lru_cache(maxsize=1)
def headless():
    policy, side = make_algorithm("greedy", CFG)
    return run_headless(CFG, policy, side, SLOTS)[0]


def on_the_wire(msg):
    """The message as a subscriber gets it (serialised and back)."""
    return deserialize_message(serialize_message(msg), PointCloud2)


class Hostile:
    """A node on the run's domain that follows the slots, records the real decisions and sends
    the scheduled bad messages."""

    def __init__(self, domain):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("hostile", context=self.ctx)
        self.pubs = {name: self.node.create_publisher(PointCloud2, name, T.topic(name).qos)
                     for name in INPUT_TOPICS}
        self.done = -1                      # last slot whose metrics came
        self.real: dict[str, list] = {T.DEVICE_DECISION: [], T.UAV_DECISION: []}
        t = T.topic(T.METRICS)
        self.node.create_subscription(t.msg_class, t.name, self._on_metrics, t.qos)
        self.mine: set[bytes] = set()       # what this node sent (it hears itself too)
        for name in self.real:
            t = T.topic(name)
            self.node.create_subscription(t.msg_class, t.name,
                                          lambda m, n=name: self._on_real(n, m), t.qos)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def _on_real(self, topic, msg):
        if serialize_message(msg) in self.mine:
            return
        try:
            decode(topic, msg, TSLOT, M, U)
        except ContractError:
            return    # one of ours after all (a byte-different echo): not a real decision
        self.real[topic].append(msg)

    def _on_metrics(self, msg):
        self.done = max(self.done, MetricsMsg.from_msg(msg).slot)

    def spin_until(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            self.executor.spin_once(timeout_sec=0.01)
        return pred()

    def matched(self):
        # every subscriber that decodes (2 per topic) plus our own on the decisions
        return all(p.get_subscription_count() >= len(SUBSCRIBERS[n]) + (n in self.real)
                   for n, p in self.pubs.items())

    def let_the_run_start(self):
        """Subscribe to the state: the simulator waits for this subscriber before slot 0
        (extra_state_subscribers). Called once ``matched``: a 120-slot run at rate 0 takes about
        a second, and a first run once matched this node's publishers only at slot 79."""
        t = T.topic(T.STATE)
        self.node.create_subscription(t.msg_class, t.name, lambda _: None, t.subscriber_qos)

    def build(self, recipe, slot):
        if recipe.kind != "replay":
            return recipe.build(slot, TSLOT, M, U)
        target = max(0, slot - recipe.back)
        old = [(s, m) for m in self.real[recipe.topic]
               if (s := stamp_to_slot(m.header.stamp, TSLOT)) <= target]
        if not old:
            return valid_message(recipe.topic, 0, TSLOT, M, U, recipe.seed)
        last = max(s for s, _ in old)        # one of the rounds of the latest such slot
        rounds = [m for s, m in old if s == last]
        return rounds[recipe.seed % len(rounds)]

    def send(self, schedule, check=True):
        """Send each (after_slot, recipe) once the run has finished ``after_slot``; returns the
        (topic, kind, recipe label) sent, and the last finished slot at the last send.
        ``check``: assert the premise of the exact counts first."""
        sent = []
        for after, recipe in sorted(schedule, key=lambda x: x[0]):
            assert self.spin_until(lambda: self.done >= after, 30), (self.done, after)
            slot = self.done
            msg = on_the_wire(self.build(recipe, slot))
            # The premise of the exact counts: malformed never decodes; the rest decodes,
            # and names a slot that no node is on (all of them have finished ``slot``).
            if not check:
                pass
            elif recipe.kind == "malformed":
                with pytest.raises(ContractError):
                    decode(recipe.topic, msg, TSLOT, M, U)
            else:
                named = decode(recipe.topic, msg, TSLOT, M, U).slot
                assert named < slot if recipe.kind != "future" else named > SLOTS + 1, (
                    recipe, named, slot)
            self.mine.add(serialize_message(msg))
            self.pubs[recipe.topic].publish(msg)
            sent.append((recipe.topic, recipe.kind, recipe.label))
        return sent, self.done

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.ctx)


def run_fuzzed(run_dir: Path, domain: int, schedule, slots=SLOTS, check=True):
    """One graph run with ``schedule`` sent into it; returns (summary, sent, logs, drops)."""
    run_dir.mkdir(parents=True)
    opt = RunOptions(algorithm="greedy", slots=slots, rate=0.0, decision_timeout=2.0,
                     visualization=False, summary_path=str(run_dir / "summary.json"),
                     extra_state_subscribers=1)
    hostile = Hostile(domain)
    g = Graph(CFG, opt, run_dir, domain)
    try:
        g.start()
        assert hostile.spin_until(hostile.matched, 30), g.log_tail("simulator")
        assert hostile.done == -1, hostile.done    # the simulator waits for the next line
        hostile.let_the_run_start()
        hostile.spin_until(lambda: False, 0.3)      # the subscribers' side of the match
        sent, at_last = hostile.send(schedule, check)
        assert at_last < slots - 20, f"the run was nearly over ({at_last}) at the last send"
        assert hostile.spin_until(lambda: g.wait("simulator", 0) is not None, 90), \
            g.log_tail("simulator")
    finally:
        hostile.close()
        g.stop()
    codes = {n: g.procs[n].returncode for n in NODES}
    logs = {n: g.logs[n].read_text() for n in NODES}
    assert codes == dict.fromkeys(NODES, 0), (codes, {n: logs[n][-2000:] for n in NODES})
    doc = json.loads((run_dir / "summary.json").read_text())
    drops = {"simulator": doc["dropped_messages"]}
    for n in ("device_scheduler", "policy"):
        line = [ln for ln in logs[n].splitlines() if f"[{n}] dropped messages:" in ln][-1]
        total, _, summary = line.split("dropped messages:")[1].strip().partition(" ")
        drops[n] = ast.literal_eval(summary)
        assert int(total) == sum(sum(v.values()) for v in drops[n].values())
    return doc, sent, logs, drops


def expected_drops(sent):
    """What each subscriber must have counted: {node: {topic: Counter(reason -> n)}}, with the
    malformed ones under one 'malformed' key (their contract reasons vary)."""
    out = {n: {} for n in NODES}
    for topic, kind, _ in sent:
        reason = {"malformed": "malformed", "stale": "stale_slot", "replay": "stale_slot",
                  "future": "future_slot"}[kind]
        for node in SUBSCRIBERS[topic]:
            out[node].setdefault(topic, Counter())[reason] += 1
    return out


def as_counted(drops):
    """A node's drop summary folded like expected_drops (contract keys -> 'malformed')."""
    out = {}
    for topic, reasons in drops.items():
        c = Counter()
        for key, n in reasons.items():
            c[key if key in ("stale_slot", "future_slot") else "malformed"] += n
            assert ":" in key or key in ("stale_slot", "future_slot"), (topic, key)
        out[topic] = c
    return out


def check_logged_once(logs, drops):
    for node, summary in drops.items():
        lines = [ln for ln in logs[node].splitlines() if "dropped " in ln and " on /" in ln
                 and "further drops" in ln]
        keys = [(t, k) for t, reasons in summary.items() for k in reasons]
        assert len(lines) == len(keys), (node, lines, keys)
        for topic, key in keys:
            n = sum(1 for ln in lines if f" on {topic}: " in ln and f"for {key} on this" in ln)
            assert n == 1, (node, topic, key, n)


def _kind(kind, least, most):
    return st.lists(st.tuples(st.integers(2, LAST_SEND), recipes(kinds=(kind,))),
                    min_size=least, max_size=most)


#: every kind in every example: 26 to 90 bad messages per run
SCHEDULE = st.builds(lambda *parts: [x for p in parts for x in p], _kind("malformed", 12, 40),
                     _kind("stale", 5, 20), _kind("replay", 5, 15), _kind("future", 4, 15))
MUTATIONS_SENT: Counter = Counter()


@settings(max_examples=4, deadline=None, derandomize=True, phases=[Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow,
                                 HealthCheck.data_too_large])
@given(schedule=SCHEDULE)
def test_bad_messages_are_counted_logged_once_and_change_nothing(schedule, tmp_path,
                                                                quiet_domain):
    run_dir = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
    doc, sent, logs, drops = run_fuzzed(run_dir, quiet_domain, schedule)
    for topic, kind, label in sent:
        TRIED[(topic, kind)] += 1
        MUTATIONS_SENT[label] += 1
    TRIED["examples"] += 1
    for node in NODES:
        assert "Traceback" not in logs[node], logs[node][-3000:]
    # every bad message counted by every subscriber that decodes its topic, under its reason
    assert {n: as_counted(drops[n]) for n in NODES} == expected_drops(sent), (sent, drops)
    check_logged_once(logs, drops)
    # and the run is the clean run
    slots = doc["per_slot"]
    assert len(slots) == SLOTS and doc["summary"]["missed_total"] == 0
    for g, h in zip(slots, headless()):
        for k in g:
            if k not in GRAPH_ONLY:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])
    (tmp_path.parent / "fuzz_tried.json").write_text(json.dumps(
        {"tried": {f"{k[0]} {k[1]}" if isinstance(k, tuple) else k: v for k, v in TRIED.items()},
         "kinds": dict(MUTATIONS_SENT)}, indent=1))
    print("bad inputs tried so far:", dict(TRIED), dict(MUTATIONS_SENT))


@st.composite
def current_slot(draw):
    """A valid decision naming the slot after the one just finished (the one the nodes are on,
    or about to be), any round, final or not."""
    topic = draw(st.sampled_from([T.DEVICE_DECISION, T.UAV_DECISION]))
    return topic, draw(st.integers(0, 2**16)), draw(st.integers(1, 6)), draw(st.booleans())


@settings(max_examples=2, deadline=None, derandomize=True, phases=[Phase.generate],
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(schedule=st.lists(st.tuples(st.integers(2, LAST_SEND), current_slot()), min_size=10,
                         max_size=30))
def test_current_slot_messages_do_not_break_the_run(schedule, tmp_path, quiet_domain):
    """Indistinguishable from the real sender's, so they may change the slot they name; the run
    still completes every slot, no node crashes, and what is dropped is counted under a reason
    of the protocol (a stale or future slot, a wrong or duplicate round, after the final)."""
    class Current:
        kind = label = "current"

        def __init__(self, topic, seed, rnd, final):
            self.topic, self.seed, self.rnd, self.final = topic, seed, rnd, final

        def build(self, slot, T_, M_, U_):
            return valid_message(self.topic, slot + 1, T_, M_, U_, self.seed, self.rnd,
                                 self.final)
    recipes_ = [(after, Current(*c)) for after, c in schedule]
    run_dir = tmp_path / f"run{len(list(tmp_path.iterdir()))}"
    doc, sent, logs, drops = run_fuzzed(run_dir, quiet_domain, recipes_, check=False)
    TRIED[("current", "sent")] += len(sent)
    print(f"current-slot decisions sent: {Counter(t for t, _, _ in sent)}; dropped: {drops}")
    assert len(doc["per_slot"]) == SLOTS
    for node in NODES:
        assert "Traceback" not in logs[node]
    allowed = {"stale_slot", "future_slot", "wrong_round", "duplicate_round", "duplicate_final",
               "after_final"}
    for node, summary in drops.items():
        for topic, reasons in summary.items():
            assert set(reasons) <= allowed, (node, topic, reasons)
    assert sum(sum(r.values()) for d in drops.values() for r in d.values()) >= 1
    check_logged_once(logs, drops)


class _Touch:
    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (Path.touch, (Path(self.marker),))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_policy_node_refuses_a_model_whose_weights_carry_code(tmp_path, ros_domain):
    """The policy process given a model directory whose weights would run code: exit code 2,
    one line naming the file, no traceback, and the code did not run."""
    import subprocess
    import sys

    import torch
    from wpmec_scheduler.distral.agent import DistralAgent
    from wpmec_scheduler.distral.config import DistralConfig
    from wpmec_scheduler.distral.model_io import save_model
    from wpmec_sim.config import to_dict
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2}})
    hp = DistralConfig(hidden=8, layers=1)
    model = tmp_path / "evil-model"
    agent = DistralAgent(2, hp)
    save_model(model, agent, {"config": to_dict(cfg), "hyperparameters": to_dict(hp)})
    marker = tmp_path / "pwned"
    torch.save({**agent.state_dict(), "q.net.0.bias": _Touch(marker)}, model / "weights.pt")
    res = subprocess.run([sys.executable, "-m", "wpmec_scheduler.policy_node", "--ros-args",
                          "-p", f"policy.model_dir:={model}", "-p", "world.num_devices:=6",
                          "-p", "world.num_uavs:=2"], capture_output=True, text=True, timeout=90)
    text = res.stdout + res.stderr
    assert res.returncode == 2, text
    assert "invalid parameter" in text and "may carry code" in text and "weights.pt" in text
    assert "Traceback" not in text, text
    assert not marker.exists()
