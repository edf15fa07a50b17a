"""The simulator's slot protocol refuses, with a reason to count, every decision it will not use."""
from wpmec_sim.config import make_config
from wpmec_sim.env import fallback_device_schedule, loiter_decision
from wpmec_sim.physics import plan_slot
from wpmec_sim.slot_coordinator import SlotCoordinator

CFG = make_config(overrides=["world.num_devices=8", "world.num_uavs=2"])


def decisions(core):
    uav = loiter_decision(core.state)
    devices = fallback_device_schedule(core.state, plan_slot(core.state, uav, CFG), CFG)
    return uav, devices


def test_every_refusal_has_its_reason_and_the_pair_is_applied():
    core = SlotCoordinator(CFG, 1)
    core.begin_slot()
    uav, dev = decisions(core)
    top = CFG.scheduling.max_rounds
    assert core.offer_devices(1, 1, dev) == "future_slot"
    assert core.offer_devices(0, top + 1, dev) == "wrong_round"
    assert core.offer_uav(0, top + 1, True, uav) == "wrong_round"
    assert core.offer_devices(0, 1, dev) is None
    assert core.offer_devices(0, 1, dev) == "duplicate_round"
    assert core.offer_uav(0, 1, False, uav) is None
    assert core.offer_uav(0, 1, False, uav) == "duplicate_round"
    assert not core.ready
    assert core.offer_devices(0, 2, dev) is None
    assert core.offer_uav(0, 2, True, uav) is None
    assert core.offer_uav(0, 2, True, uav) == "duplicate_final"
    assert core.offer_uav(0, 3, True, uav) == "duplicate_final"
    assert core.ready
    out = core.finish()
    assert not out.missed and out.metrics["rounds"] == 2
    core.begin_slot()
    assert core.offer_devices(0, 1, dev) == "stale_slot"
    assert core.offer_uav(0, 1, True, uav) == "stale_slot"
