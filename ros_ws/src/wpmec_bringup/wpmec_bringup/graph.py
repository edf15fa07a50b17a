"""The node graph as data: which nodes a run starts, with which parameters — stated once.

``wpmec run`` starts these as separate processes; ``launch/wpmec.launch.py`` (for a full ROS 2
install) is checked against the same list by a test.
"""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.middleware import middleware_environment
from wpmec_scheduler.algorithms import ALGORITHMS
from wpmec_sim.checkpoint import remove_checkpoint
from wpmec_sim.config import WpmecConfig, flatten, to_dict
from wpmec_sim.faults import FaultParams
from wpmec_sim.ros_params import write_params_file


@dataclass(frozen=True)
class NodeSpec:
    package: str      # ROS package (ros2 run <package> <executable>)
    executable: str   # console script / installed executable name
    name: str         # node name (the params-file key)
    module: str       # python -m entry here


NODES = (
    NodeSpec("wpmec_sim", "simulator", "simulator", "wpmec_sim.simulator_node"),
    NodeSpec("wpmec_scheduler", "device_scheduler", "device_scheduler",
             "wpmec_scheduler.device_scheduler_node"),
    NodeSpec("wpmec_scheduler", "policy", "policy", "wpmec_scheduler.policy_node"),
)
RECORDER = NodeSpec("wpmec_sim", "recorder", "recorder", "wpmec_sim.recorder_node")
FAULT_INJECTOR = NodeSpec("wpmec_sim", "fault_injector", "fault_injector",
                          "wpmec_sim.fault_injector_node")


@dataclass(frozen=True)
class RunOptions:
    algorithm: str = "mural"
    device_side: str = ""      # "" = the algorithm's own (AlgorithmSpec.device_side)
    model_dir: str = ""
    rate: float = 0.0
    decision_timeout: float = 2.0
    slots: int = 300
    summary_path: str = ""
    visualization: bool = True
    record: bool = False
    bag_dir: str = ""
    bag_chunk_size: int = 0   # recorder's MCAP chunk size; 0 = its default
    record_topics: str = ""   # recorder's topics ('' = all of the run)
    checkpoint_path: str = ""  # simulator's checkpoint ('' = none); a restarted one resumes
    faults: FaultParams | None = None   # a lossy link for the decisions (fault_injector)
    # more /wpmec/state subscribers (a test's observer) that the simulator waits for before slot 0
    extra_state_subscribers: int = 0
    # the nodes that follow the run stay up when it ends, for the simulator's next world
    stay_up: bool = False


def node_parameters(cfg: WpmecConfig, opt: RunOptions) -> dict[str, dict]:
    """Every node's parameters for one run (the content of its params file)."""
    side = opt.device_side or ALGORITHMS[opt.algorithm].device_side
    scenario = flatten(cfg)
    params = {
        "simulator": {**scenario, "sim.rate": opt.rate, "sim.decision_timeout": opt.decision_timeout,
                      "sim.slots": opt.slots, "sim.summary_path": opt.summary_path,
                      "sim.checkpoint": opt.checkpoint_path,
                      "sim.visualization": opt.visualization,
                      "sim.expect_nodes": (3 if opt.record else 2) + opt.extra_state_subscribers,
                      "sim.expect_recorders": 1 if opt.record else 0},
        "device_scheduler": {**scenario, "scheduler.device_side": side},
        "policy": {**scenario, "policy.algorithm": opt.algorithm, "policy.model_dir": opt.model_dir},
    }
    if opt.record:
        params["recorder"] = {"num_uavs": cfg.world.num_uavs, "bag_dir": opt.bag_dir,
                              "algorithm": opt.algorithm, "device_side": side,
                              "scenario": yaml.safe_dump(to_dict(cfg), sort_keys=False)}
        if opt.bag_chunk_size:
            params["recorder"]["chunk_size"] = opt.bag_chunk_size
        if opt.record_topics:
            params["recorder"]["topics"] = opt.record_topics
    if opt.stay_up:
        for name in params:
            if name != "simulator":
                params[name]["stay_up"] = True
    if opt.faults is not None:
        params["fault_injector"] = {
            **flatten(opt.faults), "slot_length": cfg.world.slot_length,
            "summary_path": str(Path(opt.summary_path).with_name("faults.json"))
            if opt.summary_path else "", **({"stay_up": True} if opt.stay_up else {})}
    return params


def node_arguments(opt: RunOptions) -> dict[str, list[str]]:
    """ROS arguments beyond the params file: with a fault injector, each decision node
    publishes its decision to the injector's input instead (a remapping)."""
    if opt.faults is None:
        return {}
    # the injector's topic names live with the node (rclpy): imported only with faults
    from wpmec_sim.fault_injector_node import DECISION_TOPICS, injected_topic
    return {T.topic(name).publisher: ["-r", f"{name}:={injected_topic(name)}"]
            for name in DECISION_TOPICS}


def nodes_for(opt: RunOptions) -> list[NodeSpec]:
    return (list(NODES) + ([RECORDER] if opt.record else [])
            + ([FAULT_INJECTOR] if opt.faults is not None else []))


def free_domain_id() -> int:
    """ROS_DOMAIN_ID of the environment if set, else a random one in 100..199."""
    env = os.environ.get("ROS_DOMAIN_ID")
    return int(env) if env not in (None, "") else random.SystemRandom().randint(100, 199)


def graph_environment(domain_id: int) -> dict[str, str]:
    env = middleware_environment(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    env.pop("_ROS_WHEELS_BOOTSTRAP_COMPLETE", None)
    return env


class Graph:
    """The processes of one run; a context manager that always stops what it started."""

    def __init__(self, cfg: WpmecConfig, opt: RunOptions, run_dir: Path, domain_id: int,
                 *, executables: dict[str, str] | None = None,
                 wrappers: dict[str, list[str]] | None = None,
                 node_env: dict[str, dict[str, str]] | None = None):
        """``executables``: node name -> installed executable (default ``python -m module``);
        ``wrappers``: node name -> a command prefix (e.g. ``ip netns exec <ns>``);
        ``node_env``: node name -> extra environment variables of that process."""
        self.cfg, self.opt, self.run_dir, self.domain_id = cfg, opt, Path(run_dir), domain_id
        self.executables = executables or {}
        self.wrappers = wrappers or {}
        self.node_env = node_env or {}
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, Path] = {}

    def command(self, spec: NodeSpec, params_file: Path) -> list[str]:
        exe = self.executables.get(spec.name)
        head = [exe] if exe else [sys.executable, "-m", spec.module]
        return (list(self.wrappers.get(spec.name, ())) + head
                + ["--ros-args", "--params-file", str(params_file)]
                + node_arguments(self.opt).get(spec.name, []))

    def start(self, names: list[str] | None = None) -> None:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if not self.procs and self.opt.checkpoint_path:
            # A new run is a new world; only a restart within this run resumes.
            remove_checkpoint(self.opt.checkpoint_path)
        params_file = write_params_file(self.run_dir / "params.yaml",
                                        node_parameters(self.cfg, self.opt))
        env = graph_environment(self.domain_id)
        for spec in nodes_for(self.opt):
            if names is not None and spec.name not in names:
                continue
            log = self.run_dir / f"{spec.name}.log"
            mode = "a" if spec.name in self.logs else "w"   # a restart appends to the log
            self.logs[spec.name] = log
            self.procs[spec.name] = subprocess.Popen(
                self.command(spec, params_file), env={**env, **self.node_env.get(spec.name, {})},
                stdout=log.open(mode), stderr=subprocess.STDOUT, start_new_session=True)

    def restart(self, name: str) -> None:
        self.start([name])

    def kill(self, name: str, sig=signal.SIGKILL) -> None:
        p = self.procs.get(name)
        if p is not None and p.poll() is None:
            p.send_signal(sig)
            p.wait(timeout=10)

    def wait(self, name: str, timeout: float) -> int | None:
        try:
            return self.procs[name].wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            return None

    def failed(self) -> dict[str, int]:
        """Processes that exited with an error."""
        return {n: p.returncode for n, p in self.procs.items()
                if p.poll() is not None and p.returncode not in (0, None)}

    def stop(self, timeout: float = 10.0) -> None:
        """SIGINT every process, then SIGKILL what is still alive after ``timeout``."""
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        end = time.monotonic() + timeout
        for p in self.procs.values():
            try:
                p.wait(timeout=max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()

    def log_tail(self, name: str, lines: int = 20) -> str:
        try:
            return "\n".join(self.logs[name].read_text().splitlines()[-lines:])
        except (KeyError, OSError):
            return ""

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
