"""TEAM: independent DQN per UAV, reward = minus the UAV's own flight energy, minus the penalty.

What it is (model.md section 8). Every UAV u has its own Q network Q_u(s_u, a) over the same 34
actions as MURAL (beta x 17 moves), its own target network, its own Adam optimiser and its own
gradient clipping: no shared policy pi0 and no parameter sharing between UAVs (the networks are
separate ``nn.Module`` objects, not slices of one stacked tensor). The device side is MURAL's
(alpha* threshold + exact tau*), as the table says.

Reward of UAV u in slot t: ``- T P_f(v_u^t) / E_ref - lambda_u [ (10c) failed for u ]``: TEAM
minimises the UAVs' energy by charging scheduling and trajectory design. T P_f(v_u^t) is the
flight energy of UAV u's own move (7), v_u^t = max(displacement / T, v*) (a fixed wing loiters at
v*), and E_ref = T P_f(v*), the flight energy of a loiter slot (5 J at the defaults), so a loiter
costs exactly one reward unit and lambda_u = 1 weighs one loiter slot. Serving costs nothing in
this reward (its CPU energy is not counted), so charging (beta = 0) pays only by keeping the
battery above what serving needs: the penalty is what makes TEAM charge. Per slot, as MURAL's
(model.md 7). An earlier version counted the whole UAV energy (flight + computing); its exact
optimum was never to serve (model.md section 8 explains why that was a straw man).

Learning: standard DQN (Mnih et al. 2015) on the distral pipeline: replay of joint transitions
(``distral/replay.py``, each UAV learns only from its own column), Q-learning targets
``r_u + gamma max_a Q_u^target(s_u', a)`` with Polyak target copies, squared loss. Exploration:
Boltzmann, a_u ~ softmax(mu Q_u(s_u, .)) with MURAL's mu (= 5) and MURAL's sampler (Gumbel noise
drawn once per slot, ``distral/policy.py``); MURAL's task policy pi_u is exactly this softmax when
pi0 is uniform, so the exploration schedule (constant temperature) is the same. Evaluation acts
greedily (argmax Q_u). Every other knob (episodes, batch, lr, hidden sizes, replay, learning
starts, target rate, validation/checkpoint selection) is MURAL's ``DistralConfig``, untouched.
The observation is MURAL's (``distral/observation.py``).

Where it departs from the cited paper: TEAM has no public code; this is a documented
reconstruction of what the MURAL paper says about it (independent per-UAV learners minimising
UAV energy). Its network sizes, optimiser, exploration and observation are not given there and
are taken from MURAL so that the comparison changes the learning scheme and the reward only. The
checkpoint is selected (as MURAL's is) on the validation seeds by TEAM's *own* mean reward.
"""
from __future__ import annotations

import copy

import numpy as np
import torch
from torch import nn

from wpmec_sim.physics import _derived, flight_power

from ..actions import NUM_ACTIONS
from ..distral.agent import polyak_update
from ..distral.config import DistralConfig
from ..distral.observation import observation_size

ALGORITHM = "team"


def mlp(n_in: int, hidden: int, layers: int, n_out: int = NUM_ACTIONS) -> nn.Sequential:
    """The same MLP as MURAL's networks (ReLU, nn.Linear's default initialisation)."""
    sizes = [n_in] + [hidden] * layers
    blocks: list[nn.Module] = []
    for a, b in zip(sizes[:-1], sizes[1:]):
        blocks += [nn.Linear(a, b), nn.ReLU()]
    blocks.append(nn.Linear(sizes[-1], n_out))
    return nn.Sequential(*blocks)


def flight_energy_reference(cfg) -> float:
    """E_ref: the flight energy of one loiter slot, T P_f(v*) (J)."""
    k = _derived(cfg)
    return float(k.slot_length * flight_power(k.loiter_speed, cfg))


def uav_flight_energy(env) -> np.ndarray:
    """(N, U) J: T P_f(v) of each UAV's flight in the last slot (charging or serving alike)."""
    return _derived(env.config).slot_length * env.last_plan.flight_power


def team_rewards(env, rewards, cfg):
    """(N, U): - T P_f(v_u) / E_ref - lambda_u on a violation of UAV u's (10c)."""
    return (-uav_flight_energy(env) / flight_energy_reference(cfg)
            - cfg.reward.violation_penalty * env.last_record.uav_violation)


def slot_flight_energy(slot: dict, cfg) -> float:
    """The UAVs' total flight energy sum_u T P_f(v_u) (J) from one slot's metrics.

    The metrics carry the energy the UAVs paid (``energy_uavs``: flight, plus T k_u f_u^3 for each
    effectively serving UAV, ``n_type1_uavs``) and the flight energy charging UAVs could not pay
    (``uav_unpaid``; a serving UAV always pays in full, else it is forced to charge). So the
    flight energy is paid - serving CPU + unpaid, exactly what ``uav_flight_energy`` sums.
    """
    cpu = float(_derived(cfg).uav_cpu_energy)
    return slot["energy_uavs"] - slot["n_type1_uavs"] * cpu + slot["uav_unpaid"]


def team_validation_reward(slot: dict, cfg) -> float:
    """The mean over UAVs of TEAM's reward, from one slot's metrics."""
    u = cfg.world.num_uavs
    return (-slot_flight_energy(slot, cfg) / (u * flight_energy_reference(cfg))
            - cfg.reward.violation_penalty * slot["uav_violations"] / u)


def make_agent(num_uavs: int, hp: DistralConfig) -> "TeamAgent":
    return TeamAgent(num_uavs, hp)


def training_device_side(hp: DistralConfig) -> str:
    """TEAM trains on MURAL's device side (hyperparameter ``device_side``: mural or fallback)."""
    return hp.device_side


# The names the shared training loop takes from a trainable algorithm's module (the list is in
# distral/learned.py); the team_* names are the same functions.
def slot_rewards(env, rewards, cfg, hp: DistralConfig):
    """The training loop's per-slot reward (TEAM has no reward options)."""
    return team_rewards(env, rewards, cfg)


validation_reward = team_validation_reward


class TeamAgent(nn.Module):
    """U independent Q networks, one per UAV (its state_dict is ``weights.pt``)."""

    def __init__(self, num_uavs: int, hp: DistralConfig):
        super().__init__()
        self.num_uavs, self.mu = num_uavs, hp.mu
        size = observation_size(hp)
        self.q = nn.ModuleList(mlp(size, hp.hidden, hp.layers) for _ in range(num_uavs))

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (N, U, D) -> Q_u(s_u, .), (N, U, 34): UAV u through its own network only."""
        return torch.stack([net(obs[:, u]) for u, net in enumerate(self.q)], dim=1)

    def log_policies(self, obs: torch.Tensor) -> torch.Tensor:
        """The Boltzmann exploration policy log softmax(mu Q_u); its argmax is argmax Q_u."""
        return torch.log_softmax(self.mu * self.q_values(obs), dim=-1)


class DqnLearner:
    """Q-learning with target networks; one optimiser (and clipping) per parameter group.

    ``groups``: the modules updated independently (TEAM: one per UAV; SCR: the one network).
    """

    def __init__(self, agent: nn.Module, hp: DistralConfig, groups: list[nn.Module]):
        self.agent, self.hp = agent, hp
        self.target = copy.deepcopy(agent).requires_grad_(False)
        self.groups = groups
        self.opts = [torch.optim.Adam(g.parameters(), lr=hp.lr) for g in groups]
        self.steps = 0

    def optimizers(self) -> list[torch.optim.Optimizer]:
        return self.opts

    def q_loss(self, obs, act, rew, next_obs, disc=None) -> torch.Tensor:
        """Squared TD error, mean over the batch, summed over UAVs (MURAL's loss (30) form);
        ``disc`` (B,): the bootstrap discounts of n-step transitions, else gamma."""
        q_sa = self.agent.q_values(obs).gather(-1, act.unsqueeze(-1)).squeeze(-1)  # (B, U)
        with torch.no_grad():
            discount = self.hp.gamma if disc is None else disc.unsqueeze(-1)
            y = rew + discount * self.target.q_values(next_obs).max(dim=-1).values
        return ((q_sa - y) ** 2).mean(dim=0).sum()

    def update(self, q_batch, _unused_batch=None) -> dict:
        loss = self.q_loss(*q_batch)
        for o in self.opts:
            o.zero_grad(set_to_none=True)
        loss.backward()
        for g, o in zip(self.groups, self.opts):
            nn.utils.clip_grad_norm_(g.parameters(), self.hp.grad_clip)
            o.step()
        self.steps += 1
        if self.steps % self.hp.target_every == 0:
            polyak_update(self.target, self.agent, self.hp.target_tau)
        return {"q_loss": loss.item(), "pi0_loss": float("nan")}


def make_learner(agent: TeamAgent, hp: DistralConfig) -> DqnLearner:
    return DqnLearner(agent, hp, list(agent.q))
