"""Lookahead: a one-step model-based search over candidate UAV decisions (model.md section 8).

A reference, not a deployable policy: it peeks at the exact slot model. Each slot it evaluates
every candidate decision on copies of the state with the simulator's own functions, exactly as
the slot would run: ``plan_slot`` (flight, channels), MURAL's device side (alpha*, tau*) on that
plan, and ``account_slot`` (accounting with energy causality, efficiency (9)), and it returns the
candidate with the best slot efficiency eta_t.

Candidates, K = 1 + 17 U + 2^U per environment, in this order (the order breaks ties):

1. nobody serves: every UAV charges and loiters where it is;
2. UAV u alone serves with move j of ``actions.MOVE_OFFSETS`` (the others charge and loiter),
   u-major, j-minor: 17 U candidates;
3. every beta in {0, 1}^U (bit u of the index is UAV u's beta, from 0 to 2^U - 1), every UAV
   flying towards greedy's waypoint (the centroid of the devices nearest to it,
   ``greedy.GreedyPolicy``), its step capped at v* T so that the flight costs no more than a
   loiter.

Energy constraint (10c). The physics forces a UAV that cannot pay to charge and counts a
violation; a candidate that does that (``record.uav_violation``) or that leaves any UAV's flight
unpaid (``record.uav_unpaid`` > 0) is ruled out, whatever its efficiency. Candidate 1 never
violates (nobody serves), so some candidate is always admissible unless a charging UAV cannot
pay its flight in every candidate; then the candidate with the fewest violations, then the least
unpaid energy, is taken.

Ties: the first candidate of the list above with the best score (numpy's argmax rule), so the
policy is deterministic; it draws no random numbers.

The candidates are compared on the slot alone (``account_slot`` does not move the devices on).
The search reads only what a scheduler observes of the state (positions, batteries, AP gains,
last beta), so it runs from the observed state a policy gets over the wire as well as from the
simulator's.

The answer depends on the state only (not on the round's tau nor the round index: every candidate
gets its own alpha*, tau*). Within one slot the alternation asks up to I_max times; the search
runs once per state and the later rounds get the cached answer (checked against the state's
contents, not its identity). From round 2 on the round's device schedule is computed against this
answer, i.e. it is the schedule the search evaluated, so the slot that runs is the one it scored.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import (DeviceDecision, ObservedState, SlotRecord, UavDecision,
                               account_slot, plan_slot)

from ..actions import MOVE_OFFSETS, NUM_MOVES
from ..device_side import make_device_scheduler
from .greedy import GreedyPolicy

# What the slot's accounting reads of the state: the fields a scheduler observes (/wpmec/state);
# the cache compares these.
_SLOT_FIELDS = ("device_xy", "device_energy", "ap_gain", "uav_xy", "uav_energy", "uav_beta")


class StateMemo:
    """One answer kept for one state: ``get`` returns it while the scenario, the slot and the
    contents of ``_SLOT_FIELDS`` are those it was ``put`` with (the state compared by value, not
    by identity: the simulator steps its state in place), else None. The scenario is the same
    object, or with ``config_key`` one whose key compares equal."""

    def __init__(self, config_key=None):
        self._key = config_key
        self._entry: tuple | None = None

    def clear(self) -> None:
        self._entry = None

    def put(self, state: ObservedState, cfg: WpmecConfig, answer) -> None:
        snapshot = {f: np.copy(getattr(state, f)) for f in _SLOT_FIELDS}
        self._entry = (cfg if self._key is None else self._key(cfg), state.slot, snapshot, answer)

    def get(self, state: ObservedState, cfg: WpmecConfig):
        if self._entry is None:
            return None
        c_cfg, c_slot, snapshot, answer = self._entry
        same = c_cfg is cfg if self._key is None else c_cfg == self._key(cfg)
        if not same or c_slot != state.slot:
            return None
        for f, v in snapshot.items():
            a = getattr(state, f)
            if a.shape != v.shape or not np.array_equal(a, v):
                return None
        return answer

def num_candidates(num_uavs: int) -> int:
    return 1 + NUM_MOVES * num_uavs + 2 ** num_uavs


def capped_step(uav_xy: np.ndarray, target_xy: np.ndarray, reach: float) -> np.ndarray:
    """Waypoints from ``uav_xy`` towards ``target_xy``, at most ``reach`` metres away."""
    delta = target_xy - uav_xy
    dist = np.sqrt((delta * delta).sum(-1))
    scale = np.minimum(1.0, reach / np.maximum(dist, 1e-12))
    return uav_xy + delta * scale[..., None]


def candidate_decisions(state: ObservedState, cfg: WpmecConfig) -> UavDecision:
    """Every candidate of every environment: beta (N, K, U) and waypoints (N, K, U, 2)."""
    n, u = state.uav_beta.shape
    xy = state.uav_xy
    k = num_candidates(u)
    beta = np.zeros((n, k, u), dtype=np.int8)
    wp = np.repeat(xy[:, None], k, axis=1)                 # everyone loiters unless moved below
    # 2. single servers: candidate 1 + u * 17 + j
    single = 1 + np.arange(u)[:, None] * NUM_MOVES + np.arange(NUM_MOVES)[None, :]   # (U, 17)
    for v in range(u):
        beta[:, single[v], v] = 1
        wp[:, single[v], v] = xy[:, v, None, :] + MOVE_OFFSETS[None, :, :]
    # 3. every beta vector with greedy's waypoints capped at v* T
    first = 1 + NUM_MOVES * u
    bits = (np.arange(2 ** u)[:, None] >> np.arange(u)[None, :]) & 1                  # (2^U, U)
    beta[:, first:] = bits[None]
    reach = cfg.uav.min_power_speed * cfg.world.slot_length
    greedy_wp = GreedyPolicy().act(state, None, cfg).waypoint                         # (N, U, 2)
    wp[:, first:] = capped_step(xy, greedy_wp, reach)[:, None]
    return UavDecision(beta=beta, waypoint=wp)


def _repeat_state(state: ObservedState, k: int) -> ObservedState:
    """Each environment's state k times, environment-major (row n * k + c)."""
    return ObservedState(slot=state.slot, **{f: np.repeat(getattr(state, f), k, axis=0)
                                             for f in _SLOT_FIELDS})


def evaluate_decisions(state: ObservedState, decisions: UavDecision, cfg: WpmecConfig,
                       device_scheduler) -> tuple[SlotRecord, DeviceDecision]:
    """Run the slot of each of K decisions per environment on copies of ``state``.

    ``decisions`` has beta (N, K, U) and waypoints (N, K, U, 2); the record and the device
    decision are batched over N * K rows (row n * K + c). ``state`` is not changed.
    """
    n, k, u = decisions.beta.shape
    rep = _repeat_state(state, k)
    flat = UavDecision(beta=decisions.beta.reshape(n * k, u),
                       waypoint=decisions.waypoint.reshape(n * k, u, 2))
    plan = plan_slot(rep, flat, cfg)
    devices = device_scheduler(rep, plan, cfg)
    record, _, _ = account_slot(rep, plan, devices, cfg)
    return record, devices


def evaluate_actions(state: ObservedState, actions: np.ndarray, cfg: WpmecConfig,
                     device_scheduler) -> tuple[SlotRecord, DeviceDecision]:
    """``evaluate_decisions`` of K rows of MURAL's action table per environment: ``actions``
    (K, U), the same rows for every environment, or (N, K, U); each UAV's waypoint is its move
    from where it is. The record is batched over N * K rows (row n * K + c)."""
    n, u = state.uav_beta.shape
    table = np.broadcast_to(actions, (n,) + np.shape(actions)[-2:])
    beta = np.ascontiguousarray((table // NUM_MOVES).astype(np.int8))
    waypoint = state.uav_xy[:, None] + MOVE_OFFSETS[table % NUM_MOVES]   # (N, K, U, 2)
    return evaluate_decisions(state, UavDecision(beta=beta, waypoint=waypoint), cfg,
                              device_scheduler)


def select_candidate(record: SlotRecord, n: int, k: int) -> np.ndarray:
    """(N,) index of the best admissible candidate (see the module docstring for the rule)."""
    eff = record.efficiency.reshape(n, k)
    violations = record.uav_violations.reshape(n, k)
    unpaid = record.uav_unpaid.reshape(n, k)
    admissible = (violations == 0) & (unpaid <= 0.0)
    best = np.argmax(np.where(admissible, eff, -np.inf), axis=1)
    none = ~admissible.any(axis=1)
    if none.any():
        for i in np.flatnonzero(none):   # fewest violations, then least unpaid, first on ties
            best[i] = np.lexsort((np.arange(k), unpaid[i], violations[i]))[0]
    return best


@dataclass
class LookaheadPolicy:
    """One-step search over ``candidate_decisions`` with the exact slot model (module docstring).

    ``device_side`` is the device side the candidates are scored with; it must be the one the
    slot is run with (MURAL's, model.md section 8) for the scored slot to be the slot that runs.
    """
    device_side: str = "mural"
    name: str = "lookahead"
    _cache: StateMemo = field(default_factory=StateMemo, init=False, repr=False)

    def __post_init__(self):
        self._scheduler = make_device_scheduler(self.device_side)

    def reset(self, num_envs: int, seed: int | None = None) -> None:
        self._cache.clear()

    def act(self, state: ObservedState, devices: DeviceDecision | None, cfg: WpmecConfig,
            round_index: int = 1) -> UavDecision:
        hit = self._cache.get(state, cfg)
        if hit is None:
            hit = self._search(state, cfg)
            self._cache.put(state, cfg, hit)
        return UavDecision(beta=hit.beta.copy(), waypoint=hit.waypoint.copy())

    def _search(self, state: ObservedState, cfg: WpmecConfig) -> UavDecision:
        cand = candidate_decisions(state, cfg)
        n, k, _ = cand.beta.shape
        record, _ = evaluate_decisions(state, cand, cfg, self._scheduler)
        best = select_candidate(record, n, k)
        rows = np.arange(n)
        return UavDecision(beta=cand.beta[rows, best].copy(),
                           waypoint=cand.waypoint[rows, best].copy())
