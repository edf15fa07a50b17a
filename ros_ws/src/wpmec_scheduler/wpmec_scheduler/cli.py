"""The ``wpmec`` command: run, train, experiments, bag and introspection tools.

Every subcommand refuses a bad configuration before it starts, with the field and the range.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from wpmec_sim.config import ConfigError, WpmecConfig, describe, load_config, to_dict


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that builds a scenario."""
    g = p.add_argument_group("scenario")
    g.add_argument("--config", metavar="YAML", help="scenario file (sections as in "
                   "`wpmec config --show`); defaults are model.md's")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter, e.g. --set world.num_devices=60 (repeatable)")
    g.add_argument("--devices", type=int, metavar="M", help="shortcut for world.num_devices")
    g.add_argument("--uavs", type=int, metavar="U", help="shortcut for world.num_uavs")
    g.add_argument("--aps", type=int, metavar="N", help="shortcut for world.num_aps")
    g.add_argument("--seed", type=int, help="shortcut for world.seed (scenario and policy seed)")


def scenario_from_args(args) -> WpmecConfig:
    overrides = list(args.overrides)
    for opt, key in (("devices", "world.num_devices"), ("uavs", "world.num_uavs"),
                     ("aps", "world.num_aps"), ("seed", "world.seed")):
        if getattr(args, opt, None) is not None:
            overrides.append(f"{key}={getattr(args, opt)}")
    return load_config(args.config, overrides)


def _run_dir(name: str | None, algorithm: str) -> Path:
    name = name or time.strftime(f"{algorithm}-%Y%m%d-%H%M%S")
    return Path("runs") / name


def cmd_run(args) -> int:
    if not args.headless:
        from .run_graph import run_graph
        return run_graph(args, scenario_from_args(args), _run_dir(args.name, args.algorithm))
    if args.drop or args.delay or args.jitter:
        raise ConfigError("--drop/--delay/--jitter: messages are lost or late only on the node "
                          "graph, not with --headless")
    from .algorithms import make_algorithm
    from .policy import single_thread_inference
    from .rollout import run_headless, summarize_envs
    single_thread_inference()
    from wpmec_sim.metrics import format_summary
    cfg = scenario_from_args(args)
    policy, device_scheduler = make_algorithm(args.algorithm, cfg, args.model)
    out = _run_dir(args.name, args.algorithm)
    bar = _progress(args.slots, "slots")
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
    doc = {"mode": "headless", "algorithm": args.algorithm, "slots": args.slots,
           "wall_time_s": wall, "config": to_dict(cfg), "summary": summary,
           "per_slot": per_env[0]}
    (out / "summary.json").write_text(json.dumps(doc, indent=1))
    print(format_summary(summary, f"wpmec run: {args.algorithm}, M={cfg.world.num_devices}, "
                         f"U={cfg.world.num_uavs}, APs={cfg.world.num_aps}, seed "
                         f"{cfg.world.seed}, {args.slots} slots (headless, {wall:.2f} s)"))
    print(f"  written                    {out / 'summary.json'}")
    return 0


def cmd_config(args) -> int:
    if args.show:
        import yaml
        cfg = scenario_from_args(args)
        print(yaml.safe_dump(to_dict(cfg), sort_keys=False), end="")
    else:
        for name, default, rng, doc in describe(WpmecConfig):
            print(f"{name:<36} {default!r:<22} {rng:<18} {doc}")
    return 0


def _progress(total: int, unit: str):
    from tqdm import tqdm
    return tqdm(total=total, unit=unit, dynamic_ncols=True, leave=False,
                disable=not sys.stderr.isatty())


def build_parser() -> argparse.ArgumentParser:
    from .algorithms import algorithm_names
    p = argparse.ArgumentParser(prog="wpmec", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    r = sub.add_parser("run", help="run a scenario and print its summary",
                       description="Run a scenario for --slots slots and write "
                       "runs/<name>/summary.json (the summary and the per-slot metrics).")
    add_scenario_options(r)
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

    c = sub.add_parser("config", help="list every parameter, or --show the resolved scenario")
    add_scenario_options(c)
    c.add_argument("--show", action="store_true", help="print the resolved scenario as YAML")
    c.set_defaults(func=cmd_config)

    from .distral.train_cli import add_train_parser
    add_train_parser(sub)
    from .introspect import add_introspection_parsers; add_introspection_parsers(sub)
    from .bag_cli import add_bag_parser
    add_bag_parser(sub)
    from .experiments import add_experiments_parser
    add_experiments_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "slots", 1) is not None and getattr(args, "slots", 1) < 1:
        parser.error(f"--slots = {args.slots}: must be at least 1")
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"wpmec: invalid configuration: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
