"""``wpmec run`` on the node graph: start the nodes, follow the metrics, stop, summarise."""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from wpmec_sim.metrics import format_summary

from .graph import Graph, RunOptions, free_domain_id


def _follow_metrics(domain_id: int, total: int, graph: Graph, bar) -> None:
    """Show progress from /wpmec/metrics until the simulator exits (its slots are done)."""
    import os
    os.environ["ROS_DOMAIN_ID"] = str(domain_id)
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from wpmec_msgs_py import topics as T
    from wpmec_msgs_py.contract import MetricsMsg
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
        bar.update(1)

    t = T.topic(T.METRICS)
    node.create_subscription(t.msg_class, t.name, on_metrics, t.qos)
    try:
        while graph.procs["simulator"].poll() is None:
            executor.spin_once(timeout_sec=0.1)
            if graph.failed():
                break
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def run_graph(args, cfg, run_dir: Path) -> int:
    from .cli import _progress
    opt = RunOptions(algorithm=args.algorithm, model_dir=args.model or "", rate=args.rate,
                     decision_timeout=args.deadline, slots=args.slots,
                     summary_path=str(run_dir / "summary.json"), visualization=not args.no_viz)
    domain = free_domain_id()
    bar = _progress(args.slots, "slots")
    t0 = time.perf_counter()
    with Graph(cfg, opt, run_dir, domain) as graph:
        graph.start()
        _follow_metrics(domain, args.slots, graph, bar)
        graph.wait("simulator", timeout=30)
        bar.close()
        failed = graph.failed()
    wall = time.perf_counter() - t0
    if failed:
        for name, code in failed.items():
            print(f"wpmec run: node {name} exited with code {code}:\n{graph.log_tail(name)}",
                  file=sys.stderr)
        return 1
    doc = json.loads((run_dir / "summary.json").read_text())
    doc.update({"algorithm": args.algorithm, "slots": args.slots, "wall_time_s": wall,
                "ros_domain_id": domain, "rate": args.rate})
    (run_dir / "summary.json").write_text(json.dumps(doc, indent=1))
    print(format_summary(doc["summary"], f"wpmec run: {args.algorithm}, M={cfg.world.num_devices}"
                         f", U={cfg.world.num_uavs}, APs={cfg.world.num_aps}, seed "
                         f"{cfg.world.seed}, {args.slots} slots through the node graph "
                         f"(ROS_DOMAIN_ID {domain}, {wall:.1f} s, "
                         f"{args.slots / wall:.0f} slots/s)"))
    print(f"  written                    {run_dir / 'summary.json'}")
    return 0
