"""Several training seeds of one learned algorithm, and which one is kept.

A learned result counts when it holds over training seeds (model.md section 9), so a committed
model directory is trained once per seed, each into ``OUT/seeds/seed<k>/`` (a complete model
directory of its own), and one of them is kept in ``OUT/`` itself by a stated rule:

    SELECTION_RULE: the seed with the highest mean validation reward per slot of its selected
    checkpoint (``training.best_validation.reward_per_slot``, the algorithm's own reward on the
    validation seeds 900000+), ties to the lowest seed; with ``select_max_violations`` >= 0 the
    seeds whose selected checkpoint kept within that many violations per validation episode
    rank first (the checkpoints' own key, ``train.selection_key``). The evaluation seeds (1000+)
    play no part.

The kept directory's card adds ``training_seeds``: every seed's validation and held-out
evaluation, the rule and the kept seed, so the spread over training seeds is on record; the
experiments run every seed's model (``seed_model_dirs``).
"""
from __future__ import annotations

import json
import shutil
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from wpmec_sim.config import WpmecConfig, from_dict, make_config, to_dict

from ..distral.config import DistralConfig
from ..distral.model_io import CARD
from .train import selection_key, train

SELECTION_RULE = ("highest mean validation reward per slot of the selected checkpoint "
                  "(training.best_validation.reward_per_slot, validation seeds 900000+), ties to "
                  "the lowest seed; with select_max_violations >= 0 the seeds whose checkpoint "
                  "kept within that many violations per validation episode first; the "
                  "evaluation seeds play no part")
SEEDS_DIR = "seeds"


def seed_dir(out: str | Path, seed: int) -> Path:
    return Path(out) / SEEDS_DIR / f"seed{seed}"


def seed_model_dirs(model_dir: str | Path) -> list[Path]:
    """The per-seed model directories of a model trained with several seeds (sorted by seed), or
    [model_dir] itself for a model trained once."""
    d = Path(model_dir) / SEEDS_DIR
    found = sorted((p for p in d.glob("seed*") if (p / CARD).is_file()),
                   key=lambda p: int(p.name[4:]) if p.name[4:].isdigit() else -1)
    return found or [Path(model_dir)]


def _train_one(cfg_dict: dict, hp_dict: dict, out: str, algorithm: str,
               evaluate_after: bool) -> dict:
    """One seed in a worker process (quiet): its card."""
    return train(make_config(cfg_dict), from_dict(DistralConfig, hp_dict), out, progress=False,
                 log=lambda m: None, algorithm=algorithm, evaluate_after=evaluate_after)


def finished_card(directory: Path, job: tuple) -> dict | None:
    """The card of a seed already trained in ``directory`` with exactly this job's scenario,
    hyperparameters and algorithm (an interrupted multi-seed run resumes), else None."""
    cfg_dict, hp_dict, _, algorithm, evaluate_after = job
    try:
        card = json.loads((directory / CARD).read_text())
    except (OSError, ValueError):
        return None
    same = (card.get("config") == cfg_dict and card.get("hyperparameters") == hp_dict
            and card.get("algorithm") == algorithm and "weights_digest" in card
            and ("evaluation" in card or not evaluate_after))
    return card if same else None


def selected_seed(cards: dict[int, dict], hp: DistralConfig | None = None) -> int:
    """SELECTION_RULE over {seed: card} (``hp``: the select_max_violations that trained them)."""
    def score(seed):
        best = cards[seed]["training"].get("best_validation")
        return selection_key(hp or DistralConfig(), best) if best else (False, float("-inf"))
    return max(sorted(cards), key=score)


def train_seeds(cfg: WpmecConfig, hp: DistralConfig, out: str | Path, seeds: list[int], *,
                algorithm: str = "mural", workers: int = 1, log=print, command: str = "",
                evaluate_after: bool = True) -> dict:
    """Train ``algorithm`` once per scenario seed in ``seeds`` (``cfg.world.seed`` replaced),
    keep one by SELECTION_RULE in ``out`` and return the kept card."""
    if len(set(seeds)) != len(seeds) or not seeds:
        raise ValueError(f"training seeds {seeds}: expected distinct seeds")
    out = Path(out)
    jobs = {s: (to_dict(cfg.replace(world__seed=s)), to_dict(hp), str(seed_dir(out, s)),
                algorithm, evaluate_after) for s in seeds}
    cards = {s: c for s, c in ((s, finished_card(seed_dir(out, s), job)) for s, job in jobs.items())
             if c is not None}
    for s in cards:
        log(f"seed {s}: already trained with these settings, kept ({_line(cards[s])})")
    jobs = {s: job for s, job in jobs.items() if s not in cards}
    if workers > 1:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {s: pool.submit(_train_one, *job) for s, job in jobs.items()}
            for s, fut in futures.items():
                cards[s] = fut.result()
                log(f"seed {s}: {_line(cards[s])}")
    else:
        for s, job in jobs.items():
            cards[s] = _train_one(*job)
            log(f"seed {s}: {_line(cards[s])}")
    kept = selected_seed(cards, hp)
    for f in seed_dir(out, kept).iterdir():        # the kept seed's files, the seeds/ kept too
        target = out / f.name
        if f.is_dir():
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(f, target)
        else:
            shutil.copy2(f, target)
    card = json.loads((out / CARD).read_text())
    card["name"] = out.name
    card["training_seeds"] = {
        "rule": SELECTION_RULE, "kept": kept, "seeds": seeds, "command": command,
        "per_seed": {str(s): {"weights_digest": c["weights_digest"],
                              "wall_time_s": c["training"]["wall_time_s"],
                              "best_validation": c["training"].get("best_validation"),
                              "evaluation": _evaluation_means(c)}
                     for s, c in cards.items()}}
    (out / CARD).write_text(json.dumps(card, indent=1) + "\n")
    return card


def _evaluation_means(card: dict) -> dict | None:
    ev = card.get("evaluation")
    if not ev:
        return None
    own = ev["scores"][next(iter(ev["scores"]))]
    return {k: v["mean"] for k, v in own.items()}


def _line(card: dict) -> str:
    t = card["training"]
    b = t.get("best_validation", {})
    return (f"{t['wall_time_s']:.0f} s, validation reward {b.get('reward_per_slot')}, "
            f"efficiency {b.get('efficiency_mbit_per_j')} Mbit/J")
