"""``ros2 run wpmec_scheduler device_scheduler``: alpha* and tau* for every alternation round.

On /wpmec/state (slot t) it answers round 1; on each non-final /wpmec/decision/uavs of slot t,
round i, it answers round i + 1. What it answers, takes and drops (counted, logged once per
reason): ``protocols.DeviceSchedulerProtocol``; this node decodes, asks it, and publishes.
"""
from __future__ import annotations

from dataclasses import dataclass

from wpmec_msgs_py import topics as T
from wpmec_msgs_py.contract import StateMsg, UavDecisionMsg

from wpmec_sim.config import param

from .device_side import DEVICE_SIDES, make_device_scheduler
from .node_common import DecisionNode, run_node
from .protocols import DeviceSchedulerProtocol


@dataclass(frozen=True)
class DeviceSchedulerParams:
    """The device-scheduler node's own parameters."""
    device_side: str = param("mural", "device-side algorithm (model.md section 8)",
                             choices=DEVICE_SIDES)


class DeviceSchedulerNode(DecisionNode):
    def __init__(self):
        super().__init__("device_scheduler", DeviceSchedulerParams, "scheduler.")
        self.protocol = self.new_protocol()
        self.pub = self.publisher(T.DEVICE_DECISION)
        self.subscribe(T.STATE, self._on_state)
        self.subscribe(T.UAV_DECISION, self._on_uavs)
        self.get_logger().info(f"device_scheduler: device side {self.params.device_side}, "
                               f"tau rule {self.cfg.scheduling.tau_rule}")

    def new_protocol(self, seed: int | None = None) -> DeviceSchedulerProtocol:
        return DeviceSchedulerProtocol(self.cfg, make_device_scheduler(self.params.device_side))

    def _on_state(self, msg):
        m = self.guard.accept(T.STATE, StateMsg.from_msg, msg, self.slot_length,
                              M=self.cfg.world.num_devices, U=self.cfg.world.num_uavs)
        if m is not None:
            self.carry_out(self.protocol.on_state(m))

    def _on_uavs(self, msg):
        m = self.guard.accept(T.UAV_DECISION, UavDecisionMsg.from_msg, msg, self.slot_length,
                              U=self.cfg.world.num_uavs)
        if m is not None:
            self.carry_out(self.protocol.on_decision(m))


def main(args=None):
    run_node(DeviceSchedulerNode, "device_scheduler", args)


if __name__ == "__main__":
    main()
