"""The UAV-side policy interface shared by MURAL, the baselines, the headless loop and the node.

A policy answers one alternation round of one slot for a batch of environments: given the state
at the start of the slot and the round's device schedule (alpha*, tau), it returns each UAV's
beta and waypoint. Policies are deterministic given their seed and the call sequence.
"""
from __future__ import annotations

from typing import Protocol

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import DeviceDecision, ObservedState, UavDecision


class UavPolicy(Protocol):
    name: str

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        """Start an episode (seeds any randomness)."""

    def act(self, state: ObservedState, devices: DeviceDecision, cfg: WpmecConfig,
            round_index: int) -> UavDecision:
        """Beta and waypoints for every UAV of every environment, (N, U) and (N, U, 2)."""


def single_thread_inference() -> None:
    """Run torch inference on one thread. The policy networks are small: on this project's
    2-core machines a second intra-op thread made a MURAL slot 30x slower under load (111 ms
    against 3.5 ms), and several processes (nodes, experiment workers) share the cores anyway."""
    import torch
    torch.set_num_threads(1)


def seeded_rng(seed: int | None) -> np.random.Generator:
    return np.random.default_rng(0 if seed is None else seed)
