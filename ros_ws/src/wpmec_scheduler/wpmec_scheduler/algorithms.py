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
}

REPO_MODELS = Path(__file__).resolve().parents[4] / "models"


def algorithm_names() -> list[str]:
    return list(ALGORITHMS)


def make_algorithm(name: str, cfg: WpmecConfig, model_dir: str | Path | None = None):
    """(policy, device_scheduler) for the algorithm ``name``."""
    if name not in ALGORITHMS:
        raise ValueError(f"algorithm {name!r}: expected one of {', '.join(ALGORITHMS)}")
    side, _ = ALGORITHMS[name]
    if name == "greedy":
        policy = GreedyPolicy()
    elif name == "random":
        policy = RandomPolicy()
    return policy, make_device_scheduler(side)
