"""The replay memory of Algorithm 1 (line 10): joint transitions of all U UAVs of one slot.

One entry is what a slot of one environment gives every task at once: the observations s_u^t the
final alternation round acted on, the actions a_u^t, the rewards R'_u and the next observations
s_u^{t+1} (the first round of the next slot, or the observation acted on in the next slot:
``TransitionStore``). Episodes are truncations of a continuing task, so
there is no terminal flag: every transition bootstraps. A ring buffer of numpy arrays; batches
are drawn uniformly with the caller's ``numpy.random.Generator`` (reproducible).
"""
from __future__ import annotations

from typing import Callable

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


class TransitionStore:
    """Puts each slot's joint transitions into ``buffer`` with s' as
    ``DistralConfig.next_observation`` says: ``first_round`` adds at once with the next slot's
    round-1 observation; ``acted`` holds the transition until the next slot has been decided and
    takes the observation acted on there (an episode's last slot falls back to round 1's)."""

    def __init__(self, buffer: ReplayBuffer, next_observation: str):
        self.buffer, self.acted = buffer, next_observation == "acted"
        self.pending: tuple | None = None

    def acted_on(self, obs: np.ndarray) -> None:
        """The observations the slot just decided acted on: s' of the held transition."""
        if self.pending is not None:
            self.buffer.add(*self.pending, obs)
            self.pending = None

    def add(self, obs, act, rew, first_round: Callable[[], np.ndarray]) -> None:
        """This slot's transition; ``first_round()`` is the next slot's round-1 observation."""
        if self.acted:
            self.pending = (obs, act, rew)
        else:
            self.buffer.add(obs, act, rew, first_round())

    def end_episode(self, first_round: Callable[[], np.ndarray]) -> None:
        if self.pending is not None:
            self.buffer.add(*self.pending, first_round())
            self.pending = None
