"""What the device-scheduler and policy nodes share: parameters, start-up and spinning."""
from __future__ import annotations

import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.parameter import Parameter

from wpmec_sim.config import ConfigError, WpmecConfig
from wpmec_sim.ros_params import declare_dataclass, read_dataclass


def declare_scenario(node) -> WpmecConfig:
    """Declare the scenario parameters, read and validate them; use simulation time."""
    declare_dataclass(node, WpmecConfig)
    if not node.has_parameter("use_sim_time"):
        node.declare_parameter("use_sim_time", True)
    node.set_parameters([Parameter("use_sim_time", value=True)])
    return read_dataclass(node, WpmecConfig)


def run_node(factory, name: str, args=None) -> None:
    """rclpy.init, build the node, spin until SIGINT/SIGTERM, always try_shutdown."""
    rclpy.init(args=args)
    node = None
    try:
        node = factory()
        rclpy.spin(node)
    except ConfigError as exc:
        print(f"{name}: invalid parameter: {exc}", file=sys.stderr)
        sys.exit(2)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            log_drops(node)
            node.destroy_node()
        rclpy.try_shutdown()


def log_drops(node) -> None:
    """At exit, one line with the malformed/stale messages the node dropped, per topic, and one
    with what it published (its single output topic, ``node.pub``)."""
    # print, not the logger: the context may already be shut down after SIGINT
    guard = getattr(node, "guard", None)
    if guard is not None:
        print(f"[{node.get_name()}] dropped messages: {guard.total} {guard.summary()}",
              flush=True)
    if hasattr(node, "published"):
        print(f"[{node.get_name()}] published {node.published} messages on "
              f"{node.pub.topic_name}", flush=True)
