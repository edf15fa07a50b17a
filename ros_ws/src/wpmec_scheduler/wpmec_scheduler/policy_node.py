"""``ros2 run wpmec_scheduler policy``: the UAV side (beta, waypoints) of every round.

It loads the algorithm named by ``algorithm`` (a model directory for learned ones) and answers
each /wpmec/decision/devices of the current slot with /wpmec/decision/uavs of the same round,
marked final when the alternation has converged or reached max_rounds — the ``PolicyRole`` of
alternation.py, over topics.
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
        self.slot = -1
        self.last_state = None
        self.next_round = 1
        self.early = None
        t = T.topic(T.UAV_DECISION)
        self.published = 0  # messages sent, logged at exit (recording tests compare)
        self.pub = self.create_publisher(t.msg_class, t.name, t.qos)
        for name, cb in ((T.STATE, self._on_state), (T.DEVICE_DECISION, self._on_devices)):
            t = T.topic(name)
            self.create_subscription(t.msg_class, t.name, cb, t.qos)
        self.get_logger().info(f"policy: {self.params.algorithm}")

    def _on_state(self, msg):
        m = self.guard.accept(T.STATE, StateMsg.from_msg, msg, self.T,
                              M=self.cfg.world.num_devices, U=self.cfg.world.num_uavs)
        if m is None:
            return
        if m.slot < self.slot or (m.slot == self.slot and m != self.last_state):
            self.guard.count(T.STATE, "stale_slot" if m.slot < self.slot else "duplicate_slot")
            return
        # The same state again: the simulator restarted this slot (it resumed from its
        # checkpoint after a crash), so the alternation of the slot starts over.
        self.last_state = m
        self.slot, self.next_round = m.slot, 1
        self.role.start_slot(state_from_msg(m))
        early, self.early = self.early, None
        if early is not None and early.slot == self.slot:
            self._answer(early)

    def _on_devices(self, msg):
        m = self.guard.accept(T.DEVICE_DECISION, DeviceDecisionMsg.from_msg, msg, self.T,
                              M=self.cfg.world.num_devices)
        if m is None:
            return
        if m.slot > self.slot and m.round == 1:
            # Round 1 can overtake the state on its way here (two publishers): hold it.
            self.early = m
            return
        if m.slot != self.slot or m.round != self.next_round:
            self.guard.count(T.DEVICE_DECISION,
                             "stale_slot" if m.slot != self.slot else "wrong_round")
            return
        self._answer(m)

    def _answer(self, m):
        uav, final = self.role.answer(devices_from_msg(m), m.round)
        self.pub.publish(uav_to_msg(uav, self.slot, m.round, final, self.cfg).to_msg(self.T))
        self.published += 1
        self.next_round = m.round + 1

def main(args=None):
    run_node(PolicyNode, "policy", args)


if __name__ == "__main__":
    main()
