"""What several ``wpmec`` commands share: the scenario options and the progress bar."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from tqdm import tqdm

from wpmec_sim import kernels
from wpmec_sim.config import WpmecConfig, load_config

#: shortcut option -> scenario key (``wpmec run --devices 60``, ``ros2 launch ... devices:=60``)
SCENARIO_SHORTCUTS = {"devices": "world.num_devices", "uavs": "world.num_uavs",
                      "aps": "world.num_aps", "seed": "world.seed"}
_SHORTCUT_HELP = {"devices": ("M", "shortcut for world.num_devices"),
                  "uavs": ("U", "shortcut for world.num_uavs"),
                  "aps": ("N", "shortcut for world.num_aps"),
                  "seed": (None, "shortcut for world.seed (scenario and policy seed)")}


def add_scenario_options(p: argparse.ArgumentParser) -> None:
    """Options shared by every command that builds a scenario."""
    g = p.add_argument_group("scenario")
    g.add_argument("--config", metavar="YAML", help="scenario file (sections as in "
                   "`wpmec config --show`); defaults are model.md's")
    g.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override one parameter, e.g. --set world.num_devices=60 (repeatable)")
    for opt in SCENARIO_SHORTCUTS:
        metavar, text = _SHORTCUT_HELP[opt]
        g.add_argument(f"--{opt}", type=int, metavar=metavar, help=text)


def add_cpu_kernels_option(p: argparse.ArgumentParser) -> None:
    """--cpu-kernels, for the commands whose floats a card or a results table records (main()
    starts the process over with the kernels' environment: wpmec_sim/kernels.py)."""
    p.add_argument("--cpu-kernels", choices=kernels.KERNELS, default="native",
                   help="SIMD kernels of numpy and torch: native (what the CPU offers, default) "
                   "or avx2 (an AVX-512 machine computes the AVX2 machines' floats, byte for "
                   "byte; a card records it)")


def scenario_overrides(overrides: list[str], shortcuts: dict) -> list[str]:
    """``overrides`` plus key=value for every shortcut given (None or '' = not given)."""
    out = list(overrides)
    for opt, key in SCENARIO_SHORTCUTS.items():
        value = shortcuts.get(opt)
        if value is not None and value != "":
            out.append(f"{key}={value}")
    return out


def scenario_from_args(args) -> WpmecConfig:
    shortcuts = {opt: getattr(args, opt, None) for opt in SCENARIO_SHORTCUTS}
    return load_config(args.config, scenario_overrides(args.overrides, shortcuts))


def run_dir(name: str | None, algorithm: str) -> Path:
    """runs/<name>, by default runs/<algorithm>-<time>."""
    return Path("runs") / (name or time.strftime(f"{algorithm}-%Y%m%d-%H%M%S"))


def progress(total: int, unit: str):
    """A progress bar on a terminal, nothing otherwise."""
    return tqdm(total=total, unit=unit, dynamic_ncols=True, leave=False,
                disable=not sys.stderr.isatty())
