"""Per-UAV credit for the shared system reward (a switch, ``DistralConfig.reward``; not in the paper).

``difference_rewards``: D_u = eta_t / scale - eta_t^(-u) / scale - lambda_u [(10c) of u failed],
where eta_t^(-u) is the efficiency of the same slot with UAV u charging and loitering where it is
(its least flight power) instead of what it did (same state, the other UAVs' effective decisions,
the device side re-scheduled for that slot: alpha*, tau*), accounted exactly by
``physics.account_slot`` on the state before the slot. Loitering in the counterfactual keeps the
flight energy of u's move in D_u (with u's own waypoint there, a 50 m step's extra 3 W would
cancel out of the difference and the moves would go unpriced). The difference reward
of Wolpert & Tumer: it keeps the sign of each UAV's effect on the shared objective and removes
the other UAVs' noise from it, so that 4 independent learners are not each credited with what the
others did. A UAV that charged and loitered gets D_u = 0 - its penalty; what charging buys (the
battery) comes through its Q value's bootstrap.
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import ObservedState, SlotRecord, UavDecision, account_slot, plan_slot


def counterfactual_efficiency(state: ObservedState, decision: UavDecision, record: SlotRecord,
                              device_scheduler, cfg: WpmecConfig) -> np.ndarray:
    """(N, U) eta of the slot with UAV u charging and loitering (effective beta of u set to 0,
    waypoint = its position), for every u; the others keep their effective decision."""
    n, n_uav = record.beta.shape
    out = np.empty((n, n_uav))
    for u in range(n_uav):
        beta = np.asarray(record.beta, dtype=np.int8).copy()   # effective: forced charging kept
        beta[:, u] = 0
        waypoint = np.array(decision.waypoint, dtype=float)
        waypoint[:, u] = state.uav_xy[:, u]
        plan = plan_slot(state, UavDecision(beta=beta, waypoint=waypoint), cfg)
        devices = device_scheduler(state, plan, cfg)
        rec, _, _ = account_slot(state, plan, devices, cfg)
        out[:, u] = rec.efficiency
    return out


def difference_reward(eta, eta_without, violated, cfg: WpmecConfig):
    """D = eta / scale - eta_without / scale - lambda_u [violated], element-wise (the model
    prior's gains, ``prior.py``, are this too)."""
    r = cfg.reward
    return (eta - eta_without) / r.efficiency_scale - r.violation_penalty * violated


def difference_rewards(state: ObservedState, decision: UavDecision, record: SlotRecord,
                       device_scheduler, cfg: WpmecConfig) -> np.ndarray:
    """(N, U) D_u in reward units (see the module docstring)."""
    without = counterfactual_efficiency(state, decision, record, device_scheduler, cfg)
    return difference_reward(record.efficiency[:, None], without, record.uav_violation, cfg)
