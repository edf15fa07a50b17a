"""``MuralPolicy``: the trained Distral networks as a ``UavPolicy`` (Algorithm 2, line 7).

Each alternation round encodes the observations (with that round's tau) and evaluates every
UAV's task policy pi_u = pi0^lambda exp(mu (Q_u - V_u)).

- ``mode="sample"`` (training, Algorithm 1 line 7): a_u ~ pi_u by the Gumbel-max trick,
  argmax_a (log pi_u(a|s) + g_a) with g ~ Gumbel(0, 1). The noise g is drawn once per slot (at
  round 1) and reused by the later rounds, so each round is still an exact sample of pi_u of
  that round's state, but the rounds of one slot only change their answer when tau moves the
  policy, not because of fresh noise: Algorithm 2's convergence test keeps its meaning in
  training too.
- ``mode="greedy"`` (evaluation, the default): the mode argmax_a pi_u(a|s), deterministic.
  Sampling serves exploration; at mu = 5 and rewards of a few units per slot pi_u is still broad,
  and what the comparison asks is the policy's best action, not its exploration noise.

A later round of a slot whose device decision (alpha, tau: all the observation reads of it) is
the one of the round before gets the round before's answer without a forward pass: ``act`` is a
function of the state, that decision, the slot's noise and the guide's actions, so the answer is
the same bit for bit (in the default scenario round 2's alpha and tau equal round 1's in about
99 % of slots, and a slot's second round is then free).
"""
from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np
import torch

from wpmec_sim.config import RewardConfig, WpmecConfig
from wpmec_sim.physics import DeviceDecision, ObservedState, UavDecision

from ..actions import NUM_ACTIONS, NUM_MOVES, decode_actions
from .agent import DistralAgent
from .config import DistralConfig
from .observation import (encode, encode_with_order, prior_column, service_quality,
                          show_others)
from .prior import model_prior

MODES = ("greedy", "sample")


class _Question(NamedTuple):
    """What a round asked the policy (copies of the arrays): a later round that asks the same is
    answered with the same actions, without a forward pass."""
    state: ObservedState
    slot: int
    alpha: np.ndarray
    tau: np.ndarray
    forced: np.ndarray | None


class MuralPolicy:
    """Implements ``wpmec_scheduler.policy.UavPolicy`` with a ``DistralAgent``."""

    def __init__(self, agent: DistralAgent, hp: DistralConfig, mode: str = "greedy",
                 name: str = "mural", model_dir: str | None = None,
                 reward: RewardConfig | None = None):
        if mode not in MODES:
            raise ValueError(f"mode {mode!r}: expected one of {', '.join(MODES)}")
        self.agent, self.hp, self.mode, self.name = agent, hp, mode, name
        self.model_dir = model_dir   # where the weights came from (None: built in memory)
        # The reward the model was trained with (its card's), None: the scenario's (training).
        # The model prior's gains are in its units (its violation penalty): the networks were
        # fitted to them, so a scenario with another reward section must not change them.
        self.reward = reward
        self.rng = np.random.default_rng(0)
        self.noise: np.ndarray | None = None
        self.last_obs: np.ndarray | None = None       # (N, U, D) of the latest round
        self.last_actions: np.ndarray | None = None   # (N, U) action indices of the latest round
        self.last_logp: np.ndarray | None = None      # (N, U, 34) log pi_u of the latest round
        # (N, U) actions that replace the policy's where >= 0 (training's guide, guide.py)
        self.forced: np.ndarray | None = None
        self._answered: _Question | None = None   # what last_* answer

    def _repeats(self, state: ObservedState, devices: DeviceDecision, round_index: int) -> bool:
        """Whether this round asks what the previous call answered (same slot, same inputs)."""
        a = self._answered
        return (a is not None and round_index > 1 and self.hp.others_beta != "round"
                and a.state is state and a.slot == state.slot
                and np.array_equal(a.alpha, devices.alpha) and np.array_equal(a.tau, devices.tau)
                and (a.forced is None if self.forced is None
                     else a.forced is not None and np.array_equal(a.forced, self.forced)))

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        self.rng = np.random.default_rng(0 if seed is None else seed)
        self.noise = None
        self._answered = None

    def act(self, state: ObservedState, devices: DeviceDecision, cfg: WpmecConfig,
            round_index: int = 1) -> UavDecision:
        if state.uav_energy.shape[1] != self.agent.num_uavs:
            raise ValueError(f"this MURAL model was trained for U = {self.agent.num_uavs} UAVs, "
                             f"the scenario has U = {state.uav_energy.shape[1]}")
        if self._repeats(state, devices, round_index):
            return decode_actions(self.last_actions, state)
        if self.reward is not None and self.hp.model_prior != "none" and cfg.reward != self.reward:
            cfg = dataclasses.replace(cfg, reward=self.reward)
        n, u = state.uav_beta.shape
        if self.mode == "sample" and (round_index == 1 or self.noise is None
                                      or self.noise.shape != (n, u, NUM_ACTIONS)):
            self.noise = self.rng.gumbel(size=(n, u, NUM_ACTIONS))
        noise = self.noise if self.mode == "sample" else 0.0
        how = self.hp.others_beta
        if how == "sequential":
            obs, logp, actions = self._sequential(state, devices, cfg, noise)
        else:
            shown = None
            if how == "round" and round_index > 1 and self.last_actions is not None \
                    and self.last_actions.shape == (n, u):
                shown = self.last_actions // NUM_MOVES   # the previous round's beta
            obs = encode(state, devices, cfg, self.hp, others_beta=shown)
            logp = self._log_policies(obs)
            actions = np.argmax(logp + noise, axis=-1)
            if self.forced is not None:
                actions = np.where(self.forced >= 0, self.forced, actions)
        self.last_obs, self.last_actions, self.last_logp = obs, actions, logp
        self._answered = _Question(state, state.slot, np.array(devices.alpha),
                                   np.array(devices.tau),
                                   None if self.forced is None else np.array(self.forced))
        return decode_actions(actions, state)

    def _log_policies(self, obs: np.ndarray) -> np.ndarray:
        with torch.inference_mode():   # no autograd bookkeeping at all (no_grad keeps some)
            return self.agent.log_policies(torch.from_numpy(obs)).numpy()

    def _sequential(self, state, devices, cfg, noise):
        """The UAVs decide in turn, in index order, best placed first or fullest first
        (``decision_turns``); each one's observation shows the betas just chosen by those
        before it (present flag 1) and last slot's of the others (flag 0.5)."""
        n, u = state.uav_beta.shape
        shown = state.uav_beta.astype(np.float64)
        rows = np.arange(n)
        turn = decision_turns(state, cfg, self.hp)                       # (N, U): who decides k-th
        decided = np.zeros((n, u), dtype=bool)
        actions = np.empty((n, u), dtype=np.int64)
        # encoded once, as the first UAV sees it (nobody decided: the coverage block is then
        # final, not recomputed by the first show_others); from one UAV to the next only the
        # others' beta and present flag change (show_others writes both before each forward)
        obs, enc = encode_with_order(state, devices, cfg, self.hp,
                                     undecided=np.ones(u, dtype=bool))
        obs_out, logp_out = np.empty_like(obs), np.empty((n, u, NUM_ACTIONS), dtype=np.float32)
        prior_at = prior_column(self.hp) if self.hp.model_prior == "sequential" else None
        for k in range(u):
            show_others(obs, enc, shown, ~decided)
            if prior_at is not None and k > 0:   # the deciding UAVs' gains given the choices
                gains = model_prior(self.hp.device_side).given(state, cfg, actions, decided,
                                                              turn[:, k])
                obs[rows, turn[:, k], prior_at:prior_at + NUM_ACTIONS] = gains
            logp = self._log_policies(obs)
            who = turn[:, k]
            a = np.argmax(logp[rows, who] + (noise[rows, who] if np.ndim(noise) else 0.0),
                          axis=-1)
            if self.forced is not None:   # the guide's action; later UAVs see it as chosen
                a = np.where(self.forced[rows, who] >= 0, self.forced[rows, who], a)
            actions[rows, who] = a
            shown[rows, who] = a // NUM_MOVES
            decided[rows, who] = True
            obs_out[rows, who] = obs[rows, who]
            logp_out[rows, who] = logp[rows, who]
        return obs_out, logp_out, actions


def decision_turns(state: ObservedState, cfg: WpmecConfig, hp: DistralConfig) -> np.ndarray:
    """(N, U): the UAV that decides k-th in each environment under ``hp.decision_order``: index
    order, the UAVs by their service quality at their positions, highest first
    (``observation.service_quality``), or by their energy, fullest first (ties by index)."""
    n, u = state.uav_beta.shape
    if hp.decision_order == "service":
        q = service_quality(state.device_xy, state.uav_xy, cfg)
        return np.argsort(-q, axis=1, kind="stable")
    if hp.decision_order == "battery":   # the fullest can serve longest: let it claim first
        return np.argsort(-state.uav_energy, axis=1, kind="stable")
    return np.broadcast_to(np.arange(u), (n, u))
