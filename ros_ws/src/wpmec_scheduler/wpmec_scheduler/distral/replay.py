"""The replay memory of Algorithm 1 (line 10): joint transitions of all U UAVs of one slot.

One entry is what a slot of one environment gives every task at once: the observations s_u^t the
final alternation round acted on, the actions a_u^t, the rewards R'_u and the next observations
s_u^{t+1} (the first round of the next slot). Episodes are truncations of a continuing task, so
there is no terminal flag: every transition bootstraps. A ring buffer of numpy arrays; batches
are drawn uniformly with the caller's ``numpy.random.Generator`` (reproducible).
"""
from __future__ import annotations

import numpy as np


class ReplayBuffer:
    def __init__(self, capacity: int, num_uavs: int, obs_size: int):
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, num_uavs, obs_size), np.float32)
        self.next_obs = np.zeros((capacity, num_uavs, obs_size), np.float32)
        self.act = np.zeros((capacity, num_uavs), np.int64)
        self.rew = np.zeros((capacity, num_uavs), np.float32)
        self.pos = 0
        self.size = 0

    def add(self, obs, act, rew, next_obs) -> None:
        """Add a batch of joint transitions: (N, U, D), (N, U), (N, U), (N, U, D)."""
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx] = obs, act, rew, next_obs
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int):
        """(obs, act, rew, next_obs) of ``batch_size`` uniformly drawn joint transitions."""
        idx = rng.integers(0, self.size, batch_size)
        return self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx]
