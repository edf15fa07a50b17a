"""Slots per second through the node graph vs a bare rclpy relay with the same hops.

    .venv/bin/python tests/benchmarks/bench_graph.py [--slots 1000] [--sizes 40x4 100x8]
        [--executors events single] [--domain 60]

For each (M, U) and each node executor named (``WPMEC_EXECUTOR``, ``node_main.make_executor``:
rclpy's EventsExecutor, the default, or its Python SingleThreadedExecutor) it runs the real
graph (simulator, device_scheduler, policy; the default algorithm, MURAL; rate 0; no
recording) and
reports slots/s after start-up, the mean decision latency and each node's peak RSS (VmHWM). In
the same run it measures a bare relay of three rclpy processes passing a message of the state's
size around the same hop sequence as one slot of the graph (state -> devices r1 -> uavs r1 ->
devices r2 -> uavs r2): the bound that rclpy itself sets on this machine. And, in this process,
the same algorithm and scenario headless (``rollout.run_headless``: the same slot core, no
messages): the bound that the slot's own computation sets. A graph can be no faster than either;
``relay + headless`` is the rate of a graph whose messages cost what the bare relay's do and
whose nodes compute what the headless loop computes, one after the other, and the last column
is the graph's rate against it.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from wpmec_bringup.graph import Graph, RunOptions
from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import make_config
from wpmec_sim.node_main import EXECUTOR_ENV, EXECUTORS

HOPS = 5  # greedy converges at round 2: state, devices r1, uavs r1, devices r2, uavs r2


def rss_peak_mb(pid: int) -> float:
    """VmHWM of a process; nan once it has exited (a zombie's status has no VmHWM)."""
    try:
        lines = Path(f"/proc/{pid}/status").read_text().splitlines()
    except OSError:
        return float("nan")
    for line in lines:
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def scenario(m: int, u: int):
    return make_config(overrides=[f"world.num_devices={m}", f"world.num_uavs={u}"])


def run_headless_rate(m: int, u: int, slots: int, algorithm: str) -> float:
    """Slots/s of the headless loop (decision and physics), after its first tenth."""
    cfg = scenario(m, u)
    policy, device_scheduler = make_algorithm(algorithm, cfg)
    stamps: list[float] = []
    run_headless(cfg, policy, device_scheduler, slots,
                 on_slot=lambda t, _: stamps.append(time.perf_counter()))
    steady = stamps[len(stamps) // 10:]
    return (len(steady) - 1) / (steady[-1] - steady[0])


def run_graph(m: int, u: int, slots: int, domain: int, executor: str = "",
              algorithm: str = "mural") -> dict:
    cfg = scenario(m, u)
    with tempfile.TemporaryDirectory() as d:
        opt = RunOptions(algorithm=algorithm, slots=slots, summary_path=f"{d}/summary.json",
                         visualization=False)
        env = {name: {EXECUTOR_ENV: executor} for name in ("simulator", "device_scheduler",
                                                            "policy")} if executor else None
        with Graph(cfg, opt, Path(d), domain, node_env=env) as g:
            g.start()
            peaks = {}
            while g.procs["simulator"].poll() is None:
                for n, p in g.procs.items():
                    if p.poll() is None:   # keep the last read taken while it ran
                        peak = rss_peak_mb(p.pid)
                        if not math.isnan(peak):
                            peaks[n] = peak
                time.sleep(0.1)
        doc = json.loads(Path(f"{d}/summary.json").read_text())
    lat = [s["decision_latency_s"] for s in doc["per_slot"]]
    # Slot rate from the simulator's own latencies (start-up excluded): slot time ~ latency.
    steady = lat[len(lat) // 10:]
    return {"slots_per_s": len(steady) / sum(steady), "latency_ms": 1e3 * sum(steady) / len(steady),
            "misses": doc["summary"].get("missed_total", 0), "peak_rss_mb": peaks}


RELAY = r'''
import os, sys, time
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from std_msgs.msg import UInt8MultiArray
role, n, size = sys.argv[1], int(sys.argv[2]), int(sys.argv[3])
rclpy.init()
node = rclpy.create_node("relay_" + role)
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
pub = {r: node.create_publisher(UInt8MultiArray, f"hop{r}", qos) for r in range(5)}
# hop k is published by: sim 0, sched 1 and 3, policy 2 and 4 (sim receives 4)
mine = {"sim": [4], "sched": [0, 2], "policy": [1, 3]}[role]
msg = UInt8MultiArray(); msg.data = bytes(size)
count = [0]; t = [0.0, 0.0]
def on(k):
    def cb(_):
        if role == "sim":
            count[0] += 1
            if count[0] == 50: t[0] = time.perf_counter()
            if count[0] == n: t[1] = time.perf_counter(); raise SystemExit
            pub[0].publish(msg)
        else:
            pub[k + 1].publish(msg)
    return cb
for k in mine:
    node.create_subscription(UInt8MultiArray, f"hop{k}", on(k), qos)
if role == "sim":
    while min(pub[0].get_subscription_count(), node.count_publishers("hop4")) < 1:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(1.0); pub[0].publish(msg)
from rclpy.executors import ExternalShutdownException
try:
    rclpy.spin(node)
except SystemExit:
    print((n - 50) / (t[1] - t[0]))
except (KeyboardInterrupt, ExternalShutdownException):
    pass
rclpy.try_shutdown()
'''


def run_relay(slots: int, size: int, domain: int) -> float:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    others = [subprocess.Popen([sys.executable, "-c", RELAY, r, str(slots), str(size)], env=env)
              for r in ("sched", "policy")]
    try:
        out = subprocess.run([sys.executable, "-c", RELAY, "sim", str(slots), str(size)],
                             env=env, capture_output=True, text=True, timeout=300)
        return float(out.stdout.strip().splitlines()[-1])
    finally:
        for p in others:
            p.terminate()
            p.wait()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=1000)
    ap.add_argument("--sizes", nargs="+", default=["40x4", "100x8"])
    ap.add_argument("--executors", nargs="+", default=["events"], choices=EXECUTORS,
                    help="the nodes' executors to run the graph with, one row each")
    ap.add_argument("--algorithm", default="mural", help="the graph's and the headless loop's")
    ap.add_argument("--domain", type=int, default=60,
                    help="ROS_DOMAIN_ID of the first run; each further run takes the next")
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores; load average {os.getloadavg()}; "
          f"algorithm {args.algorithm}")
    print("| M | U | executor | graph slots/s | mean decision latency (ms) | bare relay slots/s "
          "(5 hops) | graph / bare | misses | peak RSS MB (sim / sched / policy) | headless "
          "slots/s | relay + headless slots/s | graph / (relay + headless) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    domain = args.domain
    for size in args.sizes:
        m, u = map(int, size.split("x"))
        state_bytes = 36 * (m + u)  # the state table's row size times rows
        bare = run_relay(args.slots, state_bytes, domain)
        headless = run_headless_rate(m, u, args.slots, args.algorithm)
        both = 1.0 / (1.0 / bare + 1.0 / headless)
        for executor in args.executors:
            domain += 1
            g = run_graph(m, u, args.slots, domain, executor, args.algorithm)
            peaks = g["peak_rss_mb"]
            print(f"| {m} | {u} | {executor} | {g['slots_per_s']:.0f} | {g['latency_ms']:.2f} | "
                  f"{bare:.0f} | {g['slots_per_s'] / bare:.2f} | {g['misses']} | "
                  f"{peaks.get('simulator', 0):.0f} / {peaks.get('device_scheduler', 0):.0f} / "
                  f"{peaks.get('policy', 0):.0f} | {headless:.0f} | {both:.0f} | "
                  f"{g['slots_per_s'] / both:.2f} |", flush=True)
        domain += 1
    print(f"load average {os.getloadavg()} at the end")


if __name__ == "__main__":
    main()
