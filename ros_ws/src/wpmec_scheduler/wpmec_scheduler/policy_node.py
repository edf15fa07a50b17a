"""``ros2 run wpmec_scheduler policy``: the UAV side (beta, waypoints) of every round.

It loads the algorithm named by ``algorithm`` (a model directory for learned ones) and answers
each /wpmec/decision/devices of the current slot with /wpmec/decision/uavs of the same round,
marked final when the alternation has converged or reached max_rounds. What it answers, takes
and drops (counted, logged once per reason): ``protocols.PolicyProtocol``; this node decodes,
asks it, and publishes.
"""
from __future__ import annotations

from dataclasses import dataclass

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, StateMsg

from wpmec_sim.config import ConfigError, param

from .algorithms import algorithm_names, make_algorithm, spec
from .node_common import DecisionNode, run_node
from .policy import single_thread_inference
from .protocols import PolicyProtocol


@dataclass(frozen=True)
class PolicyParams:
    """The policy node's own parameters."""
    algorithm: str = param("mural", "UAV-side algorithm (model.md section 8)",
                           choices=tuple(algorithm_names()))
    model_dir: str = param("", "model directory of a learned algorithm ('' = its default)")


class PolicyNode(DecisionNode):
    def __init__(self):
        super().__init__("policy", PolicyParams, "policy.")
        if spec(self.params.algorithm).policy is None:   # a learned UAV side: torch
            single_thread_inference()
        try:
            self.policy, _ = make_algorithm(self.params.algorithm, self.cfg,
                                            self.params.model_dir or None)
        except (ValueError, OSError) as exc:
            raise ConfigError(f"policy.model_dir: {exc}") from None
        self.protocol = self.new_protocol()
        self.pub = self.publisher(T.UAV_DECISION)
        self.subscribe(T.STATE, self._on_state)
        self.subscribe(T.DEVICE_DECISION, self._on_devices)
        model = getattr(self.policy, "model_dir", None)
        self.get_logger().info(f"policy: {self.params.algorithm}"
                               + (f" (model {model})" if model else ""))

    def new_protocol(self, seed: int | None = None) -> PolicyProtocol:
        """A new world: the policy starts from its initial state, as at a run's start."""
        self.policy.reset(1, self.cfg.world.seed if seed is None else seed)
        return PolicyProtocol(self.cfg, self.policy)

    def _on_state(self, msg):
        m = self.guard.accept(T.STATE, StateMsg.from_msg, msg, self.slot_length,
                              M=self.cfg.world.num_devices, U=self.cfg.world.num_uavs)
        if m is not None:
            self.carry_out(self.protocol.on_state(m))

    def _on_devices(self, msg):
        m = self.guard.accept(T.DEVICE_DECISION, DeviceDecisionMsg.from_msg, msg,
                              self.slot_length, M=self.cfg.world.num_devices)
        if m is not None:
            self.carry_out(self.protocol.on_decision(m))


def main(args=None):
    run_node(PolicyNode, "policy", args)


if __name__ == "__main__":
    main()
