"""SCR: one shared DQN for all UAVs (UAV index as input), reward = computation bits - penalty.

What it is (model.md section 8). One Q network Q(s_u, onehot(u), a) serves every UAV: the input
is MURAL's observation of UAV u (``distral/observation.py``) with the one-hot index of u appended
(``max_uavs`` = 8 entries); one set of parameters, one Adam, one target network. The device side
is ``scr`` (``device_side.py``): alpha and tau that maximise the slot's computed bits under the
energy constraints, solved exactly (the original uses a DNN for tau).

Reward of every UAV in slot t: ``B^t / B_ref - lambda_u [ (10c) failed for u ]``, B^t the bits
computed in the slot by all devices (local + offloaded: shared, like MURAL's shared eta), and
B_ref = 3e8 bit, chosen so that a slot's reward is of the order of MURAL's (about 2 units at
M = 40, U = 4), which keeps the penalty lambda_u = 1 at about the same relative weight.

Learning: the same DQN as TEAM (``team.DqnLearner``: Q-learning targets with Polyak target
copies, squared loss summed over UAVs), Boltzmann exploration softmax(mu Q) with MURAL's mu and
sampler, greedy evaluation, and every other knob MURAL's ``DistralConfig``.

**One model per U**, like MURAL. The one-hot has room for 8 UAVs so that the input size does not
depend on U, but a model trained at U = 4 never sees the index entries 4..7 set (nor a fleet of
more than 4 in the other-UAV slots), so serving U = 5..8 with it would run inputs it was never
trained on. The U sweep therefore uses ``models/scr-default`` (U = 4) and ``scr-u5`` ... ``scr-u8``;
loading refuses a model whose U differs from the scenario's.

Where it departs from the cited paper: SCR has no public code; this is a documented
reconstruction. The paper's SCR learns tau with a DNN; here tau (and alpha) is the exact
bit-maximiser. Network sizes, optimiser, exploration and observation are not given there and are
MURAL's. The checkpoint is selected on the validation seeds by SCR's *own* mean reward.
"""
from __future__ import annotations

import torch
from torch import nn

from ..distral.config import DistralConfig
from ..distral.observation import observation_size
from .team import DqnLearner, mlp

ALGORITHM = "scr"
BITS_SCALE = 3e8   # bit per reward unit


def slot_rewards(env, rewards, cfg, hp: DistralConfig):
    """(N, U): B / B_ref (shared) - lambda_u on a violation of UAV u's (10c) (no options)."""
    rec = env.last_record
    return rec.bits[:, None] / BITS_SCALE - cfg.reward.violation_penalty * rec.uav_violation


def validation_reward(slot: dict, cfg) -> float:
    u = cfg.world.num_uavs
    return (slot["bits"] / BITS_SCALE
            - cfg.reward.violation_penalty * slot["uav_violations"] / u)


class ScrAgent(nn.Module):
    """One Q network for all UAVs, the UAV's one-hot index appended to its observation."""

    def __init__(self, num_uavs: int, hp: DistralConfig):
        super().__init__()
        if num_uavs > hp.max_uavs:
            raise ValueError(f"U = {num_uavs} exceeds max_uavs = {hp.max_uavs}")
        self.num_uavs, self.mu, self.max_uavs = num_uavs, hp.mu, hp.max_uavs
        self.q = mlp(observation_size(hp) + hp.max_uavs, hp.hidden, hp.layers)
        self.register_buffer("index", torch.eye(hp.max_uavs)[:num_uavs], persistent=False)

    def q_values(self, obs: torch.Tensor) -> torch.Tensor:
        """obs (N, U, D) -> Q(s_u, onehot(u), .), (N, U, 34), one network for every u."""
        onehot = self.index.expand(obs.shape[0], -1, -1)
        return self.q(torch.cat([obs, onehot], dim=-1))

    def log_policies(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.log_softmax(self.mu * self.q_values(obs), dim=-1)


def make_agent(num_uavs: int, hp: DistralConfig) -> ScrAgent:
    return ScrAgent(num_uavs, hp)


def make_learner(agent: ScrAgent, hp: DistralConfig) -> DqnLearner:
    return DqnLearner(agent, hp, [agent.q])


def training_device_side(hp: DistralConfig) -> str:
    """SCR's own device side (alpha, tau maximising bits); MURAL's ``fallback`` stays fallback."""
    return "scr" if hp.device_side == "mural" else hp.device_side
