"""Rotation: one UAV serves at a time, the fullest, handing over below a threshold (model.md 8).

A reference policy, not from the paper. Per environment and slot:

- **The server.** Last slot's server (a UAV whose effective beta, ``state.uav_beta``, was 1)
  keeps serving while its battery is at least ``handover_below`` (40 J). When it falls below,
  or when nobody served last slot, the UAV with the most energy takes over (the lowest index on
  ties), provided it has at least ``handover_below`` itself; if no UAV has, nobody serves this
  slot (all charge) until one has. Should several UAVs have served last slot (the initial state
  has beta = 1 everywhere; a different policy may have run before), the fullest of them that is
  still at or above the threshold keeps serving. Every other UAV charges (beta = 0).
- **The flight.** Every UAV, server or not, steps towards the centroid of all devices, at most
  v* T (``cfg.uav.min_power_speed * slot_length``), so that its flight costs no more than a loiter
  (a fixed wing flies at v* at least, model.md section 4).

The battery is read at the start of the slot; with the default threshold a server can always pay
for its slot (one serving slot costs about 6.6 J), so the rule makes no energy violations.
Deterministic, no random draws; the answer does not depend on the alternation round.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import DeviceDecision, ObservedState, UavDecision

from .lookahead import capped_step


@dataclass
class RotationPolicy:
    handover_below: float = 40.0   # J: the server hands over when its battery is below this
    name: str = "rotation"

    def __post_init__(self):
        if not np.isfinite(self.handover_below) or self.handover_below < 0:
            raise ValueError(f"handover_below = {self.handover_below!r}: must be a finite "
                             "number of joules >= 0")

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        pass

    def server(self, state: ObservedState) -> np.ndarray:
        """(N,) index of this slot's server, -1 where nobody serves."""
        energy = state.uav_energy
        able = energy >= self.handover_below
        keep = (state.uav_beta == 1) & able
        incumbent = np.argmax(np.where(keep, energy, -np.inf), axis=1)
        fullest = np.argmax(energy, axis=1)
        rows = np.arange(energy.shape[0])
        chosen = np.where(keep.any(axis=1), incumbent, fullest)
        return np.where(able[rows, chosen], chosen, -1)

    def act(self, state: ObservedState, devices: DeviceDecision | None, cfg: WpmecConfig,
            round_index: int = 1) -> UavDecision:
        n, u = state.uav_beta.shape
        server = self.server(state)
        beta = (np.arange(u)[None, :] == server[:, None]).astype(np.int8)   # -1 matches nobody
        centroid = state.device_xy.mean(axis=1)                             # (N, 2)
        reach = cfg.uav.min_power_speed * cfg.world.slot_length
        waypoint = capped_step(state.uav_xy, centroid[:, None, :], reach)
        return UavDecision(beta=beta, waypoint=waypoint)
