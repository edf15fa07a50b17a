"""Run supervision: ``wpmec run`` on the node graph: start the nodes, follow the metrics, restart
a node that dies, stop, summarise."""
from __future__ import annotations

import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import MetricsMsg
from wpmec_sim.metrics import format_summary

from .cli.common import progress
from .graph import Graph, RunOptions, free_domain_id


#: restarts of one node within a run before ``wpmec run`` gives up on it
MAX_RESTARTS = 5


def _supervise(graph: Graph, restarts: dict[str, int], bar) -> bool:
    """Restart every node that died (a crash, a kill -9), as a container's restart policy
    would: the decision nodes rejoin, the simulator resumes from its checkpoint, the recorder
    continues its bag. False when one must not be restarted: it refused its parameters (exit
    code 2, it would refuse them again) or it died MAX_RESTARTS times."""
    for name, code in graph.failed().items():
        if code == 2 or restarts.get(name, 0) >= MAX_RESTARTS:
            return False
        restarts[name] = restarts.get(name, 0) + 1
        bar.write(f"wpmec run: {name} exited with code {code}; restarting it "
                  f"({restarts[name]}/{MAX_RESTARTS})")
        graph.restart(name)
    return True


def _follow_metrics(domain_id: int, total: int, graph: Graph, bar,
                    restarts: dict[str, int] | None) -> None:
    """Show progress from /wpmec/metrics until the simulator exits (its slots are done).
    With ``restarts`` (a dict to fill), a node that dies is restarted (``_supervise``)."""
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("wpmec_run_monitor", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    seen = {"n": 0, "eff": 0.0}

    def on_metrics(msg):
        try:
            m = MetricsMsg.from_msg(msg)
        except ValueError:
            return
        seen["n"] += 1
        seen["eff"] += m["efficiency"]
        bar.set_postfix_str(f"eff {seen['eff'] / seen['n'] / 1e6:.2f} Mbit/J, "
                            f"misses {int(m['deadline_misses'])}")
        if m.slot + 1 > bar.n:   # by slot index: a resumed slot is not counted twice
            bar.update(m.slot + 1 - bar.n)

    t = T.topic(T.METRICS)
    node.create_subscription(t.msg_class, t.name, on_metrics, t.qos)
    try:
        while graph.procs["simulator"].poll() != 0:
            executor.spin_once(timeout_sec=0.1)
            if graph.failed() and (restarts is None or not _supervise(graph, restarts, bar)):
                break
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def _fresh_bag_dir(bag_dir: Path) -> None:
    """Make way for this run's bag: a previous run of the same name is replaced (as its
    summary.json is); anything that is not a bag is left alone and refused."""
    if not bag_dir.exists():
        return
    if bag_dir.is_dir() and all(p.name == "metadata.yaml" or ".mcap" in p.name
                                or p.name.startswith(".") for p in bag_dir.iterdir()):
        shutil.rmtree(bag_dir)
        return
    raise SystemExit(f"wpmec run: {bag_dir} exists and is not a bag; move it away or use "
                     f"--no-record")


def _stop_recorder(graph: Graph, bag_dir: Path) -> str | None:
    """Let the recorder end with the run (it closes the bag once it has the last slot, and the
    simulator waited for that), SIGINT it if it has not (it drains, closes, exits); an error
    text or None."""
    if graph.wait("recorder", timeout=15) is None:
        graph.kill("recorder", signal.SIGINT)
    code = graph.procs["recorder"].returncode
    if code != 0:
        return f"the recorder exited with code {code}:\n{graph.log_tail('recorder')}"
    if not (bag_dir / "metadata.yaml").is_file():
        return f"the recorder did not close {bag_dir}"
    return None


def run_graph(cfg, opt: RunOptions, run_dir: Path, *, restart: bool = True) -> int:
    """Run ``opt.slots`` slots of ``cfg`` through the node graph: start the nodes, follow the
    metrics (restarting a node that dies unless ``restart`` is false), close the bag, write and
    print the summary. The exit status: 0, or 1 when a node failed or the bag did not close."""
    bag_dir = Path(opt.bag_dir)
    if opt.record:
        _fresh_bag_dir(bag_dir)
    domain = free_domain_id()
    print(f"wpmec run: starting the graph on ROS_DOMAIN_ID {domain} (logs, params and outputs in "
          f"{run_dir}/)", flush=True)
    bar = progress(opt.slots, "slots")
    t0 = time.perf_counter()
    with Graph(cfg, opt, run_dir, domain) as graph:
        graph.start()
        restarts = {} if restart else None
        _follow_metrics(domain, opt.slots, graph, bar, restarts)
        graph.wait("simulator", timeout=30)
        bar.close()
        failed = graph.failed()
        record_error = _stop_recorder(graph, bag_dir) if opt.record and not failed else None
    wall = time.perf_counter() - t0
    if failed:
        for name, code in failed.items():
            print(f"wpmec run: node {name} exited with code {code}:\n{graph.log_tail(name)}",
                  file=sys.stderr)
        return 1
    if record_error:
        print(f"wpmec run: {record_error}", file=sys.stderr)
        return 1
    summary_path = Path(opt.summary_path)
    doc = json.loads(summary_path.read_text())
    doc.update({"algorithm": opt.algorithm, "slots": opt.slots, "wall_time_s": wall,
                "ros_domain_id": domain, "rate": opt.rate, "restarts": restarts or {}})
    summary_path.write_text(json.dumps(doc, indent=1))
    print(format_summary(doc["summary"], f"wpmec run: {opt.algorithm}, M={cfg.world.num_devices}"
                         f", U={cfg.world.num_uavs}, APs={cfg.world.num_aps}, seed "
                         f"{cfg.world.seed}, {opt.slots} slots through the node graph "
                         f"(ROS_DOMAIN_ID {domain}, {wall:.1f} s, "
                         f"{opt.slots / wall:.0f} slots/s)"))
    print(f"  written                    {summary_path}")
    if opt.record:
        print(f"  recorded                   {bag_dir} (wpmec bag info {bag_dir})")
    return 0
