"""``ros2 run wpmec_scheduler device_scheduler``: alpha* and tau* for every alternation round.

On /wpmec/state (slot t) it answers round 1; on each non-final /wpmec/decision/uavs of slot t,
round i, it answers round i + 1 — the ``DeviceSchedulerRole`` of alternation.py, over topics.
What it takes and what it drops (counted, logged once per reason): input_rules.py.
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
from .input_rules import LATE_FINAL, StateGate, uav_decision_reason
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
        self.gate = StateGate()
        self.rounds_answered = 0
        self.final_seen = False
        self.late_final = None  # (slot, round) of the previous slot's final, not yet come
        t = T.topic(T.DEVICE_DECISION)
        self.published = 0  # messages sent, logged at exit (recording tests compare)
        self.pub = self.create_publisher(t.msg_class, t.name, t.qos)
        for name, cb in ((T.STATE, self._on_state), (T.UAV_DECISION, self._on_uavs)):
            t = T.topic(name)
            self.create_subscription(t.msg_class, t.name, cb, t.subscriber_qos)
        self.get_logger().info(f"device_scheduler: device side {self.params.device_side}, "
                               f"tau rule {self.cfg.scheduling.tau_rule}")

    @property
    def slot(self) -> int:
        return self.gate.slot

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
        previous = (self.slot, self.rounds_answered, self.final_seen)
        reason = self.gate.offer(m)
        if reason is not None:
            self.guard.count(T.STATE, reason, f"slot {m.slot}, on slot {self.slot}")
            return
        self.late_final = previous[:2] if previous[0] >= 0 and not previous[2] else None
        # A new slot, or the same state again: the simulator restarted this slot (it resumed
        # from its checkpoint after a crash), so the alternation of the slot starts over.
        self.final_seen = False
        self._publish(self.role.start_slot(state_from_msg(m)), 1)

    def _on_uavs(self, msg):
        m = self.guard.accept(T.UAV_DECISION, UavDecisionMsg.from_msg, msg, self.T,
                              U=self.cfg.world.num_uavs)
        if m is None:
            return
        reason = uav_decision_reason(m, self.slot, self.rounds_answered, self.final_seen,
                                     self.late_final)
        if reason == LATE_FINAL:
            self.late_final = None   # the previous slot's final, late: nothing to do
        elif reason is not None:
            self.guard.count(T.UAV_DECISION, reason, f"slot {m.slot} round {m.round}, on slot "
                             f"{self.slot} round {self.rounds_answered}")
        elif m.final:
            self.final_seen = True
        else:
            self._publish(self.role.next_round(uav_from_msg(m)), m.round + 1)


def main(args=None):
    run_node(DeviceSchedulerNode, "device_scheduler", args)


if __name__ == "__main__":
    main()
