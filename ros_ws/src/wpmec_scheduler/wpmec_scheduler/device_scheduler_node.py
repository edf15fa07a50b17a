"""``ros2 run wpmec_scheduler device_scheduler``: alpha* and tau* for every alternation round.

On /wpmec/state (slot t) it answers round 1; on each non-final /wpmec/decision/uavs of slot t,
round i, it answers round i + 1 — the ``DeviceSchedulerRole`` of alternation.py, over topics.
"""
from __future__ import annotations

from dataclasses import dataclass

from rclpy.node import Node
from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import InputGuard, StateMsg, UavDecisionMsg

from wpmec_sim.config import param
from wpmec_sim.messages import devices_to_msg, state_from_msg, uav_from_msg

from .alternation import DeviceSchedulerRole
from .device_side import DEVICE_SIDES, make_device_scheduler
from .node_common import declare_node, run_node


@dataclass(frozen=True)
class DeviceSchedulerParams:
    """The device-scheduler node's own parameters."""
    device_side: str = param("mural", "device-side algorithm (model.md section 8)",
                             choices=DEVICE_SIDES)


class DeviceSchedulerNode(Node):
    def __init__(self):
        super().__init__("device_scheduler")
        self.cfg, self.params = declare_node(self, DeviceSchedulerParams, "scheduler.")
        self.T = self.cfg.world.slot_length
        self.role = DeviceSchedulerRole(self.cfg, make_device_scheduler(self.params.device_side))
        self.guard = InputGuard(self.get_logger())
        self.slot = -1
        self.last_state = None
        self.rounds_answered = 0
        t = T.topic(T.DEVICE_DECISION)
        self.published = 0  # messages sent, logged at exit (recording tests compare)
        self.pub = self.create_publisher(t.msg_class, t.name, t.qos)
        for name, cb in ((T.STATE, self._on_state), (T.UAV_DECISION, self._on_uavs)):
            t = T.topic(name)
            self.create_subscription(t.msg_class, t.name, cb, t.qos)
        self.get_logger().info(f"device_scheduler: device side {self.params.device_side}, "
                               f"tau rule {self.cfg.scheduling.tau_rule}")

    def _publish(self, decision, round_index):
        final = round_index >= self.cfg.scheduling.max_rounds
        self.pub.publish(devices_to_msg(decision, self.slot, round_index, final).to_msg(self.T))
        self.published += 1
        self.rounds_answered = round_index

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
        self.slot = m.slot
        self._publish(self.role.start_slot(state_from_msg(m)), 1)

    def _on_uavs(self, msg):
        m = self.guard.accept(T.UAV_DECISION, UavDecisionMsg.from_msg, msg, self.T,
                              U=self.cfg.world.num_uavs)
        if m is None or m.final:
            return
        if m.slot != self.slot or m.round != self.rounds_answered:
            self.guard.count(T.UAV_DECISION, "stale_slot" if m.slot != self.slot else "wrong_round")
            return
        self._publish(self.role.next_round(uav_from_msg(m)), m.round + 1)

def main(args=None):
    run_node(DeviceSchedulerNode, "device_scheduler", args)


if __name__ == "__main__":
    main()
