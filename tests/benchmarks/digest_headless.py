"""Digests of headless runs' per-slot metrics, to show that a speed-up changed no result.

    .venv/bin/python tests/benchmarks/digest_headless.py [--slots 300] [--json out.json]

Runs ``rollout.run_headless`` for several algorithms (UAV policy + device side), scenario
sizes and batch sizes, and prints one SHA-256 per run over the exact per-slot metrics (every
float by its ``repr``, so one changed bit changes the digest; the measured decision latency is
left out). Run it before and after a change and compare the lines (``diff``).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path

for _pkg in ("wpmec_sim", "wpmec_scheduler", "wpmec_bringup", "wpmec_msgs_py"):
    _src = Path(__file__).resolve().parents[2] / "ros_ws" / "src" / _pkg
    if _src.is_dir() and str(_src) not in sys.path:
        sys.path.insert(0, str(_src))

from wpmec_scheduler.algorithms import make_policy  # noqa: E402
from wpmec_scheduler.device_side import make_device_scheduler  # noqa: E402
from wpmec_scheduler.rollout import run_headless  # noqa: E402
from wpmec_sim.config import make_config  # noqa: E402

# (UAV policy, device side, M, U, N environments)
RUNS = [
    ("mural", "mural", 40, 4, 1),
    ("mural", "mural", 40, 8, 2),
    ("team", "mural", 40, 4, 1),
    ("scr", "scr", 40, 4, 1),
    ("greedy", "mural", 40, 4, 1),
    ("lookahead", "mural", 40, 4, 1),
    ("greedy", "mural", 100, 8, 1),
    ("greedy", "mural", 40, 4, 4),
    ("random", "mural", 40, 4, 3),
    ("greedy", "nsd", 40, 4, 1),
    ("greedy", "oo", 40, 4, 1),
    ("greedy", "scr", 40, 4, 1),
    ("greedy", "fallback", 40, 4, 1),
    ("random", "fallback", 100, 8, 2),
]


def digest(per_env: list[list[dict]]) -> str:
    h = hashlib.sha256()
    for env in per_env:
        for slot in env:
            items = sorted((k, v) for k, v in slot.items() if k != "decision_latency_s")
            h.update(repr(items).encode())
    return h.hexdigest()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--slots", type=int, default=300)
    ap.add_argument("--seed", type=int, default=1000)
    ap.add_argument("--json", help="also write the digests to this file")
    args = ap.parse_args(argv)
    out = {}
    for policy, side, m, u, n in RUNS:
        cfg = make_config({"world": {"num_devices": m, "num_uavs": u}})
        per_env = run_headless(cfg, make_policy(policy, cfg), make_device_scheduler(side),
                               args.slots, num_envs=n, seed=args.seed)
        key = f"{policy}/{side} M={m} U={u} N={n}"
        out[key] = digest(per_env)
        print(f"{key}: {out[key]}", flush=True)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
