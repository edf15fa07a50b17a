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
    """``discounted``: each transition also carries the discount of its bootstrap (gamma^k for a
    k-slot reward, n-step targets), and ``sample`` returns it as a fifth array."""

    def __init__(self, capacity: int, num_uavs: int, obs_size: int, discounted: bool = False):
        self.capacity = int(capacity)
        self.obs = np.zeros((capacity, num_uavs, obs_size), np.float32)
        self.next_obs = np.zeros((capacity, num_uavs, obs_size), np.float32)
        self.act = np.zeros((capacity, num_uavs), np.int64)
        self.rew = np.zeros((capacity, num_uavs), np.float32)
        self.disc = np.zeros(capacity, np.float32) if discounted else None
        self.pos = 0
        self.size = 0

    def add(self, obs, act, rew, next_obs, disc=None) -> None:
        """Add a batch of joint transitions: (N, U, D), (N, U), (N, U), (N, U, D) [, discount]."""
        n = len(obs)
        idx = (self.pos + np.arange(n)) % self.capacity
        self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx] = obs, act, rew, next_obs
        if self.disc is not None:
            self.disc[idx] = disc
        self.pos = (self.pos + n) % self.capacity
        self.size = min(self.size + n, self.capacity)

    def sample(self, rng: np.random.Generator, batch_size: int):
        """(obs, act, rew, next_obs[, disc]) of ``batch_size`` uniformly drawn transitions."""
        idx = rng.integers(0, self.size, batch_size)
        batch = self.obs[idx], self.act[idx], self.rew[idx], self.next_obs[idx]
        return batch if self.disc is None else batch + (self.disc[idx],)


class TransitionStore:
    """Puts each slot's joint transitions into ``buffer`` with s' as
    ``DistralConfig.next_observation`` says: ``first_round`` adds at once with the next slot's
    round-1 observation; ``acted`` holds the transition until the next slot has been decided and
    takes the observation acted on there (an episode's last slot falls back to round 1's)."""

    def __init__(self, buffer: ReplayBuffer, next_observation: str, n_step: int = 1,
                 gamma: float = 0.0):
        self.buffer, self.acted = buffer, next_observation == "acted"
        self.pending: tuple | None = None
        if n_step > 1 and (self.acted or buffer.disc is None):
            raise ValueError("n-step transitions need next_observation='first_round' and a "
                             "discounted ReplayBuffer")
        self.n_step, self.gamma = n_step, gamma
        self.window: list[tuple] = []   # n-step: the last slots' (obs, act, rew), oldest first

    def acted_on(self, obs: np.ndarray) -> None:
        """The observations the slot just decided acted on: s' of the held transition."""
        if self.pending is not None:
            self.buffer.add(*self.pending, obs)
            self.pending = None

    def add(self, obs, act, rew, first_round: Callable[[], np.ndarray]) -> None:
        """This slot's transition; ``first_round()`` is the next slot's round-1 observation."""
        if self.n_step > 1:
            self.window.append((obs, act, rew))
            if len(self.window) == self.n_step:
                self._add_oldest(first_round())
        elif self.acted:
            self.pending = (obs, act, rew)
        else:
            self.buffer.add(obs, act, rew, first_round())

    def end_episode(self, first_round: Callable[[], np.ndarray]) -> None:
        if self.pending is not None:
            self.buffer.add(*self.pending, first_round())
            self.pending = None
        if self.window:   # n-step: the last slots bootstrap on the episode's final state
            last = first_round()
            while self.window:
                self._add_oldest(last)

    def _add_oldest(self, next_obs: np.ndarray) -> None:
        """The window's oldest slot t with R = sum_i gamma^i r_(t+i) over the k slots held and
        the bootstrap discount gamma^k on ``next_obs`` (the state after the newest)."""
        obs, act, _ = self.window[0]
        ret = np.zeros(self.window[0][2].shape)
        for i, (_, _, r) in enumerate(self.window):
            ret += self.gamma ** i * np.asarray(r, dtype=np.float64)
        k = len(self.window)
        self.buffer.add(obs, act, ret.astype(np.float32), next_obs, np.float32(self.gamma ** k))
        self.window.pop(0)
