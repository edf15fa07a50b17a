"""The PettingZoo parallel API over one WPMEC scenario (N = 1), with gymnasium spaces.

A thin layer over the batched slot environment (``env.WpmecEnv`` with ``num_envs = 1``): the
same physics, the same seeds, the same rewards; only the batch axis and the device side's
argument are gone. Kept apart from ``env.py`` so that what imports the batched environment (the
simulator node, the schedulers, the CLI) does not pay for importing gymnasium and PettingZoo.

Agents ``"uav_0" ... "uav_{U-1}"``, all live for the whole episode.

* Action of an agent: the simulator's raw UAV decision, ``{"beta": 0 or 1, "waypoint": (x, y)}``
  (``Dict(beta=Discrete(2), waypoint=Box(0, area_side, (2,)))``): beta 1 serves the devices and
  computes, 0 charges from the laser; the waypoint is where the UAV heads this slot, in metres.
  As in the simulator, a waypoint is clamped to the area and then to ``max_speed * T`` from the
  UAV's position (so a point outside the box is accepted and clamped, not refused). The
  scheduler's discrete moves (model.md section 7) are an encoding on top of this.
* Observation of an agent: by default its own (x, y, energy, last effective beta), each scaled
  to [0, 1] by the area side and the battery capacity (``env.own_state_observation``),
  ``Box(0, 1, (4,))``. Another encoder can be given together with its space.
* Reward: model.md (19)-(20), the shared slot efficiency in reward units minus the agent's
  penalty when its energy constraint (10c) failed (``WpmecEnv.rewards``).
* The device side (alpha, tau) is not an agent: a callable ``(state, plan, cfg) ->
  DeviceDecision`` given to the constructor schedules it each slot, on the slot's plan; the
  default is the simulator's fallback (threshold alpha, tau = 0.5).
* Episodes: nothing terminates (a UAV that cannot pay is forced to charge, and counted);
  ``max_slots`` truncates every agent after that many slots (None: the episode never ends).
* Infos: after ``step`` each agent's info is ``{"record": ...}``, the slot's ``SlotRecord`` as
  plain Python numbers (``SlotRecord.env(0)``, one dict shared by all agents).
"""
from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from .config import WpmecConfig
from .env import ObservationEncoder, WpmecEnv, own_state_observation
from .physics import DeviceScheduler, SlotRecord, WorldState


class WpmecParallelEnv(ParallelEnv):
    """One WPMEC scenario under the PettingZoo parallel API (see the module docstring)."""

    metadata = {"name": "wpmec_parallel_v0", "render_modes": []}

    def __init__(self, config: WpmecConfig, *, device_scheduler: DeviceScheduler | None = None,
                 max_slots: int | None = None, observation: ObservationEncoder | None = None,
                 observation_space: spaces.Space | None = None):
        if (observation is None) != (observation_space is None):
            raise ValueError("observation and observation_space: give both (a custom encoder "
                             "and the space of one agent's observation) or neither")
        self.slots = WpmecEnv(config, 1, device_scheduler=device_scheduler,
                              observation=observation or own_state_observation,
                              max_slots=max_slots)
        self.config = config
        self.possible_agents = list(self.slots.possible_agents)
        self.agents: list[str] = []
        side = config.world.area_side
        # One space object per agent, so that seeding one agent's space leaves the others alone.
        self.observation_spaces = {
            a: observation_space if observation_space is not None
            else spaces.Box(0.0, 1.0, shape=(4,), dtype=np.float64)
            for a in self.possible_agents}
        self.action_spaces = {
            a: spaces.Dict({"beta": spaces.Discrete(2),
                            "waypoint": spaces.Box(0.0, side, shape=(2,), dtype=np.float64)})
            for a in self.possible_agents}

    def observation_space(self, agent: str) -> spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Space:
        return self.action_spaces[agent]

    @property
    def world(self) -> WorldState | None:
        """The simulator's state (batch axis of length 1); None before ``reset``."""
        return self.slots.state

    @property
    def last_record(self) -> SlotRecord | None:
        """The record of the slot just run (batch axis of length 1)."""
        return self.slots.last_record

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Draw the scenario of ``seed`` (None: the configuration's ``world.seed``, so an unseeded
        reset replays the configured scenario). No options are defined; ``options`` is ignored."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer))
                                 or seed < 0):
            raise ValueError(f"seed = {seed!r}: expected a non-negative integer or None")
        obs, _ = self.slots.reset(seed=None if seed is None else [int(seed)])
        self.agents = list(self.possible_agents)
        return {a: obs[a][0] for a in self.agents}, {a: {} for a in self.agents}

    def step(self, actions: dict):
        if self.slots.state is None:
            raise RuntimeError("step() before reset()")
        if not self.agents:
            raise RuntimeError("step() after the episode ended: call reset()")
        for agent in self.agents:
            self._check_action(agent, actions.get(agent))
        obs, rewards, terminations, truncations, _ = self.slots.step(actions)
        info = {"record": self.slots.last_record.env(0)}
        live = self.agents
        out = ({a: obs[a][0] for a in live}, {a: float(rewards[a][0]) for a in live},
               {a: bool(terminations[a][0]) for a in live},
               {a: bool(truncations[a][0]) for a in live}, {a: info for a in live})
        self.agents = [a for a in live if not (out[2][a] or out[3][a])]
        return out

    def _check_action(self, agent: str, action) -> None:
        """A clear error for an action the simulator cannot read (an out-of-area waypoint is
        fine: the simulator clamps it)."""
        if action is None:
            raise ValueError(f"actions: no action for {agent} (agents {self.agents})")
        try:
            beta, waypoint = action["beta"], np.asarray(action["waypoint"], dtype=float)
        except (KeyError, TypeError, ValueError):
            raise ValueError(f"actions[{agent!r}] = {action!r}: expected "
                             "{'beta': 0 or 1, 'waypoint': (x, y)}") from None
        if np.ndim(beta) != 0 or beta not in (0, 1):
            raise ValueError(f"actions[{agent!r}]['beta'] = {beta!r}: expected 0 (charge) or "
                             "1 (serve)")
        if waypoint.shape != (2,) or not all(math.isfinite(v) for v in waypoint):
            raise ValueError(f"actions[{agent!r}]['waypoint'] = {action['waypoint']!r}: expected "
                             "two finite numbers (x, y) in metres")
