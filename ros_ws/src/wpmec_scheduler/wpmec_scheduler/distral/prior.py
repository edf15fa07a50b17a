"""The one-step model prior (``DistralConfig.model_prior``, not in the paper): the exact gain of
each of a UAV's 34 actions in the slot at hand, as an observation block and as the known part of
its soft Q value.

With ``model_prior = "alone"``, for every UAV u and action a the slot is run with the exact slot
model on copies of the state (``lookahead.evaluate_decisions``: flight, MURAL's alpha* / tau*,
accounting with energy causality), u doing a and every other UAV charging and loitering, and

    G_u(s, a) = (eta(u does a) - eta(nobody serves)) / scale - lambda_u [(10c) of u fails],

in reward units: the difference reward D_u (``credit.py``) of action a when u acts alone
(charge-and-loiter, action 0, is the counterfactual, so G_u(s, 0) is only its penalty). The
observation gets G_u(s, .) (34) and each other UAV's best gain max_a G_v(s, a) in the others'
order (``max_uavs - 1``, zeros after the last), and Q_u adds its own block to the network's
output:

    Q_u(s, a) = G_u(s, a) + f_u(s)_a.

Why: the immediate part of Q_u is then exact from the first update on (an untrained MURAL acts
as a one-step search for each UAV alone), and the network learns only what one step cannot see:
the battery's future (what charging now buys), the next slot's positions, and the overlap with
the others (a second server adds only the devices it reaches better, which the target r_u - G_u
carries). Loss (30), pi0, the Distral equations and the 34 actions are unchanged; the soft
value, the task policies and the targets all read the Q_u with the prior in it. G depends on
the state alone (not on tau, the round, or the others' choices), so a slot costs one batched
evaluation of 1 + 33 U decisions per environment, memoised for the state it was computed on
(s' of a transition is the next slot's state). Like the lookahead it reads only what a
scheduler observes (/wpmec/state), so the policy node computes it from the wire.

With ``model_prior = "sequential"`` (and ``others_beta = "sequential"``) the observation is the
same except that, as the UAVs decide in turn, each deciding UAV's 34 gains are those given the
actions chosen before it in the round (``gains_given``; the undecided others still charge and
loiter), so a UAV that decides after a server sees what serving as well adds, not what serving
alone would. The first to decide sees the "alone" gains, which are also what s' shows with
``next_observation = first_round`` (``acted`` shows the gains each UAV acted on). It costs one
more batched evaluation of 34 decisions per environment for each UAV after the first.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import ObservedState

from ..actions import NUM_ACTIONS
from ..baselines.lookahead import StateMemo, evaluate_actions
from ..device_side import make_device_scheduler
from .config import DistralConfig
from .credit import difference_reward


def prior_size(hp: DistralConfig) -> int:
    """Length of the prior's observation block: the own 34 gains, then the others' best."""
    return NUM_ACTIONS + hp.max_uavs - 1 if hp.model_prior != "none" else 0


def alone_actions(num_uavs: int) -> np.ndarray:
    """(K, U) action indices, K = 1 + 33 U: nobody serves (all action 0), then UAV u doing
    action a = 1 .. 33 with the others at action 0 (u-major, a-minor)."""
    k = 1 + (NUM_ACTIONS - 1) * num_uavs
    actions = np.zeros((k, num_uavs), dtype=np.int64)
    for u in range(num_uavs):
        actions[1 + u * (NUM_ACTIONS - 1) + np.arange(NUM_ACTIONS - 1), u] = \
            np.arange(1, NUM_ACTIONS)
    return actions


def one_step_gains(state: ObservedState, cfg: WpmecConfig, device_scheduler) -> np.ndarray:
    """(N, U, 34) G_u(s, a) of every UAV and action, in reward units (module docstring)."""
    n, u = state.uav_beta.shape
    table = alone_actions(u)
    k = table.shape[0]
    record, _ = evaluate_actions(state, table, cfg, device_scheduler)
    eff = record.efficiency.reshape(n, k)
    violated = np.asarray(record.uav_violation, dtype=np.float64).reshape(n, k, u)
    gains = np.empty((n, u, NUM_ACTIONS))
    gains[:, :, 0] = -cfg.reward.violation_penalty * violated[:, 0, :]   # charge and loiter
    for v in range(u):
        rows = 1 + v * (NUM_ACTIONS - 1) + np.arange(NUM_ACTIONS - 1)
        gains[:, v, 1:] = difference_reward(eff[:, rows], eff[:, :1], violated[:, rows, v], cfg)
    return gains


def gains_given(state: ObservedState, cfg: WpmecConfig, device_scheduler, actions: np.ndarray,
                decided: np.ndarray, who: np.ndarray) -> np.ndarray:
    """(N, 34) the gains of UAV ``who[n]`` in each environment n given the actions (N, U) of
    the UAVs ``decided`` (N, U) before it, the undecided others charging and loitering
    (``model_prior = "sequential"``): the slot with who doing a against the slot with it
    charging and loitering, each with those others, in reward units, minus its penalty. With
    nobody decided these are ``one_step_gains``' row of that UAV."""
    n, u = state.uav_beta.shape
    rows = np.arange(n)
    base = np.where(decided, actions, 0)                                   # (N, U)
    table = np.repeat(base[:, None, :], NUM_ACTIONS, axis=1)                # (N, 34, U)
    table[rows, :, who] = np.arange(NUM_ACTIONS)[None, :]
    record, _ = evaluate_actions(state, table, cfg, device_scheduler)
    eff = record.efficiency.reshape(n, NUM_ACTIONS)
    violated = np.asarray(record.uav_violation, dtype=np.float64).reshape(n, NUM_ACTIONS, u)
    return difference_reward(eff, eff[:, :1], violated[rows, :, who], cfg)


def slot_model(cfg: WpmecConfig) -> tuple:
    """What of a scenario a slot's outcome depends on: all of it but the initial energies
    (read at reset) and the alternation's stopping rules (training's decision config and its
    exploring-start scenario differ from the scenario only there)."""
    uav = dataclasses.replace(cfg.uav, initial_energy_min=0.0, initial_energy_max=0.0)
    return (cfg.world, cfg.channel, cfg.device, uav, cfg.scheduling.tau_rule, cfg.reward)


class ModelPrior:
    """``one_step_gains`` with the device side named by the hyperparameters, memoised for the
    last state asked (the same contents and slot model, the same answer)."""

    def __init__(self, device_side: str):
        self._scheduler = make_device_scheduler(device_side)
        self._memo = StateMemo(config_key=slot_model)

    def gains(self, state: ObservedState, cfg: WpmecConfig) -> np.ndarray:
        hit = self._memo.get(state, cfg)
        if hit is None:
            hit = one_step_gains(state, cfg, self._scheduler)
            self._memo.put(state, cfg, hit)
        return hit

    def given(self, state, cfg, actions, decided, who) -> np.ndarray:
        """``gains_given`` with this prior's device side (not memoised: it depends on the
        choices)."""
        return gains_given(state, cfg, self._scheduler, actions, decided, who)


_PRIORS: dict[str, ModelPrior] = {}


def model_prior(device_side: str) -> ModelPrior:
    """The process's ``ModelPrior`` for a device side (one memo each)."""
    prior = _PRIORS.get(device_side)
    if prior is None:
        prior = _PRIORS[device_side] = ModelPrior(device_side)
    return prior


def prior_block(state: ObservedState, cfg: WpmecConfig, hp: DistralConfig,
                order: np.ndarray) -> np.ndarray:
    """(N, U, prior_size(hp)): each UAV's gains, then each other UAV's best gain in ``order``
    (the others' order of the observation, (N, U, U - 1)), zero-padded to max_uavs - 1."""
    gains = model_prior(hp.device_side).gains(state, cfg)                  # (N, U, 34)
    n, u, _ = gains.shape
    best = gains.max(axis=-1)[np.arange(n)[:, None, None], order]           # (N, U, U - 1)
    return np.concatenate([gains, best, np.zeros((n, u, hp.max_uavs - u))], axis=-1)
