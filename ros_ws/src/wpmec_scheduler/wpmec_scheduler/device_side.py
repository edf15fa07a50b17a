"""Device-side schedulers as the environment and the nodes call them: (state, plan) -> schedule.

Each algorithm of model.md section 8 picks one of these; they are all options of the one
``device_scheduling.schedule_devices``, not copies.
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.env import FALLBACK_TAU, fallback_device_schedule
from wpmec_sim.physics import DeviceDecision, DeviceScheduler, ObservedState, SlotPlan

from .device_scheduling import schedule_devices

DEVICE_SIDES = ("mural", "nsd", "oo", "scr", "fallback")


def make_device_scheduler(kind: str = "mural") -> DeviceScheduler:
    """The device side named ``kind`` (one of DEVICE_SIDES) as a DeviceScheduler callable."""
    if kind not in DEVICE_SIDES:
        raise ValueError(f"device side {kind!r}: expected one of {', '.join(DEVICE_SIDES)}")
    if kind == "fallback":
        return fallback_device_schedule
    local = kind != "oo"
    objective = "bits" if kind == "scr" else "efficiency"

    def scheduler(state: ObservedState, plan: SlotPlan, cfg: WpmecConfig) -> DeviceDecision:
        extra = {}
        if kind == "nsd":  # no device scheduling: everyone offloads first, tau fixed at 0.5
            extra = dict(fixed_tau=FALLBACK_TAU, alpha=np.ones_like(state.device_energy, np.int8))
        return schedule_devices(state.device_energy, plan.harvest_power, plan.rate,
                                plan.tx_power, plan.uav_power, cfg.device,
                                cfg.world.slot_length, objective=objective, local=local,
                                tau_rule=cfg.scheduling.tau_rule, **extra)

    scheduler.kind = kind
    return scheduler
