"""Guided exploration (``DistralConfig.guide``, not in the paper): some training environments act
on a one-step search inside the 34-action table instead of the sampled task policies.

Why: with four or more independent learners, finding "exactly one UAV serves, the best placed
one, and it moves to where the devices are" by sampling is rare, and the states such a team
leads to (idle UAVs parked, batteries staggered) are rarer still, so the Q networks see them
late or never. Soft Q-learning (30) is off-policy: the target bootstraps on V_u of s', whatever
chose a, so transitions from a better behaviour policy are valid training data (pi0 is fitted
to the task policies on the replayed states, the guided ones among them).

The guide scores, with the exact slot model on copies of the state
(``lookahead.evaluate_decisions``: flight, MURAL's alpha* / tau*, accounting), the candidates
that the action table can express: nobody serves (every UAV charges and stays, action 0) and
UAV u alone serves with move j (action 17 + j; the others charge and stay), and returns the
best admissible one as action indices (``lookahead.select_candidate``'s rule: no violation, no
unpaid flight; ties to the first). It draws no random numbers. Evaluation never uses it: the
model that is kept acts on its own networks.
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.physics import ObservedState

from ..actions import NUM_MOVES
from ..baselines.lookahead import evaluate_actions, select_candidate
from .config import DistralConfig


def table_candidates(num_uavs: int) -> np.ndarray:
    """(K, U) action indices of the candidates, K = 1 + 17 U: nobody serves, then UAV u
    serving with move j (u-major, j-minor)."""
    k = 1 + NUM_MOVES * num_uavs
    actions = np.zeros((k, num_uavs), dtype=np.int64)
    for u in range(num_uavs):
        actions[1 + u * NUM_MOVES + np.arange(NUM_MOVES), u] = NUM_MOVES + np.arange(NUM_MOVES)
    return actions


def guide_actions(state: ObservedState, cfg: WpmecConfig, device_scheduler) -> np.ndarray:
    """(N, U) action indices of the best table candidate of every environment of ``state``."""
    n, u = state.uav_beta.shape
    table = table_candidates(u)                                        # (K, U)
    record, _ = evaluate_actions(state, table, cfg, device_scheduler)
    best = select_candidate(record, n, table.shape[0])
    return table[best]


def guided_envs(hp: DistralConfig, num_envs: int) -> np.ndarray:
    """The indices of the environments the guide drives: the first round(guide_fraction x
    num_envs) of them, none without a guide."""
    return np.arange(int(round(hp.guide_fraction * num_envs)) if hp.guide != "none" else 0)
