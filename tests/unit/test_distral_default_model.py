"""The committed default model (models/mural-default): its card, and that it beats the random
policy on held-out seeds by a margin this test measures (2 seeds x 100 slots; when committed:
24.80 and 23.48 Mbit/J against random's 19.93 and 19.08, i.e. 1.24 x)."""
from pathlib import Path

import numpy as np
import pytest

from wpmec_scheduler.algorithms import make_algorithm
from wpmec_scheduler.models import default_model_dir
from wpmec_scheduler.distral.model_io import load_model, read_card
from wpmec_scheduler.learning.card import weights_digest
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import make_config, to_dict
from wpmec_sim.metrics import summarize

MODEL = Path(__file__).resolve().parents[2] / "models" / "mural-default"
SEEDS = (1000, 1001)            # held-out: training uses seeds >= 1e6, validation 900000+
MARGIN = 1.10                   # MURAL's mean efficiency must be >= 1.10 x random's


def test_default_model_card_is_complete_and_matches_its_weights():
    card = read_card(MODEL)
    cfg = make_config()
    # the default scenario, all of it, but for the seed: the kept training seed's
    kept = card["training_seeds"]["kept"]
    assert card["seed"] == kept and kept in card["training_seeds"]["seeds"]
    assert card["config"] == to_dict(cfg.replace(world__seed=kept))
    assert len(card["training_seeds"]["seeds"]) >= 3
    assert card["num_uavs"] == 4 and card["device_side"] == "mural"
    assert card["training"]["wall_time_s"] < 15 * 60
    assert {"mural", "random", "greedy"} <= set(card["evaluation"]["scores"])
    assert card["evaluation"]["seeds"] == [1000, 1001, 1002, 1003, 1004]
    agent, _, _ = load_model(MODEL, cfg)
    assert weights_digest(agent) == card["weights_digest"]
    assert default_model_dir(cfg) == MODEL
    assert (MODEL / "weights.pt").stat().st_size < 2_000_000


def efficiency(name, cfg):
    policy, scheduler = make_algorithm(name, cfg)
    return np.array([summarize(run_headless(cfg, policy, scheduler, 100, seed=s)[0])
                     ["efficiency_mbit_per_j"] for s in SEEDS])


def test_default_model_beats_random_on_held_out_seeds():
    cfg = make_config()
    mural, rand, greedy = (efficiency(a, cfg) for a in ("mural", "random", "greedy"))
    assert (mural > rand).all(), (mural, rand)
    assert mural.mean() >= MARGIN * rand.mean(), (mural, rand)
    # when committed: 24.80, 23.48 vs greedy 23.45, 22.17 Mbit/J (+6 %); no margin asserted,
    # only the order, so that a physics change that flips it is seen
    assert mural.mean() > greedy.mean(), (mural, greedy)


@pytest.mark.parametrize("name", ["nsd", "oo"])
def test_nsd_and_oo_run_the_default_model(name):
    cfg = make_config()
    policy, scheduler = make_algorithm(name, cfg)
    assert scheduler.kind == name
    s = summarize(run_headless(cfg, policy, scheduler, 5, seed=1000)[0])
    assert s["efficiency_mbit_per_j"] > 0
