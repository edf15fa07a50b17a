"""MURAL's UAV side as the shared training loop (``learning/train.py``) uses a learned algorithm:
the networks, the learner, the per-slot reward and the reward the validation selects on.

Every trainable algorithm's module supplies these five names (``algorithms.AlgorithmSpec.learner``):
TEAM and SCR in ``baselines/team.py`` and ``baselines/scr.py``.
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.config import WpmecConfig

from .agent import DistralAgent, DistralLearner
from .config import DistralConfig
from .credit import difference_rewards


def make_agent(num_uavs: int, hp: DistralConfig) -> DistralAgent:
    """The U soft Q networks and pi0 (untrained)."""
    return DistralAgent(num_uavs, hp)


def make_learner(agent: DistralAgent, hp: DistralConfig) -> DistralLearner:
    return DistralLearner(agent, hp)


def slot_rewards(env, env_rewards: dict, cfg: WpmecConfig, hp: DistralConfig) -> np.ndarray:
    """(N, U) per slot: R'_u of (19)-(20) as the environment computes it (eta / scale minus
    lambda_u when UAV u's (10c) fails), or with ``hp.reward = "difference"`` each UAV's
    difference reward (credit.py: eta minus eta of the same slot without u's service)."""
    if hp.reward == "difference":
        return difference_rewards(env.last_state, env.last_decision, env.last_record,
                                  env.device_scheduler, cfg)
    return np.stack([env_rewards[a] for a in env.possible_agents], axis=1)


def validation_reward(slot: dict, cfg: WpmecConfig) -> float:
    """The same reward from one slot's metrics, averaged over UAVs (what checkpoint selection
    maximises)."""
    r = cfg.reward
    return (slot["efficiency"] / r.efficiency_scale
            - r.violation_penalty * slot["uav_violations"] / cfg.world.num_uavs)


def training_device_side(hp: DistralConfig) -> str:
    """The device side during training: hyperparameter ``device_side`` (mural or fallback)."""
    return hp.device_side
