"""The algorithms of model.md section 8 by name: a UAV policy and a device side each.

``make_algorithm(name, cfg, model_dir=None)`` returns (policy, device_scheduler). Learned
algorithms load their model directory (committed under models/ by default).
"""
from __future__ import annotations

from pathlib import Path

from wpmec_sim.config import WpmecConfig

from .baselines.greedy import GreedyPolicy
from .baselines.random_policy import RandomPolicy
from .device_side import make_device_scheduler

# name -> (device side, default model directory name or None)
ALGORITHMS = {
    "greedy": ("mural", None),
    "random": ("mural", None),
    # MURAL's trained UAV policy (distral/) with three device sides (model.md section 8)
    "mural": ("mural", "mural-default"),
    "nsd": ("nsd", "mural-default"),
    "oo": ("oo", "mural-default"),
    # the learned baselines (baselines/team.py, baselines/scr.py), one model per U like MURAL
    "team": ("mural", "team-default"),
    "scr": ("scr", "scr-default"),
}
# the algorithm whose model card a name loads (nsd and oo run MURAL's trained UAV policy)
MODEL_ALGORITHM = {"mural": "mural", "nsd": "mural", "oo": "mural", "team": "team", "scr": "scr"}


def _models_root() -> Path:
    """Where the committed models are: $WPMEC_MODELS, else the source checkout's models/ (an
    editable install), else ./models (a colcon install run from the repository root)."""
    import os
    if os.environ.get("WPMEC_MODELS"):
        return Path(os.environ["WPMEC_MODELS"])
    checkout = Path(__file__).resolve().parents[4] / "models"
    return checkout if checkout.is_dir() else Path.cwd() / "models"


REPO_MODELS = _models_root()


def algorithm_names() -> list[str]:
    return list(ALGORITHMS)


def default_model_dir(cfg: WpmecConfig, default: str = "mural-default") -> Path:
    """The committed model for the scenario's U: models/<alg>-default (U = 4) or <alg>-u<U>.

    One model per U (distral/networks.py): the default directory when its card's U is the
    scenario's, else models/<alg>-u<U> (alg = mural, team or scr; load_model then checks it
    like any other).
    """
    import json
    base = REPO_MODELS / default
    try:
        trained_u = json.loads((base / "card.json").read_text())["config"]["world"]["num_uavs"]
    except (OSError, ValueError, KeyError, TypeError):
        trained_u = None
    if trained_u == cfg.world.num_uavs:
        return base
    prefix = default[:-len("-default")] if default.endswith("-default") else default
    return REPO_MODELS / f"{prefix}-u{cfg.world.num_uavs}"


def make_algorithm(name: str, cfg: WpmecConfig, model_dir: str | Path | None = None):
    """(policy, device_scheduler) for the algorithm ``name``."""
    if name not in ALGORITHMS:
        raise ValueError(f"algorithm {name!r}: expected one of {', '.join(ALGORITHMS)}")
    side, default = ALGORITHMS[name]
    if name == "greedy":
        policy = GreedyPolicy()
    elif name == "random":
        policy = RandomPolicy()
    else:  # learned: MURAL's UAV policy, greedy in pi_u (distral/policy.py), or TEAM / SCR
        from .distral.model_io import ModelError, load_model
        from .distral.policy import MuralPolicy
        alg = MODEL_ALGORITHM[name]
        if model_dir is None:
            model_dir = default_model_dir(cfg, default)
            if not Path(model_dir).is_dir():
                train = "wpmec train" + ("" if alg == "mural" else f" --algorithm {alg}")
                raise ModelError(f"{model_dir}: no such model directory: algorithm {name!r} "
                                 f"has no model for U = {cfg.world.num_uavs} (train "
                                 f"it with `{train} --uavs {cfg.world.num_uavs} --out "
                                 f"{model_dir}`, or pass a model directory)")
        agent, hp, _ = load_model(model_dir, cfg, alg)
        policy = MuralPolicy(agent, hp, mode="greedy", name=name)
    return policy, make_device_scheduler(side)
