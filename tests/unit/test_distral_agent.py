"""Distral's formulas and updates (distral/agent.py) against direct computations."""
import copy
import math

import numpy as np
import pytest
import torch

from wpmec_scheduler.distral.agent import (DistralAgent, DistralLearner, polyak_update,
                                           soft_value, task_log_policy)
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.observation import observation_size

HP = DistralConfig(hidden=16, layers=2, batch_size=8, buffer_size=64)


def test_soft_value_and_task_policy_by_hand():
    q = torch.tensor([[1.0, 2.0, 0.0]], dtype=torch.float64)
    pi0 = torch.tensor([[0.5, 0.25, 0.25]], dtype=torch.float64)
    lam, mu = 0.5, 2.0
    # V = (1/mu) log sum_a pi0^lam exp(mu Q)
    s = 0.5 ** 0.5 * math.exp(2.0) + 0.25 ** 0.5 * math.exp(4.0) + 0.25 ** 0.5 * math.exp(0.0)
    v = math.log(s) / 2.0
    assert soft_value(q, pi0.log(), lam, mu).item() == pytest.approx(v, rel=1e-12)
    # pi_u = pi0^lam exp(mu (Q - V))
    expected = [p ** lam * math.exp(mu * (qa - v)) for p, qa in zip([0.5, 0.25, 0.25], [1, 2, 0])]
    got = task_log_policy(q, pi0.log(), lam, mu).exp()[0].tolist()
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert sum(got) == pytest.approx(1.0, abs=1e-12)


def test_limits_of_the_formulas():
    q = torch.tensor([0.3, -1.0, 2.0, 0.5], dtype=torch.float64)
    log_pi0 = torch.log_softmax(torch.tensor([0.1, 0.7, -0.2, 0.0], dtype=torch.float64), -1)
    # lambda = 0: pi0 drops out, pi_u = softmax(mu Q), V = (1/mu) logsumexp(mu Q)
    np.testing.assert_allclose(task_log_policy(q, log_pi0, 0.0, 3.0).exp(),
                               torch.softmax(3.0 * q, -1), rtol=1e-12)
    assert soft_value(q, log_pi0, 0.0, 3.0).item() == pytest.approx(
        torch.logsumexp(3.0 * q, -1).item() / 3.0, rel=1e-12)
    # mu large: V -> max Q, pi_u -> the argmax
    assert soft_value(q, log_pi0, 0.5, 1e4).item() == pytest.approx(2.0, abs=1e-3)
    # lambda = 1, Q constant: pi_u = pi0
    np.testing.assert_allclose(task_log_policy(torch.zeros(4, dtype=torch.float64), log_pi0,
                                               1.0, 5.0), log_pi0, atol=1e-12)


def random_batch(u=3, b=8, seed=0):
    g = torch.Generator().manual_seed(seed)
    d = observation_size(HP)
    return (torch.rand(b, u, d, generator=g), torch.randint(0, 34, (b, u), generator=g),
            torch.rand(b, u, generator=g), torch.rand(b, u, d, generator=g))


def test_q_loss_is_the_soft_bellman_error_of_each_uav():
    torch.manual_seed(0)
    agent = DistralAgent(3, HP)
    learner = DistralLearner(agent, HP)
    obs, act, rew, nxt = random_batch()
    expected = 0.0
    for u in range(3):
        x, nx = obs[:, u], nxt[:, u]
        q = agent.q(x.expand(3, -1, -1))[u]                 # the u-th member on UAV u's states
        nq = learner.target.q(nx.expand(3, -1, -1))[u]
        y = rew[:, u] + HP.gamma * soft_value(nq, learner.target.pi0(nx), HP.lam, HP.mu)
        expected += ((q.gather(1, act[:, u:u + 1])[:, 0] - y) ** 2).mean()
    assert learner.q_loss(obs, act, rew, nxt).item() == pytest.approx(expected.item(), rel=1e-5)


def test_pi0_loss_decreases_on_a_fixed_batch():
    torch.manual_seed(1)
    agent = DistralAgent(3, HP)
    learner = DistralLearner(agent, HP)
    obs = random_batch()[0]
    losses = []
    for _ in range(60):
        loss = learner.pi0_loss(obs)
        learner.pi0_opt.zero_grad()
        loss.backward()
        learner.pi0_opt.step()
        losses.append(loss.item())
    assert losses[-1] < losses[0] - 0.05
    assert all(b <= a + 1e-3 for a, b in zip(losses[:-1], losses[1:]))   # monotone, up to noise


def test_q_networks_are_independent_per_uav():
    torch.manual_seed(2)
    agent = DistralAgent(3, HP)
    obs = random_batch()[0].transpose(0, 1)
    out = agent.q(obs)
    out[1].sum().backward()
    grads = [agent.q.net[0].weight.grad[u].abs().sum().item() for u in range(3)]
    assert grads[1] > 0 and grads[0] == 0 and grads[2] == 0


def test_polyak_and_hard_target_updates():
    torch.manual_seed(3)
    src, tgt = DistralAgent(2, HP), DistralAgent(2, HP)
    before = [p.clone() for p in tgt.parameters()]
    polyak_update(tgt, src, 0.1)
    for b, t, s in zip(before, tgt.parameters(), src.parameters()):
        torch.testing.assert_close(t, 0.9 * b + 0.1 * s)
    polyak_update(tgt, src, 1.0)
    for t, s in zip(tgt.parameters(), src.parameters()):
        assert torch.equal(t, s)


@pytest.mark.parametrize("tau, every", [(0.2, 1), (1.0, 3)])
def test_learner_moves_targets_only_by_the_rule(tau, every):
    torch.manual_seed(4)
    hp = DistralConfig(hidden=16, layers=1, batch_size=8, buffer_size=64, target_tau=tau,
                       target_every=every)
    agent = DistralAgent(2, hp)
    learner = DistralLearner(agent, hp)
    batch = random_batch(u=2)
    for step in range(1, 4):
        target_before = copy.deepcopy(learner.target)
        learner.update(batch, batch)
        for tb, t, s in zip(target_before.parameters(), learner.target.parameters(),
                            agent.parameters()):
            if step % every:
                assert torch.equal(t, tb)                      # not yet
            else:
                torch.testing.assert_close(t, (1 - tau) * tb + tau * s)
        assert all(not p.requires_grad for p in learner.target.parameters())


@pytest.mark.parametrize("layers", [1, 2, 3])
def test_forwards_equal_the_module_chain_bit_for_bit(layers):
    """QEnsemble and SharedPolicy run their layers without a module call each (issue 17): the
    same floats, and the same gradients, as calling the nn.Sequential they hold."""
    torch.manual_seed(layers)
    hp = DistralConfig(hidden=24, layers=layers)
    agent = DistralAgent(3, hp)
    obs = torch.randn(5, 3, observation_size(hp))
    x = obs.transpose(0, 1)
    pairs = [(agent.q(x), agent.q.net(x)),
             (agent.pi0(x), torch.log_softmax(agent.pi0.net(x), dim=-1))]
    for fast, chain in pairs:
        assert torch.equal(fast, chain)
        grads = []
        for out in (fast, chain):
            agent.zero_grad()
            (out * torch.linspace(-1, 1, out.shape[-1])).sum().backward(retain_graph=True)
            grads.append([p.grad.clone() for p in agent.parameters() if p.grad is not None])
        assert len(grads[0]) == len(grads[1]) > 0
        assert all(torch.equal(a, b) for a, b in zip(*grads))
