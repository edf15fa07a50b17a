"""Distral (Teh et al. 2017, eqs 3-5) as model.md section 7 states it, and its updates.

With lambda = c_KL / (c_KL + c_ent) and mu = 1 / (c_KL + c_ent):

    V_u(s)      = (1/mu) log sum_a pi0(a|s)^lambda exp(mu Q_u(s, a))        soft value
    pi_u(a|s)   = pi0(a|s)^lambda exp(mu (Q_u(s, a) - V_u(s)))              Boltzmann task policy
    Q_u(s, a)  <- R'_u + gamma V_u^target(s')                                loss (30)

(The paper's (26)-(28) drop the exponent lambda and (27) counts log pi0 twice; this is the
consistent Distral form, so the log pi0 shaping of (25) lives inside V_u and nowhere else.)
R'_u is the per-slot reward (19)-(20) that ``WpmecEnv.rewards`` returns: eta_t / scale minus
lambda_u when UAV u's (10c) fails. The paper's cumulative (19) only rescales the discounted
return by 1 / (1 - gamma), so the per-slot form is the same objective (model.md section 7).

pi0 is fitted by **KL(pi_u || pi0) on replayed states**: for each replayed state s_u of UAV u,
minimise the cross-entropy - sum_a pi_u(a|s_u) log pi0(a|s_u) against the *current* task policy
(held fixed, as in the alternating maximisation). That is the expectation, over the task policy,
of the maximum-likelihood loss (31), with the sampled action replaced by the whole distribution:
lower variance, and not biased towards the older policies that filled the buffer. The gamma^t
weight of (31) is dropped, as Distral's implementations do: an episode here is a 100-slot window
of a continuing task, not a task that starts at t = 0.

Updates alternate as in Algorithm 1: first every Q_u (lines 3-13: one batch, the loss summed
over u, i.e. U independent regressions), then pi0 (lines 15-17: a fresh batch). Both targets
(Q_u and pi0 inside V^target) come from Polyak-averaged copies of the networks.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from .config import DistralConfig
from .networks import QEnsemble, SharedPolicy
from .observation import observation_size, prior_column


def soft_value(q: torch.Tensor, log_pi0: torch.Tensor, lam: float, mu: float) -> torch.Tensor:
    """V = (1/mu) log sum_a pi0^lam exp(mu Q), over the last axis."""
    return torch.logsumexp(lam * log_pi0 + mu * q, dim=-1) / mu


def task_log_policy(q: torch.Tensor, log_pi0: torch.Tensor, lam: float,
                    mu: float) -> torch.Tensor:
    """log pi_u = lam log pi0 + mu (Q - V): a normalised log-distribution over the last axis."""
    return lam * log_pi0 + mu * (q - soft_value(q, log_pi0, lam, mu).unsqueeze(-1))


class DistralAgent(nn.Module):
    """The U soft Q networks and pi0 of one scenario (its state_dict is ``weights.pt``)."""

    def __init__(self, num_uavs: int, hp: DistralConfig):
        super().__init__()
        self.num_uavs = num_uavs
        self.lam, self.mu = hp.lam, hp.mu
        size = observation_size(hp)
        prior_at = prior_column(hp) if hp.model_prior != "none" else None
        self.q = QEnsemble(num_uavs, size, hp.hidden, hp.layers, prior_at)
        self.pi0 = SharedPolicy(size, hp.hidden, hp.layers)

    def log_policies(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (N, U, D) -> log pi_u(. | s_u), (N, U, 34)."""
        x = obs.transpose(0, 1)                                  # (U, N, D): UAV u -> Q_u
        return task_log_policy(self.q(x), self.pi0(x), self.lam, self.mu).transpose(0, 1)


class DistralLearner:
    """Target networks, optimisers and one alternating update step (Algorithm 1)."""

    def __init__(self, agent: DistralAgent, hp: DistralConfig):
        self.agent, self.hp = agent, hp
        self.target = copy.deepcopy(agent).requires_grad_(False)
        # foreach: one multi-tensor kernel per Adam step instead of one per parameter; the same
        # weights bit for bit as the per-tensor loop (checked, research/bench_adam.py), faster.
        self.q_opt = torch.optim.Adam(agent.q.parameters(), lr=hp.lr, foreach=True)
        self.pi0_opt = torch.optim.Adam(agent.pi0.parameters(), lr=hp.lr, foreach=True)
        self.steps = 0

    def optimizers(self) -> list[torch.optim.Optimizer]:
        return [self.q_opt, self.pi0_opt]

    def q_loss(self, obs, act, rew, next_obs, disc=None) -> torch.Tensor:
        """Loss (30) summed over UAVs: batch (B, U, D), (B, U), (B, U), (B, U, D); ``disc`` (B,):
        each transition's bootstrap discount (n-step targets), else gamma."""
        a, hp = self.agent, self.hp
        x, nx = obs.transpose(0, 1), next_obs.transpose(0, 1)       # (U, B, D)
        q_sa = a.q(x).gather(-1, act.t().unsqueeze(-1)).squeeze(-1)  # (U, B)
        with torch.no_grad():
            v_next = soft_value(self.target.q(nx), self.target.pi0(nx), hp.lam, hp.mu)
            y = rew.t() + (hp.gamma if disc is None else disc) * v_next
        return ((q_sa - y) ** 2).mean(dim=1).sum()

    def pi0_loss(self, obs) -> torch.Tensor:
        """KL(pi_u || pi0) up to pi_u's entropy, averaged over states, summed over UAVs."""
        a = self.agent
        x = obs.transpose(0, 1)
        log_pi0 = a.pi0(x)
        with torch.no_grad():
            pi_u = task_log_policy(a.q(x), log_pi0, a.lam, a.mu).exp()
        return -(pi_u * log_pi0).sum(-1).mean(dim=1).sum()

    def update(self, q_batch, pi0_batch) -> dict:
        """One step on every Q_u, then one on pi0, then the targets; returns the losses."""
        q_loss = self.q_loss(*q_batch)
        self.q_opt.zero_grad(set_to_none=True)
        q_loss.backward()
        nn.utils.clip_grad_norm_(self.agent.q.parameters(), self.hp.grad_clip)
        self.q_opt.step()

        pi0_loss = self.pi0_loss(pi0_batch[0])
        self.pi0_opt.zero_grad(set_to_none=True)
        pi0_loss.backward()
        nn.utils.clip_grad_norm_(self.agent.pi0.parameters(), self.hp.grad_clip)
        self.pi0_opt.step()

        self.steps += 1
        if self.steps % self.hp.target_every == 0:
            polyak_update(self.target, self.agent, self.hp.target_tau)
        return {"q_loss": q_loss.item(), "pi0_loss": pi0_loss.item()}


@torch.no_grad()
def polyak_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """target <- (1 - tau) target + tau source (tau = 1: a hard copy)."""
    for t, s in zip(target.parameters(), source.parameters()):
        if tau >= 1.0:
            t.copy_(s)
        else:
            t.lerp_(s, tau)


def to_tensors(batch: tuple[np.ndarray, ...]) -> tuple[torch.Tensor, ...]:
    """Replay arrays -> tensors (actions as int64)."""
    return tuple(torch.from_numpy(b) for b in batch)
