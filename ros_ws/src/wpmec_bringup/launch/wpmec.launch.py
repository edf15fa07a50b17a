"""``ros2 launch wpmec_bringup wpmec.launch.py``: the node graph of ``wpmec run``, on a full install.

It starts the nodes of ``wpmec_bringup.graph.NODES`` (plus the recorder with ``record:=true``)
with the parameters of ``graph.node_parameters()``, written to ``<run_dir>/params.yaml`` exactly
as ``wpmec run`` writes them, and ends the launch when the simulator exits (its slots are done).
The node list and the parameters come from ``graph`` at launch time, so this file states nothing
twice. Arguments (``ros2 launch wpmec_bringup wpmec.launch.py --show-args``):

* the scenario: ``config`` (a scenario YAML, as ``wpmec run --config``), ``set`` (space-separated
  ``key=value`` overrides), ``devices``, ``uavs``, ``aps``, ``seed``;
* the run: every field of ``graph.RunOptions`` but ``summary_path`` and ``faults`` (``algorithm``, ``model_dir``,
  ``rate``, ``decision_timeout``, ``slots``, ``visualization``, ``record`` (default true, as
  ``wpmec run``), ``bag_dir``, ...), and ``run_dir`` (default ``runs/launch-<time>``;
  ``params.yaml``, ``summary.json`` and, recording, the bag ``bag/`` go there).

``launch`` and ``launch_ros`` are imported inside the functions: the project's tests load this
file without them (they are not installable on machines without a full ROS 2 install).
"""
from __future__ import annotations

import dataclasses
import time
import typing
from pathlib import Path

from wpmec_bringup.cli.common import SCENARIO_SHORTCUTS, scenario_overrides
from wpmec_bringup.graph import RunOptions, node_parameters, nodes_for
from wpmec_sim.config import load_config

# faults (the fault injector, a test tool of `wpmec run --drop/--delay`) is not a launch argument
_RUN_FIELDS = {f.name: f for f in dataclasses.fields(RunOptions)
               if f.name not in ("summary_path", "faults")}
_SCENARIO_ARGS = {"config": "", "set": "", **{opt: "" for opt in SCENARIO_SHORTCUTS}}


def _text(value) -> str:
    return str(value).lower() if isinstance(value, bool) else str(value)


#: launch argument -> default (launch arguments are strings): RunOptions' defaults, but records
#: like `wpmec run` (which has --no-record); tests/unit/test_package_files.py compares the two.
DEFAULTS: dict[str, str] = {
    **_SCENARIO_ARGS,
    **{name: _text(f.default) for name, f in _RUN_FIELDS.items()},
    "record": "true",
    "run_dir": "",
}
_DESCRIPTIONS = {
    "config": "scenario YAML file (as wpmec run --config); '' = model.md defaults",
    "set": "space-separated key=value scenario overrides, e.g. 'world.num_devices=60'",
    **{opt: f"shortcut for {key}" for opt, key in SCENARIO_SHORTCUTS.items()},
    "run_dir": "where params.yaml and summary.json go (default runs/launch-<time>)",
    "bag_dir": "with record:=true: the bag directory (default: run_dir/bag)",
}


def _convert(name: str, text: str):
    kind = typing.get_type_hints(RunOptions)[name]
    if kind is bool:
        low = text.strip().lower()
        if low not in ("true", "false", "1", "0"):
            raise ValueError(f"launch argument {name}:={text!r}: expected true or false")
        return low in ("true", "1")
    return kind(text)


def run_options(args: dict[str, str]) -> tuple[object, RunOptions, Path]:
    """(scenario config, RunOptions, run directory) from launch arguments (strings)."""
    overrides = scenario_overrides([o for o in args.get("set", "").split() if o], args)
    cfg = load_config(args.get("config") or None, overrides)
    run_dir = Path(args.get("run_dir") or time.strftime("runs/launch-%Y%m%d-%H%M%S"))
    values = {name: _convert(name, args.get(name, DEFAULTS[name])) for name in _RUN_FIELDS}
    if values["record"] and not values["bag_dir"]:
        values["bag_dir"] = str(run_dir / "bag")
    opt = RunOptions(summary_path=str(run_dir / "summary.json"), **values)
    return cfg, opt, run_dir


def graph_nodes(args: dict[str, str]) -> list[dict]:
    """The nodes to launch: [{package, executable, name, parameters}] in graph order."""
    cfg, opt, _ = run_options(args)
    params = node_parameters(cfg, opt)
    return [{"package": s.package, "executable": s.executable, "name": s.name,
             "parameters": params[s.name]} for s in nodes_for(opt)]


def _launch_nodes(context, *_, **__):
    from launch.actions import Shutdown
    from launch_ros.actions import Node
    from wpmec_sim.ros_params import write_params_file

    args = dict(DEFAULTS, **{k: v for k, v in context.launch_configurations.items()
                             if k in DEFAULTS})
    cfg, opt, run_dir = run_options(args)
    run_dir.mkdir(parents=True, exist_ok=True)
    params_file = write_params_file(run_dir / "params.yaml", node_parameters(cfg, opt))
    nodes = []
    for spec in nodes_for(opt):
        extra = {"on_exit": Shutdown(reason="the simulator finished its slots")} \
            if spec.name == "simulator" else {}
        nodes.append(Node(package=spec.package, executable=spec.executable, name=spec.name,
                          parameters=[str(params_file)], output="screen", **extra))
    return nodes


def generate_launch_description():
    from launch import LaunchDescription
    from launch.actions import DeclareLaunchArgument, OpaqueFunction

    declared = [DeclareLaunchArgument(name, default_value=default,
                                      description=_DESCRIPTIONS.get(name, f"graph.RunOptions.{name}"))
                for name, default in DEFAULTS.items()]
    return LaunchDescription([*declared, OpaqueFunction(function=_launch_nodes)])
