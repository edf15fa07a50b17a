"""Soak: a long run of the whole graph at rate 0; does any node's memory grow?

    .venv/bin/python tests/benchmarks/bench_soak.py [--slots 20000] [--algorithm mural]

Runs the graph as ``wpmec run`` does (simulator with its checkpoint, device scheduler, policy,
recorder; visualization on) and samples every node's resident memory (VmRSS) once a second
with the slot reached (from the simulator's slot journal). Prints the RSS of each node after
the first 5 % of the slots (start-up done), at half way and at the last slot, the peak after
it (the simulator writing its summary), the deadline misses, the slot rate
and the decision latency of the first and the last tenth of the run (a queue that grows would
show as a growing latency), and the bag's size.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from wpmec_bringup.graph import Graph, RunOptions, free_domain_id
from wpmec_sim.config import make_config


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return float("nan")


class JournalCounter:
    """Slots completed so far: lines of the simulator's slot journal, read incrementally."""

    def __init__(self, path: Path):
        self.path, self.offset, self.slots = path, 0, 0

    def __call__(self) -> int:
        try:
            with self.path.open("rb") as f:
                f.seek(self.offset)
                chunk = f.read()
        except OSError:
            return self.slots
        self.offset += len(chunk)
        self.slots += chunk.count(b"\n")
        return self.slots


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--slots", type=int, default=20000)
    ap.add_argument("--algorithm", default="mural")
    ap.add_argument("--devices", type=int, default=40)
    ap.add_argument("--uavs", type=int, default=4)
    ap.add_argument("--out", help="write the samples here (JSON)")
    a = ap.parse_args()
    cfg = make_config(overrides=[f"world.num_devices={a.devices}", f"world.num_uavs={a.uavs}"])
    with tempfile.TemporaryDirectory() as d:
        d = Path(d)
        opt = RunOptions(algorithm=a.algorithm, slots=a.slots, summary_path=str(d / "summary.json"),
                         record=True, bag_dir=str(d / "bag"),
                         checkpoint_path=str(d / "checkpoint.npz"))
        count = JournalCounter(d / "checkpoint.npz.slots.jsonl")
        samples = []
        t0 = time.time()
        with Graph(cfg, opt, d, free_domain_id()) as g:
            g.start()
            while g.procs["simulator"].poll() is None:
                samples.append({"t": time.time() - t0, "slot": count(),
                                **{n: rss_mb(p.pid) for n, p in g.procs.items()}})
                print(f"\r{samples[-1]['slot']}/{a.slots} slots, "
                      + ", ".join(f"{n} {samples[-1][n]:.0f} MB" for n in g.procs), end="",
                      file=sys.stderr, flush=True)
                time.sleep(1.0)
            print(file=sys.stderr)
            g.kill("recorder", signal.SIGINT)
            code = g.procs["simulator"].returncode
        if code != 0:
            sys.exit(f"simulator exited with {code}:\n{g.log_tail('simulator')}")
        doc = json.loads((d / "summary.json").read_text())
        bag_mb = sum(f.stat().st_size for f in (d / "bag").iterdir()) / 2**20
    nodes = [n for n in samples[0] if n not in ("t", "slot")]
    warm = next(s for s in samples if s["slot"] >= 0.05 * a.slots)
    mid = next(s for s in samples if s["slot"] >= 0.5 * a.slots)
    # the last sample while slots ran; after it the simulator writes its summary
    end = [s for s in samples if s["slot"] < a.slots][-1]
    after = samples[samples.index(end) + 1:] or [end]
    lat = np.array([s["decision_latency_s"] for s in doc["per_slot"]])
    tenth = max(1, len(lat) // 10)
    wall = end["t"] - warm["t"]
    print(f"soak: {a.algorithm}, M={a.devices}, U={a.uavs}, {len(doc['per_slot'])} slots at rate "
          f"0, recorded, checkpointed; load average at the end {os.getloadavg()[0]:.2f}")
    print(f"  slots/s (after start-up)      {(end['slot'] - warm['slot']) / wall:.1f}")
    print(f"  deadline misses               {doc['summary'].get('missed_total', 0)}")
    print(f"  decision latency first/last tenth  {1e3 * lat[:tenth].mean():.2f} / "
          f"{1e3 * lat[-tenth:].mean():.2f} ms")
    print(f"  bag                           {bag_mb:.1f} MiB")
    print(f"  {'node':18s} RSS at slot {warm['slot']:>6} {mid['slot']:>9} {end['slot']:>9}"
          f"   growth   peak after the last slot (summary, exit)")
    for n in nodes:
        print(f"  {n:18s} {warm[n]:10.1f} MB {mid[n]:6.1f} MB {end[n]:6.1f} MB "
              f"{end[n] - warm[n]:+6.1f} MB   {max(s[n] for s in after):.1f} MB")
    if a.out:
        Path(a.out).write_text(json.dumps({"samples": samples, "summary": doc["summary"]}))


if __name__ == "__main__":
    main()
