"""MuralPolicy answers a later round whose device decision repeats the round before without a
forward pass, and with exactly what a forward pass gives (issue 17)."""
import dataclasses

import numpy as np
import pytest
import torch

from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.learned import make_agent
from wpmec_scheduler.distral.policy import MuralPolicy
from wpmec_sim.config import WpmecConfig
from wpmec_sim.env import WpmecEnv, loiter_decision
from wpmec_sim.physics import plan_slot


def _setup(hp, mode="greedy", seed=3):
    cfg = WpmecConfig()
    env = WpmecEnv(cfg, 2, device_scheduler=make_device_scheduler("mural"))
    env.reset(seed=seed)
    state = env.state
    devices = make_device_scheduler("mural")(state, plan_slot(state, loiter_decision(state), cfg),
                                             cfg)
    torch.manual_seed(0)
    agent = make_agent(4, hp)
    policy = MuralPolicy(agent, hp, mode=mode)
    policy.reset(2, seed=5)
    calls = []
    real = agent.log_policies
    agent.log_policies = lambda obs: (calls.append(1), real(obs))[1]
    return cfg, state, devices, policy, calls


def _same(a, b):
    return np.array_equal(a.beta, b.beta) and np.array_equal(a.waypoint, b.waypoint)


@pytest.mark.parametrize("mode", ["greedy", "sample"])
@pytest.mark.parametrize("others", ["sequential", "last_slot"])
def test_a_repeated_round_is_answered_without_a_forward_and_equals_a_fresh_answer(mode, others):
    hp = DistralConfig(others_beta=others)
    cfg, state, devices, policy, calls = _setup(hp, mode)
    first = policy.act(state, devices, cfg, 1)
    n_first, obs, logp = len(calls), policy.last_obs.copy(), policy.last_logp.copy()
    assert n_first > 0
    again = policy.act(state, dataclasses.replace(devices, tau=devices.tau.copy()), cfg, 2)
    assert len(calls) == n_first                     # no forward pass
    assert _same(first, again)
    assert np.array_equal(policy.last_obs, obs) and np.array_equal(policy.last_logp, logp)
    # what a forward pass gives for round 2: another policy, same weights and noise, no memo
    _, _, _, fresh, _ = _setup(hp, mode)
    fresh.act(state, devices, cfg, 1)
    fresh._answered = None
    assert _same(fresh.act(state, devices, cfg, 2), again)


def test_a_round_with_another_tau_alpha_state_or_guide_is_computed():
    hp = DistralConfig(others_beta="sequential")
    cfg, state, devices, policy, calls = _setup(hp)
    policy.act(state, devices, cfg, 1)
    n = len(calls)
    policy.act(state, dataclasses.replace(devices, tau=devices.tau + 1e-9), cfg, 2)
    assert len(calls) > n
    n = len(calls)
    alpha = devices.alpha.copy()
    alpha[0, 0] ^= 1
    policy.act(state, dataclasses.replace(devices, alpha=alpha), cfg, 3)
    assert len(calls) > n
    n = len(calls)
    policy.act(state, dataclasses.replace(devices, alpha=alpha), cfg, 4)   # repeats round 3
    assert len(calls) == n
    policy.act(state.copy(), dataclasses.replace(devices, alpha=alpha), cfg, 2)  # another state
    assert len(calls) > n
    n = len(calls)
    policy.act(state, devices, cfg, 1)          # round 1 always computes
    assert len(calls) > n
    n = len(calls)
    policy.forced = np.full((2, 4), -1)
    policy.forced[0, 0] = 0
    policy.act(state, devices, cfg, 2)          # the guide's actions changed
    assert len(calls) > n
    n = len(calls)
    policy.act(state, devices, cfg, 3)
    assert len(calls) == n


def test_round_mode_always_computes():
    """others_beta="round" shows the previous round's betas, so a repeated tau is a new input."""
    hp = DistralConfig(others_beta="round")
    cfg, state, devices, policy, calls = _setup(hp)
    policy.act(state, devices, cfg, 1)
    n = len(calls)
    policy.act(state, devices, cfg, 2)
    assert len(calls) > n
