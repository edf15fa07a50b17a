"""The reference policies of model.md section 8 (baselines/lookahead.py, baselines/rotation.py)
and TEAM's reward (baselines/team.py): lookahead picks the best candidate of a slot, rotation
hands over at its threshold, TEAM's reward on a hand-computed slot."""
import subprocess
import sys
import types

import numpy as np
import pytest

from wpmec_scheduler.actions import MOVE_OFFSETS, NUM_MOVES
from wpmec_scheduler.alternation import decide_slot
from wpmec_scheduler.baselines.greedy import GreedyPolicy
from wpmec_scheduler.baselines.lookahead import (LookaheadPolicy, candidate_decisions,
                                                 num_candidates, select_candidate)
from wpmec_scheduler.baselines.rotation import RotationPolicy
from wpmec_scheduler.baselines.team import team_rewards, team_validation_reward
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_sim.config import WpmecConfig, make_config
from wpmec_sim.env import WpmecEnv
from wpmec_sim.metrics import slot_metrics
from wpmec_sim.physics import UavDecision, WorldState, ap_gain, apply_slot, plan_slot

MURAL = make_device_scheduler("mural")


def make_state(cfg, device_xy, device_energy, uav_xy, uav_energy, uav_beta, ap_xy):
    """A one-environment WorldState from plain lists (devices on streets, APs at 5 m)."""
    dxy = np.array([device_xy], dtype=float)
    ap = np.array([[[x, y, cfg.world.ap_height] for x, y in ap_xy]])
    return WorldState(slot=0, device_xy=dxy, device_heading=np.zeros(dxy.shape[:2], np.int8),
                      device_energy=np.array([device_energy], dtype=float),
                      ap_gain=ap_gain(dxy, ap, cfg), uav_xy=np.array([uav_xy], dtype=float),
                      uav_energy=np.array([uav_energy], dtype=float),
                      uav_beta=np.array([uav_beta], dtype=np.int8), ap_xyz=ap)


def brute_force(state, cfg):
    """Each candidate run alone (one environment, its own plan, schedule and accounting):
    every candidate's record and the index of the best admissible one (first on ties)."""
    cand = candidate_decisions(state, cfg)
    records = []
    for c in range(cand.beta.shape[1]):
        d = UavDecision(beta=cand.beta[:, c].copy(), waypoint=cand.waypoint[:, c].copy())
        plan = plan_slot(state, d, cfg)
        _, rec = apply_slot(state, plan, MURAL(state, plan, cfg), cfg,
                            [np.random.default_rng(0)])
        records.append(rec)
    eff = [r.efficiency[0] if r.uav_violations[0] == 0 and r.uav_unpaid[0] <= 0 else -np.inf
           for r in records]
    return cand, records, int(np.argmax(eff))


def chosen_index(cand, decision):
    same = [c for c in range(cand.beta.shape[1])
            if np.array_equal(cand.beta[0, c], decision.beta[0])
            and np.allclose(cand.waypoint[0, c], decision.waypoint[0], rtol=0, atol=1e-9)]
    assert same, "the decision is not a candidate"
    return same


# ------------------------------------------------------------------------------------------
# lookahead
# ------------------------------------------------------------------------------------------

CFG2 = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
CLUSTER = [(300.0, 295.0 + 2 * i) for i in range(6)]   # on the street x = 300, centred at y = 300


def cluster_state(uav0_energy=400.0):
    """Six full devices around (300, 300); UAV 0 right above them, UAV 1 in a far corner."""
    return make_state(CFG2, CLUSTER, [0.5] * 6, [(300.0, 300.0), (950.0, 950.0)],
                      [uav0_energy, 400.0], [0, 0], [(320.0, 300.0), (700.0, 100.0)])


def test_candidate_list_is_model_md_section_8():
    state = cluster_state()
    cand = candidate_decisions(state, CFG2)
    u = 2
    assert cand.beta.shape == (1, num_candidates(u), u) == (1, 1 + 17 * u + 2 ** u, u)
    xy = state.uav_xy[0]
    assert not cand.beta[0, 0].any() and np.array_equal(cand.waypoint[0, 0], xy)
    for v in range(u):
        for j in range(NUM_MOVES):
            c = 1 + v * NUM_MOVES + j
            assert list(cand.beta[0, c]) == [int(w == v) for w in range(u)]
            expect = xy.copy()
            expect[v] += MOVE_OFFSETS[j]
            assert np.allclose(cand.waypoint[0, c], expect)
    greedy = GreedyPolicy().act(state, None, CFG2).waypoint[0]
    reach = CFG2.uav.min_power_speed * CFG2.world.slot_length
    for b in range(2 ** u):
        c = 1 + NUM_MOVES * u + b
        assert list(cand.beta[0, c]) == [(b >> w) & 1 for w in range(u)]
        step = cand.waypoint[0, c] - xy
        assert (np.linalg.norm(step, axis=1) <= reach + 1e-9).all()
        for w in range(u):   # along the line to greedy's waypoint, capped at v* T
            full = greedy[w] - xy[w]
            dist = np.linalg.norm(full)
            assert np.allclose(step[w], full * min(1.0, reach / dist) if dist else 0.0)


def test_lookahead_serves_with_the_uav_above_the_devices():
    state = cluster_state()
    policy = LookaheadPolicy()
    policy.reset(1, 0)
    d = policy.act(state, None, CFG2, 1)
    # UAV 0 serves from where it is, UAV 1 (nearest to nothing) charges
    assert list(d.beta[0]) == [1, 0]
    assert np.allclose(d.waypoint[0, 0], (300.0, 300.0), atol=1e-9)
    cand, records, best = brute_force(state, CFG2)
    assert best == 1   # candidate 1: UAV 0 alone serves, move 0 (first of its ties)
    assert best in chosen_index(cand, d)
    eff = np.array([r.efficiency[0] for r in records])
    assert eff[1] == eff.max()
    assert eff[1] > eff[0] * 1.2                   # serving beats nobody serving, clearly
    both = 1 + NUM_MOVES * 2 + 3                   # both serve (greedy waypoints)
    assert eff[1] > eff[both]                      # a second server only adds CPU energy


def test_lookahead_choice_equals_brute_force_on_a_random_state():
    cfg = WpmecConfig().replace(world__num_devices=20, world__num_uavs=3)
    env = WpmecEnv(cfg, 2, device_scheduler=MURAL)
    env.reset(seed=1000)
    greedy = GreedyPolicy()
    for _ in range(5):
        env.step(decide_slot(env.state, greedy, MURAL, cfg).uav)
    policy = LookaheadPolicy()
    policy.reset(2, 1000)
    batched = policy.act(env.state, None, cfg, 1)
    for i in range(2):   # each environment of the batch against its own brute force
        one = env.state.select(i)
        cand, records, best = brute_force(one, cfg)
        d = UavDecision(beta=batched.beta[i:i + 1], waypoint=batched.waypoint[i:i + 1])
        chosen = chosen_index(cand, d)
        assert best == chosen[0]
        # the slot that then runs (alternation + MURAL's device side) is the one scored
        decision = decide_slot(one, LookaheadPolicy(), MURAL, cfg)
        plan = plan_slot(one, decision.uav, cfg)
        _, rec = apply_slot(one, plan, decision.devices, cfg, [np.random.default_rng(0)])
        assert rec.efficiency[0] == pytest.approx(records[best].efficiency[0], rel=1e-12)


def test_lookahead_never_picks_a_candidate_that_violates():
    # UAV 0 above the devices cannot pay a serving slot (about 6.6 J): serving with it would be
    # forced to charge and count a violation, so it must not be chosen.
    state = cluster_state(uav0_energy=3.0)
    d = LookaheadPolicy().act(state, None, CFG2, 1)
    assert d.beta[0, 0] == 0
    _, rec = apply_slot(state, plan_slot(state, d, CFG2), MURAL(state, plan_slot(state, d, CFG2),
                        CFG2), CFG2, [np.random.default_rng(0)])
    assert rec.uav_violations[0] == 0


def test_lookahead_needs_only_the_observed_state():
    # what a policy gets over the wire: no device headings, no AP positions
    cfg = WpmecConfig()
    env = WpmecEnv(cfg, 2, device_scheduler=MURAL)
    env.reset(seed=1003)
    full = LookaheadPolicy().act(env.state, None, cfg)
    observed = types.SimpleNamespace(**{f: getattr(env.state, f) for f in (
        "slot", "device_xy", "device_energy", "ap_gain", "uav_xy", "uav_energy", "uav_beta")})
    seen = LookaheadPolicy().act(observed, None, cfg)
    assert np.array_equal(full.beta, seen.beta) and np.array_equal(full.waypoint, seen.waypoint)


def test_select_candidate_rules_out_violations_and_breaks_ties_first():
    rec = types.SimpleNamespace(efficiency=np.array([1.0, 5.0, 3.0, 3.0, 2.0, 2.0]),
                                uav_violations=np.array([0, 1, 0, 1, 1, 2]),
                                uav_unpaid=np.array([0.0, 0.0, 0.0, 0.5, 0.2, 0.0]))
    # env 0: candidates 0-2, 1 violates (out) though it is the most efficient;
    # env 1: candidates 3-5, none admissible: the fewest violations, then the least unpaid
    assert list(select_candidate(rec, 2, 3)) == [2, 1]
    rec.efficiency[2] = 1.0                               # env 0 ties 0 and 2: the first
    assert select_candidate(rec, 2, 3)[0] == 0


def test_lookahead_answer_is_cached_per_state_not_per_object():
    state = cluster_state()
    policy = LookaheadPolicy()
    first = policy.act(state, None, CFG2, 1)
    again = policy.act(state, None, CFG2, 2)
    assert np.array_equal(first.beta, again.beta)
    state.uav_energy[0, 0] = 3.0                  # same object, new contents: search again
    assert policy.act(state, None, CFG2, 3).beta[0, 0] == 0


# ------------------------------------------------------------------------------------------
# rotation
# ------------------------------------------------------------------------------------------

CFG3 = make_config({"world": {"num_devices": 4, "num_uavs": 3, "num_aps": 2}})


def rotation_state(energies, beta):
    return make_state(CFG3, [(100.0, 150.0), (200.0, 250.0), (300.0, 350.0), (400.0, 450.0)],
                      [0.3] * 4, [(250.0, 300.0), (800.0, 800.0), (500.0, 100.0)],
                      energies, beta, [(0.0, 0.0), (1000.0, 1000.0)])


def test_rotation_hands_over_at_the_threshold():
    policy = RotationPolicy()
    assert policy.handover_below == 40.0
    # the server at 41 J keeps serving though others have more energy
    d = policy.act(rotation_state([41.0, 300.0, 200.0], [1, 0, 0]), None, CFG3)
    assert list(d.beta[0]) == [1, 0, 0]
    # at 39 J it hands over to the UAV with the most energy
    d = policy.act(rotation_state([39.0, 300.0, 200.0], [1, 0, 0]), None, CFG3)
    assert list(d.beta[0]) == [0, 1, 0]
    # nobody served last slot: the fullest starts; nobody has 40 J: nobody serves
    d = policy.act(rotation_state([100.0, 50.0, 200.0], [0, 0, 0]), None, CFG3)
    assert list(d.beta[0]) == [0, 0, 1]
    d = policy.act(rotation_state([39.0, 20.0, 10.0], [1, 0, 0]), None, CFG3)
    assert list(d.beta[0]) == [0, 0, 0]
    # several served (the initial state): the fullest of them keeps serving
    d = policy.act(rotation_state([100.0, 300.0, 200.0], [1, 0, 1]), None, CFG3)
    assert list(d.beta[0]) == [0, 0, 1]


def test_rotation_hands_over_after_the_slot_that_takes_it_below():
    # 41 J serves this slot; the physics then leaves it at 41 - T (P_f(v*) + k f^3) < 40 J
    cfg, policy = CFG3, RotationPolicy()
    state = rotation_state([41.0, 300.0, 200.0], [1, 0, 0])
    d = policy.act(state, None, cfg)
    plan = plan_slot(state, d, cfg)
    nxt, rec = apply_slot(state, plan, MURAL(state, plan, cfg), cfg, [np.random.default_rng(0)])
    assert rec.uav_violations[0] == 0 and list(rec.beta[0]) == [1, 0, 0]
    assert nxt.uav_energy[0, 0] < 40.0
    assert list(policy.act(nxt, None, cfg).beta[0]) == [0, 1, 0]


def test_rotation_steps_at_most_v_star_t_towards_the_device_centroid():
    state = rotation_state([41.0, 300.0, 200.0], [1, 0, 0])
    d = RotationPolicy().act(state, None, CFG3)
    centroid = state.device_xy[0].mean(axis=0)      # (250, 300): UAV 0 is already there
    reach = CFG3.uav.min_power_speed * CFG3.world.slot_length
    step = d.waypoint[0] - state.uav_xy[0]
    assert np.allclose(d.waypoint[0, 0], centroid)
    for u in (1, 2):
        to_c = centroid - state.uav_xy[0, u]
        assert np.linalg.norm(step[u]) == pytest.approx(reach)
        assert np.allclose(step[u], to_c / np.linalg.norm(to_c) * reach)


def test_rotation_and_lookahead_are_batched_and_deterministic():
    cfg = WpmecConfig()
    env = WpmecEnv(cfg, 3, device_scheduler=MURAL)
    env.reset(seed=1000)
    for policy in (RotationPolicy(), LookaheadPolicy()):
        batched = policy.act(env.state, None, cfg)
        for i in range(3):
            one = policy.act(env.state.select(i), None, cfg)
            assert np.array_equal(one.beta[0], batched.beta[i])
            assert np.allclose(one.waypoint[0], batched.waypoint[i], rtol=0, atol=1e-9)


def test_rotation_refuses_a_bad_threshold():
    with pytest.raises(ValueError, match="handover_below"):
        RotationPolicy(handover_below=-1.0)


# ------------------------------------------------------------------------------------------
# TEAM's reward
# ------------------------------------------------------------------------------------------

def test_team_reward_on_a_hand_computed_slot():
    cfg = make_config({"world": {"num_devices": 2, "num_uavs": 3, "num_aps": 1}})
    env = WpmecEnv(cfg, 1, device_scheduler=MURAL)
    env.reset(seed=0)
    # UAV 0 serves and flies 40 m east, UAV 1 charges and loiters, UAV 2 is asked to serve
    # with 1 J (forced to charge: a violation) and flies 50 m north.
    env.state = make_state(cfg, [(300.0, 310.0), (300.0, 290.0)], [0.5, 0.5],
                           [(260.0, 300.0), (600.0, 600.0), (500.0, 400.0)],
                           [400.0, 400.0, 1.0], [1, 0, 0], [(320.0, 300.0)])
    decision = UavDecision(beta=np.array([[1, 0, 1]], np.int8),
                           waypoint=np.array([[[300.0, 300.0], [600.0, 600.0], [500.0, 450.0]]]))
    _, env_rewards, *_ = env.step(decision)
    z1, z2, T = cfg.uav.zeta1, cfg.uav.zeta2, cfg.world.slot_length
    v_star = (z2 / (3 * z1)) ** 0.25

    def flight(v):   # (7): P_f(v) = zeta1 v^3 + zeta2 / v
        return z1 * v ** 3 + z2 / v
    e_ref = T * flight(v_star)
    expect = np.array([-T * flight(40.0) / e_ref,             # serving costs nothing here
                       -1.0,                                   # a loiter: one unit
                       -T * flight(50.0) / e_ref - cfg.reward.violation_penalty])
    assert list(env.last_record.uav_violation[0]) == [False, False, True]
    got = np.asarray(team_rewards(env, env_rewards, cfg))
    assert got.shape == (1, 3)
    assert np.allclose(got[0], expect, rtol=1e-12)
    assert e_ref == pytest.approx(5.0, rel=1e-3)              # model.md: 5 W at v*
    # the validation reward, from the slot's metrics only, is the mean over the UAVs
    slot = slot_metrics(env.last_record, T)
    assert team_validation_reward(slot, cfg) == pytest.approx(expect.mean(), rel=1e-12)


def test_team_reward_does_not_charge_for_serving():
    cfg = make_config({"world": {"num_devices": 2, "num_uavs": 1, "num_aps": 1}})
    rewards = []
    for beta in (0, 1):
        env = WpmecEnv(cfg, 1, device_scheduler=MURAL)
        env.reset(seed=0)
        env.state = make_state(cfg, [(300.0, 310.0), (300.0, 290.0)], [0.5, 0.5],
                               [(300.0, 300.0)], [400.0], [0], [(320.0, 300.0)])
        _, r, *_ = env.step(UavDecision(beta=np.array([[beta]], np.int8),
                                        waypoint=np.array([[[300.0, 300.0]]])))
        assert env.last_record.beta[0, 0] == beta
        rewards.append((team_rewards(env, r, cfg)[0, 0],
                        team_validation_reward(slot_metrics(env.last_record, 1.0), cfg)))
    assert rewards[0] == pytest.approx(rewards[1], rel=1e-12)
    assert rewards[0][0] == pytest.approx(-1.0, rel=1e-12)


def test_reference_policies_import_without_rclpy():
    code = ("import sys, wpmec_scheduler.baselines.lookahead, wpmec_scheduler.baselines.rotation, "
            "wpmec_scheduler.baselines.team; print('rclpy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
