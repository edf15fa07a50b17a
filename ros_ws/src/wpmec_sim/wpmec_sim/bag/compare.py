"""What two recorded runs' UAV decisions make the UAVs do, for ``wpmec bag compare``.

A UAV decision's waypoint is a request: the simulator clamps it to the area and then the
displacement to the reach ``max_speed * T`` (:func:`wpmec_sim.physics.clamp_waypoints`). Two
waypoints far apart (up to 392 m in the issue-15 runs) may therefore fly the UAVs to places at
most 2 * reach apart. :func:`flown_distance_max_m` compares where the UAVs end the slot.
"""
from __future__ import annotations

import numpy as np

from ..messages import state_from_msg, uav_from_msg
from ..physics import clamp_waypoints

__all__ = ['flown_xy', 'flown_distance_max_m']


def flown_xy(cfg, state, uav) -> np.ndarray:
    """(U, 2) positions, m, the UAVs of ``state`` (a StateMsg) reach at the end of the slot
    flying the UAV decision ``uav`` (a UavDecisionMsg): the clamped waypoints."""
    ws, u = state_from_msg(state), uav_from_msg(uav)
    if u.waypoint.shape != ws.uav_xy.shape:
        raise ValueError(f'the UAV decision has {u.waypoint.shape[1]} UAVs, the state '
                         f'{ws.uav_xy.shape[1]}')
    xy, _ = clamp_waypoints(ws.uav_xy, u.waypoint, cfg)
    return xy[0]


def flown_distance_max_m(cfg, state, uav_a, uav_b) -> float | None:
    """The largest distance, m, between where a UAV flies under decision A and under decision B
    from the same recorded state (horizontal: the altitude is fixed); None when the scenario,
    the state or a decision is missing."""
    if cfg is None or state is None or uav_a is None or uav_b is None:
        return None
    d = flown_xy(cfg, state, uav_a) - flown_xy(cfg, state, uav_b)
    return float(np.sqrt((d * d).sum(axis=1)).max()) if len(d) else 0.0
