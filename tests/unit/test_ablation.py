"""wpmec ablation: the variants of a switch set, and a tiny end-to-end run (train, evaluate,
table, README block)."""
import json
from dataclasses import replace

import pytest

from wpmec_bringup.readme_blocks import replace_block
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.learning.ablation import (BASE_NAME, PAPER, PAPER_NAME, markdown,
                                               run_ablation, slug, variants)
from wpmec_scheduler.learning.seeds import train_seeds
from wpmec_sim.config import make_config


def test_each_switch_on_gives_one_variant_with_it_off_and_the_paper_row():
    base = DistralConfig(reward="difference", mu=25.0, others_beta="sequential", update_every=2,
                         train_max_rounds=1, validate_batched=True, episodes=320)
    vs = {v.name: v for v in variants(base)}
    assert list(vs) == [BASE_NAME, "without difference reward", "without mu 25",
                        "without sequential decisions", "without speed switches", PAPER_NAME]
    assert vs["without mu 25"].hp == replace(base, mu=PAPER.mu)
    assert vs["without speed switches"].hp == replace(base, update_every=1, train_max_rounds=0,
                                                      validate_batched=False)
    paper = vs[PAPER_NAME].hp
    assert paper == replace(PAPER, episodes=320)     # the budget stays the base's
    assert slug(PAPER_NAME) == "paper-settings-every-switch-off"
    # the paper's own settings have nothing to ablate
    assert [v.name for v in variants(PAPER)] == [BASE_NAME]


def test_tiny_ablation_trains_evaluates_and_writes_the_table(tmp_path):
    cfg = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
    hp = DistralConfig(hidden=8, layers=1, episodes=2, num_envs=2, slots=6, learning_starts=4,
                       batch_size=4, buffer_size=100, validate_every=1, validate_seeds=1,
                       reward="difference", others_beta="sequential")
    base = tmp_path / "base"
    train_seeds(cfg, hp, base, [0], log=lambda m: None, evaluate_after=False)
    logs = []
    doc = run_ablation(base, tmp_path / "abl", [0], [1000], 4, log=logs.append)
    names = [r["variant"] for r in doc["rows"]]
    assert names == [BASE_NAME, "without difference reward", "without sequential decisions",
                     PAPER_NAME]
    for r in doc["rows"]:
        assert list(r["per_seed"]) == ["0"] and r["efficiency_mean"] > 0
    card = json.loads((tmp_path / "abl" / "without-difference-reward" / "card.json").read_text())
    assert card["hyperparameters"]["reward"] == "shared"
    assert card["hyperparameters"]["others_beta"] == "sequential"
    # a rerun trains nothing again and evaluates from its cache: the same document
    again = run_ablation(base, tmp_path / "abl", [0], [1000], 4, log=logs.append)
    assert again == doc
    # rerunning some rows keeps the earlier run's other rows where they compare ...
    one = run_ablation(base, tmp_path / "abl", [0], [1000], 4, only=["without-difference-reward"],
                       log=logs.append)
    assert one == doc
    # ... and drops them where the evaluation differs
    other = run_ablation(base, tmp_path / "abl", [0], [1001], 4,
                         only=["without-difference-reward"], log=logs.append)
    assert [r["variant"] for r in other["rows"]] == [BASE_NAME, "without difference reward"]
    doc = run_ablation(base, tmp_path / "abl", [0], [1000], 4, log=logs.append)
    table = markdown(doc)
    assert table.count("\n| ") == 1 + len(names)      # header + one row per variant
    readme = tmp_path / "README.md"
    readme.write_text("x\n<!-- ablation:begin -->\nold\n<!-- ablation:end -->\ny\n")
    replace_block(readme, "ablation", table, "wpmec ablation")
    text = readme.read_text()
    assert "old" not in text and table in text and text.startswith("x\n") and text.endswith("y\n")
    with pytest.raises(SystemExit, match="no <!-- other:begin -->"):
        replace_block(readme, "other", table, "x")
