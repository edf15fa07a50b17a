"""Invariants of the physics core over random scenarios and decisions (hypothesis)."""
import numpy as np
from hypothesis import given, settings, strategies as st

from wpmec_sim.config import make_config
from wpmec_sim.env import WpmecEnv
from wpmec_sim.physics import DeviceDecision, UavDecision

scenario = st.fixed_dictionaries({
    "num_devices": st.integers(1, 30), "num_uavs": st.integers(1, 5),
    "num_aps": st.integers(1, 6), "seed": st.integers(0, 2**31)})


def random_decisions(rng, n, m, u, side=1000.0):
    uav = UavDecision(beta=rng.integers(0, 2, (n, u)), waypoint=rng.uniform(-100, side + 100, (n, u, 2)))
    dev = DeviceDecision(alpha=rng.integers(0, 2, (n, m)), tau=rng.uniform(0, 1, n),
                         local=bool(rng.integers(0, 2)))
    return uav, dev


@settings(max_examples=40, deadline=None)
@given(scenario, st.integers(1, 3), st.integers(0, 2**31))
def test_batteries_books_and_streets(world, n, seed):
    cfg = make_config({"world": world})
    env = WpmecEnv(cfg, n)
    env.reset(seed=world["seed"])
    rng = np.random.default_rng(seed)
    for _ in range(25):
        uav, dev = random_decisions(rng, n, world["num_devices"], world["num_uavs"])
        env.step(uav, dev)
        s, rec = env.state, env.last_record
        assert (s.device_energy >= 0).all() and (s.device_energy <= cfg.device.battery_capacity).all()
        assert (s.uav_energy >= 0).all() and (s.uav_energy <= cfg.uav.battery_capacity).all()
        assert (rec.audit_error < 1e-9).all()
        on = np.isclose(s.device_xy / 100.0, np.round(s.device_xy / 100.0), atol=1e-9).any(-1)
        assert on.all() and (s.device_xy >= 0).all() and (s.device_xy <= 1000).all()
        assert (s.uav_xy >= 0).all() and (s.uav_xy <= 1000).all()
        assert np.isfinite(rec.efficiency).all() and (rec.efficiency >= 0).all()


@settings(max_examples=15, deadline=None)
@given(scenario, st.integers(2, 5), st.integers(0, 2**31))
def test_batch_of_n_equals_n_single_runs(world, n, seed):
    cfg = make_config({"world": world})
    batch = WpmecEnv(cfg, n)
    batch.reset(seed=world["seed"])
    singles = [WpmecEnv(cfg, 1) for _ in range(n)]
    for i, e in enumerate(singles):
        e.reset(seed=[world["seed"] + i])
    rng = np.random.default_rng(seed)
    for _ in range(15):
        uav, dev = random_decisions(rng, n, world["num_devices"], world["num_uavs"])
        batch.step(uav, dev)
        for i, e in enumerate(singles):
            e.step(UavDecision(uav.beta[i:i + 1], uav.waypoint[i:i + 1]),
                   DeviceDecision(dev.alpha[i:i + 1], dev.tau[i:i + 1], dev.local))
            for name in ("device_xy", "device_energy", "uav_xy", "uav_energy", "uav_beta"):
                np.testing.assert_array_equal(getattr(batch.state, name)[i],
                                              getattr(e.state, name)[0])
            assert batch.last_record.efficiency[i] == e.last_record.efficiency[0]


def test_seeded_runs_are_bit_for_bit_reproducible():
    cfg = make_config()
    runs = []
    for _ in range(2):
        env = WpmecEnv(cfg, 2)
        env.reset(seed=7)
        rng = np.random.default_rng(1)
        effs = []
        for _ in range(50):
            env.step(*random_decisions(rng, 2, 40, 4))
            effs.append(env.last_record.efficiency.copy())
        runs.append((np.array(effs), env.state.device_xy.copy(), env.state.uav_energy.copy()))
    for a, b in zip(*runs):
        np.testing.assert_array_equal(a, b)
