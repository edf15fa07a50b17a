"""``wpmec config``: every parameter with its default, range and meaning, or the resolved
scenario as YAML."""
from __future__ import annotations

import yaml

from wpmec_sim.config import WpmecConfig, describe, to_dict

from .common import add_scenario_options, scenario_from_args


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(name, help=help)
    add_scenario_options(p)
    p.add_argument("--show", action="store_true", help="print the resolved scenario as YAML")
    p.set_defaults(func=cmd_config)


def cmd_config(args) -> int:
    if args.show:
        print(yaml.safe_dump(to_dict(scenario_from_args(args)), sort_keys=False), end="")
    else:
        for name, default, rng, doc in describe(WpmecConfig):
            print(f"{name:<36} {default!r:<22} {rng:<18} {doc}")
    return 0
