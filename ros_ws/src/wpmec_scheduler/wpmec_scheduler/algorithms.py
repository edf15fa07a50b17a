"""Every algorithm of model.md section 8, stated once: one ``AlgorithmSpec`` per name.

An algorithm is a UAV side and a device side. A UAV side is either a plain policy class (greedy,
random, and the two reference policies lookahead and rotation) or a learned one: a module that
supplies the networks, the learner and the reward to the shared training loop
(``learning/train.py``) and whose trained weights live in ``models/<model>-default`` /
``models/<model>-u<U>`` (and, where trained, one per point of the M and AP sweeps: ``models.py``).
NSD and OO run MURAL's trained UAV policy with other device sides.

Adding an algorithm is one entry here plus its own module. The learned modules import torch, so
they are named by module path and imported when used (``AlgorithmSpec.learned_module``): this
table, ``wpmec --help`` and the torch-free algorithms do not load torch.
"""
from __future__ import annotations

import importlib
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

from wpmec_sim.config import WpmecConfig

from .baselines.greedy import GreedyPolicy
from .baselines.lookahead import LookaheadPolicy
from .baselines.random_policy import RandomPolicy
from .baselines.rotation import RotationPolicy
from .device_side import make_device_scheduler
from .models import ModelError, default_model_dir


@dataclass(frozen=True)
class AlgorithmSpec:
    """One algorithm: what decides the UAVs, what decides the devices, and how it is trained."""
    name: str
    label: str                 # for tables and plots
    uav_side: str              # one line: what decides beta and the waypoints
    device_side: str           # device_side.DEVICE_SIDES
    policy: type | None = None  # a policy class (no training), or None for a learned UAV side
    model: str | None = None    # learned: the algorithm whose trained model runs the UAV side
    learner: str | None = None  # trainable: module supplying make_agent, make_learner, rewards,
    #                             validation_reward and training_device_side

    @property
    def trainable(self) -> bool:
        return self.learner is not None

    def learned_module(self) -> ModuleType:
        """The module of a trainable algorithm (imports torch)."""
        if self.learner is None:
            raise ValueError(f"algorithm {self.name!r} is not trained")
        return importlib.import_module(self.learner)


SPECS = (
    AlgorithmSpec("mural", "MURAL", "Distral multi-task soft Q (trained)", "mural",
                  model="mural", learner="wpmec_scheduler.distral.learned"),
    AlgorithmSpec("nsd", "NSD", "MURAL's trained UAV policy", "nsd", model="mural"),
    AlgorithmSpec("oo", "OO", "MURAL's trained UAV policy", "oo", model="mural"),
    AlgorithmSpec("team", "TEAM", "independent DQN per UAV, reward minus own flight energy "
                  "(trained)", "mural", model="team", learner="wpmec_scheduler.baselines.team"),
    AlgorithmSpec("scr", "SCR", "one shared DQN, reward computed bits (trained)", "scr",
                  model="scr", learner="wpmec_scheduler.baselines.scr"),
    AlgorithmSpec("greedy", "greedy", "serve from the centroid of the nearest devices, charge "
                  "below 25 %", "mural", policy=GreedyPolicy),
    AlgorithmSpec("random", "random", "uniform random actions", "mural", policy=RandomPolicy),
    AlgorithmSpec("lookahead", "lookahead", "one-step search with the exact slot model "
                  "(reference)", "mural", policy=LookaheadPolicy),
    AlgorithmSpec("rotation", "rotation", "one UAV serves, the fullest, hand over below 40 J "
                  "(reference)", "mural", policy=RotationPolicy),
)
ALGORITHMS: dict[str, AlgorithmSpec] = {s.name: s for s in SPECS}
TRAINABLE = tuple(s.name for s in SPECS if s.trainable)


def algorithm_names() -> list[str]:
    return list(ALGORITHMS)


def spec(name: str) -> AlgorithmSpec:
    """The spec of ``name``; ValueError naming the choices otherwise."""
    try:
        return ALGORITHMS[name]
    except KeyError:
        raise ValueError(f"algorithm {name!r}: expected one of {', '.join(ALGORITHMS)}") from None


def make_policy(name: str, cfg: WpmecConfig, model_dir: str | Path | None = None):
    """The UAV policy of ``name``; a learned one loads ``model_dir`` (default: the committed
    model for the scenario's U), greedy in pi_u (``distral/policy.py``)."""
    s = spec(name)
    if s.policy is not None:
        return s.policy()
    committed = model_dir is None
    if committed:
        model_dir = default_model_dir(cfg, s.model)
    if not Path(model_dir).is_dir():
        train = "wpmec train" + ("" if s.model == "mural" else f" --algorithm {s.model}")
        whose = (f": algorithm {name!r} has no model for U = {cfg.world.num_uavs}"
                 if committed else "")
        raise ModelError(f"{model_dir}: no such model directory{whose} (train it with `{train} "
                         f"--uavs {cfg.world.num_uavs} --out {model_dir}`"
                         + (", or pass a model directory)" if committed else ")"))
    from .distral.policy import MuralPolicy   # torch: only when a learned side runs
    from .distral.model_io import card_scenario
    agent, hp, card = load_model(model_dir, cfg, s.model)
    # the reward it was trained with (the card's scenario, validated by load_model)
    return MuralPolicy(agent, hp, mode="greedy", name=name, model_dir=str(model_dir),
                       reward=card_scenario(card).reward)


def load_model(model_dir: str | Path, cfg: WpmecConfig | None = None, name: str = "mural"):
    """(agent, hyperparameters, card) of a model directory of the trainable algorithm ``name``,
    checked against its card and the scenario (``distral/model_io.load_model``)."""
    from .distral import model_io   # torch: only when a model is loaded
    return model_io.load_model(model_dir, cfg, name,
                               make_agent=spec(name).learned_module().make_agent)


def make_algorithm(name: str, cfg: WpmecConfig, model_dir: str | Path | None = None):
    """(policy, device_scheduler) for the algorithm ``name``."""
    return make_policy(name, cfg, model_dir), make_device_scheduler(spec(name).device_side)
