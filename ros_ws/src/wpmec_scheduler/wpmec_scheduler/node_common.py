"""What the device-scheduler and policy nodes share: the scenario parameters and sim time, and
``DecisionNode``, which carries a protocol's answers (protocols.py) to the graph, follows the
run (a new world: a new protocol, counted in ``restarts``; the run's end: exit 0 unless
``stay_up``) and times its input handling (``latency_s`` on /diagnostics)."""
from __future__ import annotations

from rclpy.parameter import Parameter
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, InputGuard, StateMsg, UavDecisionMsg

from wpmec_sim.config import WpmecConfig, validate
from wpmec_sim.node_main import CountingPublisher, WpmecNode, run_node  # noqa: F401
from wpmec_sim.ros_params import declare_dataclass, read_dataclass

from .protocols import Answer, Drop, Publish

# The topic each contract message travels on (a dropped message is counted on its own topic).
_TOPIC_OF = {StateMsg: T.STATE, DeviceDecisionMsg: T.DEVICE_DECISION,
             UavDecisionMsg: T.UAV_DECISION}


def declare_scenario(node) -> WpmecConfig:
    """Declare the scenario parameters, read and validate them; use simulation time."""
    declare_dataclass(node, WpmecConfig)
    if not node.has_parameter("use_sim_time"):
        node.declare_parameter("use_sim_time", True)
    node.set_parameters([Parameter("use_sim_time", value=True)])
    return read_dataclass(node, WpmecConfig)


def declare_node(node, params_cls, prefix: str):
    """The scenario and the node's own parameters (``prefix`` + field), both validated."""
    cfg = declare_scenario(node)
    declare_dataclass(node, params_cls, prefix)
    params = read_dataclass(node, params_cls, prefix)
    validate(params)
    return cfg, params


class DecisionNode(WpmecNode):
    """A decision node: the scenario and its own parameters, an InputGuard, the publisher of its
    decision topic (``pub``, created by the node once its protocol exists), and ``carry_out``
    for the protocol's answers."""

    def __init__(self, name: str, params_cls, prefix: str):
        super().__init__(name)
        self.cfg, self.params = declare_node(self, params_cls, prefix)
        self.slot_length = self.cfg.world.slot_length
        self.guard = InputGuard(self.get_logger())
        self.pub: CountingPublisher | None = None
        self.protocol = None
        self.follow_run()

    def new_protocol(self, seed: int | None = None):
        """The node's protocol for a new world of seed ``seed`` (None: the scenario's), at start
        and on every new run id."""
        raise NotImplementedError

    def on_new_run(self, info) -> None:
        self.protocol = self.new_protocol(info.seed)

    def subscribe(self, name: str, callback) -> None:
        """Subscribe ``callback`` to the registry topic ``name`` (its type, subscriber QoS);
        its handling time counts into ``latency``."""
        t = T.topic(name)

        def timed(msg):
            with self.latency.time():
                callback(msg)
        self.create_subscription(t.msg_class, t.name, timed, t.subscriber_qos)

    def carry_out(self, answer: Answer) -> None:
        """Publish the answer's message, or count its drop on the dropped message's topic."""
        if isinstance(answer, Publish):
            self.pub.publish(answer.message.to_msg(self.slot_length))
        elif isinstance(answer, Drop):
            self.guard.count(_TOPIC_OF[type(answer.message)], answer.reason, answer.detail)
