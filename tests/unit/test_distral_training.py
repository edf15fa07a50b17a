"""Tiny training runs (distral/train.py): they finish in seconds, write a loadable model, repeat
bit for bit, and the convergence measure does what its docstring says."""
import csv
import json

import numpy as np
import pytest
import torch

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_bringup.cli import main
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.distral.model_io import load_model
from wpmec_scheduler.learning.card import convergence, weights_digest
from wpmec_scheduler.learning.train import train, training_seeds
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import ConfigError, describe, make_config, validate

CFG = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
TINY = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                     batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5,
                     device_side="fallback")
TINY_ARGS = ["--hidden", "16", "--layers", "1", "--episodes", "4", "--num-envs", "2",
             "--slots", "10", "--learning-starts", "8", "--batch-size", "8", "--buffer-size",
             "200", "--eval-seeds", "1", "--eval-slots", "5", "--device-side", "fallback",
             "--devices", "6", "--uavs", "2", "--aps", "2", "--quiet"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny") / "model"
    return out, train(CFG, TINY, out, progress=False, log=lambda m: None)


def test_tiny_run_writes_a_complete_loadable_model(trained):
    out, card = trained
    for name in ("weights.pt", "card.json", "training_log.csv", "training_curve.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0
    assert card["format"] == "wpmec-model/1" and card["algorithm"] == "mural"
    assert card["config"]["world"]["num_uavs"] == 2 and card["hyperparameters"]["episodes"] == 4
    t = card["training"]
    assert t["grad_steps"] == 2 * 10 - 8 // 2 + 1 and t["wall_time_s"] > 0
    assert 1 <= t["episodes_to_convergence"] <= 4
    assert {"torch", "numpy", "python"} <= set(card["versions"])
    ev = card["evaluation"]
    assert set(ev["scores"]) == {"mural", "random", "greedy"} and ev["seeds"] == [1000]
    assert "| mural |" in ev["markdown"]
    rows = list(csv.DictReader(open(out / "training_log.csv")))
    assert [int(r["episode"]) for r in rows] == [1, 2, 3, 4]
    assert [int(r["scenario_seed"]) for r in rows] == training_seeds(0, 0, 4)
    agent, hp, _ = load_model(out, CFG)
    assert hp == TINY and weights_digest(agent) == card["weights_digest"]
    policy, scheduler = make_algorithm("mural", CFG, out)
    per_env = run_headless(CFG, policy, scheduler, 3, seed=1000)
    assert len(per_env[0]) == 3


def test_same_seed_same_weights_other_seed_other_weights(trained, tmp_path):
    out, card = trained
    again = train(CFG, TINY, tmp_path / "again", progress=False, evaluate_after=False,
                  log=lambda m: None)
    assert again["weights_digest"] == card["weights_digest"]
    a, _, _ = load_model(out)
    b, _, _ = load_model(tmp_path / "again")
    for (k, x), (_, y) in zip(a.state_dict().items(), b.state_dict().items()):
        assert torch.equal(x, y), k
    def returns(d):
        return [(r["return"], r["q_loss"], r["pi0_loss"])
                for r in csv.DictReader(open(d / "training_log.csv"))]
    assert returns(out) == returns(tmp_path / "again")
    other = train(CFG.replace(world__seed=1), TINY, tmp_path / "other", progress=False,
                  evaluate_after=False, log=lambda m: None)
    assert other["weights_digest"] != card["weights_digest"]


def test_training_seeds_never_meet_the_held_out_seeds():
    seeds = training_seeds(0, 0, 100_000) + training_seeds(7, 0, 1000)
    assert min(seeds) >= 1_000_000 and len(set(seeds)) == len(seeds)


def test_wpmec_train_cli_and_its_help(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for name, *_ in describe(DistralConfig):
        assert "--" + name.replace("_", "-") in text
    for opt in ("--out", "--seed", "--devices", "--uavs", "--aps", "--set", "--no-eval"):
        assert opt in text
    assert main(["train", *TINY_ARGS, "--no-eval", "--out", str(tmp_path / "cli")]) == 0
    card = json.loads((tmp_path / "cli" / "card.json").read_text())
    assert card["hyperparameters"]["hidden"] == 16 and "evaluation" not in card
    assert main(["train", *TINY_ARGS, "--episodes", "3", "--out", str(tmp_path / "bad")]) == 2
    assert "multiple of" in capsys.readouterr().err


def test_hyperparameters_are_validated():
    validate(DistralConfig())
    with pytest.raises(ConfigError, match="gamma"):
        validate(DistralConfig(gamma=1.0))
    with pytest.raises(ConfigError, match="batch_size"):
        validate(DistralConfig(batch_size=500, buffer_size=100))


def test_convergence_on_known_curves():
    rise = np.concatenate([np.linspace(0, 100, 50), np.full(150, 100.0)])
    c = convergence(rise)
    assert c["learned"] and c["plateau_return"] == pytest.approx(100.0)
    assert 45 <= c["episodes_to_convergence"] <= 60           # the trailing mean lags a little
    neg = rise - 300.0                                          # the same shape below zero
    assert convergence(neg)["episodes_to_convergence"] == c["episodes_to_convergence"]
    assert convergence(neg)["episodes_to_95pct_of_plateau_absolute"] is None
    flat = np.full(100, 5.0)
    assert convergence(flat)["learned"] is False
    assert convergence(flat)["episodes_to_convergence"] == 1


def test_checkpoint_selection_keeps_the_best_validation_reward(tmp_path):
    hp = DistralConfig(**{**TINY.__dict__, "episodes": 8, "validate_every": 1,
                          "validate_seeds": 1, "eval_seeds": 0})
    card = train(CFG, hp, tmp_path / "sel", progress=False, log=lambda m: None)
    rows = [r for r in csv.DictReader(open(tmp_path / "sel" / "training_log.csv"))
            if r["validation_reward_per_slot"]]
    assert len(rows) == 8                     # one check per iteration, on every row
    rewards = [float(r["validation_reward_per_slot"]) for r in rows]
    best = card["training"]["best_validation"]
    assert best["reward_per_slot"] == max(rewards)
    assert f"after episode {best['episode']}" in card["training"]["selected"]
    assert all(1_000_000 > s >= 900_000 for s in card["training"]["validation_seeds"])
