"""Recording and replay throughput, bag size per slot, and what recording costs the graph.

    .venv/bin/python tests/benchmarks/bench_recording.py [--slots 300] [--big-slots 60]
                                                          [--repeats 3] [--quick]

1. Recording, for the default scenario (M=40, U=4) and for (M, U) = (1000, 8): the real graph
   (greedy, rate 0, visualization on) with the recorder; reports what the recorder wrote
   (messages/s and MB/s of CDR payload over the bag's duration, i.e. at the rate the graph
   produces them), the recorder's CPU time per slot, and the bag size per slot (the .mcap,
   zstd chunks).
2. Replay at --rate 0 of that bag into a fresh recorder: the player's messages/s and MB/s (all
   topics, as fast as rclpy publishes), the time until the recorder has everything, and whether
   it got every message.
3. Slot time of the graph at (40, 4) with and without recording: median over --repeats
   alternating runs of the mean wall time between consecutive /wpmec/metrics (after slot 10), as
   a monitor in this process receives them.

MB = 10^6 bytes. On a shared 2-core machine the numbers move with the load: compare within a run.
"""
from __future__ import annotations

import argparse
import os
import random
import signal
import statistics
import tempfile
import threading
import time
from pathlib import Path

from wpmec_msgs_py import topics as T
from wpmec_bringup.bag import PlayOptions, play_bag
from wpmec_bringup.graph import Graph, RunOptions
from wpmec_sim.bag import open_bag
from wpmec_sim.config import make_config


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class MetricsClock:
    """Receive times of /wpmec/metrics in this process (its own context and thread)."""

    def __init__(self, domain: int):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        self.ctx = rclpy.Context()
        rclpy.init(args=[], context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("bench_metrics_clock", context=self.ctx)
        self.times: list[float] = []
        t = T.topic(T.METRICS)
        self.node.create_subscription(t.msg_class, t.name,
                                      lambda _m: self.times.append(time.perf_counter()), t.qos,
                                      raw=True)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while self.ctx.ok():
            try:
                self.executor.spin_once(timeout_sec=0.05)
            except Exception:  # noqa: BLE001 - shutting down
                return

    def close(self):
        import rclpy
        rclpy.try_shutdown(context=self.ctx)
        self.thread.join(timeout=2)

    def slot_time(self, skip: int = 10) -> float:
        ts = self.times[skip:]
        return (ts[-1] - ts[0]) / (len(ts) - 1)


def graph_run(cfg, slots: int, record: bool, workdir: Path, domain: int, *, viz: bool = True,
              clock: bool = False) -> dict:
    run_dir = workdir / f"run-{random.getrandbits(32):08x}"
    opt = RunOptions(slots=slots, summary_path=str(run_dir / "summary.json"), visualization=viz,
                     record=record, bag_dir=str(run_dir / "bag"))
    mc = MetricsClock(domain) if clock else None
    out: dict = {"dir": run_dir}
    try:
        with Graph(cfg, opt, run_dir, domain) as g:
            g.start()
            if record:   # the recorder's CPU time from when it is ready (not its start-up)
                log = g.logs["recorder"]
                end = time.monotonic() + 60
                while "recording" not in log.read_text() and time.monotonic() < end:
                    time.sleep(0.01)
                cpu0 = cpu_seconds(g.procs["recorder"].pid)
            if g.wait("simulator", 600) != 0:
                raise RuntimeError(g.log_tail("simulator"))
            if record:
                out["recorder_cpu_s"] = cpu_seconds(g.procs["recorder"].pid) - cpu0
                g.kill("recorder", signal.SIGINT)
    finally:
        if mc is not None:
            time.sleep(0.1)
            mc.close()
    if mc is not None:
        out["slot_time_s"] = mc.slot_time()
    if record:
        out["bag"] = run_dir / "bag"
    return out


def bag_stats(bag_dir: Path, slots: int) -> dict:
    bag = open_bag(bag_dir)
    payload = sum(len(m.data) for m in bag.messages())
    dur = (bag.end_ns - bag.start_ns) / 1e9
    size = sum(p.stat().st_size for p in bag.files)
    return {"messages": bag.message_count, "payload_mb": payload / 1e6, "duration_s": dur,
            "msg_per_s": bag.message_count / dur, "mb_per_s": payload / 1e6 / dur,
            "bytes_per_slot": size / slots, "payload_per_slot": payload / slots,
            "file_mb": size / 1e6}


def replay(cfg, bag_dir: Path, workdir: Path, domain: int) -> dict:
    out = workdir / f"replay-{random.getrandbits(32):08x}"
    opt = RunOptions(record=True, bag_dir=str(out / "bag"))
    with Graph(cfg, opt, out, domain) as g:
        g.start(["recorder"])
        os.environ["ROS_DOMAIN_ID"] = str(domain)
        t0 = time.perf_counter()
        stats = play_bag(bag_dir, PlayOptions(rate=0.0, wait={"*": 1}, domain_id=domain))
        t_acked = time.perf_counter() - t0   # includes the wait for the subscriber + settle
        g.kill("recorder", signal.SIGINT)
    got = open_bag(out / "bag")
    want = open_bag(bag_dir)
    rec_dur = (got.end_ns - got.start_ns) / 1e9
    offsets = sorted((m.log_time_ns - got.start_ns) / 1e9 for m in got.messages())
    return {"played": stats.messages, "play_s": stats.wall_s,
            "play_msg_per_s": stats.messages / stats.wall_s,
            "play_mb_per_s": stats.bytes / 1e6 / stats.wall_s,
            "received": got.message_count, "complete": got.message_count == want.message_count,
            "recorder_span_s": rec_dur, "total_s": t_acked,
            "p95_s": offsets[int(0.95 * (len(offsets) - 1))] if offsets else 0.0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=300, help="slots of the (40, 4) runs")
    ap.add_argument("--big-slots", type=int, default=60, help="slots of the (1000, 8) run")
    ap.add_argument("--repeats", type=int, default=3, help="alternating runs per variant")
    ap.add_argument("--quick", action="store_true", help="100 / 20 slots, 2 repeats")
    args = ap.parse_args()
    if args.quick:
        args.slots, args.big_slots, args.repeats = 100, 20, 2
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    domain = 150 + os.getpid() % 50
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    with tempfile.TemporaryDirectory() as d:
        work = Path(d)
        print(f"recording (greedy, rate 0, visualization on; {os.cpu_count()} CPUs)")
        for (m, u), slots in (((40, 4), args.slots), ((1000, 8), args.big_slots)):
            cfg = make_config(overrides=[f"world.num_devices={m}", f"world.num_uavs={u}"])
            r = graph_run(cfg, slots, True, work, domain)
            s = bag_stats(r["bag"], slots)
            print(f"  M={m:<5} U={u}: {slots} slots, {s['messages']} messages in "
                  f"{s['duration_s']:.2f} s: {s['msg_per_s']:.0f} msg/s, {s['mb_per_s']:.2f} MB/s "
                  f"recorded; recorder CPU {r['recorder_cpu_s'] / slots * 1e3:.2f} ms/slot; "
                  f"bag {s['bytes_per_slot'] / 1024:.1f} KiB/slot on disk "
                  f"({s['payload_per_slot'] / 1024:.1f} KiB/slot of CDR)")
            p = replay(cfg, r["bag"], work, domain)
            print(f"      replay --rate 0 into a recorder: {p['played']} messages in "
                  f"{p['play_s']:.3f} s: {p['play_msg_per_s']:.0f} msg/s, "
                  f"{p['play_mb_per_s']:.1f} MB/s published; recorder got "
                  f"{p['received']}/{p['played']} over {p['recorder_span_s']:.3f} s, 95 % "
                  f"within {p['p95_s']:.3f} s ({'complete' if p['complete'] else 'INCOMPLETE'})")

        print(f"slot time at M=40 U=4, {args.slots} slots, {args.repeats} alternating runs each")
        cfg = make_config()
        times: dict[bool, list[float]] = {False: [], True: []}
        for _ in range(args.repeats):
            for record in (False, True):
                times[record].append(graph_run(cfg, args.slots, record, work, domain,
                                               clock=True)["slot_time_s"])
        off, on = statistics.median(times[False]), statistics.median(times[True])
        print(f"  without recording  {off * 1e3:7.2f} ms/slot  (runs: "
              + ", ".join(f"{t * 1e3:.2f}" for t in times[False]) + ")")
        print(f"  with recording     {on * 1e3:7.2f} ms/slot  (runs: "
              + ", ".join(f"{t * 1e3:.2f}" for t in times[True]) + ")")
        print(f"  recording adds     {(on / off - 1) * 100:+.1f} %  (target: under 10 %)")


if __name__ == "__main__":
    main()
