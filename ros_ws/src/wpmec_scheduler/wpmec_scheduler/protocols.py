"""The two decision nodes' slot protocols, ROS-free: a decoded message in, what to do out.

``DeviceSchedulerProtocol`` and ``PolicyProtocol`` are to the device scheduler and the policy
node what ``wpmec_sim.slot_coordinator.SlotCoordinator`` is to the simulator: they hold the
slot and round bookkeeping and the rules for input of the wrong slot or round, and drive the
alternation's roles (``alternation.DeviceSchedulerRole`` / ``PolicyRole``, the ones the headless
``decide_slot`` drives). Each method takes one contract message (``wpmec_msgs_py.contract``,
already decoded and validated) and answers

* ``Publish(message)``: send this contract message;
* ``Drop(message, reason, detail)``: a well-formed message not acted on; the node counts it
  (``InputGuard.count``) on that message's topic, so that every message that is not acted on
  is counted exactly once;
* ``Wait(why)``: taken, nothing to send.

The rules (what is taken, what is dropped and under which reason):

* ``/wpmec/state`` (``StateGate``, both nodes): the next slot is taken; the same state of the
  current slot again means the simulator restarted the slot (taken: the alternation starts
  over); an older slot is ``stale_slot``, the current slot with other content
  ``duplicate_slot``, and a jump of more than one slot ahead ``future_slot`` — unless no state
  was taken for ``gap_s`` seconds of wall time (states were lost, or the node is new: then any
  slot is taken).
* Decisions of the other side, at either node: another slot is ``stale_slot`` /
  ``future_slot``, a round that is not the one expected ``wrong_round``, anything after the
  slot's final ``after_final``. At the device scheduler, the previous slot's final UAV decision
  that the next state overtook is taken once and does nothing (``Wait("late_final")``). The
  policy may hold one round-1 device decision of the *next* slot (round 1 can overtake the
  state on its way, two publishers): a second one for that slot is a ``duplicate_round`` (the
  first is kept, as the simulator does), any other future one a ``future_slot``, and a held one
  whose slot never comes is dropped as ``stale_slot`` when the next state is taken.
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Union

from wpmec_msgs_py.contract import DeviceDecisionMsg, StateMsg, UavDecisionMsg

from wpmec_sim.config import WpmecConfig
from wpmec_sim.messages import (devices_from_msg, devices_to_msg, state_from_msg, uav_from_msg,
                                uav_to_msg)
from wpmec_sim.physics import DeviceScheduler

from .alternation import DeviceSchedulerRole, PolicyRole
from .policy import UavPolicy

#: Wall time without a taken state after which a state of any later slot is taken.
STATE_GAP_S = 5.0

#: ``PolicyProtocol.device_decision_reason`` for a round-1 decision of the next slot: hold it.
EARLY = "early"
#: ``DeviceSchedulerProtocol.uav_decision_reason`` for the previous slot's final that the
#: state overtook.
LATE_FINAL = "late_final"


@dataclass(frozen=True)
class Publish:
    """Send ``message`` (a contract message) on the node's decision topic."""
    message: DeviceDecisionMsg | UavDecisionMsg


@dataclass(frozen=True)
class Drop:
    """``message`` is not acted on, for ``reason`` (the counter's key); ``detail`` says where
    the node stood (logged with the first drop of a reason)."""
    message: StateMsg | DeviceDecisionMsg | UavDecisionMsg
    reason: str
    detail: str


@dataclass(frozen=True)
class Wait:
    """Taken; nothing to send. ``why``: "final" (the slot's last decision came), "late_final"
    (the previous slot's, overtaken by the state), "held" (a device decision ahead of its
    state) or "state" (a state taken that asks for nothing yet)."""
    why: str


Answer = Union[Publish, Drop, Wait]


class StateGate:
    """The slot a decision node is on, and which /wpmec/state it takes (see the module doc)."""

    def __init__(self, gap_s: float = STATE_GAP_S, clock: Callable[[], float] = time.monotonic):
        self.gap_s, self._clock = gap_s, clock
        self.slot = -1
        self.last: Any = None
        self._taken_at = float("-inf")

    def offer(self, m: Any) -> str | None:
        """A drop reason, or None when the node takes the state ``m`` (a ``StateMsg``)."""
        now = self._clock()
        if self.slot >= 0:
            if m.slot < self.slot:
                return "stale_slot"
            if m.slot == self.slot and m != self.last:
                return "duplicate_slot"
            if m.slot > self.slot + 1 and now - self._taken_at < self.gap_s:
                return "future_slot"
        self.slot, self.last, self._taken_at = m.slot, m, now
        return None


def _round_reason(m: Any, slot: int, slot_done: bool, expected_round: int) -> str | None:
    """Both nodes' rule for a decision (not held early): of slot ``slot``, before the slot's
    final (``slot_done``), of the round expected next."""
    if m.slot < slot:
        return "stale_slot"
    if m.slot > slot:
        return "future_slot"
    if slot_done:
        return "after_final"
    if m.round != expected_round:
        return "wrong_round"
    return None


class DeviceSchedulerProtocol:
    """The device scheduler: on a state (slot t) it answers round 1; on each non-final UAV
    decision of slot t, round i, it answers round i + 1; the slot's final UAV decision ends it.

    Its place in the slot: ``slot`` (-1: no state yet), ``rounds_answered`` (the last round
    sent), ``final_seen`` (the slot's final UAV decision came), ``late_final`` ((slot, round) of
    the previous slot's final when it had not come before the next state)."""

    def __init__(self, cfg: WpmecConfig, device_scheduler: DeviceScheduler,
                 gate: StateGate | None = None):
        self.cfg = cfg
        self.role = DeviceSchedulerRole(cfg, device_scheduler)
        self.gate = gate if gate is not None else StateGate()
        self.rounds_answered = 0
        self.final_seen = False
        self.late_final: tuple[int, int] | None = None

    @property
    def slot(self) -> int:
        return self.gate.slot

    def on_state(self, m: StateMsg) -> Answer:
        previous = (self.slot, self.rounds_answered, self.final_seen)
        reason = self.gate.offer(m)
        if reason is not None:
            return Drop(m, reason, f"slot {m.slot}, on slot {self.slot}")
        self.late_final = previous[:2] if previous[0] >= 0 and not previous[2] else None
        # A new slot, or the same state again: the simulator restarted this slot (it resumed
        # from its checkpoint after a crash), so the alternation of the slot starts over.
        self.final_seen = False
        return self._answer(self.role.start_slot(state_from_msg(m)), 1)

    def on_decision(self, m: UavDecisionMsg) -> Answer:
        reason = self.uav_decision_reason(m)
        if reason == LATE_FINAL:
            self.late_final = None      # the previous slot's final, late: nothing to do
            return Wait("late_final")
        if reason is not None:
            return Drop(m, reason, f"slot {m.slot} round {m.round}, on slot {self.slot} round "
                                   f"{self.rounds_answered}")
        if m.final:
            self.final_seen = True
            return Wait("final")
        return self._answer(self.role.next_round(uav_from_msg(m)), m.round + 1)

    def uav_decision_reason(self, m: UavDecisionMsg) -> str | None:
        """The drop reason for UAV decision ``m``, ``LATE_FINAL`` for the previous slot's final
        that the state overtook (taken, nothing to do), or None to take it (answer round
        ``m.round + 1`` unless it is final)."""
        if m.final and self.late_final is not None and (m.slot, m.round) == tuple(self.late_final):
            return LATE_FINAL
        return _round_reason(m, self.slot, self.final_seen, self.rounds_answered)

    def _answer(self, decision, round_index: int) -> Publish:
        final = round_index >= self.cfg.scheduling.max_rounds
        self.rounds_answered = round_index
        return Publish(devices_to_msg(decision, self.slot, round_index, final))


class PolicyProtocol:
    """The policy: answers each device decision of the current slot with the UAV decision of the
    same round, marked final when the alternation has converged or reached max_rounds.

    Its place in the slot: ``slot`` (-1: no state yet), ``next_round`` (the round it expects),
    ``final_sent`` (it answered the slot's final round), ``early`` (a round-1 device decision of
    the next slot, held until its state comes)."""

    def __init__(self, cfg: WpmecConfig, policy: UavPolicy, gate: StateGate | None = None):
        self.cfg = cfg
        self.role = PolicyRole(cfg, policy)
        self.gate = gate if gate is not None else StateGate()
        self.next_round = 1
        self.final_sent = False
        self.early: DeviceDecisionMsg | None = None

    @property
    def slot(self) -> int:
        return self.gate.slot

    def on_state(self, m: StateMsg) -> Answer:
        reason = self.gate.offer(m)
        if reason is not None:
            return Drop(m, reason, f"slot {m.slot}, on slot {self.slot}")
        # A new slot, or the same state again: the simulator restarted this slot (it resumed
        # from its checkpoint after a crash), so the alternation of the slot starts over.
        self.next_round, self.final_sent = 1, False
        self.role.start_slot(state_from_msg(m))
        early, self.early = self.early, None
        if early is None:
            return Wait("state")
        if early.slot == self.slot:
            return self._answer(early)
        return Drop(early, "stale_slot", f"held round 1 of slot {early.slot}, now on slot "
                                         f"{self.slot}")

    def on_decision(self, m: DeviceDecisionMsg) -> Answer:
        reason = self.device_decision_reason(m)
        if reason == EARLY:
            # Round 1 can overtake the state on its way here (two publishers): hold it.
            self.early = m
            return Wait("held")
        if reason is not None:
            return Drop(m, reason, f"slot {m.slot} round {m.round}, on slot {self.slot} round "
                                   f"{self.next_round}")
        return self._answer(m)

    def device_decision_reason(self, m: DeviceDecisionMsg) -> str | None:
        """The drop reason for device decision ``m``, ``EARLY`` to hold it for the next slot,
        or None to answer it."""
        if m.slot > self.slot:
            if m.round != 1 or (self.slot >= 0 and m.slot != self.slot + 1):
                return "future_slot"
            if self.early is not None:
                return "duplicate_round" if self.early.slot == m.slot else "future_slot"
            return EARLY
        return _round_reason(m, self.slot, self.final_sent, self.next_round)

    def _answer(self, m: DeviceDecisionMsg) -> Publish:
        uav, final = self.role.answer(devices_from_msg(m), m.round)
        self.next_round = m.round + 1
        self.final_sent = final
        return Publish(uav_to_msg(uav, self.slot, m.round, final, self.cfg))
