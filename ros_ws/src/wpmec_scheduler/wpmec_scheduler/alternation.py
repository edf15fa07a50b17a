"""Algorithm 2's alternation inside a slot between tau* and the UAV policies (model.md 7).

Round i computes the device schedule from the UAV decision of round i-1 (at i = 1: slot t-1's
decision, i.e. every UAV keeps its beta and loiters where it is), then the policy answers round i
given alpha* and tau^(t,i). The loop stops when, from round 2 on, at most psi_beta UAVs changed
beta, no waypoint moved more than psi_waypoint and tau moved at most psi_tau, in every
environment of the batch, or after max_rounds; the final round's pair is applied.

The two halves are roles with one method per message: ``DeviceSchedulerRole`` (state or the UAV
decision of round i -> device decision of round i+1) and ``PolicyRole`` (device decision of round
i -> UAV decision of round i and whether it is final). The headless ``decide_slot`` and the two
ROS nodes drive the same roles, so the graph and the environment take the same decisions.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.env import loiter_decision
from wpmec_sim.physics import (DeviceDecision, DeviceScheduler, ObservedState, UavDecision,
                               plan_slot)

from .policy import UavPolicy

__all__ = ["DeviceScheduler", "DeviceSchedulerRole", "PolicyRole", "SlotDecision",
           "decide_slot", "round_converged"]


@dataclass
class SlotDecision:
    uav: UavDecision
    devices: DeviceDecision
    rounds: int


def round_converged(prev_uav: UavDecision, uav: UavDecision, prev_tau, tau,
                    cfg: WpmecConfig) -> bool:
    """psi1/psi2/psi3 of Algorithm 2, over the whole batch."""
    sc = cfg.scheduling
    if prev_tau is None:
        return False
    beta_changes = (np.asarray(prev_uav.beta) != np.asarray(uav.beta)).sum(axis=-1)
    moved = np.sqrt(((np.asarray(prev_uav.waypoint) - np.asarray(uav.waypoint)) ** 2).sum(-1))
    return bool((beta_changes <= sc.psi_beta).all() and (moved <= sc.psi_waypoint).all()
                and (np.abs(np.asarray(tau) - np.asarray(prev_tau)) <= sc.psi_tau).all())


class DeviceSchedulerRole:
    """The device side of the alternation: alpha*, tau* for each round of a slot."""

    def __init__(self, cfg: WpmecConfig, device_scheduler: DeviceScheduler):
        self.cfg, self.device_scheduler = cfg, device_scheduler
        self.state: ObservedState | None = None

    def start_slot(self, state: ObservedState) -> DeviceDecision:
        """Round 1: schedule against slot t-1's UAV decision (keep beta, loiter)."""
        self.state = state
        return self.device_scheduler(state, plan_slot(state, loiter_decision(state), self.cfg),
                                     self.cfg)

    def next_round(self, uav: UavDecision) -> DeviceDecision:
        """Round i+1: schedule against the UAV decision of round i."""
        return self.device_scheduler(self.state, plan_slot(self.state, uav, self.cfg), self.cfg)


class PolicyRole:
    """The UAV side of the alternation: answers each round and says when the slot is final."""

    def __init__(self, cfg: WpmecConfig, policy: UavPolicy):
        self.cfg, self.policy = cfg, policy
        self.state: ObservedState | None = None

    def start_slot(self, state: ObservedState) -> None:
        self.state = state
        self.prev_uav, self.prev_tau = loiter_decision(state), None

    def answer(self, devices: DeviceDecision, round_index: int) -> tuple[UavDecision, bool]:
        uav = self.policy.act(self.state, devices, self.cfg, round_index)
        final = (round_index >= self.cfg.scheduling.max_rounds
                 or round_converged(self.prev_uav, uav, self.prev_tau, devices.tau, self.cfg))
        self.prev_uav, self.prev_tau = uav, devices.tau
        return uav, final


def decide_slot(state: ObservedState, policy: UavPolicy, device_scheduler: DeviceScheduler,
                cfg: WpmecConfig) -> SlotDecision:
    """Alternate device scheduling and the UAV policy until converged or max_rounds."""
    device_role, policy_role = DeviceSchedulerRole(cfg, device_scheduler), PolicyRole(cfg, policy)
    policy_role.start_slot(state)
    devices = device_role.start_slot(state)
    for i in range(1, cfg.scheduling.max_rounds + 1):
        uav, final = policy_role.answer(devices, i)
        if final:
            break
        devices = device_role.next_round(uav)
    return SlotDecision(uav=uav, devices=devices, rounds=i)
