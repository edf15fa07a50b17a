"""The graph on three "hosts": the simulator, the device scheduler and the policy each in its own
network namespace (scripts/netns.sh), joined by a Linux bridge, discovering each other over DDS
multicast. The run equals the headless one slot for slot, and the messages went over the bridge:
the byte counters of the bridge ports grow by at least the payload of the messages (all three in
one namespace, the same run moves ~12 kB over the simulator's port, under the 166 kB of states
asserted), and no node maps a Fast DDS shared-memory segment. Fast DDS is limited to UDPv4
(FASTDDS_BUILTIN_TRANSPORTS, Fast DDS >= 2.12; 2.14.5 here) because /dev/shm is common to every
namespace of one kernel: with its default transports each node opens SHM segments there (seen),
and only the host id Fast DDS 2.14 hashes from the host name and the IPv4 addresses, which
differ between the namespaces, keeps the data on UDP; a version that identified the host
otherwise would bypass the bridge.

Skipped, with the reason, where namespaces cannot be made (not root, no iproute2, no
CAP_SYS_ADMIN in a container ...). The namespaces are always removed, also when the test fails.
"""
import itertools
import json
import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.schema import DEVICE_DECISION_DTYPE, STATE_DTYPE, UAV_DECISION_DTYPE
from wpmec_bringup.graph import NODES
from wpmec_sim.config import make_config

from graph_helpers import assert_matches_headless, graph_summary, wait_for

pytestmark = pytest.mark.ros

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "netns.sh"
HOST_OF = {"simulator": "sim", "device_scheduler": "dev", "policy": "pol"}  # node -> netns.sh host
_counter = itertools.count()


class Hosts:
    """The namespaces of one `netns.sh up`: ``ns[node]``, and the bridge ports' byte counters."""

    def __init__(self, prefix):
        self.prefix = prefix
        self.ns = {node: f"{prefix}-{h}" for node, h in HOST_OF.items()}
        self.bridge_ns = f"{prefix}-br"

    def port_bytes(self) -> dict[str, tuple[int, int]]:
        """node -> (bytes the node sent into the bridge, bytes the bridge sent to the node)."""
        out = subprocess.run(["ip", "-n", self.bridge_ns, "-s", "-j", "link", "show"],
                             check=True, capture_output=True, text=True).stdout
        links = {link["ifname"]: link["stats64"] for link in json.loads(out)}
        return {node: (links[f"p-{h}"]["rx"]["bytes"], links[f"p-{h}"]["tx"]["bytes"])
                for node, h in HOST_OF.items()}

    def set_ports(self, state: str) -> None:
        for h in HOST_OF.values():
            subprocess.run(["ip", "-n", self.bridge_ns, "link", "set", f"p-{h}", state], check=True)


def netns(prefix, *args):
    return subprocess.run(["bash", str(SCRIPT), "--prefix", prefix, *args],
                          capture_output=True, text=True, timeout=60)


@pytest.fixture
def hosts():
    if os.geteuid() != 0:
        pytest.skip("network namespaces need root (CAP_SYS_ADMIN, CAP_NET_ADMIN); not root here")
    if shutil.which("ip") is None:
        pytest.skip("no 'ip' (iproute2) on PATH: cannot create network namespaces")
    prefix = f"wpmt{os.getpid()}-{next(_counter)}"  # unique per test process and test
    subnet = f"10.231.{os.getpid() % 250}"
    try:
        up = netns(prefix, "--subnet", subnet, "up")
        if up.returncode != 0:
            pytest.skip(f"cannot create network namespaces here: {(up.stderr or up.stdout).strip()}")
        yield Hosts(prefix)
    finally:
        down = netns(prefix, "down")
        assert down.returncode == 0, down.stderr
        left = [n for n in os.listdir("/run/netns") if n.startswith(prefix + "-")] \
            if os.path.isdir("/run/netns") else []
        assert not left, f"netns.sh down left {left}"


def netns_run(start_graph, hosts, cfg, sim_ros_args=(), **options):
    """start_graph with each node on its host; ``sim_ros_args`` are appended to the simulator's
    command line (after its --params-file), through a shell."""
    wrappers = {node: ["ip", "netns", "exec", ns] for node, ns in hosts.ns.items()}
    if sim_ros_args:
        wrappers["simulator"] += ["sh", "-c", 'exec "$@" ' + " ".join(sim_ros_args), "sh"]
    return start_graph(
        cfg, visualization=False, wrappers=wrappers,
        node_env={node: {"ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
                         "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"} for node in hosts.ns},
        **options)


def test_one_host_per_node_of_the_graph():
    """netns.sh makes one namespace per node of graph.NODES (no root needed to list them)."""
    assert set(HOST_OF) == {s.name for s in NODES}
    names = netns("x", "names")
    assert names.returncode == 0, names.stderr
    assert names.stdout.split() == [f"x-{h}" for h in HOST_OF.values()]


def test_graph_on_three_hosts_matches_headless_over_the_bridge(hosts, start_graph, tmp_path):
    # hosts first: set up before the graph, so torn down (netns.sh down) after it has stopped
    slots, algorithm = 150, "greedy"
    cfg = make_config(overrides=["world.num_devices=20", "world.seed=3"])
    before = hosts.port_bytes()
    t0 = time.monotonic()
    graph = netns_run(start_graph, hosts, cfg, algorithm=algorithm, slots=slots)
    # every node really runs in its own network namespace, none in this one (once `ip netns
    # exec` has entered it and exec'd the node)
    own = os.readlink("/proc/self/ns/net")
    spaces = {}

    def apart():
        spaces.update({n: os.readlink(f"/proc/{p.pid}/ns/net") for n, p in graph.procs.items()})
        return len(set(spaces.values())) == 3 and own not in spaces.values()
    assert wait_for(apart, 10), spaces
    doc = graph_summary(graph, tmp_path / "summary.json", timeout=90)
    elapsed = time.monotonic() - t0
    after = hosts.port_bytes()
    sent = {n: after[n][0] - before[n][0] for n in after}
    received = {n: after[n][1] - before[n][1] for n in after}
    print(f"\nnetns run: {slots} slots in {elapsed:.1f} s; bytes into the bridge {sent}, "
          f"out of it {received}")

    assert doc["summary"]["missed_total"] == 0
    assert_matches_headless(doc, cfg, algorithm, slots)

    # No shared-memory transport: the deciders (still running) map no Fast DDS segment.
    for node in ("device_scheduler", "policy"):
        maps = Path(f"/proc/{graph.procs[node].pid}/maps").read_text()
        assert "/dev/shm/fastrtps_" not in maps, f"{node} uses Fast DDS shared memory"
    # The payload bytes alone (PointCloud2 data, no headers) that had to cross: the states the
    # simulator published and at least one device and one UAV decision per slot.
    M, U = cfg.world.num_devices, cfg.world.num_uavs
    states = doc["published"][T.STATE]
    assert states >= slots
    assert sent["simulator"] >= states * (M + U) * STATE_DTYPE.itemsize, sent
    assert sent["device_scheduler"] >= slots * M * DEVICE_DECISION_DTYPE.itemsize, sent
    assert sent["policy"] >= slots * U * UAV_DECISION_DTYPE.itemsize, sent
    # each state reached both deciders through their ports
    for node in ("device_scheduler", "policy"):
        assert received[node] >= states * (M + U) * STATE_DTYPE.itemsize, received


def test_with_the_bridge_ports_down_the_hosts_find_nobody(hosts, start_graph, tmp_path):
    """The counterfactual: the bridge is the only way between the namespaces (no shared memory,
    no loopback), so with its ports down the simulator sees no decider, waits out its startup
    timeout and falls back in every slot."""
    hosts.set_ports("down")
    before = hosts.port_bytes()
    slots = 3
    graph = netns_run(start_graph, hosts, make_config(overrides=["world.num_devices=5"]),
                      sim_ros_args=["-p", "sim.startup_timeout:=3.0"],  # not 30 s
                      algorithm="greedy", slots=slots, decision_timeout=0.2)
    doc = graph_summary(graph, tmp_path / "summary.json", timeout=60)
    assert doc["summary"]["missed_total"] == slots
    assert "starting with 0 of 2 expected state subscribers" in graph.log_tail("simulator", 200)
    assert hosts.port_bytes() == before  # nothing crossed
