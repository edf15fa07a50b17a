"""``wpmec run``: a scenario through the node graph (default) or headless in this process."""
from __future__ import annotations

import json
import time

from wpmec_scheduler.algorithms import algorithm_names, make_algorithm
from wpmec_scheduler.policy import single_thread_inference
from wpmec_scheduler.rollout import run_headless, summarize_envs
from wpmec_sim.config import ConfigError, to_dict, validate
from wpmec_sim.faults import FaultParams
from wpmec_sim.metrics import format_summary

from ..graph import RunOptions
from ..run import run_graph
from .common import (add_cpu_kernels_option, add_scenario_options, progress, run_dir,
                     scenario_from_args)


def register(sub, name: str, help: str) -> None:
    r = sub.add_parser(name, help=help,
                       description="Run a scenario for --slots slots and write "
                       "runs/<name>/summary.json (the summary and the per-slot metrics).")
    add_scenario_options(r)
    add_cpu_kernels_option(r)
    r.add_argument("--algorithm", default="mural", choices=algorithm_names(),
                   help="UAV policy and device side (default: %(default)s)")
    r.add_argument("--model", metavar="DIR", help="model directory for a learned algorithm")
    r.add_argument("--slots", type=int, default=300, help="slots to run (default: %(default)s)")
    r.add_argument("--name", help="run name: output in runs/<name>/ (default: algorithm-time)")
    r.add_argument("--headless", action="store_true",
                   help="run the headless environment in this process instead of the node graph")
    r.add_argument("--rate", type=float, default=0.0,
                   help="graph: slots per slot length of wall time (0 = as fast as the decisions "
                   "come; 1 = real time) (default: %(default)s)")
    r.add_argument("--deadline", type=float, default=2.0, metavar="S",
                   help="graph: wall-time deadline of a slot's decisions; with --rate R it is "
                   "also kept under 0.9 T/R (default: %(default)s)")
    r.add_argument("--no-viz", action="store_true", help="graph: no markers/paths")
    r.add_argument("--no-record", action="store_true",
                   help="graph: do not record the run (default: every topic into "
                   "runs/<name>/bag, a rosbag2 MCAP bag; see `wpmec bag`)")
    r.add_argument("--no-restart", action="store_true",
                   help="graph: end the run when a node dies (default: restart it; the "
                   "simulator resumes from its checkpoint)")
    f = r.add_argument_group("faults (graph: a fault_injector node between the decision nodes "
                             "and the rest of the graph)")
    f.add_argument("--drop", type=float, default=0.0, metavar="P",
                   help="drop each decision message with probability P (default: %(default)s)")
    f.add_argument("--delay", type=float, default=0.0, metavar="S",
                   help="deliver each decision message S seconds late (default: %(default)s)")
    f.add_argument("--jitter", type=float, default=0.0, metavar="S",
                   help="plus a uniform extra delay in [0, S] (default: %(default)s)")
    r.set_defaults(func=cmd_run)


def faults_from_args(args, cfg) -> FaultParams | None:
    """The fault injector's parameters from --drop/--delay/--jitter (None: no injector)."""
    if not (args.drop or args.delay or args.jitter):
        return None
    faults = FaultParams(drop=args.drop, delay=args.delay, jitter=args.jitter,
                         seed=cfg.world.seed)
    validate(faults)   # ConfigError naming the field, before anything starts
    return faults


def cmd_run(args) -> int:
    cfg = scenario_from_args(args)
    out = run_dir(args.name, args.algorithm)
    if not args.headless:
        opt = RunOptions(faults=faults_from_args(args, cfg), algorithm=args.algorithm,
                         model_dir=args.model or "", rate=args.rate,
                         decision_timeout=args.deadline, slots=args.slots,
                         summary_path=str(out / "summary.json"), visualization=not args.no_viz,
                         record=not args.no_record, bag_dir=str(out / "bag"),
                         checkpoint_path=str(out / "checkpoint.npz"))
        return run_graph(cfg, opt, out, restart=not args.no_restart)
    if args.drop or args.delay or args.jitter:
        raise ConfigError("--drop/--delay/--jitter: messages are lost or late only on the node "
                          "graph, not with --headless")
    single_thread_inference()
    policy, device_scheduler = make_algorithm(args.algorithm, cfg, args.model)
    bar = progress(args.slots, "slots")
    eff_sum = [0.0]

    def on_slot(t, metrics):
        eff_sum[0] += metrics[0]["efficiency"]
        bar.set_postfix_str(f"eff {eff_sum[0] / (t + 1) / 1e6:.2f} Mbit/J")
        bar.update(1)

    t0 = time.perf_counter()
    per_env = run_headless(cfg, policy, device_scheduler, args.slots, on_slot=on_slot)
    bar.close()
    wall = time.perf_counter() - t0
    summary = summarize_envs(per_env)["per_env"][0]
    out.mkdir(parents=True, exist_ok=True)
    model = getattr(policy, "model_dir", None)   # a learned UAV side: which weights ran
    doc = {"mode": "headless", "algorithm": args.algorithm, "model_dir": model,
           "slots": args.slots, "wall_time_s": wall, "config": to_dict(cfg), "summary": summary,
           "per_slot": per_env[0]}
    (out / "summary.json").write_text(json.dumps(doc, indent=1))
    print(format_summary(summary, f"wpmec run: {args.algorithm}, M={cfg.world.num_devices}, "
                         f"U={cfg.world.num_uavs}, APs={cfg.world.num_aps}, seed "
                         f"{cfg.world.seed}, {args.slots} slots (headless, {wall:.2f} s)"))
    if model:
        print(f"  model                      {model}")
    print(f"  written                    {out / 'summary.json'}")
    return 0
