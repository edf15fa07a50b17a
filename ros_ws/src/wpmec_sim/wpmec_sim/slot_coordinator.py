"""The simulator's slot protocol, ROS-free: collect a slot's decisions, apply them or fall back.

The simulator node publishes the state of slot t, then feeds every decision message of slot t to
``offer_devices`` / ``offer_uav``. The slot is complete when the UAV decision marked final for
round i and the device decision of the same round i have both arrived (in either order). When the
deadline passes first, ``finish`` applies the documented fallback and counts a miss:

* UAVs: the final UAV decision if it came, else every UAV keeps its last beta and loiters;
* devices: the device decision of the applied round if it came, else threshold alpha* and
  tau = 0.5 (``env.fallback_device_schedule``).

Messages of another slot (stale or future), of a round past ``scheduling.max_rounds`` or of a
round already taken are refused with a reason, for the node to count.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

from .config import WpmecConfig
from .env import fallback_device_schedule, loiter_decision
from .metrics import slot_metrics
from .physics import (DeviceDecision, SlotRecord, UavDecision, WorldState, apply_slot,
                      initial_state, plan_slot)


@dataclass
class SlotOutcome:
    record: SlotRecord
    metrics: dict
    devices: DeviceDecision
    uav: UavDecision
    missed: bool


@dataclass
class SlotCoordinator:
    cfg: WpmecConfig
    seed: int
    state: WorldState = field(init=False)
    deadline_misses: int = 0

    def __post_init__(self):
        self.state, self.rngs = initial_state(self.cfg, [self.seed])
        self._devices: dict[int, DeviceDecision] = {}
        self._final_uav: tuple[int, UavDecision] | None = None
        self._uav_rounds: set[int] = set()
        self._started = time.perf_counter()

    def resume(self, state: WorldState, rngs: list, deadline_misses: int) -> None:
        """Continue a world from a checkpoint (``wpmec_sim.checkpoint``) instead of slot 0."""
        self.state, self.rngs, self.deadline_misses = state, rngs, deadline_misses

    @property
    def slot(self) -> int:
        return self.state.slot

    def begin_slot(self) -> WorldState:
        """Start collecting the decisions of the current slot; returns its state."""
        self._devices.clear()
        self._uav_rounds.clear()
        self._final_uav = None
        self._started = time.perf_counter()
        return self.state

    def _check_slot(self, slot: int) -> str | None:
        if slot < self.slot:
            return "stale_slot"
        if slot > self.slot:
            return "future_slot"
        return None

    def _check_round(self, round_index: int) -> str | None:
        return "wrong_round" if round_index > self.cfg.scheduling.max_rounds else None

    def offer_devices(self, slot: int, round_index: int, decision: DeviceDecision) -> str | None:
        """Take a device decision; returns a refusal reason or None."""
        reason = self._check_slot(slot) or self._check_round(round_index)
        if reason is None:
            if round_index in self._devices:
                return "duplicate_round"
            self._devices[round_index] = decision
        return reason

    def offer_uav(self, slot: int, round_index: int, final: bool,
                  decision: UavDecision) -> str | None:
        """Take a UAV decision (only the final one is applied, the others are checked and
        counted); returns a refusal reason or None."""
        reason = self._check_slot(slot) or self._check_round(round_index)
        if reason is not None:
            return reason
        if round_index in self._uav_rounds:
            return "duplicate_final" if final and self._final_uav is not None else \
                "duplicate_round"
        self._uav_rounds.add(round_index)
        if final:
            if self._final_uav is not None:
                return "duplicate_final"
            self._final_uav = (round_index, decision)
        return None

    @property
    def ready(self) -> bool:
        return self._final_uav is not None and self._final_uav[0] in self._devices

    def finish(self) -> SlotOutcome:
        """Apply the slot's decisions (or the fallback), step the physics, return the outcome."""
        latency = time.perf_counter() - self._started
        missed = not self.ready
        if self._final_uav is not None:
            rounds, uav = self._final_uav
        else:
            rounds, uav = 0, loiter_decision(self.state)
        plan = plan_slot(self.state, uav, self.cfg)
        devices = self._devices.get(rounds) if rounds else None
        if devices is None:
            devices = fallback_device_schedule(self.state, plan, self.cfg)
        if missed:
            self.deadline_misses += 1
        self.state, record = apply_slot(self.state, plan, devices, self.cfg, self.rngs)
        extra = {"rounds": rounds,
                 "decision_latency_s": latency, "missed": int(missed),
                 "deadline_misses": self.deadline_misses,
                 "n_starved": int(devices.n_starved[0]) if devices.n_starved is not None else 0,
                 "infeasible": int(bool(devices.infeasible[0]))
                 if devices.infeasible is not None else 0}
        return SlotOutcome(record=record, metrics=slot_metrics(record, self.cfg.world.slot_length, 0, **extra),
                           devices=devices, uav=uav, missed=missed)
