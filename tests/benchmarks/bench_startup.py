"""Start-up of the node graph: from ``wpmec run`` to the first slot (a script, not a test).

    .venv/bin/python tests/benchmarks/bench_startup.py [--algorithm mural greedy] [--domain 171]

Runs ``wpmec run --slots 1 --no-viz --no-record`` in a temporary directory for each algorithm
and prints, relative to the moment the command was started, when each node logged its first
line (it has imported its modules, read its parameters and made its publishers: it is up),
when the simulator began slot 0 (its line "start-up: slot 0 after ... s, how"), and when the
command ended (the one slot, the end reports and the shutdown included). The first slot starts
after the last node is up, discovery, and the decision nodes' announcements that their matches
are complete (``simulator_node._wait_for_graph``; without them a settle time of 0.5 s). Then
the import time of each node's module (``python -X importtime``, cumulative, in
microseconds).
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
NODE_MODULES = {"simulator": "wpmec_sim.simulator_node",
                "device_scheduler": "wpmec_scheduler.device_scheduler_node",
                "policy": "wpmec_scheduler.policy_node"}
SLOT0 = "start-up: slot 0"     # the simulator's line when it begins slot 0
LOG_LINE = re.compile(r"^\[(\w+)\] \[(\d+\.\d+)\] \[([\w.]+)\]: (.*)$")


def one_run(algorithm: str, domain: int) -> None:
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    with tempfile.TemporaryDirectory(prefix="wpmec-startup-") as tmp:
        t0 = time.time()
        proc = subprocess.run([str(BIN / "wpmec"), "run", "--slots", "1", "--no-viz",
                               "--no-record", "--algorithm", algorithm, "--name", "startup"],
                              cwd=tmp, env=env, capture_output=True, text=True)
        total = time.time() - t0
        print(f"\n{algorithm}: `wpmec run --slots 1` exit {proc.returncode}, {total:.2f} s in all")
        for log in sorted((Path(tmp) / "runs" / "startup").glob("*.log")):
            first = True
            for line in log.read_text().splitlines():
                m = LOG_LINE.match(line)
                if m and (first or m.group(4).startswith(SLOT0)):
                    print(f"  +{float(m.group(2)) - t0:6.2f} s  {m.group(3)}: {m.group(4)[:80]}")
                    first = False


def import_times() -> None:
    print("\nimport time of each node's module (cumulative us, one run each):")
    for node, module in NODE_MODULES.items():
        out = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"],
                             capture_output=True, text=True).stderr.splitlines()
        total = out[-1].split("|")[1].strip() if out else "?"
        heavy = [ln for ln in out if re.search(r"\| +(torch|rclpy|numpy)$", ln)]
        print(f"  {node}: {total} us" + "".join(f"\n    {h.split('import time:')[1].strip()}"
                                                 for h in heavy))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--algorithm", nargs="*", default=["mural", "greedy"])
    ap.add_argument("--domain", type=int, default=171, help="ROS_DOMAIN_ID of the runs")
    args = ap.parse_args(argv)
    print(f"load average {os.getloadavg()[0]:.2f} at start; "
          f"PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '')!r}")
    for algorithm in args.algorithm:
        one_run(algorithm, args.domain)
    import_times()
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
