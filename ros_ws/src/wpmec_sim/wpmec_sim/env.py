"""The batched slot environment: N independent WPMEC scenarios stepped together, one slot a call.

This is the form training and the headless loop use. It is *not* a PettingZoo environment:
every value carries a leading batch axis N, and ``step`` takes the device schedule as an optional
second argument so that a caller that alternates the two sides (``wpmec_scheduler.alternation``)
can pass the schedule it settled on. The PettingZoo parallel API over one scenario (N = 1), with
gymnasium spaces, is ``wpmec_sim.parallel_env.WpmecParallelEnv``, built on this class.

``reset(seed) -> (observations, infos)``; ``step(actions, devices=None) -> (observations,
rewards, terminations, truncations, infos)``, each a dict keyed by agent ``"uav_0" ...
"uav_{U-1}"`` whose values lead with N (observations (N, 4), rewards and flags (N,)).

Actions are the UAV decisions: per agent ``{"beta": (N,), "waypoint": (N, 2)}``, or one
``UavDecision`` for all. The device schedule (alpha, tau) is either passed to ``step`` or made by
the ``device_scheduler`` the environment was built with; the default is the simulator's fallback
(threshold alpha, tau = 0.5). ``wpmec_scheduler`` injects MURAL's exact tau*.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from .config import WpmecConfig, validate
from .physics import (DeviceDecision, DeviceScheduler, ObservedState, SlotPlan,
                      SlotRecord, UavDecision, WorldState, apply_slot, initial_state, plan_slot,
                      threshold_alpha)
ObservationEncoder = Callable[[WorldState, WpmecConfig], np.ndarray]

FALLBACK_TAU = 0.5


def fallback_device_schedule(state: ObservedState, plan: SlotPlan,
                             cfg: WpmecConfig) -> DeviceDecision:
    """Threshold alpha* (13) and tau = 0.5: what the simulator applies when no schedule comes."""
    tau = np.empty(state.num_envs)
    tau.fill(FALLBACK_TAU)   # np.full, without its Python-level overhead
    return DeviceDecision(alpha=threshold_alpha(state.device_energy, cfg), tau=tau)


def own_state_observation(state: WorldState, cfg: WpmecConfig) -> np.ndarray:
    """Minimal per-UAV observation (N, U, 4): own x, y, energy (normalised) and last beta."""
    side = cfg.world.area_side
    obs = np.empty(state.uav_energy.shape + (4,))
    obs[..., :2] = state.uav_xy
    obs[..., 2] = state.uav_energy
    obs[..., 3] = state.uav_beta
    obs /= np.array([side, side, cfg.uav.battery_capacity, 1.0])   # one division for all four
    return obs


def loiter_decision(state: ObservedState) -> UavDecision:
    """Keep the last beta and stay where you are (a fixed wing loiters at v*)."""
    return UavDecision(beta=state.uav_beta.copy(), waypoint=state.uav_xy.copy())


class WpmecEnv:
    """The batched slot environment on the physics core (see the module docstring).

    ``state`` is the ``WorldState`` of all N scenarios, ``last_plan``/``last_devices``/
    ``last_record`` describe the slot just run, ``last_state``/``last_decision`` what it started
    from. ``max_slots`` truncates every scenario after
    that many slots (None: never); nothing terminates (a UAV that cannot pay is forced to charge).
    """

    def __init__(self, config: WpmecConfig, num_envs: int = 1, *,
                 device_scheduler: DeviceScheduler | None = None,
                 observation: ObservationEncoder | None = None,
                 max_slots: int | None = None):
        validate(config)
        if int(num_envs) < 1:
            raise ValueError(f"num_envs = {num_envs!r}: must be at least 1")
        if max_slots is not None and int(max_slots) < 1:
            raise ValueError(f"max_slots = {max_slots!r}: must be at least 1 (or None)")
        self.config = config
        self.num_envs = int(num_envs)
        self.device_scheduler = device_scheduler or fallback_device_schedule
        self.observation = observation or own_state_observation
        self.max_slots = max_slots
        self.possible_agents = [f"uav_{u}" for u in range(config.world.num_uavs)]
        self.agents: list[str] = []
        self.state: WorldState | None = None
        self.rngs: list[np.random.Generator] = []
        self.last_plan: SlotPlan | None = None
        self.last_devices: DeviceDecision | None = None
        self.last_record: SlotRecord | None = None
        self.last_state: WorldState | None = None          # the state the last slot started from
        self.last_decision: UavDecision | None = None      # and the UAV decision it ran

    # -- reset and step (batched; the PettingZoo parallel API is parallel_env.py) ---------------
    def reset(self, seed: int | list[int] | None = None, options: dict | None = None):
        """Draw new scenarios; ``seed`` is one int (env i gets seed + i) or one seed per env."""
        if seed is None:
            seed = self.config.world.seed
        seeds = list(seed) if isinstance(seed, (list, tuple, np.ndarray)) else [
            int(seed) + i for i in range(self.num_envs)]
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: got {len(seeds)} seeds for num_envs = {self.num_envs}")
        self.seeds = seeds
        self.state, self.rngs = initial_state(self.config, seeds)
        self.agents = list(self.possible_agents)
        self.last_plan = self.last_devices = self.last_record = None
        self.last_state = self.last_decision = None
        return self._observations(), {a: {} for a in self.agents}

    def step(self, actions, devices: DeviceDecision | None = None):
        """Run one slot in every environment.

        ``actions``: the UAV decisions (see the module docstring). ``devices``: the schedule to
        apply; None asks ``device_scheduler`` for one on this slot's plan.
        """
        if self.state is None:
            raise RuntimeError("step() before reset()")
        decision = self.uav_decision(actions)
        plan = plan_slot(self.state, decision, self.config)
        if devices is None:
            devices = self.device_scheduler(self.state, plan, self.config)
        self.last_state, self.last_decision = self.state, decision
        self.state, record = apply_slot(self.state, plan, devices, self.config, self.rngs)
        self.last_plan, self.last_devices, self.last_record = plan, devices, record
        rewards = self.rewards(record)
        shape = (len(self.agents), self.num_envs)   # one row (its own memory) per agent
        done = self.max_slots is not None and self.state.slot >= self.max_slots
        terminations = dict(zip(self.agents, np.zeros(shape, dtype=bool)))
        truncations = dict(zip(self.agents, (np.ones if done else np.zeros)(shape, dtype=bool)))
        infos = {a: {"record": record} for a in self.agents}
        return self._observations(), rewards, terminations, truncations, infos

    # -- helpers ------------------------------------------------------------------------------
    def plan(self, actions) -> SlotPlan:
        """The slot as the given UAV decision would make it (no state change)."""
        return plan_slot(self.state, self.uav_decision(actions), self.config)

    def rewards(self, record: SlotRecord) -> dict[str, np.ndarray]:
        """(19)-(20): the shared per-slot efficiency in reward units minus each UAV's penalty."""
        r = self.config.reward
        shared = record.efficiency / r.efficiency_scale
        # All agents at once, agent-major so that each agent's row is contiguous.
        penalty = r.violation_penalty * record.uav_violation.T
        per_agent = np.subtract(shared, penalty, out=np.empty(penalty.shape))
        return dict(zip(self.possible_agents, per_agent))

    def uav_decision(self, actions) -> UavDecision:
        if isinstance(actions, UavDecision):
            return actions
        n, u = self.num_envs, self.config.world.num_uavs
        missing = [a for a in self.possible_agents if a not in actions]
        if missing:
            raise ValueError(f"actions: no action for {missing[0]} (agents {self.possible_agents})")
        beta = np.empty((n, u), dtype=np.int8)
        wp = np.empty((n, u, 2))
        for i, a in enumerate(self.possible_agents):
            beta[:, i] = np.asarray(actions[a]["beta"]).reshape(n)
            wp[:, i] = np.asarray(actions[a]["waypoint"], dtype=float).reshape(n, 2)
        return UavDecision(beta=beta, waypoint=wp)

    def _observations(self):
        obs = self.observation(self.state, self.config)
        return dict(zip(self.possible_agents, obs.swapaxes(0, 1)))   # obs[:, u] per agent
