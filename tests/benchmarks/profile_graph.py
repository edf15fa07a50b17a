"""Where a slot of the node graph spends its time (a script, not a test).

    .venv/bin/python tests/benchmarks/profile_graph.py [--size 40x4] [--slots 100 1100]
        [--cprofile DIR] [--domain 80]

CPU per slot of each node: the graph (MURAL, rate 0, no recording, no visualization) is run
twice, with the two slot counts given, and each node's CPU time (user + system, from the
kernel's accounting of the ended process, ``os.wait4``) of the short run is subtracted from the
long run's, so that start-up and teardown cancel: what is left is the CPU of the extra slots.
Also printed: the wall time per slot (from the simulator's per-slot latencies, as
``bench_graph.py``) and the load average.

``--cprofile DIR``: a third run (the long one) with every node under cProfile timed by the
CPU time of its main thread (``time.thread_time``: a wait or a preemption by another process
costs nothing, the middleware's own threads are not in it), its statistics written to
``DIR/<node>.pstats`` and the top functions by own time printed. cProfile slows the Python
parts about twice; read its numbers as shares, not as times.
"""
from __future__ import annotations

import argparse
import json
import os
import pstats
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from wpmec_bringup.graph import Graph, RunOptions, graph_environment, nodes_for, node_parameters
from wpmec_sim.config import make_config
from wpmec_sim.ros_params import write_params_file


def run_once(m: int, u: int, slots: int, domain: int, cprofile_dir: Path | None = None) -> dict:
    """One run of the graph; each node's CPU seconds and the simulator's per-slot latencies."""
    cfg = make_config(overrides=[f"world.num_devices={m}", f"world.num_uavs={u}"])
    with tempfile.TemporaryDirectory() as d:
        opt = RunOptions(slots=slots, summary_path=f"{d}/summary.json", visualization=False)
        g = Graph(cfg, opt, Path(d), domain)
        params = write_params_file(Path(d) / "params.yaml", node_parameters(cfg, opt))
        env = graph_environment(domain)
        cpu: dict[str, float] = {}
        codes: dict[str, int] = {}
        threads = []
        procs = {}
        for spec in nodes_for(opt):
            cmd = g.command(spec, params)
            if cprofile_dir is not None:    # this script --as-node F module --ros-args ...
                cmd = [sys.executable, __file__, "--as-node",
                       str(cprofile_dir / f"{spec.name}.pstats")] + cmd[2:]
            log = open(Path(d) / f"{spec.name}.log", "w")
            p = subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT,
                                 start_new_session=True)
            procs[spec.name] = p

            def reap(name=spec.name, pid=p.pid):
                _, status, ru = os.wait4(pid, 0)
                cpu[name] = ru.ru_utime + ru.ru_stime
                codes[name] = os.waitstatus_to_exitcode(status)
            t = threading.Thread(target=reap)
            t.start()
            threads.append(t)
        threads_cpu: dict[str, dict[str, float]] = {}
        while any(t.is_alive() for t in threads):
            for name, p in procs.items():
                if name not in codes:
                    got = thread_cpu(p.pid)
                    if got:
                        threads_cpu[name] = got
            time.sleep(0.2)
        for t in threads:
            t.join(timeout=600)
        for name, p in procs.items():
            p.returncode = codes.get(name)      # reaped by wait4 above
        if any(codes.get(n) != 0 for n in procs):
            logs = {n: (Path(d) / f"{n}.log").read_text()[-2000:] for n in procs}
            raise SystemExit(f"a node failed: {codes}\n{logs}")
        doc = json.loads(Path(f"{d}/summary.json").read_text())
    lat = [s["decision_latency_s"] for s in doc["per_slot"]]
    return {"cpu_s": cpu, "latency_s": lat, "slots": len(lat), "threads_cpu_s": threads_cpu}


def thread_cpu(pid: int) -> dict[str, float]:
    """CPU seconds so far of process ``pid``'s threads, summed by kind: the main thread
    (Python and what it calls: the codecs, rclpy, publishing) and the others (Fast DDS's
    receive, event and shared-memory threads, and ours)."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {"main": 0.0, "other threads": 0.0}
    try:
        for task in Path(f"/proc/{pid}/task").iterdir():
            stat = (task / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()
            cpu = (int(fields[11]) + int(fields[12])) / tick
            out["main" if int(task.name) == pid else "other threads"] += cpu
    except (OSError, ValueError):
        return {}
    return out


def print_top(path: Path, n: int = 25) -> None:
    st = pstats.Stats(str(path))
    total = st.total_tt
    print(f"\n{path.stem}: {total:.2f} s of profiled own time; top {n} by own time")
    rows = sorted(st.stats.items(), key=lambda kv: kv[1][2], reverse=True)[:n]
    for (file, line, fn), (cc, nc, tt, ct, _) in rows:
        where = f"{Path(file).name}:{line}" if line else file
        print(f"  {100 * tt / total:5.1f} %  own {tt:7.3f} s  cum {ct:7.3f} s  calls {nc:8d}  "
              f"{fn} ({where})")


def as_node(out: str, module: str, args: list[str]) -> None:
    """Run node ``module`` as ``python -m`` would, under cProfile on the main thread's CPU
    time; write the statistics to ``out`` however the node ends."""
    import cProfile
    import runpy
    sys.argv = [module] + args
    prof = cProfile.Profile(time.thread_time)
    prof.enable()
    try:
        runpy.run_module(module, run_name="__main__", alter_sys=True)
    finally:
        prof.disable()
        prof.dump_stats(out)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["--as-node"]:
        as_node(argv[1], argv[2], argv[3:])
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", default="40x4")
    ap.add_argument("--slots", nargs=2, type=int, default=[100, 1100])
    ap.add_argument("--cprofile", type=Path, default=None)
    ap.add_argument("--domain", type=int, default=80)
    ap.add_argument("--no-cpu", action="store_true", help="only the cProfile run")
    args = ap.parse_args(argv)
    m, u = map(int, args.size.split("x"))
    short, long_ = args.slots
    print(f"load average {os.getloadavg()} at start; (M, U) = ({m}, {u})")
    if not args.no_cpu:
        cpu_per_slot(m, u, short, long_, args.domain)
    if args.cprofile is not None:
        args.cprofile.mkdir(parents=True, exist_ok=True)
        run_once(m, u, long_, args.domain, args.cprofile)
        for f in sorted(args.cprofile.glob("*.pstats")):
            print_top(f)
        print(f"load average {os.getloadavg()} after the cProfile run")
    return 0


def cpu_per_slot(m: int, u: int, short: int, long_: int, domain: int) -> None:
    a = run_once(m, u, short, domain)
    b = run_once(m, u, long_, domain)
    extra = b["slots"] - a["slots"]
    steady = b["latency_s"][len(b["latency_s"]) // 10:]
    print(f"wall per slot (long run, after its first tenth): {1e3 * sum(steady) / len(steady):.2f}"
          f" ms ({len(steady) / sum(steady):.0f} slots/s)")
    print("| node | CPU short run (s) | CPU long run (s) | CPU per slot (ms) |")
    print("|---|---:|---:|---:|")
    total = 0.0
    for name in b["cpu_s"]:
        per = 1e3 * (b["cpu_s"][name] - a["cpu_s"][name]) / extra
        total += per
        print(f"| {name} | {a['cpu_s'][name]:.2f} | {b['cpu_s'][name]:.2f} | {per:.2f} |")
    print(f"| all | | | {total:.2f} |")
    print("of which, by thread (read every 0.2 s while the nodes run):")
    for name, kinds in b["threads_cpu_s"].items():
        before = a["threads_cpu_s"][name]
        parts = ", ".join(f"{kind} {1e3 * (kinds[kind] - before[kind]) / extra:.2f} ms"
                          for kind in kinds)
        print(f"  {name}: {parts} per slot")
    print(f"load average {os.getloadavg()} after the CPU runs")


if __name__ == "__main__":
    sys.exit(main())
