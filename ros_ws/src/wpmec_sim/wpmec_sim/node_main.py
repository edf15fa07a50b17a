"""The main() of every wpmec node: init, spin, report what was dropped and published, shut down."""
from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException

from .config import ConfigError


def run_node(factory, name: str, args=None, spin=rclpy.spin) -> None:
    """rclpy.init, build the node, ``spin(node)`` until done or SIGINT/SIGTERM (rclpy turns
    both into a shutdown of the context), report at exit, always try_shutdown. An invalid
    parameter ends the process with one line and exit code 2."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        spin(node)
    except ConfigError as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            at_exit = getattr(node, "at_exit", None)
            if at_exit is not None:
                at_exit()
            log_drops(node)
            node.destroy_node()
        rclpy.try_shutdown()


def log_drops(node) -> None:
    """At exit, one line with the malformed/stale messages the node dropped, per topic, and one
    per topic it published on: ``node.published`` is a count for its one publisher
    ``node.pub`` or a mapping topic -> count."""
    # print, not the logger: the context may already be shut down after SIGINT
    guard = getattr(node, "guard", None)
    if guard is not None:
        print(f"[{node.get_name()}] dropped messages: {guard.total} {guard.summary()}",
              flush=True)
    published = getattr(node, "published", None)
    if isinstance(published, int):
        published = {node.pub.topic_name: published}
    for topic, n in (published or {}).items():
        print(f"[{node.get_name()}] published {n} messages on {topic}", flush=True)
