"""The model directory: ``weights.pt`` (a state_dict) and ``card.json`` (what it is), loaded safely.

A model directory holds

- ``weights.pt``: the agent's ``state_dict()`` written by ``torch.save``: tensors only;
- ``card.json``: ``format`` (``wpmec-model/1``), ``algorithm`` (``mural``, or the learned
  baselines ``team`` and ``scr``, which share the format and the loader), the observation
  encoding tag, the full scenario configuration, the hyperparameters, the seed, the training
  wall time, episodes to convergence, the evaluation, library versions;
- ``training_log.csv`` and ``training_curve.png`` (written by ``train.py``, not needed to load).

``load_model`` reads the weights with ``torch.load(weights_only=True)``, which unpickles tensors
and plain containers only and refuses anything else *before* running it, and refuses with one
``ModelError`` line: a directory without a card, a card of another format or algorithm, weights
that are missing, truncated, corrupt, a pickle that carries code or not a state_dict, and
weights or a scenario that disagree with the card (another U, other network shapes).
"""
from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import torch

from wpmec_sim.config import ConfigError, WpmecConfig, from_dict, validate

from ..models import ModelError
from .agent import DistralAgent
from .config import DistralConfig

FORMAT = "wpmec-model/1"
ALGORITHM = "mural"
OBSERVATION = "egocentric-logpolar/2"
WEIGHTS, CARD = "weights.pt", "card.json"


def save_model(out_dir: str | Path, agent, card: dict, algorithm: str = ALGORITHM) -> Path:
    """Write ``weights.pt`` and ``card.json`` (format, algorithm and observation tags added)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    torch.save(agent.state_dict(), out / WEIGHTS)
    full = {"format": FORMAT, "algorithm": algorithm, "observation": OBSERVATION, **card}
    (out / CARD).write_text(json.dumps(full, indent=1, sort_keys=False) + "\n")
    return out


def _alg_option(algorithm: str) -> str:
    return "" if algorithm == "mural" else f" --algorithm {algorithm}"


def read_card(model_dir: str | Path, algorithm: str = ALGORITHM) -> dict:
    """The card of a model directory, checked for this project's format and algorithm."""
    d = Path(model_dir)
    if not d.is_dir():
        raise ModelError(f"{d}: no such model directory (train one with "
                         f"`wpmec train{_alg_option(algorithm)} --out {d}`; one model per U)")
    path = d / CARD
    if not path.is_file():
        raise ModelError(f"{d}: not a model directory (no {CARD}); train one with `wpmec train`")
    try:
        card = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelError(f"{path}: not a readable JSON model card ({exc})") from None
    if not isinstance(card, dict) or card.get("format") != FORMAT:
        got = card.get("format") if isinstance(card, dict) else type(card).__name__
        raise ModelError(f"{path}: not a wpmec model card (format {got!r}, expected {FORMAT!r})")
    if card.get("algorithm") != algorithm:
        raise ModelError(f"{path}: a model of algorithm {card.get('algorithm')!r}, expected "
                         f"{algorithm!r}")
    if card.get("observation") != OBSERVATION:
        raise ModelError(f"{path}: observation encoding {card.get('observation')!r}, this code "
                         f"reads {OBSERVATION!r}")
    return card


def _card_section(card: dict, key: str, cls, what: str, where: str):
    """The validated ``cls`` in ``card[key]``; ModelError naming ``what`` otherwise."""
    try:
        value = from_dict(cls, card.get(key))
        validate(value)
    except (ConfigError, TypeError) as exc:
        raise ModelError(f"{where}: bad {what} ({exc})") from None
    return value


def card_hyperparameters(card: dict, where: str = CARD) -> DistralConfig:
    return _card_section(card, "hyperparameters", DistralConfig, "hyperparameters", where)


def card_scenario(card: dict, where: str = CARD) -> WpmecConfig:
    return _card_section(card, "config", WpmecConfig, "scenario configuration", where)


def load_weights(path: Path) -> dict:
    """A state_dict of tensors, via ``torch.load(weights_only=True)``; ModelError otherwise."""
    if not path.is_file():
        raise ModelError(f"{path}: missing weights file")
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"{path}: refused, not a plain tensor state_dict (it may carry code; "
                         f"torch.load weights_only=True stopped before running it: {first})"
                         ) from None
    except (RuntimeError, EOFError, OSError, ValueError, zipfile.BadZipFile, KeyError,
            AttributeError, ImportError, TypeError, IndexError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ModelError(f"{path}: corrupt or truncated weights file ({first})") from None
    if not isinstance(state, dict) or not state or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        raise ModelError(f"{path}: not a state_dict (expected a mapping of names to tensors, "
                         f"got {type(state).__name__})")
    return state


def load_model(model_dir: str | Path, cfg: WpmecConfig | None = None,
               algorithm: str = ALGORITHM, make_agent=DistralAgent):
    """(agent, hyperparameters, card) of a model directory; ``cfg``: the scenario it must fit;
    ``algorithm``: the one its card must name; ``make_agent(num_uavs, hp)``: its networks
    (MURAL's by default; ``algorithms.load_model`` passes each algorithm's own)."""
    d = Path(model_dir)
    card = read_card(d, algorithm)
    where = str(d / CARD)
    hp = card_hyperparameters(card, where)
    trained = card_scenario(card, where)
    num_uavs = trained.world.num_uavs
    if cfg is not None and cfg.world.num_uavs != num_uavs:
        raise ModelError(f"{d}: trained for U = {num_uavs} UAVs, the scenario has U = "
                         f"{cfg.world.num_uavs} (one model per U: train one with "
                         f"`wpmec train{_alg_option(algorithm)} --uavs {cfg.world.num_uavs}`)")
    state = load_weights(d / WEIGHTS)
    agent = make_agent(num_uavs, hp)
    try:
        agent.load_state_dict(state, strict=True)
    except RuntimeError as exc:
        detail = " ".join(str(exc).split())
        raise ModelError(f"{d / WEIGHTS}: weights do not fit the networks that {CARD} describes "
                         f"(U = {num_uavs}, hidden = {hp.hidden}, layers = {hp.layers}): "
                         f"{detail[:300]}") from None
    agent.eval()
    return agent, hp, card
