"""Which well-formed input the two decision nodes act on, ROS-free (the nodes count the rest).

A message that decodes (``contract.py`` validated it) can still be of the wrong slot or round.
These rules say, for each input, whether the node takes it or drops it and under which reason,
so that every message that is not acted on is counted exactly once (``InputGuard.count``):

* ``/wpmec/state`` (``StateGate``): the next slot is taken; the same state of the current slot
  again means the simulator restarted the slot (taken: the alternation starts over); an older
  slot is ``stale_slot``, the current slot with other content ``duplicate_slot``, and a jump of
  more than one slot ahead ``future_slot`` — unless no state was taken for ``gap_s`` seconds of
  wall time (states were lost, or the node is new: then any slot is taken).
* UAV decisions at the device scheduler (``uav_decision_reason``) and device decisions at the
  policy (``device_decision_reason``): another slot is ``stale_slot`` / ``future_slot``, a round
  that is not the one expected ``wrong_round``, anything after the slot's final ``after_final``
  (the previous slot's final, overtaken by the next state, is taken once and does nothing).
  The policy may hold one round-1 device decision of the *next* slot (``EARLY``: round 1 can
  overtake the state on its way, two publishers); a second one for that slot is a
  ``duplicate_round`` (the first is kept, as the simulator does), any other future one a
  ``future_slot``, and a held one whose slot never comes is counted ``stale_slot`` when the
  next state is taken.
"""
from __future__ import annotations

import time
from typing import Any, Callable

#: Wall time without a taken state after which a state of any later slot is taken.
STATE_GAP_S = 5.0

#: ``device_decision_reason``'s answer for a round-1 decision of the next slot: hold it.
EARLY = "early"
#: ``uav_decision_reason``'s answer for the previous slot's final that the state overtook.
LATE_FINAL = "late_final"


class StateGate:
    """The slot a decision node is on, and which /wpmec/state it takes (see module doc)."""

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


def _slot_reason(msg_slot: int, slot: int) -> str | None:
    if msg_slot < slot:
        return "stale_slot"
    if msg_slot > slot:
        return "future_slot"
    return None


def _round_reason(m: Any, slot: int, slot_done: bool, expected_round: int) -> str | None:
    """Both decision nodes' rule for a message of a slot not held early: of slot ``slot``,
    before the slot's final (``slot_done``), of the round expected next."""
    reason = _slot_reason(m.slot, slot)
    if reason is not None:
        return reason
    if slot_done:
        return "after_final"
    if m.round != expected_round:
        return "wrong_round"
    return None


def uav_decision_reason(m: Any, slot: int, rounds_answered: int, final_seen: bool,
                        late_final: tuple[int, int] | None = None) -> str | None:
    """The device scheduler on slot ``slot``, having answered round ``rounds_answered`` and
    (``final_seen``) taken the slot's final UAV decision: a drop reason, or None to take ``m``
    (answer round ``m.round + 1`` if it is not final). ``late_final`` = (slot, round) of the
    previous slot's final when it had not come before the next state (the simulator's state
    can overtake it): that one message is ``LATE_FINAL`` (not a drop; nothing to do)."""
    if m.final and late_final is not None and (m.slot, m.round) == tuple(late_final):
        return LATE_FINAL
    return _round_reason(m, slot, final_seen, rounds_answered)


def device_decision_reason(m: Any, slot: int, next_round: int, final_sent: bool,
                           early: Any = None) -> str | None:
    """The policy on slot ``slot`` (-1: no state yet), expecting round ``next_round``, having
    (``final_sent``) answered the slot's final round, holding ``early``: a drop reason,
    ``EARLY`` to hold ``m`` for the next slot, or None to answer it."""
    if m.slot > slot:
        if m.round != 1 or (slot >= 0 and m.slot != slot + 1):
            return "future_slot"
        if early is not None:
            return "duplicate_round" if early.slot == m.slot else "future_slot"
        return EARLY
    return _round_reason(m, slot, final_sent, next_round)
