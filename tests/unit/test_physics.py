"""Each formula of model.md sections 2-5 against values computed by hand (one device/UAV/AP)."""
import math

import numpy as np
import pytest

from wpmec_sim import physics
from wpmec_sim.config import make_config
from wpmec_sim.physics import DeviceDecision, UavDecision, WorldState


def one_of_each(cfg, device_xy=(0.0, 0.0), uav_xy=(30.0, 40.0), ap_xyz=(0.0, 100.0, 5.0),
                device_energy=0.25, uav_energy=300.0, beta=1):
    dxy = np.array([[device_xy]], dtype=float)
    ap = np.array([[ap_xyz]], dtype=float)
    return WorldState(slot=0, device_xy=dxy, device_heading=np.zeros((1, 1), np.int8),
                      device_energy=np.array([[device_energy]]),
                      ap_gain=physics.ap_gain(dxy, ap, cfg),
                      uav_xy=np.array([[uav_xy]], dtype=float),
                      uav_energy=np.array([[uav_energy]]),
                      uav_beta=np.array([[beta]], np.int8), ap_xyz=ap)


@pytest.fixture
def cfg():
    return make_config({"world": {"num_devices": 1, "num_uavs": 1, "num_aps": 1}})


def test_uplink_rate_by_hand(cfg):
    state = one_of_each(cfg)
    plan = physics.plan_slot(state, UavDecision(np.array([[1]]), state.uav_xy.copy()), cfg)
    h = 1e-5 / (10.0 ** 2 + 30.0 ** 2 + 40.0 ** 2)          # (2): H^2 + horizontal distance^2
    expected = 1e6 * math.log2(1 + 0.1 * h / 1e-14)
    assert plan.rate[0, 0] == pytest.approx(expected, rel=1e-12)
    assert plan.tx_power[0, 0] == 0.1 and plan.target[0, 0] == 0


def test_no_type1_uav_means_no_offloading(cfg):
    state = one_of_each(cfg, beta=0)
    plan = physics.plan_slot(state, UavDecision(np.array([[0]]), state.uav_xy.copy()), cfg)
    assert plan.rate[0, 0] == 0.0 and plan.tx_power[0, 0] == 0.0 and plan.target[0, 0] == -1


def test_ap_gain_and_harvest_by_hand(cfg):
    state = one_of_each(cfg)
    d2 = 100.0 ** 2 + 5.0 ** 2                               # 3-D distance to the AP antenna
    assert state.ap_gain[0, 0] == pytest.approx(200.0 / d2, rel=1e-12)
    plan = physics.plan_slot(state, UavDecision(np.array([[1]]), state.uav_xy.copy()), cfg)
    assert plan.harvest_power[0, 0] == pytest.approx(0.5 * 60.0 * 200.0 / d2, rel=1e-12)


@pytest.mark.parametrize("v, expected", [(10.0, 4.63e-5 * 1000 + 112.5 / 10),
                                         (30.0, 4.63e-5 * 27000 + 112.5 / 30),
                                         (50.0, 4.63e-5 * 125000 + 112.5 / 50)])
def test_flight_power_by_hand(cfg, v, expected):
    assert physics.flight_power(np.array(v), cfg) == pytest.approx(expected, rel=1e-12)


def test_loiter_rule(cfg):
    v_star = (112.5 / (3 * 4.63e-5)) ** 0.25
    assert cfg.uav.min_power_speed == pytest.approx(v_star)
    assert v_star == pytest.approx(30.0, abs=0.01)
    # Displacements under v* T fly at v*; above it at displacement / T.
    speeds = physics.airspeed_of(np.array([0.0, 10.0, 29.0, 40.0, 50.0]), cfg)
    np.testing.assert_allclose(speeds, [v_star, v_star, v_star, 40.0, 50.0])
    # Staying put costs the loiter power, about 5 W: no 1/0 at v = 0.
    assert physics.flight_power(speeds[0], cfg) == pytest.approx(5.0, rel=1e-3)


@pytest.mark.parametrize("distance, harvested_w", [(100.0, 112.2), (500.0, 71.25)])
def test_laser_gain_by_hand(cfg, distance, harvested_w):
    # A UAV at horizontal distance d_h with H = 10 m: the 3-D distance is `distance`.
    d_h = math.sqrt(distance ** 2 - 10.0 ** 2)
    g = physics.laser_gain(np.array([[[500.0 + d_h, 500.0]]]), cfg)[0, 0]
    by_hand = 0.01 * 0.2 * math.exp(-1e-6 * distance) / (0.05 + 3.4e-5 * distance) ** 2
    assert g == pytest.approx(by_hand, rel=1e-12)
    assert 0.8 * 200 * g == pytest.approx(harvested_w, abs=0.1)


def test_waypoint_clamped_to_area_and_speed(cfg):
    uav = np.array([[[990.0, 500.0]]])
    xy, dist = physics.clamp_waypoints(uav, np.array([[[2000.0, 500.0]]]), cfg)
    np.testing.assert_allclose(xy, [[[1000.0, 500.0]]])      # area first
    xy, dist = physics.clamp_waypoints(uav, np.array([[[0.0, 500.0]]]), cfg)
    np.testing.assert_allclose(xy, [[[940.0, 500.0]]])       # then 50 m/s * 1 s
    assert dist[0, 0] == pytest.approx(50.0)


def slot(cfg, state, alpha, tau, beta=1, waypoint=None):
    wp = state.uav_xy.copy() if waypoint is None else np.array([[waypoint]], dtype=float)
    plan = physics.plan_slot(state, UavDecision(np.array([[beta]]), wp), cfg)
    rngs = [np.random.default_rng(0)]
    return plan, *physics.apply_slot(state, plan, DeviceDecision(np.array([[alpha]]),
                                                                 np.array([tau])), cfg, rngs)


def test_type1_device_slot_by_hand(cfg):
    state = one_of_each(cfg, device_energy=0.25, ap_xyz=(600.0, 600.0, 5.0))
    plan, nxt, rec = slot(cfg, state, alpha=1, tau=0.3)
    R, ph = plan.rate[0, 0], plan.harvest_power[0, 0]
    p_loc = 1e-28 * (5e8) ** 3                               # 0.0125 W
    assert p_loc == pytest.approx(0.0125)
    local_bits = 5e8 / 50 * 1.0
    assert rec.bits_local[0] == pytest.approx(local_bits)
    assert rec.bits_offloaded[0] == pytest.approx(0.3 * R)      # (4) with alpha = 1
    assert rec.energy_devices[0] == pytest.approx(p_loc + 0.3 * 0.1)  # (5)
    assert rec.harvested_devices[0] == pytest.approx(ph * 0.7)  # (3): harvests in phase 2
    assert nxt.device_energy[0, 0] == pytest.approx(0.25 - p_loc - 0.03 + 0.7 * ph)
    v = cfg.uav.min_power_speed
    p_fly = 4.63e-5 * v ** 3 + 112.5 / v
    assert rec.energy_uavs[0] == pytest.approx(p_fly + 1e-28 * 2.5e9 ** 3)  # (8)
    assert rec.efficiency[0] == pytest.approx(rec.bits[0] / (rec.energy_devices[0]
                                                             + rec.energy_uavs[0]))  # (9)


def test_type2_device_slot_by_hand(cfg):
    state = one_of_each(cfg, device_energy=0.25)
    plan, nxt, rec = slot(cfg, state, alpha=0, tau=0.3)
    R, ph = plan.rate[0, 0], plan.harvest_power[0, 0]
    assert rec.bits_offloaded[0] == pytest.approx(0.7 * R)
    assert rec.energy_devices[0] == pytest.approx(0.0125 + 0.07)
    assert rec.harvested_devices[0] == pytest.approx(0.3 * ph)


def test_battery_runs_out_mid_phase(cfg):
    # Far from the AP (almost no harvest) with 0.02 J: type-1, tau = 0.5. Phase 1 wants
    # (0.0125 + 0.1) * 0.5 = 0.05625 J > 0.02 J + 0 harvest: it runs at 0.02 / 0.05625.
    state = one_of_each(cfg, device_energy=0.02, ap_xyz=(1000.0, 1000.0, 5.0))
    plan, nxt, rec = slot(cfg, state, alpha=1, tau=0.5)
    ph = plan.harvest_power[0, 0]
    frac1 = 0.02 / 0.05625
    # Phase 2: local 0.0125 * 0.5 against harvest ph * 0.5 and an empty battery.
    demand2 = 0.0125 * 0.5
    frac2 = min(1.0, ph * 0.5 / demand2)
    assert rec.bits_offloaded[0] == pytest.approx(frac1 * 0.5 * plan.rate[0, 0])
    assert rec.bits_local[0] == pytest.approx(1e7 * 0.5 * (frac1 + frac2))
    assert rec.device_shortfalls[0] == 1
    assert nxt.device_energy[0, 0] >= 0.0
    assert rec.audit_error[0] < 1e-12


def test_battery_clipped_and_waste_counted(cfg):
    # Next to the AP with a full battery: the harvest that does not fit is wasted.
    state = one_of_each(cfg, device_energy=0.5, device_xy=(0.0, 100.0))
    plan, nxt, rec = slot(cfg, state, alpha=0, tau=0.9)
    # Phase 1 (0.9 s) harvests and fills the battery: the rest is wasted. Phase 2 (0.1 s)
    # offloads from the full battery.
    wasted = 0.9 * (plan.harvest_power[0, 0] - 0.0125)
    assert rec.wasted_devices[0] == pytest.approx(wasted)
    assert nxt.device_energy[0, 0] == pytest.approx(0.5 - 0.1 * (0.0125 + 0.1))
    assert rec.audit_error[0] < 1e-12


def test_uav_that_cannot_pay_is_forced_to_charge(cfg):
    state = one_of_each(cfg, uav_energy=3.0)          # serving costs ~6.56 J
    _, nxt, rec = slot(cfg, state, alpha=1, tau=0.5, beta=1)
    assert rec.uav_violation[0, 0] and rec.uav_violations[0] == 1
    assert rec.beta[0, 0] == 0 and rec.bits_offloaded[0] == 0.0
    assert rec.harvested_uavs[0] > 0 and nxt.uav_energy[0, 0] > 3.0


def test_charging_uav_harvests_laser(cfg):
    state = one_of_each(cfg, uav_xy=(500.0, 500.0), uav_energy=100.0)
    _, nxt, rec = slot(cfg, state, alpha=1, tau=0.5, beta=0)
    g = 0.01 * 0.2 * math.exp(-1e-5) / (0.05 + 3.4e-5 * 10) ** 2
    assert rec.harvested_uavs[0] == pytest.approx(0.8 * 200 * g)
    assert nxt.uav_energy[0, 0] == pytest.approx(100.0 + 0.8 * 200 * g - rec.energy_uavs[0])


def test_devices_walk_along_streets_and_turn(cfg):
    cfg = make_config({"world": {"num_devices": 200, "num_uavs": 1, "num_aps": 1}})
    state, rngs = physics.initial_state(cfg, [3])
    xy, head = state.device_xy, state.device_heading
    for _ in range(500):
        new, head = physics.move_devices(xy, head, cfg, rngs)
        step = np.abs(new - xy).sum(axis=-1)     # Manhattan length of the move
        assert (step <= cfg.device.speed_max + 1e-9).all()
        assert (step >= cfg.device.speed_min - 1e-9).all()
        xy = new
        on = np.isclose(xy / 100.0, np.round(xy / 100.0), atol=1e-9).any(axis=-1)
        assert on.all()
        assert (xy >= 0).all() and (xy <= 1000).all()


def test_threshold_alpha(cfg):
    theta = (0.0125 + 0.1) * 1.0
    e = np.array([[0.0, theta, theta + 1e-9, 0.5]])
    np.testing.assert_array_equal(physics.threshold_alpha(e, cfg), [[0, 0, 1, 1]])
