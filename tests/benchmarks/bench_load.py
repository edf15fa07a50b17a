"""Large M: headless and graph slots/s, message sizes, memory, and what the transport delivers.

    .venv/bin/python tests/benchmarks/bench_load.py [--slots 40] [--quick]
        [--sizes 40x4 1000x16 10000x16] [--transports shm udp] [--no-record] [--no-viz]
        [--probe] [--probe-mib 0.5 1 ...]

UAV side: greedy (the learned models exist only for U = 4..8; greedy needs none), with its
default device side, MURAL's alpha* / tau* (algorithms.ALGORITHMS["greedy"]).

For each (M, U), each in a child process of its own (so that its peak RSS is its own):
  headless   one environment, rollout.run_headless: slots/s (wall and CPU), peak RSS;
  graph      the real processes (simulator, device_scheduler, policy, and the recorder unless
             --no-record), rate 0, visualization on (unless --no-viz), decision timeout
             60 s: slots/s from the arrival times of /wpmec/metrics at the recorder (with
             --no-record: at a monitor node in the child; the first tenth left out), CPU ms
             per slot of each node (start-up left out), deadline misses, each node's peak
             RSS (VmHWM), and the serialized size of every topic's message as received by the
             monitor (raw subscriptions) next to sizes.py's prediction;
             once per transport: 'shm' is Fast DDS's default (SHM + UDPv4: SHM between
             processes of one host), 'udp' sets FASTDDS_BUILTIN_TRANSPORTS=UDPv4 (what the
             multi-host setup uses).
--probe    sends PointCloud2 messages of 0.25 to 64 MiB between two processes with the
           contract's QoS, over each transport, and reports how many arrived intact: the
           measurement behind sizes.DELIVERY_LIMIT.
--quick    (1000, 16) only, 10 slots, shm only.

The monitor subscribes to /wpmec/state only after the first /wpmec/metrics (slot 0 done), so it
never counts as one of the simulator's expected state subscribers.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_graph import rss_peak_mb  # noqa: E402  (the graph benchmark's RSS reading)

ALGORITHM = "greedy"
TRANSPORT_ENV = {"shm": {}, "udp": {"FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}}


def _cfg(m: int, u: int):
    from wpmec_sim.config import make_config
    return make_config(overrides=[f"world.num_devices={m}", f"world.num_uavs={u}"])


def cpu_seconds(pid: int) -> float:
    """user + system CPU time of a process so far (load-independent, unlike slots/s)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


# -- children ---------------------------------------------------------------------------------
def child_headless(m: int, u: int, slots: int) -> dict:
    from wpmec_scheduler.algorithms import make_algorithm
    from wpmec_scheduler.rollout import run_headless
    cfg = _cfg(m, u)
    policy, side = make_algorithm(ALGORITHM, cfg)
    run_headless(cfg, policy, side, 2)  # warm-up (imports, first allocations)
    w0, c0 = time.perf_counter(), time.process_time()
    run_headless(cfg, policy, side, slots)
    w, c = time.perf_counter() - w0, time.process_time() - c0
    return {"slots": slots, "slots_per_s_wall": slots / w, "slots_per_s_cpu": slots / c,
            "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}


def child_graph(m: int, u: int, slots: int, record: bool, domain: int, viz: bool) -> dict:
    import threading

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from wpmec_msgs_py import sizes
    from wpmec_msgs_py import topics as T
    from wpmec_bringup.graph import Graph, RunOptions
    cfg = _cfg(m, u)
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    rclpy.init()
    node = rclpy.create_node("wpmec_load_monitor")
    arrivals: list[float] = []
    seen: dict[str, list[int]] = {}
    clock_secs: list[int] = []

    def on(name):
        def cb(raw: bytes):
            seen.setdefault(name, []).append(len(raw))
            if name == T.CLOCK:   # int32 sec after the 4-byte encapsulation: which slots came
                clock_secs.append(int.from_bytes(raw[4:8], "little", signed=True))
            if name == T.METRICS:
                arrivals.append(time.monotonic())
                if len(arrivals) == 1:  # slot 0 done: now the state (see the docstring)
                    node.create_subscription(T.topic(T.STATE).msg_class, T.STATE, on(T.STATE),
                                             T.topic(T.STATE).qos, raw=True)
        return cb
    for t in T.all_topics(u):
        if t.name != T.STATE:
            node.create_subscription(t.msg_class, t.name, on(t.name), t.qos, raw=True)
    ex = SingleThreadedExecutor()
    ex.add_node(node)
    stop = threading.Event()

    def spin():
        while not stop.is_set():
            ex.spin_once(timeout_sec=0.05)
    spinner = threading.Thread(target=spin)
    spinner.start()
    with tempfile.TemporaryDirectory(prefix="wpmec_load_") as d:
        opt = RunOptions(algorithm=ALGORITHM, slots=slots, summary_path=f"{d}/summary.json",
                         visualization=viz, decision_timeout=60.0, record=record,
                         bag_dir=f"{d}/bag")
        t0 = time.monotonic()
        peaks: dict[str, float] = {}
        cpu: dict[str, float] = {}
        cpu0: dict[str, float] = {}   # at the first /wpmec/metrics: start-up left out
        with Graph(cfg, opt, Path(d), domain) as g:
            g.start()
            while g.procs["simulator"].poll() is None and time.monotonic() - t0 < 550:
                for n, p in g.procs.items():
                    if p.poll() is None:
                        peaks[n] = max(peaks.get(n, 0.0), rss_peak_mb(p.pid))
                        c = cpu_seconds(p.pid)
                        cpu[n] = c if c == c else cpu.get(n, 0.0)
                if arrivals and not cpu0:
                    cpu0 = dict(cpu)
                time.sleep(0.05)
            code = g.wait("simulator", 30)
            if record:
                g.wait("recorder", 30)
            tails = {n: g.log_tail(n, 5) for n in g.procs} if code != 0 else {}
        wall = time.monotonic() - t0
        doc = json.loads(Path(f"{d}/summary.json").read_text()) if code == 0 else {}
        bag_mb = sum(f.stat().st_size for f in Path(f"{d}/bag").glob("*")) / 2**20 if record else 0
        if record and code == 0:
            # The recorder's receive times: the simulator waits for the recorder before slot 0,
            # not for the monitor, whose discovery under load was late once (it saw 2 of 20).
            from wpmec_sim.bag import open_bag
            arrivals = [m.log_time_ns / 1e9 for m in open_bag(f"{d}/bag").messages(T.METRICS)]
    time.sleep(0.3)
    steady = arrivals[len(arrivals) // 10:]
    span = steady[-1] - steady[0] if len(steady) > 2 else 0.0
    rate = (len(steady) - 1) / span if span > 0 else float("nan")
    predicted = sizes.topic_sizes_for(cfg, visualization=viz)
    for name in predicted:   # a path holds one pose per slot so far (at most PATH_POSES)
        if name.startswith("/wpmec/path/"):
            predicted[name] = sizes.path_size(min(slots, sizes.PATH_POSES))
    # CPU per slot from the first metrics on (slot 0, and with it start-up, left out)
    after = max(1, slots - 1)
    result = {"code": code, "wall_s": wall, "slots_per_s": rate, "monitor_metrics": len(arrivals),
              "misses": doc.get("summary", {}).get("missed_total"),
              "cpu_ms_per_slot": {n: 1e3 * (c - cpu0.get(n, 0.0)) / after
                                  for n, c in cpu.items()},
              "published": doc.get("published"),
              "dropped": doc.get("dropped_messages"), "peak_rss_mb": peaks, "bag_mb": bag_mb,
              "sizes": {k: max(v) for k, v in seen.items()},
              "counts": {k: len(v) for k, v in seen.items()},
              "predicted": predicted, "tails": tails, "clock_secs": clock_secs}
    print(json.dumps(result), flush=True)   # before shutting rclpy down (see run_child)
    stop.set()
    spinner.join()
    node.destroy_node()
    rclpy.try_shutdown()
    return result


PROBE = r'''
import array, json, sys, time
import rclpy
from rclpy.duration import Duration
from sensor_msgs.msg import PointCloud2
from wpmec_msgs_py import topics as T
role, size, count, timeout = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
rclpy.init()
node = rclpy.create_node("wpmec_probe_" + role)
qos = T.topic(T.STATE).qos   # the contract's QoS: reliable, volatile, keep_last(1000)
end = time.monotonic() + timeout
if role == "sub":
    got = []
    def cb(m):
        d = m.data
        got.append(len(d) == size and d[size - 1] == len(got) % 251)
    node.create_subscription(PointCloud2, "wpmec_probe", cb, qos)
    while len(got) < count and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(json.dumps({"received": len(got), "intact": sum(got)}), flush=True)
else:
    pub = node.create_publisher(PointCloud2, "wpmec_probe", qos)
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    time.sleep(0.5)
    t0, acked, each = time.perf_counter(), 0, []
    for i in range(count):   # lockstep like the slot loop: the next one after the last is acked
        m = PointCloud2(height=1, width=size, point_step=1, row_step=size)
        buf = bytearray(size)
        buf[-1] = i % 251
        m.data = array.array("B", buf)
        t1 = time.perf_counter()
        pub.publish(m)
        acked += bool(pub.wait_for_all_acked(Duration(seconds=max(0.0, end - time.monotonic()))))
        each.append(time.perf_counter() - t1)
    each.sort()
    print(json.dumps({"acked": acked, "seconds": time.perf_counter() - t0,
                      "median_ms": 1e3 * each[len(each) // 2], "max_ms": 1e3 * each[-1]}),
          flush=True)
    time.sleep(0.5)
rclpy.try_shutdown()
'''


def probe(size: int, count: int, transport: str, domain: int, timeout: float = 60.0) -> dict:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               **TRANSPORT_ENV[transport])
    args = [str(size), str(count), str(timeout)]
    sub = subprocess.Popen([sys.executable, "-c", PROBE, "sub", *args], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        pub = subprocess.run([sys.executable, "-c", PROBE, "pub", *args], env=env,
                             capture_output=True, text=True, timeout=timeout + 20)
        out, err = sub.communicate(timeout=timeout + 20)
    finally:
        if sub.poll() is None:
            sub.kill()
            sub.wait()
    res = {}
    for text in (pub.stdout, out):
        lines = [ln for ln in text.splitlines() if ln.startswith("{")]
        if lines:
            res.update(json.loads(lines[-1]))
    res["errors"] = sorted({ln.strip()[:160] for ln in (pub.stderr + err).splitlines()
                            if "Error" in ln or "error" in ln})[:3]
    return res


# -- driver -------------------------------------------------------------------------------------
def run_child(kind: str, *args, env=None, timeout=600) -> dict:
    cmd = [sys.executable, __file__, "--child", kind, *map(str, args)]
    out = subprocess.run(cmd, env={**os.environ, **(env or {})}, capture_output=True, text=True,
                         timeout=timeout)
    lines = [ln for ln in out.stdout.splitlines() if ln.startswith("{")]
    if not lines:  # (the result is printed before rclpy shuts down: an exit crash keeps it)
        raise RuntimeError(f"{kind} child failed ({out.returncode}): {out.stderr[-2000:]}")
    return json.loads(lines[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=0,
                    help="graph slots per size (default 60 at M <= 1000, 20 above)")
    ap.add_argument("--headless-slots", type=int, default=0, help="default 5x --slots")
    ap.add_argument("--sizes", nargs="+", default=["40x4", "1000x16", "10000x16"])
    ap.add_argument("--transports", nargs="+", default=["shm", "udp"], choices=list(TRANSPORT_ENV))
    ap.add_argument("--no-record", action="store_true")
    ap.add_argument("--no-viz", action="store_true", help="sim.visualization=false (no markers)")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--probe", action="store_true", help="only the transport delivery probe")
    ap.add_argument("--probe-mib", nargs="+", type=float, default=[0.25, 0.5, 1, 4, 16, 64],
                    help="message sizes of --probe, MiB (0.5 is sent as 0.5 MiB + 1 byte)")
    ap.add_argument("--child", nargs="+", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        kind, *rest = args.child
        if kind == "headless":
            print(json.dumps(child_headless(*map(int, rest))))
        else:
            m, u, slots, record, domain, viz = map(int, rest)
            child_graph(m, u, slots, bool(record), domain, bool(viz))
        return
    nan = float("nan")
    print(f"machine: {os.cpu_count()} cores; load average {os.getloadavg()}; {time.ctime()}")
    base = 100 + os.getpid() % 50
    if args.probe:
        mib = 2**20
        print("| transport | message | sent (acked) | received intact | s for all | "
              "publish to ack: median / max ms |")
        print("|---|---|---|---|---|---|")
        for i, tr in enumerate(args.transports):
            for j, size in enumerate(int(x * mib) + (x == 0.5) for x in args.probe_mib):
                count = 20 if size <= 4 * mib else 5
                r = probe(size, count, tr, base + 10 * i + j)
                print(f"| {tr} | {size / mib:.2f} MiB | {count} ({r.get('acked')}) | "
                      f"{r.get('intact')} | {r.get('seconds', float('nan')):.2f} | "
                      f"{r.get('median_ms', nan):.1f} / {r.get('max_ms', nan):.1f} | "
                      f"{'; '.join(r['errors'])}", flush=True)
        return
    if args.quick:
        args.sizes, args.transports = ["1000x16"], ["shm"]
        args.slots = args.slots or 10
    record = not args.no_record
    print("| (M, U) | transport | headless slots/s wall (CPU) | headless RSS MB | graph slots/s | "
          "misses | peak RSS MB sim / sched / policy / recorder | CPU ms/slot (same order) | "
          "bag MB |")
    print("|---|---|---|---|---|---|---|---|---|")
    details = []
    for i, size in enumerate(args.sizes):
        m, u = map(int, size.split("x"))
        slots = args.slots or (60 if m <= 1000 else 20)
        h = run_child("headless", m, u, args.headless_slots or 5 * slots)
        for k, tr in enumerate(args.transports):
            g = run_child("graph", m, u, slots, int(record), base + 3 * i + k,
                          int(not args.no_viz), env=TRANSPORT_ENV[tr])
            p = g["peak_rss_mb"]
            names = ("simulator", "device_scheduler", "policy", "recorder")
            rss = " / ".join(f"{p.get(n, 0):.0f}" for n in names)
            cpu = " / ".join(f"{g['cpu_ms_per_slot'].get(n, 0):.0f}" for n in names)
            print(f"| ({m}, {u}) | {tr} | {h['slots_per_s_wall']:.1f} "
                  f"({h['slots_per_s_cpu']:.1f}) | {h['peak_rss_mb']:.0f} | "
                  f"{g['slots_per_s']:.1f} ({slots} slots) | {g['misses']} | "
                  f"{rss} | {cpu} | {g['bag_mb']:.1f} |", flush=True)
            missing = sorted(set(range(slots)) - set(g["clock_secs"]))  # T = 1 s: sec = slot
            if missing:
                print(f"  the monitor missed /clock of slots {missing}")
            if g["code"] != 0:
                print("  graph FAILED:", json.dumps(g["tails"], indent=1))
            details.append((m, u, tr, g))
    print("\nmessage sizes (bytes: received by the monitor / sizes.py prediction; count received)")
    for m, u, tr, g in details:
        print(f"({m}, {u}) {tr}:")
        for name in sorted(g["predicted"], key=lambda n: -g["predicted"][n]):
            if name.startswith("/wpmec/path/uav_") and not name.endswith("_0"):
                continue
            pub = (g["published"] or {}).get(name, "-")   # decisions: not the simulator's
            print(f"  {name:28s} {g['sizes'].get(name, 0):>10,} / {g['predicted'][name]:>10,}  "
                  f"({g['counts'].get(name, 0)} received, {pub} published)")


if __name__ == "__main__":
    main()
