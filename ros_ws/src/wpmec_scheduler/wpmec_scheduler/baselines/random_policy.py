"""Random: each UAV draws one of the 34 discrete actions uniformly every round (model.md 8)."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import DeviceDecision, ObservedState, UavDecision

from ..actions import NUM_ACTIONS, decode_actions
from ..policy import seeded_rng


@dataclass
class RandomPolicy:
    name: str = "random"
    rng: np.random.Generator = field(default_factory=lambda: seeded_rng(None))

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        self.rng = seeded_rng(seed)

    def act(self, state: ObservedState, devices: DeviceDecision, cfg: WpmecConfig,
            round_index: int = 1) -> UavDecision:
        return decode_actions(self.rng.integers(0, NUM_ACTIONS, state.uav_beta.shape), state)
