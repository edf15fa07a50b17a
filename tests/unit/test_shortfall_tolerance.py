"""A device phase short of energy by rounding (the scheduler's 1e-12 tolerance leaves ~1e-13 J on
the binding tau bound) is not a shortfall: it is counted apart, in device_shortfalls_rounding."""
import numpy as np
import pytest

from wpmec_sim import physics
from wpmec_sim.config import make_config
from wpmec_sim.metrics import format_summary, slot_metrics, summarize
from wpmec_sim.physics import SHORTFALL_TOLERANCE_J, DeviceDecision, UavDecision, WorldState

PHASE1_DEMAND_J = (0.0125 + 0.1) * 0.5   # type-1, tau = 0.5: local + transmit power, 0.5 s


@pytest.fixture
def cfg():
    return make_config({"world": {"num_devices": 1, "num_uavs": 1, "num_aps": 1}})


def run_slot(cfg, device_energy):
    """Type-1 device, tau = 0.5: phase 1 (offloading, no harvest) wants PHASE1_DEMAND_J from
    the battery; phase 2 is paid by the AP's harvest (the AP is 100 m away)."""
    dxy = np.zeros((1, 1, 2))
    ap = np.array([[[0.0, 100.0, 5.0]]])
    state = WorldState(slot=0, device_xy=dxy, device_heading=np.zeros((1, 1), np.int8),
                       device_energy=np.array([[device_energy]]),
                       ap_gain=physics.ap_gain(dxy, ap, cfg),
                       uav_xy=np.array([[[30.0, 40.0]]]), uav_energy=np.array([[300.0]]),
                       uav_beta=np.array([[1]], np.int8), ap_xyz=ap)
    plan = physics.plan_slot(state, UavDecision(np.array([[1]]), state.uav_xy.copy()), cfg)
    _, rec = physics.apply_slot(state, plan, DeviceDecision(np.array([[1]]), np.array([0.5])),
                                cfg, [np.random.default_rng(0)])
    return rec


@pytest.mark.parametrize("deficit_j, real, rounding", [
    (0.0, 0, 0),
    (2e-13, 0, 1),            # as measured in the runs: 1.4e-13 to 2.3e-13 J
    (SHORTFALL_TOLERANCE_J / 2, 0, 1),
    (SHORTFALL_TOLERANCE_J * 10, 1, 0),
    (1e-3, 1, 0),
])
def test_rounding_deficit_is_counted_apart(cfg, deficit_j, real, rounding):
    rec = run_slot(cfg, PHASE1_DEMAND_J - deficit_j)
    assert rec.device_shortfalls[0] == real
    assert rec.device_shortfalls_rounding[0] == rounding
    m = slot_metrics(rec, cfg.world.slot_length)
    assert (m["device_shortfalls"], m["device_shortfalls_rounding"]) == (real, rounding)


def test_summary_reports_both_counters(cfg):
    slots = [slot_metrics(run_slot(cfg, PHASE1_DEMAND_J - d), cfg.world.slot_length)
             for d in (2e-13, 2e-13, 1e-3, 0.0)]
    s = summarize(slots)
    assert s["device_shortfalls"] == 1 and s["device_shortfalls_rounding"] == 2
    text = format_summary(s)
    assert "device phase shortfalls    1" in text
    assert "rounding-level" in text and "2" in text.split("rounding-level")[1]


def test_metric_label_states_the_tolerance():
    from wpmec_msgs_py.schema import METRICS_COUNTS, METRICS_FIELDS
    text = dict(METRICS_FIELDS)
    assert f"{SHORTFALL_TOLERANCE_J:g}".replace("e-09", "e-9") in text["device_shortfalls"]
    assert "device_shortfalls_rounding" in METRICS_COUNTS
