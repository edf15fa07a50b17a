"""What the device-scheduler and policy nodes share: the scenario parameters and sim time, and
``DecisionNode``, which carries a protocol's answers (protocols.py) to the graph, follows the
run (a new world: a new protocol, counted in ``restarts``; the run's end: exit 0 unless
``stay_up``) and times its input handling (``latency_s`` on /diagnostics).

Start-up: a decision node announces on /diagnostics (``matched_run``, the run id) when, while
it follows the simulator's run, every topic it takes has all the publishers it has discovered
matched to its reader, at least one, and its decision topic all the subscribers it has
discovered, at least one: then nothing sent on those topics is lost for want of a match on its
side. It repeats the announcement every ``ANNOUNCE_PERIOD_S`` until the slots begin (a status
sent before the simulator's reader matched is lost too). The simulator starts slot 0 once every
node on the state and decision topics has announced, instead of after its fixed settle time
(``simulator_node._wait_for_graph``)."""
from __future__ import annotations

from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, InputGuard, StateMsg, UavDecisionMsg

from wpmec_sim.config import WpmecConfig, validate
from wpmec_sim.node_main import (CountingPublisher, WpmecNode, readers_matched,  # noqa: F401
                                  run_node)
from wpmec_sim.ros_params import declare_dataclass, read_dataclass

from .protocols import Answer, Drop, Publish

# The topic each contract message travels on (a dropped message is counted on its own topic).
_TOPIC_OF = {StateMsg: T.STATE, DeviceDecisionMsg: T.DEVICE_DECISION,
             UavDecisionMsg: T.UAV_DECISION}
#: How often a decision node checks its matches, and repeats its announcement, at start-up.
ANNOUNCE_PERIOD_S = 0.05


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
        self._inputs = []                       # the subscriptions of ``subscribe``
        self.matched_run: str | None = None     # the run whose matches were complete
        self.follow_run()
        self._announcer = self.create_timer(ANNOUNCE_PERIOD_S, self._announce,
                                            clock=Clock(clock_type=ClockType.STEADY_TIME))

    def new_protocol(self, seed: int | None = None):
        """The node's protocol for a new world of seed ``seed`` (None: the scenario's), at start
        and on every new run id."""
        raise NotImplementedError

    def on_new_run(self, info) -> None:
        self.protocol = self.new_protocol(info.seed)
        self._announcer.reset()     # a new simulator: its matches are checked again

    def counters(self):
        c = super().counters()
        if self.matched_run is not None:
            c["matched_run"] = self.matched_run
        return c

    def _matched(self) -> bool:
        """Every reader of this node has matched every writer it discovered on its topic and
        the decision writer every reader (one at least, each), and /diagnostics has a reader."""
        if self.pub is None or not self._inputs or self._health_pub.get_subscription_count() < 1:
            return False
        if self.pub.get_subscription_count() < max(1, self.count_subscribers(self.pub.topic_name)):
            return False
        return readers_matched(self, self._inputs)

    def _announce(self) -> None:
        run = self.run_info
        if run is None or run.ended:
            return
        if self.matched_run != run.run_id:
            if not self._matched():
                return
            self.matched_run = run.run_id
        if self.protocol is not None and self.protocol.slot >= 0:   # the slots have begun
            self._announcer.cancel()
        else:
            self.publish_health()

    def subscribe(self, name: str, callback) -> None:
        """Subscribe ``callback`` to the registry topic ``name`` (its type, subscriber QoS);
        its handling time counts into ``latency``."""
        t = T.topic(name)

        def timed(msg):
            with self.latency.time():
                callback(msg)
        self._inputs.append(self.create_subscription(t.msg_class, t.name, timed,
                                                     t.subscriber_qos))

    def carry_out(self, answer: Answer) -> None:
        """Publish the answer's message, or count its drop on the dropped message's topic."""
        if isinstance(answer, Publish):
            self.pub.publish(answer.message.to_msg(self.slot_length))
        elif isinstance(answer, Drop):
            self.guard.count(_TOPIC_OF[type(answer.message)], answer.reason, answer.detail)
