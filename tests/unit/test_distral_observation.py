"""The egocentric observation (distral/observation.py): layout by hand, a loop reference, shapes."""
import math

import numpy as np
import pytest

from wpmec_scheduler.actions import MOVE_OFFSETS
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.observation import (CELL_CHANNELS, GLOBAL_FEATURES, OTHER_FEATURES,
                                                 OWN_FEATURES, SECTORS, encode,
                                                 observation_size, ring_edges)
from wpmec_sim.config import make_config
from wpmec_sim.env import WpmecEnv, fallback_device_schedule
from wpmec_sim.physics import DeviceDecision, WorldState

HP = DistralConfig()


def grid_offset(hp=HP):
    return OWN_FEATURES + GLOBAL_FEATURES + OTHER_FEATURES * (hp.max_uavs - 1)


def cell(obs, ring, sector, hp=HP):
    i = grid_offset(hp) + (ring * SECTORS + sector) * CELL_CHANNELS
    return obs[i:i + CELL_CHANNELS]


def hand_state(cfg):
    r = 150.0 / math.sqrt(2.0)
    dxy = np.array([[[530.0, 500.0], [500.0 + r, 500.0 + r], [500.0, 100.0]]])
    return WorldState(slot=0, device_xy=dxy, device_heading=np.zeros((1, 3), np.int8),
                      device_energy=np.array([[0.25, 0.5, 0.05]]), ap_gain=np.ones((1, 3)),
                      uav_xy=np.array([[[500.0, 500.0], [600.0, 500.0]]]),
                      uav_energy=np.array([[400.0, 100.0]]), uav_beta=np.array([[1, 0]], np.int8),
                      ap_xyz=np.zeros((1, 1, 3)))


def test_layout_by_hand():
    cfg = make_config({"world": {"num_devices": 3, "num_uavs": 2}})
    state = hand_state(cfg)
    dev = DeviceDecision(alpha=np.array([[1, 1, 0]], np.int8), tau=np.array([0.3]))
    obs = encode(state, dev, cfg, HP)
    assert obs.shape == (1, 2, observation_size(HP)) and obs.dtype == np.float32
    o = obs[0, 0]
    np.testing.assert_allclose(o[:4], [0.5, 0.5, 1.0, 1.0], rtol=1e-6)     # x, y, energy, beta
    assert o[4] == pytest.approx(math.hypot(0, 0) / 1000)                   # at the laser
    assert o[5] == 1.0 and o[6] == 1.0                      # plenty of energy, can serve
    g = OWN_FEATURES
    np.testing.assert_allclose(o[g:g + 3], [0.3, 2 / 3, (0.5 + 1.0 + 0.1) / 3], rtol=1e-6)
    # the other UAV: 100 m east, 1/4 battery, charging, present; then zero padding
    k = OWN_FEATURES + GLOBAL_FEATURES
    np.testing.assert_allclose(o[k:k + OTHER_FEATURES], [0.1, 0.0, 0.25, 0.0, 1.0], rtol=1e-6,
                               atol=1e-7)
    assert not o[k + OTHER_FEATURES:grid_offset()].any()
    # devices: 30 m east -> ring 0 sector 0; 150 m north-east -> ring 2 sector 1;
    # 400 m south -> ring 4 (400 is that ring's inner edge) sector 6
    np.testing.assert_allclose(cell(o, 0, 0), [1 / 3, 0.5, 1.0], rtol=1e-6)
    np.testing.assert_allclose(cell(o, 2, 1), [1 / 3, 1.0, 1.0], rtol=1e-6)
    np.testing.assert_allclose(cell(o, 4, 6), [1 / 3, 0.1, 0.0], rtol=1e-6)
    # nothing anywhere else: counts 1, energies 0.5 + 1.0 + 0.1, alpha 1 + 1 + 0
    assert o[grid_offset():].sum() == pytest.approx(1.0 + 1.6 + 2.0, rel=1e-6)
    # the sectors are the headings of the move actions: sector k is the direction of move 1 + k
    for k in range(8):
        ang = math.atan2(MOVE_OFFSETS[1 + k, 1], MOVE_OFFSETS[1 + k, 0])
        assert round(ang / (math.pi / 4)) % 8 == k


def reference_grid(state, devices, cfg, hp):
    """A plain loop over environments, UAVs and devices."""
    n, u = state.uav_energy.shape
    m = state.device_energy.shape[1]
    edges = ring_edges(hp)
    out = np.zeros((n, u, hp.rings, SECTORS, 3))
    for i in range(n):
        for j in range(u):
            for k in range(m):
                dx, dy = state.device_xy[i, k] - state.uav_xy[i, j]
                ring = int(np.sum(edges <= math.hypot(dx, dy))) - 1
                sector = int(math.floor(math.atan2(dy, dx) / (math.pi / 4) + 0.5)) % 8
                out[i, j, ring, sector] += [1, state.device_energy[i, k] / 0.5,
                                            devices.alpha[i, k]]
    cnt = out[..., 0:1]
    out[..., 1:] = np.where(cnt > 0, out[..., 1:] / np.maximum(cnt, 1), 0)
    out[..., 0] /= m
    return out.reshape(n, u, -1)


def test_vectorised_grid_equals_a_loop():
    cfg = make_config({"world": {"num_devices": 23, "num_uavs": 3}})
    env = WpmecEnv(cfg, 2)
    env.reset(seed=7)
    dev = fallback_device_schedule(env.state, None, cfg)
    obs = encode(env.state, dev, cfg, HP)
    np.testing.assert_allclose(obs[..., grid_offset():], reference_grid(env.state, dev, cfg, HP),
                               rtol=1e-6, atol=1e-7)


@pytest.mark.parametrize("m, u, aps", [(20, 4, 4), (100, 4, 9), (40, 8, 4), (5, 1, 1)])
def test_size_does_not_depend_on_m_or_aps(m, u, aps):
    cfg = make_config({"world": {"num_devices": m, "num_uavs": u, "num_aps": aps}})
    env = WpmecEnv(cfg, 2)
    env.reset(seed=1)
    obs = encode(env.state, fallback_device_schedule(env.state, None, cfg), cfg, HP)
    assert obs.shape == (2, u, observation_size(HP)) and np.isfinite(obs).all()


def test_low_battery_features():
    cfg = make_config({"world": {"num_devices": 3, "num_uavs": 2}})
    state = hand_state(cfg)
    state.uav_energy[0] = [6.0, 40.0]          # one slot of serving at loiter costs about 6.56 J
    dev = DeviceDecision(alpha=np.array([[1, 1, 0]], np.int8), tau=np.array([0.3]))
    o = encode(state, dev, cfg, HP)[0]
    assert o[0, 6] == 0.0 and o[1, 6] == 1.0
    assert o[0, 5] == pytest.approx(6.0 / 65.6, rel=2e-3) and o[1, 5] == pytest.approx(
        40.0 / 65.6, rel=2e-3)


def test_others_sorted_by_distance_and_too_many_uavs_refused():
    cfg = make_config({"world": {"num_devices": 5, "num_uavs": 4}})
    env = WpmecEnv(cfg, 1)
    env.reset(seed=3)
    env.state.uav_xy[0] = [[0, 0], [300, 0], [100, 0], [0, 200]]
    obs = encode(env.state, fallback_device_schedule(env.state, None, cfg), cfg, HP)
    k0 = OWN_FEATURES + GLOBAL_FEATURES
    rel_x = [obs[0, 0, k0 + k * OTHER_FEATURES] for k in range(3)]
    rel_y = [obs[0, 0, k0 + 1 + k * OTHER_FEATURES] for k in range(3)]
    np.testing.assert_allclose(rel_x, [0.1, 0.0, 0.3], atol=1e-7)
    np.testing.assert_allclose(rel_y, [0.0, 0.2, 0.0], atol=1e-7)
    with pytest.raises(ValueError, match="max_uavs"):
        encode(env.state, fallback_device_schedule(env.state, None, cfg), cfg,
               DistralConfig(max_uavs=3))


def test_service_features_by_hand():
    """The switch appends own q, the 16 moves' relative gains and the others' relative gains."""
    from wpmec_scheduler.distral.observation import SERVICE_GAIN_SCALE
    cfg = make_config({"world": {"num_devices": 3, "num_uavs": 2}})
    state = hand_state(cfg)
    dev = DeviceDecision(alpha=np.array([[1, 1, 0]], np.int8), tau=np.array([0.3]))
    hp = DistralConfig(service_features=True)
    obs = encode(state, dev, cfg, hp)
    assert obs.shape == (1, 2, observation_size(HP) + 17 + hp.max_uavs - 1)
    # the rest of the vector is the observation without the switch
    np.testing.assert_array_equal(obs[..., :observation_size(HP)], encode(state, dev, cfg, HP))
    ch, h2 = cfg.channel, cfg.world.uav_altitude ** 2
    snr0 = cfg.device.tx_power * ch.reference_gain / ch.noise_power

    def q(x, y):   # the loop reference: mean relative uplink rate from (x, y)
        rates = [math.log2(1 + snr0 / ((dx - x) ** 2 + (dy - y) ** 2 + h2))
                 for dx, dy in state.device_xy[0]]
        return sum(rates) / len(rates) / math.log2(1 + snr0 / h2)

    tail = obs[0, 0, observation_size(HP):]
    q0 = q(500.0, 500.0)
    assert tail[0] == pytest.approx(q0, rel=1e-6)
    for j in range(1, 17):
        x, y = np.clip(np.array([500.0, 500.0]) + MOVE_OFFSETS[j], 0, 1000)
        assert tail[j] == pytest.approx(SERVICE_GAIN_SCALE * (q(x, y) / q0 - 1), abs=1e-5)
    assert tail[17] == pytest.approx(SERVICE_GAIN_SCALE * (q(600.0, 500.0) / q0 - 1), abs=1e-5)
    assert not tail[18:].any()                                  # padding of the absent UAVs
    # UAV 1 sees UAV 0 as better placed (nearer the devices): a positive gain
    assert obs[0, 1, observation_size(HP) + 17] > 0 > tail[17]


def test_coverage_features_by_hand():
    """The switch appends, per destination, the rate the UAV would add over the devices' best
    known server, as a fraction of its own mean rate: 1 at its position when nobody serves."""
    cfg = make_config({"world": {"num_devices": 3, "num_uavs": 2}})
    state = hand_state(cfg)                      # UAV 0 at (500, 500) serves, UAV 1 does not
    dev = DeviceDecision(alpha=np.array([[1, 1, 0]], np.int8), tau=np.array([0.3]))
    hp = DistralConfig(coverage_features=True)
    obs = encode(state, dev, cfg, hp)
    assert obs.shape == (1, 2, observation_size(HP) + 17)
    np.testing.assert_array_equal(obs[..., :observation_size(HP)], encode(state, dev, cfg, HP))
    ch, h2 = cfg.channel, cfg.world.uav_altitude ** 2
    snr0 = cfg.device.tx_power * ch.reference_gain / ch.noise_power

    def rates(x, y):
        return [math.log2(1 + snr0 / ((dx - x) ** 2 + (dy - y) ** 2 + h2))
                for dx, dy in state.device_xy[0]]

    def dest(xy, j):
        return np.clip(np.asarray(xy) + MOVE_OFFSETS[j], 0, 1000)

    served = rates(500.0, 500.0)
    for viewer, xy, best in ((0, (500.0, 500.0), [0.0] * 3), (1, (600.0, 500.0), served)):
        own = sum(rates(*xy))
        tail = obs[0, viewer, observation_size(HP):]
        for j in range(17):
            added = sum(max(0.0, r - b) for r, b in zip(rates(*dest(xy, j)), best))
            assert tail[j] == pytest.approx(added / own, rel=1e-6, abs=1e-7)
    assert obs[0, 0, observation_size(HP)] == pytest.approx(1.0)
    # UAV 1 reaches only the device at (606, 606) better than the serving UAV 0: it adds little
    assert 0 < obs[0, 1, observation_size(HP)] < 0.5
    # not yet decided this round (sequential): the others' last beta is not counted
    late = encode(state, dev, cfg, hp, undecided=np.array([True, False]))
    assert late[0, 1, observation_size(HP)] == pytest.approx(1.0)
