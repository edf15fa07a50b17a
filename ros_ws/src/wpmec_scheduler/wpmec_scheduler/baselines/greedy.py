"""Greedy: no learning. Charge below 25 % battery, else serve from the centroid of your devices.

Each UAV's devices are those for which it is the nearest UAV; a UAV with none stays. It flies
toward that centroid at most max_speed * T per slot (the physics clamps the waypoint). This is the
heuristic baseline of model.md section 8; it departs from no paper (none defines it).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import DeviceDecision, ObservedState, UavDecision


@dataclass
class GreedyPolicy:
    charge_below: float = 0.25   # fraction of battery capacity under which a UAV charges
    name: str = "greedy"

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        pass

    def act(self, state: ObservedState, devices: DeviceDecision, cfg: WpmecConfig,
            round_index: int = 1) -> UavDecision:
        dxy, uxy = state.device_xy, state.uav_xy
        d2 = ((dxy[:, :, None, :] - uxy[:, None, :, :]) ** 2).sum(-1)       # (N, M, U)
        nearest = d2.argmin(axis=2)                                          # (N, M)
        mine = nearest[:, :, None] == np.arange(uxy.shape[1])[None, None, :]  # (N, M, U)
        count = mine.sum(axis=1)                                             # (N, U)
        sums = np.einsum("nmu,nmk->nuk", mine.astype(float), dxy)
        centroid = np.where(count[..., None] > 0, sums / np.maximum(count, 1)[..., None], uxy)
        beta = (state.uav_energy >= self.charge_below * cfg.uav.battery_capacity).astype(np.int8)
        return UavDecision(beta=beta, waypoint=centroid)
