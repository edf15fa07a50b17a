"""The one-step model prior (DistralConfig.model_prior, distral/prior.py): what the gains are,
where they go in the observation, that Q_u adds them, and that a tiny run trains with it."""
import dataclasses

import numpy as np
import pytest
import torch
from test_training_reproducible import CFG, TINY

from wpmec_scheduler.actions import NUM_ACTIONS, decode_actions
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_scheduler.distral.agent import DistralAgent
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.credit import difference_rewards
from wpmec_scheduler.distral.observation import encode, observation_size, prior_column
from wpmec_scheduler.distral.policy import MuralPolicy
from wpmec_scheduler.distral.prior import gains_given, one_step_gains, slot_model
from wpmec_scheduler.learning.train import decision_config, train, training_scenario
from wpmec_sim.config import ConfigError, WpmecConfig, validate
from wpmec_sim.env import WpmecEnv, loiter_decision
from wpmec_sim.physics import plan_slot

SCHED = make_device_scheduler("mural")


def _env(cfg, seed=(3, 4)):
    env = WpmecEnv(cfg, len(seed), device_scheduler=SCHED)
    env.reset(seed=list(seed))
    return env


@pytest.mark.parametrize("uav, action", [(0, 17 + 3), (2, 17), (1, 9), (3, 0)])
def test_gain_is_the_difference_reward_of_the_uav_acting_alone(uav, action):
    """G_u(s, a): the slot run for real with u doing a and the others charging and loitering
    gives u exactly that difference reward (credit.py)."""
    cfg = WpmecConfig()
    env = _env(cfg)
    before = env.state.view().select(np.arange(2))   # a copy: the step changes the state
    gains = one_step_gains(env.state, cfg, SCHED)
    assert gains.shape == (2, 4, NUM_ACTIONS)
    actions = np.zeros((2, 4), dtype=np.int64)
    actions[:, uav] = action
    decision = decode_actions(actions, before)
    env.step(decision)
    d = difference_rewards(before, decision, env.last_record, SCHED, cfg)
    np.testing.assert_allclose(gains[:, uav, action], d[:, uav], rtol=0, atol=1e-12)


def test_observation_block_holds_own_gains_then_the_others_best_in_their_order():
    cfg = WpmecConfig()
    hp = DistralConfig(service_features=True, model_prior="alone")
    state = _env(cfg).state
    devices = SCHED(state, plan_slot(state, loiter_decision(state), cfg), cfg)
    obs = encode(state, devices, cfg, hp)
    assert obs.shape[-1] == observation_size(hp) == prior_column(hp) + NUM_ACTIONS + hp.max_uavs - 1
    gains = one_step_gains(state, cfg, SCHED).astype(np.float32)
    at = prior_column(hp)
    np.testing.assert_array_equal(obs[..., at:at + NUM_ACTIONS], gains)
    best = obs[..., at + NUM_ACTIONS:]
    for n in range(2):
        for u in range(4):   # the others nearest first, as the others' block orders them
            d = np.hypot(*(state.uav_xy[n] - state.uav_xy[n, u]).T)
            d[u] = np.inf
            order = np.argsort(d, kind="stable")[:3]
            np.testing.assert_array_equal(best[n, u, :3], gains[n, order].max(axis=-1))
            assert not best[n, u, 3:].any()
    # everything before the block is the observation without the prior
    plain = encode(state, devices, cfg, dataclasses.replace(hp, model_prior="none"))
    np.testing.assert_array_equal(obs[..., :at], plain)


def test_q_networks_add_the_prior_and_keep_their_parameters():
    hp = DistralConfig(model_prior="alone", hidden=8, layers=1)
    torch.manual_seed(0)
    with_prior = DistralAgent(3, hp)
    without = DistralAgent(3, dataclasses.replace(hp, model_prior="none"))
    # no parameters of its own: the same names (only the input layer is wider)
    assert with_prior.state_dict().keys() == without.state_dict().keys()
    x = torch.randn(3, 5, observation_size(hp))
    net_only = DistralAgent(3, hp)
    net_only.load_state_dict(with_prior.state_dict())
    net_only.q.prior_at = None
    at = prior_column(hp)
    torch.testing.assert_close(with_prior.q(x), net_only.q(x) + x[..., at:at + NUM_ACTIONS],
                               rtol=0, atol=0)


def test_memo_holds_across_trainings_decision_and_exploring_start_scenarios():
    """The training loop asks with three scenario objects that differ only where a slot does
    not read them; they share the memo, a scenario that changes the slot does not."""
    cfg, hp = WpmecConfig(), DistralConfig(train_max_rounds=1)
    assert slot_model(cfg) == slot_model(decision_config(cfg, hp)) \
        == slot_model(training_scenario(cfg, hp))
    assert slot_model(cfg) != slot_model(cfg.replace(reward__violation_penalty=2.0))
    assert slot_model(cfg) != slot_model(cfg.replace(scheduling__tau_rule="theorem3"))


def test_tiny_run_with_the_prior_is_deterministic_and_mural_only(tmp_path):
    hp = dataclasses.replace(TINY, model_prior="alone", service_features=True)
    cards = [train(CFG, hp, tmp_path / f"run{i}", progress=False, evaluate_after=False,
                   log=lambda m: None) for i in range(2)]
    assert cards[0]["weights_digest"] == cards[1]["weights_digest"]
    assert cards[0]["hyperparameters"]["model_prior"] == "alone"
    assert "--model-prior alone" in cards[0]["command"]
    plain = train(CFG, dataclasses.replace(hp, model_prior="none"), tmp_path / "plain",
                  progress=False, evaluate_after=False, log=lambda m: None)
    assert plain["weights_digest"] != cards[0]["weights_digest"]
    for alg in ("team", "scr"):
        with pytest.raises(ConfigError, match="model_prior = 'alone': MURAL's soft Q networks"):
            train(CFG, hp, tmp_path / alg, progress=False, evaluate_after=False,
                  log=lambda m: None, algorithm=alg)


def test_ablation_has_a_row_without_the_prior():
    from wpmec_scheduler.learning.ablation import variants
    base = DistralConfig(reward="difference", model_prior="alone")
    vs = {v.name: v.hp for v in variants(base)}
    assert vs["without model prior"] == dataclasses.replace(base, model_prior="none")
    assert "without model prior" not in {v.name for v in variants(dataclasses.replace(
        base, model_prior="none"))}


def test_sequential_gains_are_the_difference_reward_given_the_earlier_choices():
    """gains_given: with nobody decided, the alone gains; with UAV 0 decided (serving), UAV 1's
    gain of each action is its difference reward in the slot run for real with UAV 0 serving
    and the others charging and loitering."""
    cfg = WpmecConfig()
    env = _env(cfg)
    state = env.state.view().select(np.arange(2))
    who = np.array([1, 1])
    chosen = np.zeros((2, 4), dtype=np.int64)
    chosen[:, 0] = 17 + 5
    nobody = np.zeros((2, 4), dtype=bool)
    np.testing.assert_allclose(gains_given(state, cfg, SCHED, chosen, nobody, who),
                               one_step_gains(state, cfg, SCHED)[:, 1], rtol=0, atol=1e-12)
    decided = nobody.copy()
    decided[:, 0] = True
    given = gains_given(state, cfg, SCHED, chosen, decided, who)
    for action in (0, 9, 17, 17 + 5, 33):
        run = _env(cfg)
        actions = chosen.copy()
        actions[:, 1] = action
        decision = decode_actions(actions, state)
        run.step(decision)
        d = difference_rewards(state, decision, run.last_record, SCHED, cfg)
        np.testing.assert_allclose(given[:, action], d[:, 1], rtol=0, atol=1e-12)
    # serving after a server adds less than serving alone
    assert (given[:, 17:].max(axis=1) < one_step_gains(state, cfg, SCHED)[:, 1, 17:].max(axis=1)).all()


def test_sequential_policy_shows_each_deciding_uav_its_gains_given_the_choices_before_it():
    cfg = WpmecConfig()
    hp = DistralConfig(model_prior="sequential", others_beta="sequential", hidden=8, layers=1)
    torch.manual_seed(1)
    policy = MuralPolicy(DistralAgent(4, hp), hp, mode="sample")
    policy.reset(2, seed=3)
    state = _env(cfg).state
    devices = SCHED(state, plan_slot(state, loiter_decision(state), cfg), cfg)
    policy.act(state, devices, cfg)
    at, acts = prior_column(hp), policy.last_actions
    for k in range(4):   # index order: UAV k decides k-th
        decided = np.zeros((2, 4), dtype=bool)
        decided[:, :k] = True
        want = gains_given(state, cfg, SCHED, acts, decided, np.full(2, k))
        np.testing.assert_allclose(policy.last_obs[:, k, at:at + NUM_ACTIONS], want, atol=1e-6)


def test_sequential_prior_needs_sequential_decisions_and_trains_deterministically(tmp_path):
    with pytest.raises(ConfigError, match="model_prior = 'sequential': needs others_beta"):
        validate(DistralConfig(model_prior="sequential"))
    hp = dataclasses.replace(TINY, model_prior="sequential", others_beta="sequential",
                             next_observation="acted")
    digests = {train(CFG, hp, tmp_path / f"run{i}", progress=False, evaluate_after=False,
                     log=lambda m: None)["weights_digest"] for i in range(2)}
    alone = train(CFG, dataclasses.replace(hp, model_prior="alone"), tmp_path / "alone",
                  progress=False, evaluate_after=False, log=lambda m: None)
    assert len(digests) == 1 and alone["weights_digest"] not in digests


def test_prior_keeps_the_reward_the_model_was_trained_with(tmp_path):
    """A model trained with violation_penalty 5 sees its gains with that penalty in a scenario
    whose reward section says 1 (the policy node's, the experiments'): the networks were fitted
    to those gains. make_policy reads the reward from the model's card."""
    from wpmec_scheduler.algorithms import make_policy
    trained = CFG.replace(reward__violation_penalty=5.0)
    hp = dataclasses.replace(TINY, model_prior="alone", service_features=True)
    train(trained, hp, tmp_path / "m", progress=False, evaluate_after=False, log=lambda m: None)
    scenario = CFG
    policy = make_policy("mural", scenario, tmp_path / "m")
    assert policy.reward == trained.reward != scenario.reward
    state = _env(scenario).state
    state.uav_energy[:, 0] = 1.0   # UAV 0 cannot pay a flight: its gains carry the penalty
    devices = SCHED(state, plan_slot(state, loiter_decision(state), scenario), scenario)
    want = one_step_gains(state, trained, SCHED)
    assert not np.allclose(want, one_step_gains(state, scenario, SCHED))   # the penalty shows
    policy.act(state, devices, scenario)
    at = prior_column(hp)
    np.testing.assert_allclose(policy.last_obs[..., at:at + NUM_ACTIONS], want, atol=1e-6)
