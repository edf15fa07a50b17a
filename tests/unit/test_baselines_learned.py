"""The learned baselines TEAM and SCR (baselines/team.py, baselines/scr.py): valid decisions from
their committed models, TEAM's UAVs share no parameters, SCR's one network and bit-maximising
device side, tiny training runs that write loadable models, refusals, determinism."""
import copy

import numpy as np
import pytest
import torch

from wpmec_scheduler.algorithms import ALGORITHMS, make_algorithm
from wpmec_scheduler.alternation import decide_slot
from wpmec_scheduler.baselines.scr import ScrAgent
from wpmec_scheduler.baselines.team import TeamAgent, make_learner
from wpmec_scheduler.device_scheduling import schedule_devices
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.algorithms import load_model
from wpmec_scheduler.models import ModelError
from wpmec_scheduler.distral.observation import observation_size
from wpmec_scheduler.learning.card import weights_digest
from wpmec_scheduler.learning.train import train
from wpmec_sim.config import WpmecConfig, make_config
from wpmec_sim.env import WpmecEnv

CFG = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
TINY = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                     batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5)


def quiet(msg):
    pass


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("learned")
    return {a: (root / a, train(CFG, TINY, root / a, progress=False, log=quiet, algorithm=a))
            for a in ("team", "scr")}


def run_checked(cfg, policy, scheduler, slots=3, seed=1000):
    """A short episode through the alternation; every decision checked for validity."""
    env = WpmecEnv(cfg, 1, device_scheduler=scheduler)
    env.reset(seed=seed)
    policy.reset(1, seed)
    for _ in range(slots):
        d = decide_slot(env.state, policy, scheduler, cfg)
        assert set(np.unique(d.uav.beta)) <= {0, 1}
        assert d.uav.beta.shape == (1, cfg.world.num_uavs)
        assert np.isfinite(d.uav.waypoint).all() and d.uav.waypoint.shape == (1, cfg.world.num_uavs, 2)
        env.step(d.uav, d.devices)
    return env


@pytest.mark.parametrize("name", ["team", "scr", "greedy", "random"])
def test_committed_default_models_give_valid_decisions(name):
    cfg = WpmecConfig()
    policy, scheduler = make_algorithm(name, cfg)
    assert scheduler.kind == ALGORITHMS[name].device_side
    run_checked(cfg, policy, scheduler)


@pytest.mark.parametrize("name, cls", [("team", TeamAgent), ("scr", ScrAgent)])
def test_committed_models_load_as_their_algorithm_only(name, cls):
    from wpmec_scheduler.models import REPO_MODELS
    d = REPO_MODELS / f"{name}-default"
    agent, hp, card = load_model(d, WpmecConfig(), name)
    assert isinstance(agent, cls) and card["algorithm"] == name and hp == DistralConfig()
    assert card["training"]["episodes"] == DistralConfig().episodes   # MURAL's budget
    assert card["device_side"] == ALGORITHMS[name].device_side
    for other in {"mural", "team", "scr"} - {name}:
        with pytest.raises(ModelError, match=f"a model of algorithm '{name}', expected '{other}'"):
            load_model(d, WpmecConfig(), other)


def test_missing_per_u_model_names_the_directory():
    cfg = WpmecConfig().replace(world__num_uavs=3)
    for name in ("team", "scr"):
        with pytest.raises(ModelError, match=f"{name}-u3: no such model directory"):
            make_algorithm(name, cfg)


def test_team_uavs_share_no_parameters():
    hp = TINY
    agent = TeamAgent(3, hp)
    ptrs = [p.data_ptr() for p in agent.parameters()]
    assert len(ptrs) == len(set(ptrs)) == 3 * 2 * (hp.layers + 1)
    d = observation_size(hp)
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(8, 3, d, generator=g)
    nxt = torch.randn(8, 3, d, generator=g)
    act = torch.randint(0, 34, (8, 3), generator=g)
    rew = torch.randn(8, 3, generator=g)
    results = []
    for r0 in (rew, rew + torch.tensor([5.0, 0.0, 0.0])):   # only UAV 0's reward differs
        a = copy.deepcopy(agent)
        learner = make_learner(a, hp)
        for _ in range(3):
            learner.update((obs, act, r0, nxt))
        results.append(a)
    for u in range(3):
        same = all(torch.equal(p, q) for p, q in zip(results[0].q[u].parameters(),
                                                     results[1].q[u].parameters()))
        assert same == (u != 0), u   # UAV 0 moved, UAVs 1 and 2 did not notice
    # and UAV 0 did learn something
    assert not torch.equal(results[0].q[0][0].weight, agent.q[0][0].weight)


def test_scr_is_one_network_with_the_uav_index_as_input():
    agent = ScrAgent(3, TINY)
    assert len(list(agent.parameters())) == 2 * (TINY.layers + 1)
    obs = torch.zeros(1, 3, observation_size(TINY))          # the same observation for every UAV
    q = agent.q_values(obs)[0]
    assert not torch.equal(q[0], q[1]) and not torch.equal(q[1], q[2])   # only the index differs
    x = torch.cat([obs[0, 1], torch.eye(TINY.max_uavs)[1]])
    assert torch.allclose(agent.q(x), q[1])


def test_scr_device_side_maximises_bits_over_a_tau_grid():
    cfg = WpmecConfig()
    policy, scheduler = make_algorithm("greedy", cfg)
    env = WpmecEnv(cfg, 1, device_scheduler=scheduler)
    env.reset(seed=1001)
    d = decide_slot(env.state, policy, scheduler, cfg)
    plan = env.plan(d.uav)
    args = (env.state.device_energy, plan.harvest_power, plan.rate, plan.tx_power,
            plan.uav_power, cfg.device, cfg.world.slot_length)
    best = schedule_devices(*args, objective="bits")
    chosen = make_device_scheduler("scr")(env.state, plan, cfg)
    assert chosen.tau == pytest.approx(best.tau) and np.array_equal(chosen.alpha, best.alpha)
    grid = [schedule_devices(*args, objective="bits", fixed_tau=t) for t in np.linspace(0, 1, 201)]
    feasible = [g.objective[0] for g in grid if not g.infeasible[0]]   # energy constraints hold
    assert len(feasible) > 50 and not best.infeasible[0]
    assert best.objective[0] >= max(feasible) * (1 - 1e-9)
    mural = schedule_devices(*args, objective="efficiency")
    mural_bits = schedule_devices(*args, objective="bits", alpha=mural.alpha,
                                  fixed_tau=float(mural.tau[0])).objective[0]
    assert best.objective[0] >= mural_bits * (1 - 1e-9)


@pytest.mark.parametrize("name", ["team", "scr"])
def test_tiny_training_writes_a_loadable_model(tiny, name):
    out, card = tiny[name]
    for f in ("weights.pt", "card.json", "training_log.csv", "training_curve.png"):
        assert (out / f).is_file() and (out / f).stat().st_size > 0
    assert card["format"] == "wpmec-model/1" and card["algorithm"] == name
    assert set(card["evaluation"]["scores"]) == {name, "random", "greedy"}
    assert card["command"].startswith(f"wpmec train --algorithm {name}")
    agent, hp, _ = load_model(out, CFG, name)
    assert hp == TINY and weights_digest(agent) == card["weights_digest"]
    policy, scheduler = make_algorithm(name, CFG, out)
    run_checked(CFG, policy, scheduler)
    with pytest.raises(ModelError, match="expected 'mural'"):
        make_algorithm("mural", CFG, out)


@pytest.mark.parametrize("name", ["team", "scr"])
def test_same_seed_same_weights(tiny, tmp_path, name):
    out, card = tiny[name]
    again = train(CFG, TINY, tmp_path / "again", progress=False, evaluate_after=False,
                  log=quiet, algorithm=name)
    assert again["weights_digest"] == card["weights_digest"]
    other = train(CFG.replace(world__seed=1), TINY, tmp_path / "other", progress=False,
                  evaluate_after=False, log=quiet, algorithm=name)
    assert other["weights_digest"] != card["weights_digest"]
