"""Where the committed models are and how a scenario finds its model, without torch.

One model directory per (algorithm, U): ``models/<alg>-default`` (trained at U = 4) and
``models/<alg>-u<U>``. Loading and checking the weights is ``distral/model_io.py`` (torch).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from wpmec_sim.config import ConfigError, WpmecConfig


class ModelError(ConfigError):
    """A model directory that cannot be used: the message says which file and why, in one line.

    A ``ConfigError`` (so a ``ValueError``): every ``wpmec`` command already reports those in one
    line with exit status 2, ``wpmec run --algorithm mural --model DIR`` included.
    """


def _models_root() -> Path:
    """$WPMEC_MODELS, else the source checkout's models/ (an editable install), else ./models
    (a colcon install run from the repository root)."""
    if os.environ.get("WPMEC_MODELS"):
        return Path(os.environ["WPMEC_MODELS"])
    checkout = Path(__file__).resolve().parents[4] / "models"
    return checkout if checkout.is_dir() else Path.cwd() / "models"


REPO_MODELS = _models_root()


def default_model_dir(cfg: WpmecConfig, model: str = "mural") -> Path:
    """The committed model of algorithm ``model`` for the scenario's U: models/<model>-default
    when its card's U is the scenario's, else models/<model>-u<U> (``load_model`` then checks it
    like any other)."""
    base = REPO_MODELS / f"{model}-default"
    try:
        trained_u = json.loads((base / "card.json").read_text())["config"]["world"]["num_uavs"]
    except (OSError, ValueError, KeyError, TypeError):
        trained_u = None
    if trained_u == cfg.world.num_uavs:
        return base
    return REPO_MODELS / f"{model}-u{cfg.world.num_uavs}"
