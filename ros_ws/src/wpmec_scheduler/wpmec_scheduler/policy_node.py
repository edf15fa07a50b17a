"""``ros2 run wpmec_scheduler policy``: the UAV side (beta, waypoints) of every round.

It loads the algorithm named by ``algorithm`` (a model directory for learned ones) and answers
each /wpmec/decision/devices of the current slot with /wpmec/decision/uavs of the same round,
marked final when the alternation has converged or reached max_rounds — the ``PolicyRole`` of
alternation.py, over topics. What it takes and what it drops (counted, logged once per reason):
input_rules.py.
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import DeviceDecisionMsg, InputGuard, StateMsg

from wpmec_sim.config import ConfigError, param
from wpmec_sim.messages import devices_from_msg, state_from_msg, uav_to_msg

from .alternation import PolicyRole
from .algorithms import algorithm_names, make_algorithm
from .input_rules import EARLY, StateGate, device_decision_reason
from .node_common import declare_node, run_node
from .policy import single_thread_inference


@dataclass(frozen=True)
class PolicyParams:
    """The policy node's own parameters."""
    algorithm: str = param("mural", "UAV-side algorithm (model.md section 8)",
                           choices=tuple(algorithm_names()))
    model_dir: str = param("", "model directory of a learned algorithm ('' = its default)")


class PolicyNode(Node):
    def __init__(self):
        super().__init__("policy")
        self.cfg, self.params = declare_node(self, PolicyParams, "policy.")
        self.T = self.cfg.world.slot_length
        single_thread_inference()
        try:
            policy, _ = make_algorithm(self.params.algorithm, self.cfg, self.params.model_dir or None)
        except (ValueError, OSError) as exc:
            raise ConfigError(f"policy.model_dir: {exc}") from None
        policy.reset(1, self.cfg.world.seed)
        self.role = PolicyRole(self.cfg, policy)
        self.guard = InputGuard(self.get_logger())
        self.gate = StateGate()
        self.next_round = 1
        self.final_sent = False
        self.early = None  # a round-1 device decision of the next slot, ahead of its state
        t = T.topic(T.UAV_DECISION)
        self.published = 0  # messages sent, logged at exit (recording tests compare)
        self.pub = self.create_publisher(t.msg_class, t.name, t.qos)
        for name, cb in ((T.STATE, self._on_state), (T.DEVICE_DECISION, self._on_devices)):
            t = T.topic(name)
            self.create_subscription(t.msg_class, t.name, cb, t.subscriber_qos)
        self.get_logger().info(f"policy: {self.params.algorithm}")

    @property
    def slot(self) -> int:
        return self.gate.slot

    def _on_state(self, msg):
        m = self.guard.accept(T.STATE, StateMsg.from_msg, msg, self.T,
                              M=self.cfg.world.num_devices, U=self.cfg.world.num_uavs)
        if m is None:
            return
        reason = self.gate.offer(m)
        if reason is not None:
            self.guard.count(T.STATE, reason, f"slot {m.slot}, on slot {self.slot}")
            return
        # A new slot, or the same state again: the simulator restarted this slot (it resumed
        # from its checkpoint after a crash), so the alternation of the slot starts over.
        self.next_round, self.final_sent = 1, False
        self.role.start_slot(state_from_msg(m))
        early, self.early = self.early, None
        if early is not None and early.slot == self.slot:
            self._answer(early)
        elif early is not None:
            self.guard.count(T.DEVICE_DECISION, "stale_slot",
                             f"held round 1 of slot {early.slot}, now on slot {self.slot}")

    def _on_devices(self, msg):
        m = self.guard.accept(T.DEVICE_DECISION, DeviceDecisionMsg.from_msg, msg, self.T,
                              M=self.cfg.world.num_devices)
        if m is None:
            return
        reason = device_decision_reason(m, self.slot, self.next_round, self.final_sent,
                                        self.early)
        if reason == EARLY:
            # Round 1 can overtake the state on its way here (two publishers): hold it.
            self.early = m
        elif reason is not None:
            self.guard.count(T.DEVICE_DECISION, reason, f"slot {m.slot} round {m.round}, on "
                             f"slot {self.slot} round {self.next_round}")
        else:
            self._answer(m)

    def _answer(self, m):
        uav, final = self.role.answer(devices_from_msg(m), m.round)
        self.pub.publish(uav_to_msg(uav, self.slot, m.round, final, self.cfg).to_msg(self.T))
        self.published += 1
        self.next_round = m.round + 1
        self.final_sent = final


def main(args=None):
    run_node(PolicyNode, "policy", args)


if __name__ == "__main__":
    main()
