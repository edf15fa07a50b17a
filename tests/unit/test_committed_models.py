"""Every committed model under models/: its weights load (``weights_only``), equal its card's
digest, seed by seed, and a model named after a sweep point was trained at that point."""
import re
from pathlib import Path

import pytest

from wpmec_scheduler.algorithms import load_model
from wpmec_scheduler.distral.model_io import read_card
from wpmec_scheduler.learning.card import weights_digest
from wpmec_scheduler.learning.seeds import seed_model_dirs
from wpmec_scheduler.models import point_model_name
from wpmec_sim.config import make_config

MODELS = Path(__file__).resolve().parents[2] / "models"
DIRS = sorted(d for d in MODELS.iterdir() if (d / "card.json").is_file())
POINT_NAME = re.compile(r"^(mural|team|scr)-(default|(m\d+)?(-?u\d+)?(-?ap\d+)?)$")


def test_the_sweep_points_have_their_models():
    names = {d.name for d in DIRS}
    for alg in ("mural", "team", "scr"):
        for point in ("default", "m20", "m60", "m80", "m100", "u5", "u6", "u7", "u8",
                      "ap5", "ap6", "ap7", "ap8", "ap9"):
            assert f"{alg}-{point}" in names


@pytest.mark.parametrize("model", DIRS, ids=lambda d: d.name)
def test_a_committed_model_loads_and_matches_its_card(model):
    alg = model.name.split("-")[0]
    card = read_card(model, alg)
    cfg = make_config(card["config"])
    if POINT_NAME.match(model.name):
        assert point_model_name(cfg, alg) == model.name, "trained at another point"
    for d in seed_model_dirs(model) + ([model] if (model / "seeds").is_dir() else []):
        seed_card = read_card(d, alg)
        agent, _, _ = load_model(d, make_config(seed_card["config"]), alg)
        assert weights_digest(agent) == seed_card["weights_digest"], d
