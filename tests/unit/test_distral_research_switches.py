"""The switches beyond the paper (DistralConfig.reward, others_beta, update_every,
train_max_rounds, validate_batched, next_observation): what each computes, and that a tiny run
trains with them."""
import csv
import dataclasses

import numpy as np
import pytest
import torch
from test_training_reproducible import CFG, TINY

from wpmec_scheduler.actions import NUM_MOVES, decode_actions
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.credit import counterfactual_efficiency, difference_rewards
from wpmec_scheduler.distral.learned import make_agent
from wpmec_scheduler.distral.observation import OTHER_FEATURES, OWN_FEATURES, GLOBAL_FEATURES, encode
from wpmec_scheduler.distral.policy import MuralPolicy
from wpmec_scheduler.learning.train import train
from wpmec_sim.config import ConfigError, WpmecConfig, make_config, validate
from wpmec_sim.env import WpmecEnv
from wpmec_sim.physics import UavDecision, apply_slot, plan_slot


def _slot(cfg, actions, seed=3, n=2):
    sched = make_device_scheduler("mural")
    env = WpmecEnv(cfg, n, device_scheduler=sched)
    env.reset(seed=seed)
    state = env.state
    decision = decode_actions(np.asarray(actions), state)
    env.step(decision)
    return state, decision, env.last_record, sched


def test_difference_reward_is_the_slot_minus_the_slot_with_u_charging_and_loitering():
    cfg = WpmecConfig()
    serve_move, charge_stay = NUM_MOVES + 1, 0
    state, decision, record, sched = _slot(cfg, [[serve_move, charge_stay, charge_stay,
                                                  serve_move]] * 2)
    d = difference_rewards(state, decision, record, sched, cfg)
    # UAV 1 charged and loitered: its counterfactual is the real slot
    assert np.allclose(d[:, 1], -cfg.reward.violation_penalty * record.uav_violation[:, 1])
    # UAV 0 served: recompute its counterfactual by hand with the slot model
    beta = record.beta.copy()
    beta[:, 0] = 0
    wp = decision.waypoint.copy()
    wp[:, 0] = state.uav_xy[:, 0]
    plan = plan_slot(state, UavDecision(beta=beta, waypoint=wp), cfg)
    _, rec = apply_slot(state, plan, sched(state, plan, cfg), cfg,
                        [np.random.default_rng(9)] * 2)
    expect = (record.efficiency - rec.efficiency) / cfg.reward.efficiency_scale
    assert np.allclose(d[:, 0] + cfg.reward.violation_penalty * record.uav_violation[:, 0],
                       expect)
    # the real state was not touched (the counterfactuals run on it)
    assert np.array_equal(counterfactual_efficiency(state, decision, record, sched, cfg),
                          counterfactual_efficiency(state, decision, record, sched, cfg))


def test_others_beta_shown_and_undecided_flag():
    cfg = WpmecConfig()
    hp = DistralConfig()
    state, _, _, sched = _slot(cfg, [[0, 0, 0, 0]] * 2)
    from wpmec_sim.env import loiter_decision
    devices = sched(state, plan_slot(state, loiter_decision(state), cfg), cfg)
    shown = np.array([[1, 0, 1, 0]] * 2)
    obs = encode(state, devices, cfg, hp, others_beta=shown, undecided=np.array([0, 0, 1, 1], bool))
    base = OWN_FEATURES + GLOBAL_FEATURES
    others = obs[:, :, base: base + OTHER_FEATURES * (hp.max_uavs - 1)].reshape(2, 4, -1,
                                                                               OTHER_FEATURES)
    # each UAV sees 3 others: their shown betas and flags are those of the UAVs other than itself
    for u in range(4):
        rest = [j for j in range(4) if j != u]
        assert sorted(others[0, u, :3, 3].tolist()) == sorted(shown[0, rest].tolist())
        assert sorted(others[0, u, :3, 4].tolist()) == sorted([0.5 if j >= 2 else 1.0
                                                               for j in rest])
    assert np.array_equal(encode(state, devices, cfg, hp), encode(state, devices, cfg, hp,
                                                                  others_beta=state.uav_beta))


def test_sequential_policy_shows_earlier_uavs_choices():
    cfg = WpmecConfig()
    hp = DistralConfig(others_beta="sequential")
    torch.manual_seed(0)
    policy = MuralPolicy(make_agent(4, hp), hp, mode="greedy")
    state, _, _, sched = _slot(cfg, [[0, 0, 0, 0]] * 2)
    from wpmec_sim.env import loiter_decision
    devices = sched(state, plan_slot(state, loiter_decision(state), cfg), cfg)
    decision = policy.act(state, devices, cfg, 1)
    beta = decision.beta.astype(float)
    # UAV 3's observation: UAVs 0-2 decided (flag 1) with their chosen betas
    obs3 = encode(state, devices, cfg, hp, others_beta=np.concatenate(
        [beta[:, :3], state.uav_beta[:, 3:]], axis=1), undecided=np.arange(4) >= 3)
    assert np.array_equal(policy.last_obs[:, 3], obs3[:, 3])


def test_tiny_run_with_every_switch():
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    hp = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                       batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5,
                       reward="difference", others_beta="sequential", update_every=2,
                       train_max_rounds=1, validate_every=1, validate_seeds=2,
                       validate_batched=True)
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        card = train(cfg, hp, d, progress=False, evaluate_after=False, log=lambda m: None)
    # 20 batched slots of 2 transitions; the buffer holds 8 from slot 4 on; every 2nd slot:
    # slots 4, 6, ..., 20 (17 steps with update_every = 1)
    assert card["training"]["grad_steps"] == 9
    assert dataclasses.asdict(hp)["reward"] == "difference"


def test_acted_next_observation_is_the_next_slots_acted_observation():
    from wpmec_scheduler.distral.replay import ReplayBuffer, TransitionStore
    obs = [np.full((2, 3, 4), t, np.float32) for t in range(3)]     # slot t's acted observation
    act, rew = np.zeros((2, 3), np.int64), np.zeros((2, 3), np.float32)
    first_round = {t: np.full((2, 3, 4), 10 + t, np.float32) for t in range(3)}
    for how, expect in (("first_round", [10, 11, 12]), ("acted", [1, 2, 12])):
        buf = ReplayBuffer(10, 3, 4)
        store = TransitionStore(buf, how)
        for t in range(3):
            store.acted_on(obs[t])
            store.add(obs[t], act, rew, lambda t=t: first_round[t])
        store.end_episode(lambda: first_round[2])
        assert buf.size == 6
        # each slot's s is its own acted observation; s' the next slot's (acted) or round 1's
        assert [buf.obs[2 * t, 0, 0] for t in range(3)] == [0, 1, 2]
        assert [buf.next_obs[2 * t, 0, 0] for t in range(3)] == expect, how


def test_tiny_run_with_acted_next_observation():
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    hp = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                       batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5,
                       others_beta="sequential", next_observation="acted", validate_every=0)
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        card = train(cfg, hp, d, progress=False, evaluate_after=False, log=lambda m: None)
    # slot t's transition enters the buffer once slot t + 1 is decided: 8 transitions after
    # slot 5, so updates in slots 5-10 and 11-20 of the 20 batched slots
    assert card["training"]["grad_steps"] == 16


@pytest.mark.parametrize("coverage", [False, True])
def test_show_others_writes_what_encode_writes(coverage):
    from wpmec_scheduler.distral.observation import encode_with_order, show_others
    cfg = make_config({"world": {"num_uavs": 5}})
    hp = DistralConfig(coverage_features=coverage)
    state, _, _, sched = _slot(cfg, [[0, 18, 0, 1, 20]] * 3, n=3)
    from wpmec_sim.env import loiter_decision
    devices = sched(state, plan_slot(state, loiter_decision(state), cfg), cfg)
    rng = np.random.default_rng(4)
    obs, enc = encode_with_order(state, devices, cfg, hp)
    for k in range(6):
        shown = rng.integers(0, 2, (3, 5)).astype(np.float64)
        undecided = np.arange(5) >= k
        show_others(obs, enc, shown, undecided)
        assert np.array_equal(obs, encode(state, devices, cfg, hp, others_beta=shown,
                                          undecided=undecided))
    # one environment's UAV 2 decides to serve: only that environment's known servers change
    undecided = np.broadcast_to(np.arange(5) >= 3, (3, 5)).copy()
    undecided[1, 2] = True
    shown[:] = 0
    shown[:, 2] = 1
    show_others(obs, enc, shown, undecided)
    undecided[1, 2] = False
    show_others(obs, enc, shown, undecided)
    assert np.array_equal(obs, encode(state, devices, cfg, hp, others_beta=shown,
                                      undecided=undecided))


def test_linear_lr_schedule_runs_from_lr_to_lr_final_and_constant_stays():
    from wpmec_scheduler.learning.train import scheduled_lr
    hp = DistralConfig(lr=1e-3, learning_starts=2000, num_envs=8, lr_schedule="linear",
                       lr_final=0.1)
    total = 8000                                   # 640 episodes x 100 slots / 8 environments
    start = 2000 // 8                              # the first update's batched slot
    assert scheduled_lr(hp, start, total) == 1e-3
    assert np.isclose(scheduled_lr(hp, (start + total) // 2, total), 1e-3 * 0.55)
    assert np.isclose(scheduled_lr(hp, total, total), 1e-4)
    rates = [scheduled_lr(hp, t, total) for t in range(start, total + 1, 97)]
    assert all(a >= b for a, b in zip(rates, rates[1:]))
    flat = dataclasses.replace(hp, lr_schedule="constant")
    assert {scheduled_lr(flat, t, total) for t in (1, start, total)} == {1e-3}


def test_tiny_run_sets_the_scheduled_rate_on_every_optimizer():
    import tempfile
    from wpmec_scheduler.learning import train as train_mod
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    hp = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                       batch_size=8, buffer_size=200, eval_seeds=1, validate_every=0,
                       lr_schedule="linear", lr_final=0.0)
    seen = []
    real = train_mod.set_learning_rate

    def spy(learner, lr):
        real(learner, lr)
        seen.append([g["lr"] for o in learner.optimizers() for g in o.param_groups])
    train_mod.set_learning_rate = spy
    try:
        with tempfile.TemporaryDirectory() as d:
            train_mod.train(cfg, hp, d, progress=False, evaluate_after=False, log=lambda m: None)
    finally:
        train_mod.set_learning_rate = real
    assert len(seen) == 17 and all(len(set(r)) == 1 and len(r) == 2 for r in seen)
    assert seen[0][0] == hp.lr and seen[-1][0] == 0.0


def test_service_order_lets_the_best_placed_uav_decide_first():
    from wpmec_scheduler.distral.observation import service_quality
    from wpmec_scheduler.distral.policy import decision_turns
    cfg = WpmecConfig()
    hp = DistralConfig(others_beta="sequential", decision_order="service")
    state, _, _, sched = _slot(cfg, [[0, 0, 0, 0]] * 2)
    q = service_quality(state.device_xy, state.uav_xy, cfg)
    turns = decision_turns(state, cfg, hp)
    for n in range(2):
        assert list(turns[n]) == sorted(range(4), key=lambda j: -q[n, j])
    assert not np.array_equal(turns[0], np.arange(4)) or not np.array_equal(turns[1], np.arange(4))
    _assert_each_uav_saw_the_choices_before_it(state, sched, cfg, hp, turns)
    # the order is a switch of the sequential decisions only
    with pytest.raises(ConfigError, match="decision_order"):
        validate(DistralConfig(decision_order="service"))


def test_battery_order_lets_the_fullest_uav_decide_first():
    from wpmec_scheduler.distral.policy import decision_turns
    cfg = WpmecConfig()
    hp = DistralConfig(others_beta="sequential", decision_order="battery")
    state, _, _, sched = _slot(cfg, [[0, 0, 0, 0]] * 2)
    state.uav_energy[0] = [10.0, 80.0, 80.0, 300.0]   # a tie (1, 2) goes by index
    state.uav_energy[1] = [300.0, 20.0, 200.0, 100.0]
    turns = decision_turns(state, cfg, hp)
    assert turns.tolist() == [[3, 1, 2, 0], [0, 2, 3, 1]]
    _assert_each_uav_saw_the_choices_before_it(state, sched, cfg, hp, turns)


def _assert_each_uav_saw_the_choices_before_it(state, sched, cfg, hp, turns):
    """A greedy MuralPolicy acting on ``state``: the observation of the UAV deciding k-th in
    ``turns`` shows the betas chosen by the k before it and last slot's of the others."""
    from wpmec_sim.env import loiter_decision
    torch.manual_seed(0)
    policy = MuralPolicy(make_agent(4, hp), hp, mode="greedy")
    devices = sched(state, plan_slot(state, loiter_decision(state), cfg), cfg)
    beta = policy.act(state, devices, cfg, 1).beta.astype(float)
    for n in range(len(turns)):
        for k, who in enumerate(turns[n]):
            before = set(turns[n][:k].tolist())
            shown = np.array([beta[n, j] if j in before else state.uav_beta[n, j]
                              for j in range(4)])[None]
            undecided = np.array([j not in before for j in range(4)])
            obs = encode(_row(state, n), _row(devices, n), cfg, hp, others_beta=shown,
                         undecided=undecided)
            assert np.array_equal(policy.last_obs[n, who], obs[0, who])


def _row(batch, n):
    """Environment n of a batched state or device decision, as a batch of one."""
    return dataclasses.replace(batch, **{f.name: getattr(batch, f.name)[n:n + 1]
                                         for f in dataclasses.fields(batch)
                                         if isinstance(getattr(batch, f.name), np.ndarray)})


def test_n_step_transitions_by_hand():
    """n = 3, gamma = 0.5, one episode of 4 slots in 2 environments: slot t stores
    r_t + r_(t+1)/2 + r_(t+2)/4 with s' = s_(t+3) and discount 1/8; the last two slots, stored at
    the episode's end, sum what is left and bootstrap on the final state."""
    from wpmec_scheduler.distral.replay import ReplayBuffer, TransitionStore
    n_env, u, d, g = 2, 3, 4, 0.5
    obs = [np.full((n_env, u, d), t, np.float32) for t in range(4)]
    rew = [np.full((n_env, u), 2.0 ** t, np.float32) * [[1], [-1]] for t in range(4)]
    after = {t: np.full((n_env, u, d), 10 + t, np.float32) for t in range(4)}  # s_(t+1)
    act = np.zeros((n_env, u), np.int64)
    buf = ReplayBuffer(20, u, d, discounted=True)
    store = TransitionStore(buf, "first_round", n_step=3, gamma=g)
    for t in range(4):
        store.add(obs[t], act, rew[t], lambda t=t: after[t])
        assert buf.size == (2 if t >= 2 else 0) * (t - 1 if t >= 2 else 1)
    store.end_episode(lambda: after[3])
    assert buf.size == 8
    # rows in pairs (the two environments), oldest slot first
    assert [buf.obs[2 * k, 0, 0] for k in range(4)] == [0, 1, 2, 3]
    assert [buf.next_obs[2 * k, 0, 0] for k in range(4)] == [12, 13, 13, 13]
    np.testing.assert_allclose([buf.rew[2 * k, 0] for k in range(4)],
                               [1 + 2 * g + 4 * g ** 2, 2 + 4 * g + 8 * g ** 2, 4 + 8 * g, 8])
    np.testing.assert_allclose(buf.rew[1::2, 0], -buf.rew[0::2, 0])
    np.testing.assert_allclose([buf.disc[2 * k] for k in range(4)], [g ** 3, g ** 3, g ** 2, g])
    assert len(buf.sample(np.random.default_rng(0), 5)) == 5


def test_n_step_loss_uses_each_transitions_discount():
    from wpmec_scheduler.baselines.team import make_agent as team_agent, make_learner
    from wpmec_scheduler.distral.agent import DistralLearner, soft_value
    hp = DistralConfig(hidden=8, layers=1, gamma=0.9)
    torch.manual_seed(0)
    agent = make_agent(2, hp)
    learner = DistralLearner(agent, hp)
    from wpmec_scheduler.distral.observation import observation_size
    b, size = 5, observation_size(hp)
    obs, nxt = torch.randn(b, 2, size), torch.randn(b, 2, size)
    act, rew = torch.randint(0, 34, (b, 2)), torch.randn(b, 2)
    disc = torch.tensor([0.9, 0.81, 0.729, 0.9, 0.5])
    with torch.no_grad():
        nx = nxt.transpose(0, 1)
        v = soft_value(learner.target.q(nx), learner.target.pi0(nx), hp.lam, hp.mu)   # (U, B)
        q = agent.q(obs.transpose(0, 1)).gather(-1, act.t().unsqueeze(-1)).squeeze(-1)
        want = ((q - (rew.t() + disc * v)) ** 2).mean(dim=1).sum()
        assert torch.allclose(learner.q_loss(obs, act, rew, nxt, disc), want)
        # every discount gamma: the one-step loss
        assert torch.allclose(learner.q_loss(obs, act, rew, nxt, torch.full((b,), 0.9)),
                              learner.q_loss(obs, act, rew, nxt))
        dqn = make_learner(team_agent(2, hp), hp)
        assert torch.allclose(dqn.q_loss(obs, act, rew, nxt, torch.full((b,), 0.9)),
                              dqn.q_loss(obs, act, rew, nxt))
        assert not torch.allclose(dqn.q_loss(obs, act, rew, nxt, disc),
                                  dqn.q_loss(obs, act, rew, nxt))


def test_n_step_needs_first_round_next_observation_and_a_tiny_run_trains():
    with pytest.raises(ConfigError, match="n_step = 3: needs next_observation = 'first_round'"):
        validate(DistralConfig(n_step=3, next_observation="acted"))
    with pytest.raises(ConfigError, match="n_step"):
        validate(DistralConfig(n_step=0))
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    hp = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                       batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5, n_step=3,
                       validate_every=0)
    import tempfile
    for algorithm in ("mural", "team"):
        with tempfile.TemporaryDirectory() as d:
            card = train(cfg, hp, d, progress=False, evaluate_after=False, log=lambda m: None,
                         algorithm=algorithm)
        # slot t (of 10 an episode) enters at slot t + 2 and the episode's last two at its end:
        # 8 transitions once 6 slots of the first episode ran (2 each from slot 3 on: slots 3-6),
        # so updates in slots 6-10 and 11-20 of the 20 batched slots
        assert card["training"]["grad_steps"] == 15, algorithm
        assert card["hyperparameters"]["n_step"] == 3


def test_scenario_mixture_is_checked_and_a_tiny_run_draws_from_it(monkeypatch):
    import wpmec_scheduler.learning.train as train_mod
    from wpmec_scheduler.distral.config import scenario_list
    assert scenario_list("") == () and scenario_list("20, 40,60") == (20, 40, 60)
    with pytest.raises(ConfigError, match="train_devices = '20,x': expected comma-separated"):
        validate(DistralConfig(train_devices="20,x"))
    with pytest.raises(ConfigError, match="train_aps = '0,4': every value must be at least 1"):
        validate(DistralConfig(train_aps="0,4"))
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    with pytest.raises(ConfigError, match="num_aps"):   # out of the scenario's own range
        train_mod.training_mixture(cfg, DistralConfig(train_aps="2,100000"))
    hp = DistralConfig(hidden=16, layers=1, episodes=8, num_envs=2, slots=5, learning_starts=8,
                       batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5,
                       reward="difference", validate_every=0, train_devices="6,9",
                       train_aps="2,3")
    assert [(c.world.num_devices, c.world.num_aps)
            for c in train_mod.training_mixture(cfg, hp)] == [(6, 2), (6, 3), (9, 2), (9, 3)]
    made = []
    real_env = train_mod.WpmecEnv

    def spy(config, n, **kw):
        made.append((config.world.num_devices, config.world.num_aps))
        return real_env(config, n, **kw)
    monkeypatch.setattr(train_mod, "WpmecEnv", spy)
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        card = train(cfg, hp, d, progress=False, evaluate_after=False, log=lambda m: None)
    # one environment batch per iteration (4) after the scenario's own, each from the mixture
    assert len(made) == 5 and made[0] == (6, 2)
    assert set(made[1:]) <= {(6, 2), (6, 3), (9, 2), (9, 3)} and len(set(made[1:])) > 1
    assert card["config"]["world"]["num_devices"] == 6   # the model's scenario stays cfg
    assert card["hyperparameters"]["train_devices"] == "6,9"
    assert "--train-devices 6,9" in card["command"]


def test_table_guide_picks_the_best_admissible_table_candidate_by_brute_force():
    from wpmec_scheduler.distral.guide import guide_actions, table_candidates
    from wpmec_sim.physics import account_slot
    cfg = WpmecConfig()
    sched = make_device_scheduler("mural")
    env = WpmecEnv(cfg, 2, device_scheduler=sched)
    env.reset(seed=11)
    for _ in range(3):                                   # a few slots in: batteries differ
        env.step(decode_actions(np.full((2, 4), NUM_MOVES + 3), env.state))
    state = env.state
    table = table_candidates(4)
    assert table.shape == (1 + 17 * 4, 4) and not table[0].any()
    assert list(table[1 + 17 * 2 + 5]) == [0, 0, NUM_MOVES + 5, 0]   # UAV 2 serves, move 5
    got = guide_actions(state, cfg, sched)
    for n in range(2):                                   # each candidate's slot, one by one
        one = state.select(n)
        scores = []
        for cand in table:
            decision = decode_actions(cand[None], one)
            plan = plan_slot(one, decision, cfg)
            rec, _, _ = account_slot(one, plan, sched(one, plan, cfg), cfg)
            ok = rec.uav_violations[0] == 0 and rec.uav_unpaid[0] <= 0
            scores.append(rec.efficiency[0] if ok else -np.inf)
        assert list(got[n]) == list(table[int(np.argmax(scores))])
        assert np.isfinite(max(scores)) and max(scores) > 0   # someone serves here
    assert env.state.slot == state.slot                  # the search ran on copies


def test_guided_training_forces_the_guides_actions_in_the_guided_environments(monkeypatch):
    import tempfile
    import wpmec_scheduler.learning.train as train_mod
    with pytest.raises(ConfigError, match="guide_fraction = 1.5: out of range"):
        validate(DistralConfig(guide="table_lookahead", guide_fraction=1.5))
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    hp = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=4, slots=6, learning_starts=8,
                       batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5,
                       others_beta="sequential", reward="difference", validate_every=0,
                       guide="table_lookahead", guide_fraction=0.5)
    seen = []
    real_decide = train_mod.decide_slot

    def spy(state, policy, scheduler, c):
        d = real_decide(state, policy, scheduler, c)
        seen.append((policy.forced.copy(), policy.last_actions.copy(),
                     train_mod.guide_actions(state.select([0, 1]), c, scheduler)))
        return d
    monkeypatch.setattr(train_mod, "decide_slot", spy)
    with tempfile.TemporaryDirectory() as d:
        card = train_mod.train(cfg, hp, d, progress=False, evaluate_after=False,
                               log=lambda m: None)
    assert len(seen) == 6 and card["hyperparameters"]["guide"] == "table_lookahead"
    for forced, acted, expect in seen:
        assert (forced[2:] == -1).all()                      # envs 2, 3 sample the policy
        assert np.array_equal(forced[:2], expect)            # envs 0, 1: the guide's actions
        assert np.array_equal(acted[:2], expect)             # ... and they are what was acted
    assert "--guide table_lookahead" in card["command"]


def test_validate_slots_sets_the_validation_episodes_length(monkeypatch):
    import tempfile
    import wpmec_scheduler.learning.train as train_mod
    lengths = []
    real = train_mod.run_headless

    def spy(cfg, policy, scheduler, slots, **kw):
        lengths.append(slots)
        return real(cfg, policy, scheduler, slots, **kw)
    monkeypatch.setattr(train_mod, "run_headless", spy)
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    for validate_slots, batched, expect in ((0, False, [5, 5]), (12, False, [12, 12]),
                                            (12, True, [12])):
        lengths.clear()
        hp = DistralConfig(hidden=16, layers=1, episodes=2, num_envs=2, slots=5,
                           learning_starts=8, batch_size=8, buffer_size=200, eval_seeds=0,
                           validate_every=1, validate_seeds=2, validate_slots=validate_slots,
                           validate_batched=batched)
        with tempfile.TemporaryDirectory() as d:
            card = train_mod.train(cfg, hp, d, progress=False, evaluate_after=False,
                                   log=lambda m: None)
        assert lengths == expect, (validate_slots, batched)
        assert card["training"]["best_validation"]["episode"] == 2


def test_selection_key_puts_checks_within_the_violation_limit_first():
    from wpmec_scheduler.learning.train import selection_key
    clean = {"reward_per_slot": 1.70, "violations": 0.0}
    better_but_violating = {"reward_per_slot": 1.79, "violations": 2.5}
    off = DistralConfig()                                  # the paper's rule: reward alone
    assert selection_key(off, better_but_violating) > selection_key(off, clean)
    limit = DistralConfig(select_max_violations=1.0)
    assert selection_key(limit, clean) > selection_key(limit, better_but_violating)
    # within one group the reward still decides
    assert selection_key(limit, {"reward_per_slot": 1.75, "violations": 1.0}) > \
        selection_key(limit, clean)
    assert selection_key(limit, {"reward_per_slot": 1.80, "violations": 3.0}) > \
        selection_key(limit, better_but_violating)


def _training_rows(out):
    """The training log without what validation or the clock writes."""
    with open(out / "training_log.csv") as f:
        return [{k: v for k, v in row.items() if not k.startswith("validation_") and k != "wall_s"}
                for row in csv.DictReader(f)]


@pytest.mark.parametrize("select_best", [True, False])
def test_average_policy_weights_keep_the_targets_average_and_train_the_same(tmp_path,
                                                                           select_best):
    """policy_weights=average changes what is validated and kept, never what is learned: the
    training rows equal the online run's; with a hard target copy (tau 1) the average is the
    online weights, so the two keep the same digest, and with tau < 1 they keep other weights."""
    base = dataclasses.replace(TINY, select_best=select_best, episodes=6)
    digests = {}
    for tau in (1.0, 0.2):
        for weights in ("online", "average"):
            hp = dataclasses.replace(base, target_tau=tau, policy_weights=weights)
            out = tmp_path / f"{tau}-{weights}"
            digests[tau, weights] = train(CFG, hp, out, progress=False, evaluate_after=False,
                                          log=lambda m: None)["weights_digest"]
        assert _training_rows(tmp_path / f"{tau}-online") == \
            _training_rows(tmp_path / f"{tau}-average")
    assert digests[1.0, "online"] == digests[1.0, "average"]
    assert digests[0.2, "online"] != digests[0.2, "average"]


def test_average_rate_keeps_a_running_average_of_its_own_and_trains_the_same(tmp_path):
    """average_rate keeps a separate average, updated every gradient step: at the target rate
    (target_every 1) it is the target networks' average bit for bit; at another rate it keeps
    other weights; neither changes what is learned."""
    base = dataclasses.replace(TINY, select_best=False, episodes=6, target_tau=0.2,
                               policy_weights="average")
    digests = {}
    for rate in (0.0, 0.2, 0.05):
        out = tmp_path / f"rate-{rate}"
        digests[rate] = train(CFG, dataclasses.replace(base, average_rate=rate), out,
                              progress=False, evaluate_after=False,
                              log=lambda m: None)["weights_digest"]
        assert _training_rows(out) == _training_rows(tmp_path / "rate-0.0")
    assert digests[0.2] == digests[0.0]
    assert digests[0.05] != digests[0.0]


def test_average_rate_needs_average_policy_weights():
    with pytest.raises(ConfigError, match="average_rate = 0.001: needs policy_weights"):
        validate(dataclasses.replace(TINY, average_rate=0.001))


def test_revalidate_top_picks_the_best_candidate_on_all_its_validation_episodes(tmp_path):
    """revalidate_top K: the K best checks validated again on further seeds; of one candidate
    the kept weights are select_best's own; of several, the one whose pooled check ranks first
    (the candidates are the K best of the first validation); the training rows never change."""
    # (on the AVX-512 VM this setting keeps another checkpoint than the first validation's best)
    base = dataclasses.replace(TINY, episodes=8, validate_seeds=1, revalidate_seeds=3,
                               select_max_violations=0)
    cards = {}
    for top in (0, 1, 3):
        out = tmp_path / f"top-{top}"
        cards[top] = train(CFG, dataclasses.replace(base, revalidate_top=top), out,
                           progress=False, evaluate_after=False, log=lambda m: None)
        assert _training_rows(out) == _training_rows(tmp_path / "top-0")
    assert cards[1]["weights_digest"] == cards[0]["weights_digest"]
    assert "revalidated" not in cards[0]["training"]
    cand = cards[3]["training"]["revalidated"]
    assert len(cand) == 3
    with open(tmp_path / "top-3" / "training_log.csv") as f:   # a check after each iteration
        first = {int(r["iteration"]) * base.num_envs: (float(r["validation_violations"]) <= 0,
                                                       float(r["validation_reward_per_slot"]))
                 for r in csv.DictReader(f) if r["validation_reward_per_slot"]}
    # the candidates: the three best checks by the first validation, best first
    assert [c["episode"] for c in cand] == sorted(first, key=lambda e: first[e],
                                                  reverse=True)[:3]
    for c in cand:   # the pooled check: 1 first seed and 3 further ones
        for k, rounding in (("reward_per_slot", 1e-5), ("violations", 1e-2)):
            assert c[k] == pytest.approx((c["first_validation"][k]
                                          + 3 * c["revalidation"][k]) / 4, abs=rounding)
    kept = max(cand, key=lambda c: (c["violations"] <= 0, c["reward_per_slot"]))
    assert cards[3]["training"]["best_validation"]["episode"] == kept["episode"]
    assert f"after episode {kept['episode']} " in cards[3]["training"]["selected"]


def test_revalidate_top_needs_select_best_and_validation():
    with pytest.raises(ConfigError, match="revalidate_top = 2: needs select_best = True"):
        validate(dataclasses.replace(TINY, revalidate_top=2, select_best=False))
    with pytest.raises(ConfigError, match="revalidate_top = 2: needs"):
        validate(dataclasses.replace(TINY, revalidate_top=2, validate_every=0))
