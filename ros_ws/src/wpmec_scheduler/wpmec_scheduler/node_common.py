"""What the device-scheduler and policy nodes share: the scenario parameters and sim time."""
from __future__ import annotations

from rclpy.parameter import Parameter

from wpmec_sim.config import WpmecConfig
from wpmec_sim.node_main import run_node  # noqa: F401  (the nodes' main)
from wpmec_sim.ros_params import declare_dataclass, read_dataclass


def declare_scenario(node) -> WpmecConfig:
    """Declare the scenario parameters, read and validate them; use simulation time."""
    declare_dataclass(node, WpmecConfig)
    if not node.has_parameter("use_sim_time"):
        node.declare_parameter("use_sim_time", True)
    node.set_parameters([Parameter("use_sim_time", value=True)])
    return read_dataclass(node, WpmecConfig)


def declare_node(node, params_cls, prefix: str):
    """The scenario and the node's own parameters (``prefix`` + field), both validated."""
    from wpmec_sim.config import validate
    from wpmec_sim.ros_params import declare_dataclass, read_dataclass
    cfg = declare_scenario(node)
    declare_dataclass(node, params_cls, prefix)
    params = read_dataclass(node, params_cls, prefix)
    validate(params)
    return cfg, params
