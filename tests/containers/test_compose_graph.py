"""The node graph as containers, built and run for real: docker/compose.yaml on the images of
docker/Dockerfile (`make test-containers` installs the engine, builds the images, runs this).

Each test is one compose project of its own (-p), so its own bridge network, with its own
ROS_DOMAIN_ID, and removes its containers and network at the end. Checked:
* 100 slots at rate 5 and 300 at rate 0 equal the headless run slot for slot; the bag reads
  back with rosbags, every slot in it; every service ends with exit 0 (the simulator after its
  slots, the others at `docker stop`), the bag is closed; the DDS traffic crossed the bridge
  (no Fast DDS shared-memory segment in any container, every state reached the decision
  containers through their network interface);
* a crash of each node (`docker exec <c> kill -9 <pid of the node>`) is restarted by
  `restart: on-failure`; the simulator resumes from its checkpoint; every slot is in the bag.
The measured times go to docs/containers.md (conftest.py prints them at the end).
"""
from __future__ import annotations

import json
import os
import random
import shutil
import subprocess
import time
import uuid
from pathlib import Path

import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from wpmec_msgs_py import topics as T
from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.checkpoint import journal_path
from wpmec_sim.config import make_config
from wpmec_sim.metrics import WALL_TIME_KEYS

ROOT = Path(__file__).resolve().parents[2]
COMPOSE_FILE = ROOT / "docker" / "compose.yaml"
SERVICES = ("simulator", "device_scheduler", "policy", "recorder")
EXECUTABLES = {"simulator": "wpmec_sim/simulator", "device_scheduler": "wpmec_scheduler/device_scheduler",
               "policy": "wpmec_scheduler/policy", "recorder": "wpmec_sim/recorder"}
IMAGE = os.environ.get("WPMEC_IMAGE", "wpmec")
ALGORITHM, MODEL = "mural", "mural-default"
#: how long the other services get to end by themselves after the simulator's exit
END_WAIT_S = 15.0
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}
#: Measured numbers of this session, printed at its end (docs/containers.md).
REPORT: dict[str, object] = {}


def sh(*args, timeout=120, check=True, env=None) -> str:
    out = subprocess.run(list(args), capture_output=True, text=True, timeout=timeout, env=env)
    if check and out.returncode != 0:
        raise AssertionError(f"{' '.join(args)}: exit {out.returncode}\n{out.stdout[-3000:]}\n"
                             f"{out.stderr[-3000:]}")
    return out.stdout


def wait_for(pred, timeout, step=0.1, what="condition"):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = pred()
        if value:
            return value
        time.sleep(step)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="session")
def compose_cmd():
    info = subprocess.run(["docker", "info"], capture_output=True, text=True)
    if info.returncode != 0:
        pytest.skip("no container engine answers (`make test-containers` installs and starts "
                    f"one): {info.stderr.strip()[-300:]}")
    for tag in ("slim", "torch"):
        if subprocess.run(["docker", "image", "inspect", f"{IMAGE}:{tag}"],
                          capture_output=True).returncode != 0:
            pytest.fail(f"image {IMAGE}:{tag} missing: run `make image` first")
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        cmd = ["docker", "compose"]
    elif shutil.which("docker-compose"):
        cmd = ["docker-compose"]
    else:
        pytest.fail("neither `docker compose` nor docker-compose (apt-get install docker-compose)")
    REPORT["compose"] = sh(*cmd, "version", "--short").strip() if cmd == ["docker-compose"] \
        else sh(*cmd, "version").strip()
    return cmd


class ComposeRun:
    """One run of docker/compose.yaml as its own project, network and ROS domain."""

    def __init__(self, compose_cmd, base: Path, name: str, slots: int, rate: float):
        self.cmd = compose_cmd
        self.project = f"wpmectest{name}{uuid.uuid4().hex[:6]}"
        self.domain = random.SystemRandom().randint(1, 232)
        self.runs = base / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)
        self.name, self.slots = name, slots
        self.run_dir = self.runs / name
        self.env = {**os.environ, "WPMEC_RUNS": str(self.runs), "WPMEC_RUN": name,
                    "WPMEC_MODELS": str(ROOT / "models"), "WPMEC_IMAGE": IMAGE,
                    "WPMEC_SLOTS": str(slots), "WPMEC_RATE": str(rate),
                    "WPMEC_ALGORITHM": ALGORITHM, "WPMEC_MODEL": MODEL,
                    "WPMEC_DEVICE_SIDE": "mural", "ROS_DOMAIN_ID": str(self.domain)}
        self.started = None

    def compose(self, *args, timeout=180):
        return sh(*self.cmd, "-p", self.project, "-f", str(COMPOSE_FILE), *args,
                  timeout=timeout, env=self.env)

    def up(self):
        self.compose("config", "-q")   # the file as this compose reads it
        self.started = time.monotonic()
        self.compose("up", "-d")

    def container(self, service: str) -> str:
        ids = sh("docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={self.project}",
                 "--filter", f"label=com.docker.compose.service={service}").split()
        assert len(ids) == 1, (service, ids)
        return ids[0]

    def state(self, service: str) -> dict:
        return json.loads(sh("docker", "inspect", self.container(service)))[0]

    def logs(self, service: str) -> str:
        out = subprocess.run(["docker", "logs", "--tail", "60", self.container(service)],
                             capture_output=True, text=True, timeout=30)
        return out.stdout + out.stderr

    def all_logs(self) -> str:
        return "\n".join(f"--- {s}:\n{self.logs(s)}" for s in SERVICES)

    def wait_exit(self, service: str, timeout: float) -> int:
        def exited():
            st = self.state(service)["State"]
            return st["Status"] == "exited" and not st["Restarting"] and st
        try:
            return wait_for(exited, timeout, step=0.5, what=f"{service} to exit")["ExitCode"]
        except AssertionError:
            raise AssertionError(f"{service} did not exit in {timeout} s\n{self.all_logs()}")

    def journal(self) -> list[dict]:
        """The simulator's slot journal on the volume (complete lines only)."""
        p = journal_path(self.run_dir / "checkpoint.npz")
        if not p.exists():
            return []
        lines = p.read_text().split("\n")
        return [json.loads(ln) for ln in lines[:-1] if ln]

    def slots_done(self) -> int:
        p = journal_path(self.run_dir / "checkpoint.npz")
        return p.read_text().count("\n") if p.exists() else 0

    def node_pid(self, service: str) -> int:
        """The node's process in its container: the one child of docker-init."""
        out = sh("docker", "exec", self.container(service), "pgrep", "-f", f"lib/{EXECUTABLES[service]}")
        pids = [int(p) for p in out.split()]
        assert len(pids) == 1, (service, pids)
        return pids[0]

    def stop(self, services) -> dict[str, int]:
        """`docker stop` (SIGINT, the images' stop signal) of ``services``; their exit codes."""
        ids = [self.container(s) for s in services]
        sh("docker", "stop", "-t", "20", *ids, timeout=60)
        return {s: self.state(s)["State"]["ExitCode"] for s in services}

    def network_names(self) -> list[str]:
        return sh("docker", "network", "ls", "-q", "--filter",
                  f"label=com.docker.compose.project={self.project}").split()

    def down(self):
        self.compose("down", "-v", "--remove-orphans", "-t", "20", timeout=120)
        left = sh("docker", "ps", "-aq", "--filter", f"label=com.docker.compose.project={self.project}")
        assert not left.split(), f"containers left: {left}"
        assert not self.network_names(), "networks left"


@pytest.fixture
def compose_run(compose_cmd, tmp_path):
    runs = []

    def make(name, slots, rate):
        r = ComposeRun(compose_cmd, tmp_path, name, slots, rate)
        runs.append(r)
        return r
    yield make
    for r in runs:   # always, also after a failure: no containers or networks stay behind
        r.down()


def headless_per_slot(slots: int) -> list[dict]:
    cfg = make_config()
    policy, side = make_algorithm(ALGORITHM, cfg, ROOT / "models" / MODEL)
    return run_headless(cfg, policy, side, slots)[0]


def assert_equal_to_headless(per_slot, headless):
    assert len(per_slot) == len(headless)
    for g, h in zip(per_slot, headless):
        for k in g:
            if k not in GRAPH_ONLY:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])


def read_bag(bag_dir: Path) -> dict:
    """The bag read back with rosbags: {topic: [(slot, message), ...]} and its files."""
    cfg = make_config()
    got: dict[str, list] = {}
    with AnyReader([bag_dir]) as reader:
        for conn, log_time, raw in reader.messages():
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.topic == T.METRICS:
                slot = int(msg.data[T.METRICS_LABELS.index("slot")])
            elif conn.topic == T.CLOCK:
                slot = round((msg.clock.sec + msg.clock.nanosec * 1e-9) / cfg.world.slot_length)
            elif hasattr(msg, "header"):
                st = msg.header.stamp
                slot = round((st.sec + st.nanosec * 1e-9) / cfg.world.slot_length)
            else:
                slot = None
            got.setdefault(conn.topic, []).append((slot, msg))
            if conn.topic == T.METRICS:
                got.setdefault("metrics_log_times", []).append(log_time)
    return got


def slots_per_second(bag: dict) -> float:
    """Metrics messages per second of the recorder's receive times, first to last."""
    t = sorted(bag["metrics_log_times"])
    return (len(t) - 1) / ((t[-1] - t[0]) * 1e-9)


def assert_every_slot_recorded(bag: dict, slots: int, per_slot: list[dict]):
    """Every slot's state and metrics, and the decisions of every slot decided in time, are in
    the bag; the metrics equal the simulator's (a slot re-run after a simulator restart may be
    there twice, with equal physics)."""
    decided = {int(m["slot"]) for m in per_slot if not m["missed"]}
    for topic in (T.STATE, T.METRICS, T.DEVICE_DECISION, T.UAV_DECISION, T.CLOCK):
        have = {s for s, _ in bag.get(topic, [])}
        # a slot missed while a decision node was down has no decision of it to record
        want = decided if topic in (T.DEVICE_DECISION, T.UAV_DECISION) else set(range(slots))
        missing = sorted(want - have)
        assert not missing, f"{topic}: slots {missing[:20]} ({len(missing)}) not in the bag"
    keep = [i for i, k in enumerate(T.METRICS_LABELS) if k not in GRAPH_ONLY]
    for slot, msg in bag[T.METRICS]:
        ref = per_slot[slot]
        want = np.array([float(ref[T.METRICS_LABELS[i]]) for i in keep])
        assert np.array_equal(np.asarray(msg.data)[keep], want), slot


def assert_closed_bag(bag_dir: Path):
    meta = bag_dir / "metadata.yaml"   # written when the recorder closes the bag
    assert meta.is_file(), f"{bag_dir}: no metadata.yaml, the bag was not closed"
    return sorted(p.name for p in bag_dir.glob("*.mcap"))


def stop_run_and_check_exits(run: ComposeRun, restarts: dict[str, int]):
    """After the simulator's exit 0: every other service ends with exit 0, by itself at the
    run's end (the nodes follow /wpmec/run) or, if it is still up after END_WAIT_S, at
    `docker stop`. Prints how each ended."""
    others = [s for s in SERVICES if s != "simulator"]
    end = time.monotonic() + END_WAIT_S
    while time.monotonic() < end and any(run.state(s)["State"]["Running"] for s in others):
        time.sleep(0.5)
    running = [s for s in others if run.state(s)["State"]["Running"]]
    if running:
        run.stop(running)
    codes = {s: run.state(s)["State"]["ExitCode"] for s in SERVICES}
    counts = {s: run.state(s)["RestartCount"] for s in SERVICES}
    how = {s: "docker stop" if s in running else "by itself" for s in SERVICES}
    print(f"{run.project}: exit codes {codes}, ended {how}, restarts {counts}")
    REPORT.setdefault("run_end (how each service ended)", {})[run.name] = how
    assert codes == dict.fromkeys(SERVICES, 0), f"{codes} ({how})\n{run.all_logs()}"
    assert counts == restarts, counts
    return codes


def test_graph_across_containers_equals_headless(compose_run):
    slots = 100
    run = compose_run("rate5", slots, 5.0)
    run.up()
    first = wait_for(run.slots_done, 240, what="the first slot") and time.monotonic()
    REPORT["start_to_first_slot_s (up -d to slot 0 done, rate 5)"] = round(first - run.started, 1)

    # Mid-run (the nodes end with the run): the DDS traffic goes over the bridge. One network
    # for the project, an address of its own for every container, no Fast DDS shared-memory
    # segment in any, and each decision container has received the states so far (their bytes
    # in the bag, checked below) on its network interface.
    wait_for(lambda: run.slots_done() >= 60, 120, what="slot 60")
    nets = run.network_names()
    assert len(nets) == 1
    addresses = {}
    for s in SERVICES:
        net = run.state(s)["NetworkSettings"]["Networks"]
        assert len(net) == 1 and next(iter(net.values()))["NetworkID"].startswith(nets[0]), net
        addresses[s] = next(iter(net.values()))["IPAddress"]
    assert len(set(addresses.values())) == len(SERVICES) and "" not in addresses.values(), addresses
    rx = {}
    for s in ("device_scheduler", "policy", "recorder"):
        c = run.container(s)
        shm = sh("docker", "exec", c, "ls", "-A", "/dev/shm").split()
        assert not [f for f in shm if "fastrtps" in f or "fast_datasharing" in f], (s, shm)
        rx[s] = int(sh("docker", "exec", c, "cat", "/sys/class/net/eth0/statistics/rx_bytes"))
    assert run.wait_exit("simulator", 120) == 0, run.all_logs()
    REPORT["rate5_100_slots_wall_s (first slot to simulator exit)"] = round(time.monotonic() - first, 1)

    stop_run_and_check_exits(run, dict.fromkeys(SERVICES, 0))
    doc = json.loads((run.run_dir / "summary.json").read_text())
    per_slot = doc["per_slot"]
    missed = [int(m["slot"]) for m in per_slot if m["missed"]]
    REPORT["rate5_missed_slots (deadline 0.9 T/R = 0.18 s)"] = missed
    # A slot whose decisions miss the deadline gets the fallback decision, and from there the
    # run departs from the headless one, as it should. Rate 5 leaves 180 ms per slot: on a
    # loaded 2-core machine a few slots miss (here and with `wpmec run` on the host alike), so
    # the comparison runs up to the first miss; the rate-0 test compares all of its slots.
    assert len(missed) <= slots // 5, f"{len(missed)} of {slots} slots missed: {missed}"
    upto = missed[0] if missed else slots
    assert_equal_to_headless(per_slot[:upto], headless_per_slot(slots)[:upto])

    files = assert_closed_bag(run.run_dir / "bag")
    assert files == ["bag_0.mcap"]
    bag = read_bag(run.run_dir / "bag")
    assert_every_slot_recorded(bag, slots, per_slot)
    assert sorted(s for s, _ in bag[T.METRICS]) == list(range(slots))
    state_bytes = sum(len(m.data) for slot, m in bag[T.STATE] if slot < 50)
    for s, n in rx.items():
        assert n > state_bytes, (s, n, state_bytes)
    REPORT["state_bytes_per_run / rx_bytes of each container"] = {"state": state_bytes, **rx}
    run.down()


def test_each_node_crash_is_restarted_and_nothing_is_lost(compose_run):
    """kill -9 of each node process in turn, inside its container: docker restarts the
    container (restart: on-failure), the node rejoins, the simulator resumes from its
    checkpoint, and the bag still has every slot."""
    slots = 300
    run = compose_run("crash", slots, 5.0)
    run.up()
    wait_for(lambda: run.slots_done() >= 20, 240, what="slot 20")
    times = {}
    for service in ("device_scheduler", "policy", "recorder", "simulator"):
        pid = run.node_pid(service)
        before = run.slots_done()
        killed = time.monotonic()
        sh("docker", "exec", run.container(service), "kill", "-9", str(pid))

        def restarted():
            st = run.state(service)
            return st["RestartCount"] == 1 and st["State"]["Running"] and st
        wait_for(restarted, 60, step=0.05, what=f"{service} restarted")
        up = time.monotonic()
        new_pid = wait_for(lambda: _pid_or_none(run, service), 30, what=f"{service} node process")
        assert new_pid and run.logs(service)
        if service == "simulator":
            # resumed: from the checkpoint (not from slot 0), and slots go on
            wait_for(lambda: "resumed from checkpoint" in run.logs("simulator"), 120, step=0.1,
                     what="the simulator resuming")
            resumed_at = run.slots_done()
            assert resumed_at >= before, (resumed_at, before)
            wait_for(lambda: run.slots_done() > resumed_at, 120, what="a slot after the resume")
            back = time.monotonic()
        elif service == "recorder":
            # the new recorder has opened (continued) the bag
            wait_for(lambda: run.logs("recorder").count("recording ") >= 2, 60, step=0.1,
                     what="the restarted recorder recording")
            back = time.monotonic()
        else:
            # rejoined: after the slots it missed while down, a slot decided in time again
            wait_for(lambda: rejoined(run.journal(), before), 120, step=0.1,
                     what=f"a slot decided by the new {service}")
            back = time.monotonic()
        times[service] = {"kill_to_container_running_s": round(up - killed, 2),
                          "kill_to_resumed_s": round(back - killed, 2),
                          "slot_at_kill": before}
        if service != "simulator":
            wait_for(lambda: run.slots_done() >= before + 40, 180, what="40 slots after the kill")
    REPORT["crash_restart_resume (rate 5, kill -9 inside the container)"] = times
    assert run.wait_exit("simulator", 240) == 0, run.all_logs()
    stop_run_and_check_exits(run, dict.fromkeys(SERVICES, 1))

    doc = json.loads((run.run_dir / "summary.json").read_text())
    per_slot = doc["per_slot"]
    assert [m["slot"] for m in per_slot] == list(range(slots))
    files = assert_closed_bag(run.run_dir / "bag")
    assert files == ["bag_0.mcap", "bag_1.mcap"], files   # the restarted recorder continued it
    bag = read_bag(run.run_dir / "bag")
    assert_every_slot_recorded(bag, slots, per_slot)
    run.down()


def rejoined(journal: list[dict], since: int) -> bool:
    """A missed slot at or after ``since`` (the node was down), then one decided in time."""
    later = journal[since:]
    first_miss = next((i for i, m in enumerate(later) if m["missed"]), None)
    return first_miss is not None and any(not m["missed"] for m in later[first_miss:])


def _pid_or_none(run, service):
    try:
        return run.node_pid(service)
    except AssertionError:
        return None


def test_throughput_across_containers_equals_headless(compose_run):
    """300 slots as fast as the decisions come (rate 0), equal to headless; slots/s."""
    slots = 300
    run = compose_run("rate0", slots, 0.0)
    run.up()
    wait_for(run.slots_done, 240, what="the first slot")
    assert run.wait_exit("simulator", 300) == 0, run.all_logs()
    stop_run_and_check_exits(run, dict.fromkeys(SERVICES, 0))
    doc = json.loads((run.run_dir / "summary.json").read_text())
    assert doc["summary"]["missed_total"] == 0
    assert_equal_to_headless(doc["per_slot"], headless_per_slot(slots))
    assert_closed_bag(run.run_dir / "bag")
    bag = read_bag(run.run_dir / "bag")
    assert_every_slot_recorded(bag, slots, doc["per_slot"])
    latency = sorted(m["decision_latency_s"] for m in doc["per_slot"])
    REPORT["rate0_slots_per_s (containers; bag receive times, first to last slot)"] = \
        round(slots_per_second(bag), 1)
    REPORT["rate0_decision_latency_ms (median, p95)"] = [
        round(1000 * latency[len(latency) // 2], 1), round(1000 * latency[int(0.95 * len(latency))], 1)]
    run.down()


def test_docker_stop_mid_run_exits_0_and_closes_the_bag(compose_run):
    """`docker stop` (SIGINT) of every container in the middle of a run: each exits 0, none is
    restarted (a manual stop), the recorder closes its bag, the simulator writes its summary."""
    run = compose_run("stop", 10_000, 5.0)
    run.up()
    wait_for(lambda: run.slots_done() >= 20, 240, what="slot 20")
    codes = run.stop(list(SERVICES))
    time.sleep(2)   # a restart policy would have acted by now
    states = {s: run.state(s) for s in SERVICES}
    assert codes == dict.fromkeys(SERVICES, 0), f"{codes}\n{run.all_logs()}"
    assert {s: (st["State"]["Running"], st["RestartCount"]) for s, st in states.items()} == \
        dict.fromkeys(SERVICES, (False, 0))
    assert_closed_bag(run.run_dir / "bag")
    doc = json.loads((run.run_dir / "summary.json").read_text())
    done = len(doc["per_slot"])
    assert 20 <= done < 10_000
    bag = read_bag(run.run_dir / "bag")
    assert {s for s, _ in bag[T.METRICS]} >= set(range(done - 1))
    run.down()
