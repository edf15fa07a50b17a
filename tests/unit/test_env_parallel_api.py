"""The PettingZoo parallel environment (N = 1): PettingZoo's own API and seed checks, the spaces
it declares, and that its episode is the batched slot environment's, slot for slot."""
import numpy as np
import pytest
from pettingzoo.test import parallel_api_test, parallel_seed_test

from wpmec_sim.config import make_config
from wpmec_sim.env import WpmecEnv
from wpmec_sim.parallel_env import WpmecParallelEnv
from wpmec_sim.physics import DeviceDecision, threshold_alpha

CFG = make_config({"world": {"num_devices": 12, "num_uavs": 3, "num_aps": 2}})


def test_pettingzoo_parallel_api_test():
    parallel_api_test(WpmecParallelEnv(CFG), num_cycles=60)
    parallel_api_test(WpmecParallelEnv(CFG, max_slots=7), num_cycles=60)   # episodes that end


def test_pettingzoo_parallel_seed_test():
    parallel_seed_test(lambda: WpmecParallelEnv(CFG, max_slots=40))


def test_agents_spaces_and_episode_end():
    env = WpmecParallelEnv(CFG, max_slots=30)
    assert env.possible_agents == ["uav_0", "uav_1", "uav_2"]
    obs, infos = env.reset(seed=3)
    assert env.agents == env.possible_agents and set(infos) == set(env.agents)
    for a in env.possible_agents:   # the same object on every call, one per agent
        assert env.action_space(a) is env.action_space(a)
    assert env.action_space("uav_0") is not env.action_space("uav_1")
    for a in env.possible_agents:
        env.action_space(a).seed(7)
    slots = 0
    while env.agents:
        for a in env.agents:
            assert env.observation_space(a).contains(obs[a]), (a, obs[a])
        actions = {a: env.action_space(a).sample() for a in env.agents}
        obs, rewards, terminations, truncations, infos = env.step(actions)
        slots += 1
        for a in env.possible_agents:
            assert type(rewards[a]) is float and np.isfinite(rewards[a])
            assert terminations[a] is False and truncations[a] is (slots == 30)
            assert infos[a]["record"]["slot"] == slots - 1
    assert slots == 30
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})


def test_bad_actions_are_named():
    env = WpmecParallelEnv(CFG)
    env.reset(seed=0)
    good = {a: {"beta": 1, "waypoint": (500.0, 500.0)} for a in env.possible_agents}
    with pytest.raises(ValueError, match="no action for uav_1"):
        env.step({k: v for k, v in good.items() if k != "uav_1"})
    with pytest.raises(ValueError, match=r"\['beta'\] = 2"):
        env.step({**good, "uav_2": {"beta": 2, "waypoint": (0.0, 0.0)}})
    with pytest.raises(ValueError, match="waypoint"):
        env.step({**good, "uav_0": {"beta": 0, "waypoint": (np.nan, 1.0)}})
    with pytest.raises(ValueError, match="seed"):
        env.reset(seed=-1)


def tau_from_energy(state, plan, cfg):
    """A device side that depends on the state and the plan (so that passing the wrong ones
    would show): threshold alpha, tau from the mean device battery."""
    alpha = threshold_alpha(state.device_energy, cfg)
    tau = 0.2 + 0.6 * state.device_energy.mean(axis=1) / cfg.device.battery_capacity
    return DeviceDecision(alpha=alpha, tau=tau + 0.0 * plan.rate.sum(axis=1))


@pytest.mark.parametrize("device_scheduler", [None, tau_from_energy])
def test_parallel_episode_equals_batched_slot_for_slot(device_scheduler):
    """Same seed, same actions: the parallel env's observations, rewards, flags and records are
    the batched env's (N = 1) exactly, slot for slot."""
    slots = 60
    par = WpmecParallelEnv(CFG, device_scheduler=device_scheduler, max_slots=slots)
    bat = WpmecEnv(CFG, 1, device_scheduler=device_scheduler, max_slots=slots)
    obs_p, _ = par.reset(seed=11)
    obs_b, _ = bat.reset(seed=11)
    rng = np.random.default_rng(5)
    for t in range(slots):
        for a in par.possible_agents:
            np.testing.assert_array_equal(obs_p[a], obs_b[a][0])
        actions = {a: {"beta": int(rng.integers(0, 2)),
                       "waypoint": rng.uniform(-50.0, 1050.0, 2)} for a in par.possible_agents}
        batched_actions = {a: {"beta": np.array([v["beta"]]), "waypoint": v["waypoint"][None]}
                           for a, v in actions.items()}
        obs_p, rew_p, term_p, trunc_p, info_p = par.step(actions)
        obs_b, rew_b, term_b, trunc_b, _ = bat.step(batched_actions)
        for a in par.possible_agents:
            assert rew_p[a] == rew_b[a][0]
            assert term_p[a] == term_b[a][0] and trunc_p[a] == trunc_b[a][0]
        assert info_p["uav_0"]["record"] == bat.last_record.env(0)
        for name in ("device_xy", "device_energy", "uav_xy", "uav_energy", "uav_beta"):
            np.testing.assert_array_equal(getattr(par.world, name), getattr(bat.state, name))
    assert par.agents == [] and all(trunc_p.values())
