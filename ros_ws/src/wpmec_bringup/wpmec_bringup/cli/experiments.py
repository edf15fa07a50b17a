"""``wpmec experiments``: the command line of ``experiments.py`` (the sweeps of model.md
section 9)."""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

from wpmec_scheduler.algorithms import algorithm_names
from wpmec_sim.config import load_config

from .. import experiments
from ..experiments import (FULL, QUICK, aggregate, convergence, markdown, plot, run_sweeps,
                           through_graph_check, time_per_slot, update_readme, write_csv)
from .common import add_cpu_kernels_option, progress


def cmd_experiments(args) -> int:
    base = load_config(args.config, args.overrides)
    sweeps = QUICK if args.quick else FULL
    if args.sweeps:
        sweeps = {name: sweeps[name] for name in args.sweeps}
    if args.default_only:   # the base scenario alone (the point the three sweeps share)
        sweeps = {"devices": (FULL["devices"][0], [base.world.num_devices])}
    if args.readme and "devices" not in sweeps:
        print("wpmec experiments: --readme takes the default point from the devices sweep; "
              "add devices to --sweeps", file=sys.stderr)
        return 2
    seeds = args.seeds if args.seeds is not None else (2 if args.quick else 5)
    slots = args.slots if args.slots is not None else (50 if args.quick else 300)
    algorithms = args.algorithms or algorithm_names()
    unknown = [a for a in algorithms if a not in algorithm_names()]
    if unknown:
        print(f"wpmec experiments: unknown algorithm {unknown[0]!r}; choose from "
              f"{', '.join(algorithm_names())}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    if args.through_graph:
        res = through_graph_check(base, args.through_graph, args.graph_slots, out)
        print(json.dumps(res, indent=1))
        return 0 if res["agrees"] else 1
    bar = progress(0, "run")
    rows = run_sweeps(base, algorithms, sweeps, seeds, slots, Path(args.cache or out / "cache"),
                      args.workers, bar)
    bar.close()
    # execution time against M: with the devices sweep only
    timing = (time_per_slot(base, algorithms, sweeps["devices"][1], args.timing_slots)
              if "devices" in sweeps else [])
    conv = convergence(algorithms)
    wall = time.perf_counter() - t0
    write_csv(rows, out / "runs.csv")
    write_csv(timing, out / "execution_time.csv")
    files = plot(rows, sweeps, timing, out)
    meta = {"command": "wpmec experiments " + " ".join(sys.argv[2:]) if sys.argv[1:2] ==
            ["experiments"] else "wpmec experiments", "seeds": sorted({r["seed"] for r in rows}),
            "slots": slots, "wall_s": wall, "cores": os.cpu_count()}
    table = markdown(rows, sweeps, timing, conv, meta)
    (out / "results.md").write_text(table)
    (out / "meta.json").write_text(json.dumps(meta | {"convergence": conv}, indent=1))
    if args.readme:
        update_readme(Path(args.readme), out, aggregate(rows), sweeps, base)
    print(f"wpmec experiments: {len(rows)} runs, {wall:.0f} s; wrote {out / 'runs.csv'}, "
          f"{out / 'results.md'}, " + ", ".join(str(f) for f in files))
    return 0


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help, description=experiments.__doc__.split("\n\n")[0])
    add_cpu_kernels_option(p)
    p.add_argument("--quick", action="store_true",
                   help="small version: 2 values per sweep, 2 seeds, 50 slots (under 2 minutes)")
    p.add_argument("--algorithms", nargs="+", metavar="NAME", help="default: all of them")
    p.add_argument("--sweeps", nargs="+", choices=tuple(FULL), metavar="SWEEP",
                   help="only these sweeps: devices, aps, uavs (default: all three)")
    p.add_argument("--default-only", action="store_true",
                   help="only the base scenario (every algorithm, the seeds and slots as given), "
                   "not the sweeps")
    p.add_argument("--seeds", type=int, help="seeds per point (default 5; --quick 2)")
    p.add_argument("--slots", type=int, help="slots per run (default 300; --quick 50)")
    p.add_argument("--timing-slots", type=int, default=30,
                   help="slots per execution-time measurement (default: %(default)s)")
    p.add_argument("--workers", type=int, default=os.cpu_count() or 1,
                   help="parallel processes (default: the number of cores)")
    p.add_argument("--out", default="runs/experiments", help="output folder (default: %(default)s)")
    p.add_argument("--cache", help="cache folder (default: OUT/cache); finished runs are reused")
    p.add_argument("--readme", metavar="README.md",
                   help="also replace the README's generated Results block with this run's")
    p.add_argument("--through-graph", metavar="ALG:SWEEP=VALUE",
                   help="run one point through the ROS 2 nodes and check it agrees with headless")
    p.add_argument("--graph-slots", type=int, default=50,
                   help="slots for --through-graph (default: %(default)s)")
    p.add_argument("--config", metavar="YAML", help="base scenario (default: model.md's)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a base-scenario parameter (repeatable)")
    p.set_defaults(func=cmd_experiments)
