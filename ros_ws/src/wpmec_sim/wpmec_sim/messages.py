"""Codecs between the core's structures (physics.py) and the contract's messages (wpmec_msgs_py).

The nodes call only these: a node never builds a table by hand. Every value is float64 on the
wire, so a state decoded from a message is bit-for-bit the state that was encoded.
"""
from __future__ import annotations

import numpy as np
from wpmec_msgs_py.contract import DeviceDecisionMsg, MetricsMsg, StateMsg, UavDecisionMsg
from wpmec_msgs_py.schema import METRICS_LABELS

from .config import WpmecConfig
from .physics import DeviceDecision, ObservedState, UavDecision


def state_to_msg(state: ObservedState, cfg: WpmecConfig, env: int = 0) -> StateMsg:
    H = cfg.world.uav_altitude
    dxy, uxy = state.device_xy[env], state.uav_xy[env]
    return StateMsg.from_arrays(
        state.slot,
        device_xyz=np.column_stack([dxy, np.zeros(len(dxy))]),
        device_energy=state.device_energy[env], ap_gain=state.ap_gain[env],
        uav_xyz=np.column_stack([uxy, np.full(len(uxy), H)]),
        uav_energy=state.uav_energy[env], uav_beta=state.uav_beta[env])


def state_from_msg(msg: StateMsg) -> ObservedState:
    """The one-environment state a scheduler sees, exactly what the message carries."""
    d, u = msg.devices, msg.uavs
    return ObservedState(
        slot=msg.slot,
        device_xy=np.column_stack([d["x"], d["y"]])[None].astype(float),
        device_energy=np.asarray(d["energy"], float)[None],
        ap_gain=np.asarray(d["ap_gain"], float)[None],
        uav_xy=np.column_stack([u["x"], u["y"]])[None].astype(float),
        uav_energy=np.asarray(u["energy"], float)[None],
        uav_beta=np.asarray(u["beta"], np.int8)[None])


def devices_to_msg(d: DeviceDecision, slot: int, round_index: int, final: bool) -> DeviceDecisionMsg:
    m = d.alpha.shape[1]
    return DeviceDecisionMsg(
        slot, round_index, final, np.arange(m, dtype=np.uint32), d.alpha[0], float(d.tau[0]),
        local=bool(d.local),
        starved=int(d.n_starved[0]) if d.n_starved is not None else 0,
        infeasible=bool(d.infeasible[0]) if d.infeasible is not None else False)


def devices_from_msg(msg: DeviceDecisionMsg) -> DeviceDecision:
    return DeviceDecision(alpha=np.asarray(msg.alpha, np.int8)[None],
                          tau=np.array([msg.tau], dtype=float), local=bool(msg.local),
                          n_starved=np.array([msg.starved]),
                          infeasible=np.array([bool(msg.infeasible)]))


def uav_to_msg(u: UavDecision, slot: int, round_index: int, final: bool,
               cfg: WpmecConfig) -> UavDecisionMsg:
    n = u.beta.shape[1]
    wp = np.asarray(u.waypoint[0], dtype=float)
    return UavDecisionMsg(slot, round_index, final, np.arange(n, dtype=np.uint32), u.beta[0],
                          wp[:, 0], wp[:, 1], np.full(n, cfg.world.uav_altitude))


def uav_from_msg(msg: UavDecisionMsg) -> UavDecision:
    return UavDecision(beta=np.asarray(msg.beta, np.int8)[None],
                       waypoint=np.column_stack([msg.x, msg.y])[None].astype(float))


def metrics_to_msg(metrics: dict) -> MetricsMsg:
    """The contract's metrics vector from a slot_metrics dict (every label must be present)."""
    return MetricsMsg.from_dict({k: float(metrics[k]) for k in METRICS_LABELS})
