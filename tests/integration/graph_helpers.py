"""Small helpers shared by the tests that start ROS 2 processes."""
import json
import time
from pathlib import Path

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.metrics import WALL_TIME_KEYS

# Per-slot keys of the graph that the headless loop does not have (wall time, deadlines).
GRAPH_ONLY = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}


def wait_for(pred, timeout, step=0.02):
    """Poll ``pred`` until it is true or ``timeout`` seconds pass; returns its last value."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(step)
    return bool(pred())


class SlotWatcher:
    """Follows /wpmec/metrics from the test process on its own context: ``slots`` finished (from
    the slot index the message carries, so a late match does not shift it), the cumulative
    ``missed``, and ``seen``: (receive time, slot, missed in that slot) of every message, the time
    in ``time.time()`` seconds like the stamps of the nodes' log lines."""

    def __init__(self, domain):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from wpmec_msgs_py import topics as T
        from wpmec_msgs_py.contract import MetricsMsg
        self._rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = rclpy.create_node("slot_watcher", context=self.ctx)
        self.slots, self.missed = 0, 0
        self.seen: list[tuple[float, int, int]] = []
        self.sent: list[tuple[int, int]] = []    # (the simulator's send time in ns, slot)
        t = T.topic(T.METRICS)

        def on_metrics(msg, info):
            m = MetricsMsg.from_msg(msg)
            self.slots = m.slot + 1
            self.missed = int(m["deadline_misses"])
            self.seen.append((time.time(), m.slot, int(m["missed"])))
            self.sent.append((info["source_timestamp"], m.slot))
        self.node.create_subscription(t.msg_class, t.name, on_metrics, t.qos)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def slot_at(self, t_ns: int) -> int:
        """The last slot the simulator had finished at ``t_ns`` (``time.time_ns()``), by the
        send times of its metrics: what ``slots - 1`` reads only when this watcher's executor
        keeps up, which under load it does not (it takes the messages in bursts)."""
        return max((slot for sent, slot in self.sent if sent <= t_ns), default=-1)

    def until(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end and not pred():
            self.executor.spin_once(timeout_sec=0.05)
        return pred()

    def spin_for(self, seconds):
        self.until(lambda: False, seconds)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.ctx)


def graph_summary(graph, summary_path, timeout=120):
    """Wait for the simulator to finish its slots; its summary.json (fails with its log tail)."""
    code = graph.wait("simulator", timeout)
    assert code == 0, f"simulator exit {code}:\n{graph.log_tail('simulator')}"
    return json.loads(Path(summary_path).read_text())


def assert_matches_headless(doc, cfg, algorithm, slots):
    """The graph's per-slot metrics (``doc``: its summary.json) equal the headless run's, slot
    for slot and key for key (exact equality, as in test_graph.py)."""
    policy, side = make_algorithm(algorithm, cfg)
    headless = run_headless(cfg, policy, side, slots)[0]
    assert len(doc["per_slot"]) == slots
    for g, h in zip(doc["per_slot"], headless):
        for k in g:
            if k not in GRAPH_ONLY:
                assert g[k] == h[k], (g["slot"], k, g[k], h[k])
