"""The discrete UAV action space of model.md section 7: beta in {0, 1} x 17 moves = 34 actions.

Move 0 stays (a fixed wing loiters); moves 1-16 fly one of 8 headings (east, north-east, ...) by
25 m or 50 m. Action index a = beta * 17 + move. Waypoints are clamped to the area by the physics.
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.physics import ObservedState, UavDecision

NUM_MOVES = 17
NUM_ACTIONS = 2 * NUM_MOVES
_ANGLES = np.arange(8) * (np.pi / 4)
MOVE_OFFSETS = np.concatenate([
    np.zeros((1, 2)),
    np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=1) * 25.0,
    np.stack([np.cos(_ANGLES), np.sin(_ANGLES)], axis=1) * 50.0,
])  # (17, 2) metres


def decode_actions(actions: np.ndarray, state: ObservedState) -> UavDecision:
    """(N, U) action indices -> beta and waypoints relative to the UAVs' current positions."""
    a = np.asarray(actions, dtype=np.int64)
    if a.shape != state.uav_beta.shape:
        raise ValueError(f"actions: shape {a.shape}, expected {state.uav_beta.shape} (N, U)")
    if a.min(initial=0) < 0 or a.max(initial=0) >= NUM_ACTIONS:
        raise ValueError(f"actions: indices must lie in [0, {NUM_ACTIONS - 1}]")
    return UavDecision(beta=(a // NUM_MOVES).astype(np.int8),
                       waypoint=state.uav_xy + MOVE_OFFSETS[a % NUM_MOVES])


def encode_actions(beta: np.ndarray, move: np.ndarray) -> np.ndarray:
    return np.asarray(beta, dtype=np.int64) * NUM_MOVES + np.asarray(move, dtype=np.int64)
