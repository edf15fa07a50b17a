"""The decision nodes' slot protocols without processes (wpmec_scheduler.protocols): the rules
for well-formed input of the wrong slot or round, the answers, and a whole slot loop of
contract messages between the simulator's SlotCoordinator and the two protocols, which must
decide what the headless decide_slot decides."""
import subprocess
import sys
from types import SimpleNamespace as NS

import numpy as np
import pytest

from wpmec_msgs_py.contract import DeviceDecisionMsg, StateMsg, UavDecisionMsg
from wpmec_scheduler.alternation import decide_slot
from wpmec_scheduler.baselines.greedy import GreedyPolicy
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_scheduler.protocols import (EARLY, LATE_FINAL, DeviceSchedulerProtocol, Drop,
                                       PolicyProtocol, Publish, StateGate, Wait)
from wpmec_sim.config import make_config
from wpmec_sim.env import fallback_device_schedule, loiter_decision
from wpmec_sim.messages import (devices_from_msg, devices_to_msg, state_from_msg, state_to_msg,
                                uav_from_msg, uav_to_msg)
from wpmec_sim.metrics import RECORD_KEYS, slot_metrics
from wpmec_sim.physics import ObservedState, apply_slot, initial_state, plan_slot
from wpmec_sim.slot_coordinator import SlotCoordinator

CFG = make_config()          # max_rounds = 3
MURAL = make_device_scheduler("mural")


class Clock:
    t = 0.0

    def __call__(self):
        return self.t


def state(slot, content=0):
    return NS(slot=slot, content=content)   # StateMsg compares by value; so does NS


# --------------------------------------------------------------------------------------------
# The rules, one case at a time (the protocol put in the situation by hand)
# --------------------------------------------------------------------------------------------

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


def device_scheduler_at(slot, answered=2, seen=False, late=None):
    p = DeviceSchedulerProtocol(CFG, MURAL)
    p.gate.slot, p.rounds_answered, p.final_seen, p.late_final = slot, answered, seen, late
    return p


def policy_at(slot, next_round=2, sent=False, early=None):
    p = PolicyProtocol(CFG, GreedyPolicy())
    p.gate.slot, p.next_round, p.final_sent, p.early = slot, next_round, sent, early
    return p


def test_uav_decisions_at_the_device_scheduler():
    def r(slot, rnd, final=False, answered=2, seen=False, late=None):
        return device_scheduler_at(7, answered, seen, late).uav_decision_reason(
            NS(slot=slot, round=rnd, final=final))
    assert r(7, 2) is None and r(7, 2, final=True) is None
    assert r(6, 2) == "stale_slot" and r(8, 2) == "future_slot"
    assert r(7, 1) == "wrong_round" and r(7, 3, final=True) == "wrong_round"
    assert r(7, 2, final=True, seen=True) == "after_final" == r(7, 2, seen=True)
    # slot 6's final came after slot 7's state: taken once, quietly; anything else is stale
    assert r(6, 3, final=True, late=(6, 3)) == LATE_FINAL
    assert r(6, 3, late=(6, 3)) == "stale_slot" == r(6, 2, final=True, late=(6, 3))


def test_device_decisions_at_the_policy():
    def r(slot, rnd, on=7, nxt=2, sent=False, early=None):
        return policy_at(on, nxt, sent, early).device_decision_reason(NS(slot=slot, round=rnd))
    assert r(7, 2) is None
    assert r(6, 2) == "stale_slot" and r(7, 1) == "wrong_round" and r(7, 2, sent=True) == "after_final"
    assert r(8, 1) == EARLY                                      # round 1 ahead of its state
    assert r(8, 2) == "future_slot" and r(9, 1) == "future_slot"
    assert r(8, 1, early=NS(slot=8)) == "duplicate_round"        # the first one is kept
    assert r(50, 1, on=-1) == EARLY                               # no state yet: any slot
    assert r(51, 1, on=-1, early=NS(slot=50)) == "future_slot"


# --------------------------------------------------------------------------------------------
# The answers, driven by messages
# --------------------------------------------------------------------------------------------

@pytest.fixture
def world():
    s, rngs = initial_state(CFG, [3])
    return s, rngs


def state_msg(s, slot=None):
    m = state_to_msg(s, CFG)
    if slot is not None:
        m = StateMsg(slot, m.devices, m.uavs)
    return m


def uav_msg(s, slot, rnd, final):
    return uav_to_msg(loiter_decision(s), slot, rnd, final, CFG)


def device_msg(s, slot, rnd, final=False):
    plan = plan_slot(s, loiter_decision(s), CFG)
    return devices_to_msg(fallback_device_schedule(s, plan, CFG), slot, rnd, final)


def test_device_scheduler_answers_each_round_and_counts_the_rest(world):
    s, _ = world
    p = DeviceSchedulerProtocol(CFG, MURAL)
    a = p.on_state(state_msg(s))
    assert isinstance(a, Publish) and isinstance(a.message, DeviceDecisionMsg)
    assert (a.message.slot, a.message.round, a.message.final) == (0, 1, False)
    a = p.on_decision(uav_msg(s, 0, 1, False))
    assert (a.message.round, a.message.final) == (2, False)
    # a repeat of round 1 is the wrong round: dropped with where the node stood
    a = p.on_decision(uav_msg(s, 0, 1, False))
    assert isinstance(a, Drop) and a.reason == "wrong_round"
    assert a.detail == "slot 0 round 1, on slot 0 round 2"
    assert isinstance(a.message, UavDecisionMsg)
    a = p.on_decision(uav_msg(s, 0, 2, False))
    assert (a.message.round, a.message.final) == (3, True)     # max_rounds: the last one
    assert p.on_decision(uav_msg(s, 0, 3, True)) == Wait("final")
    assert p.on_decision(uav_msg(s, 0, 3, True)).reason == "after_final"
    # the next slot: its state overtook nothing (slot 0's final came): no late final
    a = p.on_state(state_msg(s, 1))
    assert a.message.slot == 1 and p.late_final is None
    assert p.on_state(state_msg(s, 0)).reason == "stale_slot"


def test_device_scheduler_takes_the_late_final_once(world):
    s, _ = world
    p = DeviceSchedulerProtocol(CFG, MURAL)
    p.on_state(state_msg(s))
    p.on_decision(uav_msg(s, 0, 1, False))     # answers round 2
    p.on_state(state_msg(s, 1))                # slot 1 before slot 0's final
    assert p.late_final == (0, 2)
    assert p.on_decision(uav_msg(s, 0, 2, True)) == Wait("late_final")
    assert p.on_decision(uav_msg(s, 0, 2, True)).reason == "stale_slot"   # only once


def test_device_scheduler_restarts_the_slot_on_the_same_state(world):
    s, _ = world
    p = DeviceSchedulerProtocol(CFG, MURAL)
    first = p.on_state(state_msg(s)).message
    p.on_decision(uav_msg(s, 0, 1, False))
    again = p.on_state(state_msg(s))           # the simulator resumed slot 0
    assert again.message == first and p.rounds_answered == 1
    changed = StateMsg(0, state_msg(s).devices.copy(), state_msg(s).uavs)
    changed.devices["energy"][0] += 1.0
    assert p.on_state(changed).reason == "duplicate_slot"


def test_policy_holds_round_one_ahead_of_its_state(world):
    s, _ = world
    p = PolicyProtocol(CFG, GreedyPolicy())
    p.role.policy.reset(1, 0)
    early = device_msg(s, 0, 1)
    assert p.on_decision(early) == Wait("held") and p.early is early
    assert p.on_decision(device_msg(s, 0, 1)).reason == "duplicate_round"
    a = p.on_state(state_msg(s))               # its state: the held one is answered
    assert isinstance(a, Publish) and isinstance(a.message, UavDecisionMsg)
    assert (a.message.slot, a.message.round, a.message.final) == (0, 1, False)
    assert p.next_round == 2 and p.early is None
    # a held decision whose slot never comes is dropped when the next state is taken (states
    # were lost: after gap_s any later slot is taken)
    p2 = PolicyProtocol(CFG, GreedyPolicy(), StateGate(gap_s=0.0))
    p2.role.policy.reset(1, 0)
    p2.on_state(state_msg(s))
    p2.on_decision(device_msg(s, 1, 1))
    a = p2.on_state(state_msg(s, 3))
    assert isinstance(a, Drop) and a.reason == "stale_slot" and a.message.slot == 1
    assert a.detail == "held round 1 of slot 1, now on slot 3"


def test_policy_stops_at_the_final_round(world):
    s, _ = world
    p = PolicyProtocol(CFG, GreedyPolicy())
    p.role.policy.reset(1, 0)
    assert p.on_state(state_msg(s)) == Wait("state")
    finals = [p.on_decision(device_msg(s, 0, r)).message.final for r in (1, 2, 3)
              if not p.final_sent]
    assert finals[-1] and not any(finals[:-1]) and p.final_sent
    a = p.on_decision(device_msg(s, 0, len(finals) + 1))
    assert isinstance(a, Drop) and a.reason == "after_final"


# --------------------------------------------------------------------------------------------
# The slot loop over contract messages equals the headless alternation
# --------------------------------------------------------------------------------------------

def run_protocols(slots, device_side, policy, seed):
    """The graph's slot loop without processes: every message goes through its contract
    (to_msg + from_msg, as on the wire) between the coordinator and the two protocols."""
    core = SlotCoordinator(CFG, seed)
    dev_p = DeviceSchedulerProtocol(CFG, make_device_scheduler(device_side))
    pol_p = PolicyProtocol(CFG, policy)
    T = CFG.world.slot_length
    wire = {StateMsg: StateMsg.from_msg, DeviceDecisionMsg: DeviceDecisionMsg.from_msg,
            UavDecisionMsg: UavDecisionMsg.from_msg}

    def carry(m):
        return wire[type(m)](m.to_msg(T), T)

    out = []
    for _ in range(slots):
        st = carry(state_to_msg(core.begin_slot(), CFG))
        inbox = []                                  # (receiver, message)
        for p in (pol_p, dev_p):
            a = p.on_state(st)
            if isinstance(a, Publish):
                inbox.append(a.message)
        while inbox:
            m = carry(inbox.pop(0))
            if isinstance(m, DeviceDecisionMsg):
                assert core.offer_devices(m.slot, m.round, devices_from_msg(m)) is None
                a = pol_p.on_decision(m)
            else:
                assert core.offer_uav(m.slot, m.round, m.final, uav_from_msg(m)) is None
                a = dev_p.on_decision(m)
            assert not isinstance(a, Drop), a
            if isinstance(a, Publish):
                inbox.append(a.message)
        assert core.ready
        outcome = core.finish()
        assert not outcome.missed
        out.append(outcome.metrics)
    return out


@pytest.mark.parametrize("device_side", ["mural", "scr"])
def test_protocols_decide_what_the_headless_loop_decides(device_side):
    slots, seed = 12, 4
    p = GreedyPolicy()
    p.reset(1, seed)
    graph = run_protocols(slots, device_side, p, seed)
    q = GreedyPolicy()
    q.reset(1, seed)
    s, rngs = initial_state(CFG, [seed])
    side = make_device_scheduler(device_side)
    for t in range(slots):
        d = decide_slot(s, q, side, CFG)
        s, record = apply_slot(s, plan_slot(s, d.uav, CFG), d.devices, CFG, rngs)
        want = slot_metrics(record, CFG.world.slot_length)
        got = graph[t]
        assert {k: got[k] for k in RECORD_KEYS} == {k: want[k] for k in RECORD_KEYS}, t
        assert got["rounds"] == d.rounds and got["n_starved"] == int(d.devices.n_starved[0])


def test_a_scheduler_sees_only_the_observed_state(world):
    s, _ = world
    seen = state_from_msg(state_to_msg(s, CFG))
    assert type(seen) is ObservedState and not hasattr(seen, "ap_xyz")
    v = s.view()
    assert type(v) is ObservedState
    for name in ObservedState.__dataclass_fields__:
        if name != "slot":
            np.testing.assert_array_equal(getattr(seen, name), getattr(v, name))


def test_the_protocols_import_without_rclpy_or_torch():
    code = ("import sys, wpmec_scheduler.protocols; "
            "bad = [m for m in sys.modules if m.startswith(('rclpy', 'torch'))]; "
            "assert not bad, bad")
    subprocess.run([sys.executable, "-c", code], check=True)
