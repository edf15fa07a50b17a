"""The ``wpmec`` command: run, config, train, experiments, ablation, bag, node and topic.

One module per command (``cli/<module>.py`` with ``register(subparsers, name, help)``); the
dispatch table below names them, and only the module of the command that runs is imported, so
that ``wpmec --help`` and the light commands load neither torch nor rclpy's executors. Every
subcommand refuses a bad configuration before it starts, with the field and the range.
"""
from __future__ import annotations

import argparse
import importlib
import sys

from wpmec_sim import kernels
from wpmec_sim.config import ConfigError

#: command -> (module of this package, one-line help)
COMMANDS = {
    "run": ("run", "run a scenario through the node graph (or --headless) and print its "
                   "summary"),
    "config": ("config", "list every parameter, or --show the resolved scenario"),
    "train": ("train", "train a learned UAV side (MURAL, TEAM, SCR) and write a model "
                       "directory"),
    "experiments": ("experiments", "run the sweeps of model.md section 9"),
    "ablation": ("ablation", "MURAL's switches beyond the paper, each turned off, over "
                             "training seeds"),
    "bag": ("bag", "recorded runs: info, play, compare, export, recover, whatif"),
    "node": ("introspection", "inspect the nodes of the ROS 2 graph (like ros2 node)"),
    "topic": ("introspection", "inspect the topics of the ROS 2 graph (like ros2 topic)"),
}


def build_parser(only: set[str] | None = None) -> argparse.ArgumentParser:
    """The parser with every command listed; the options of the commands in ``only`` (default:
    all) are registered, which imports their modules, the others are listed by name only."""
    p = argparse.ArgumentParser(prog="wpmec", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, (module, text) in COMMANDS.items():
        if only is None or name in only:
            importlib.import_module(f"{__name__}.{module}").register(sub, name, text)
        else:
            sub.add_parser(name, help=text)
    return p


def main(argv: list[str] | None = None) -> int:
    from_command_line = argv is None
    argv = sys.argv[1:] if argv is None else list(argv)
    command = next((a for a in argv if not a.startswith("-")), None)
    parser = build_parser({command} & set(COMMANDS))
    args = parser.parse_args(argv)
    # before anything computes: numpy reads its kernel settings when it is imported, so the
    # process starts over with them (not a caller's process: main(argv) from Python)
    kind = getattr(args, "cpu_kernels", "native")
    if kernels.needs_restart(kind):
        why = kernels.unavailable(kind)
        if why:
            parser.error(f"--cpu-kernels {kind}: {why}; use native")
        if not from_command_line:
            parser.error(f"--cpu-kernels {kind}: the kernels are set when a process starts; "
                         "run wpmec as a command, or set wpmec_sim.kernels.LIBRARY_ENV's "
                         "variables before Python starts")
        kernels.reexec(kind, argv, __name__)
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
