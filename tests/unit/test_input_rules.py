"""The decision nodes' rules for well-formed input of the wrong slot or round (input_rules.py)."""
from types import SimpleNamespace as NS

from wpmec_scheduler.input_rules import (EARLY, LATE_FINAL, StateGate, device_decision_reason,
                                         uav_decision_reason)


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def state(slot, content=0):
    return NS(slot=slot, content=content)   # StateMsg compares by value; so does NS


def test_state_gate():
    clock = Clock()
    g = StateGate(gap_s=5.0, clock=clock)
    assert g.offer(state(40)) is None and g.slot == 40          # a new node takes any slot
    assert g.offer(state(41)) is None
    assert g.offer(state(41)) is None                            # the simulator restarted it
    assert g.offer(state(41, 1)) == "duplicate_slot"
    assert g.offer(state(3)) == "stale_slot"
    assert g.offer(state(43)) == "future_slot" and g.slot == 41  # a jump is not taken ...
    assert g.offer(state(10**6)) == "future_slot"
    clock.t = 5.1
    assert g.offer(state(45)) is None and g.slot == 45           # ... unless states stopped


def test_uav_decisions_at_the_device_scheduler():
    def r(slot, rnd, final=False, answered=2, seen=False, late=None):
        return uav_decision_reason(NS(slot=slot, round=rnd, final=final), 7, answered, seen,
                                   late)
    assert r(7, 2) is None and r(7, 2, final=True) is None
    assert r(6, 2) == "stale_slot" and r(8, 2) == "future_slot"
    assert r(7, 1) == "wrong_round" and r(7, 3, final=True) == "wrong_round"
    assert r(7, 2, final=True, seen=True) == "after_final" == r(7, 2, seen=True)
    # slot 6's final came after slot 7's state: taken once, quietly; anything else is stale
    assert r(6, 3, final=True, late=(6, 3)) == LATE_FINAL
    assert r(6, 3, late=(6, 3)) == "stale_slot" == r(6, 2, final=True, late=(6, 3))


def test_device_decisions_at_the_policy():
    def r(slot, rnd, on=7, nxt=2, sent=False, early=None):
        return device_decision_reason(NS(slot=slot, round=rnd), on, nxt, sent, early)
    assert r(7, 2) is None
    assert r(6, 2) == "stale_slot" and r(7, 1) == "wrong_round" and r(7, 2, sent=True) == "after_final"
    assert r(8, 1) == EARLY                                      # round 1 ahead of its state
    assert r(8, 2) == "future_slot" and r(9, 1) == "future_slot"
    assert r(8, 1, early=NS(slot=8)) == "duplicate_round"        # the first one is kept
    assert r(50, 1, on=-1) == EARLY                               # no state yet: any slot
    assert r(51, 1, on=-1, early=NS(slot=50)) == "future_slot"
