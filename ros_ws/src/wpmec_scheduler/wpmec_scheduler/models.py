"""Where the committed models are and how a scenario finds its model, without torch.

One model directory per (algorithm, U): ``models/<alg>-default`` (trained at U = 4) and
``models/<alg>-u<U>``; and where one was trained at a point of the M or AP sweep, a model of that
point: ``models/<alg>-m<M>``, ``models/<alg>-ap<N>`` (named by the sweep parameters that differ
from the default scenario's). Loading and checking the weights is ``distral/model_io.py``
(torch).
"""
from __future__ import annotations

import json
import os
from pathlib import Path

from wpmec_sim.config import ConfigError, WpmecConfig, make_config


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


# The sweep parameters a model directory's name may carry, in name order: (prefix, field).
POINT_FIELDS = (("m", "num_devices"), ("u", "num_uavs"), ("ap", "num_aps"))


def point_model_name(cfg: WpmecConfig, model: str = "mural") -> str:
    """The name of the model trained at the scenario's point of the sweeps: ``<model>-`` and each
    of M, U, APs that differs from the default scenario's (``mural-m60``, ``mural-ap7``,
    ``mural-u5``, ``mural-m60-u8``), ``<model>-default`` where none does."""
    default = make_config().world
    parts = [f"{prefix}{getattr(cfg.world, field)}" for prefix, field in POINT_FIELDS
             if getattr(cfg.world, field) != getattr(default, field)]
    return f"{model}-{'-'.join(parts) or 'default'}"


def _trained_world(d: Path) -> dict | None:
    try:
        return json.loads((d / "card.json").read_text())["config"]["world"]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def default_model_dir(cfg: WpmecConfig, model: str = "mural") -> Path:
    """The committed model of algorithm ``model`` for the scenario: the one trained at its point
    (``point_model_name``) when there is one whose card says so; else the one for its U:
    models/<model>-default when its card's U is the scenario's, else models/<model>-u<U>
    (``load_model`` then checks it like any other). A model trained at another M or another
    number of APs runs unchanged (the observation does not depend on them)."""
    point = REPO_MODELS / point_model_name(cfg, model)
    world = _trained_world(point)
    if world is not None and all(world.get(f) == getattr(cfg.world, f) for _, f in POINT_FIELDS):
        return point
    base = REPO_MODELS / f"{model}-default"
    world = _trained_world(base)
    if world is not None and world.get("num_uavs") == cfg.world.num_uavs:
        return base
    return REPO_MODELS / f"{model}-u{cfg.world.num_uavs}"
