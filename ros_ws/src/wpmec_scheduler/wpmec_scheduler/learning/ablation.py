"""The ablation of MURAL's switches beyond the paper: each change off, at the same budget.

The base is a trained model's hyperparameters (``models/mural-default``: the switch set it was
trained with). Every switch group of ``SWITCHES`` that the base turns on gives one variant with
that group back at the paper's value (the others as in the base), and ``paper`` turns them all
off; every variant keeps the base's budget (episodes, networks, learning rate), so a row says
what that one change buys. Each variant is trained with the same training seeds
(``seeds.train_seeds``: resumable, one directory per variant) and every seed's model is
evaluated on the same held-out seeds (1000+, greedy policy, MURAL's device side), as the
experiments evaluate; the base row is the committed model's own seeds, not retrained.
"""
from __future__ import annotations

import json
import re
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from wpmec_sim.config import WpmecConfig, from_dict, make_config
from wpmec_sim.metrics import summarize

from ..algorithms import make_algorithm
from ..distral.config import DistralConfig
from ..rollout import run_headless
from .seeds import seed_model_dirs, train_seeds

#: switch group -> the fields it sets, at the paper's values (DistralConfig's defaults)
SWITCHES = {
    "difference reward": ("reward",),
    "mu 25": ("mu",),
    "sequential decisions": ("others_beta", "decision_order"),   # the order needs them
    "service order": ("decision_order",),
    "service features": ("service_features",),
    "model prior": ("model_prior",),
    "acted s'": ("next_observation",),
    "lr schedule": ("lr_schedule", "lr_final"),
    "speed switches": ("update_every", "train_max_rounds", "validate_batched"),
}
PAPER = DistralConfig()
BASE_NAME = "switch set (the base model's own seeds)"
PAPER_NAME = "paper settings (every switch off)"


@dataclass(frozen=True)
class Variant:
    name: str
    hp: DistralConfig
    off: tuple[str, ...]   # the switch groups turned off against the base


def variants(base: DistralConfig) -> list[Variant]:
    """The base, one variant per switch group that the base turns on, and the paper's."""
    paper_of = {f.name: getattr(PAPER, f.name) for f in fields(DistralConfig)}
    on = [g for g, names in SWITCHES.items()
          if any(getattr(base, n) != paper_of[n] for n in names)]
    out = [Variant(BASE_NAME, base, ())]
    for g in on:
        out.append(Variant(f"without {g}", replace(base, **{n: paper_of[n] for n in SWITCHES[g]}),
                           (g,)))
    if len(on) > 1:
        out.append(Variant(PAPER_NAME, replace(
            base, **{n: paper_of[n] for g in on for n in SWITCHES[g]}), tuple(on)))
    return out


def slug(name: str) -> str:
    """A variant's directory name (and ``--only`` name): 'without-difference-reward'."""
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def evaluate_model(model_dir: Path, cfg: WpmecConfig, seeds: list[int], slots: int) -> dict:
    """The greedy policy of one model on the held-out seeds: per-seed efficiency, servers and
    violations (MURAL's device side)."""
    policy, side = make_algorithm("mural", cfg, model_dir)
    eff, servers, viol = [], [], []
    for s in seeds:
        slot_rows = run_headless(cfg, policy, side, slots, seed=int(s))[0]
        summary = summarize(slot_rows)
        eff.append(summary["efficiency_mbit_per_j"])
        viol.append(summary["uav_violations"])
        servers.append(float(np.mean([x["n_type1_uavs"] for x in slot_rows])))
    return {"efficiency_per_seed": eff, "efficiency": float(np.mean(eff)),
            "servers_per_slot": float(np.mean(servers)), "violations_per_run": float(np.mean(viol))}


def run_ablation(base_model: Path, out: Path, training_seeds: list[int], eval_seeds: list[int],
                 slots: int, workers: int = 1, only: list[str] | None = None, log=print) -> dict:
    """Train the variants (resumable), evaluate every seed's model, write ``out/ablation.json``
    and ``out/ablation.md``; return the document."""
    card = json.loads((base_model / "card.json").read_text())
    cfg = make_config(card["config"])
    base = from_dict(DistralConfig, card["hyperparameters"])
    cache_file = out / "evaluations.json"
    out.mkdir(parents=True, exist_ok=True)
    cache = json.loads(cache_file.read_text()) if cache_file.exists() else {}
    kept = _earlier_rows(out / "ablation.json", base_model, training_seeds, eval_seeds, slots)
    rows = []
    for v in variants(base):
        if only and v.name != BASE_NAME and slug(v.name) not in only:
            if v.name in kept:   # a row of an earlier run in this directory stays in the table
                rows.append(kept[v.name])
            continue
        if v.name == BASE_NAME:
            dirs = seed_model_dirs(base_model)
        else:
            d = out / slug(v.name)
            log(f"{v.name}: training seeds {training_seeds} -> {d}")
            train_seeds(cfg, v.hp, d, training_seeds, workers=workers, log=log,
                        evaluate_after=False)
            dirs = seed_model_dirs(d)
        per_seed = {}
        for d in dirs:
            model_card = json.loads((d / "card.json").read_text())
            key = f"{model_card['weights_digest']}_{eval_seeds[0]}x{len(eval_seeds)}_n{slots}"
            if key not in cache:
                cache[key] = evaluate_model(d, cfg, eval_seeds, slots)
                cache_file.write_text(json.dumps(cache, indent=1) + "\n")
            per_seed[str(model_card["seed"])] = {
                **cache[key], "wall_time_s": model_card["training"]["wall_time_s"]}
        effs = [r["efficiency"] for r in per_seed.values()]
        rows.append({"variant": v.name, "off": list(v.off), "per_seed": per_seed,
                     "efficiency_mean": float(np.mean(effs)),
                     "efficiency_std_training_seeds": float(np.std(effs, ddof=1))
                     if len(effs) > 1 else 0.0,
                     "servers_per_slot": float(np.mean([r["servers_per_slot"]
                                                        for r in per_seed.values()])),
                     "violations_per_run": float(np.mean([r["violations_per_run"]
                                                          for r in per_seed.values()])),
                     "train_s_mean": float(np.mean([r["wall_time_s"]
                                                    for r in per_seed.values()]))})
    doc = {"base_model": str(base_model), "eval_seeds": eval_seeds, "slots": slots,
           "training_seeds": training_seeds, "rows": rows}
    (out / "ablation.json").write_text(json.dumps(doc, indent=1) + "\n")
    (out / "ablation.md").write_text(markdown(doc) + "\n")
    return doc


def _earlier_rows(path: Path, base_model: Path, training_seeds: list[int],
                  eval_seeds: list[int], slots: int) -> dict:
    """The rows of an earlier ``ablation.json`` by variant, where it was made with the same
    base, training seeds and evaluation (else none: its numbers would not compare)."""
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
        same = (Path(doc["base_model"]).resolve() == Path(base_model).resolve()
                and doc["training_seeds"] == list(training_seeds)
                and doc["eval_seeds"] == list(eval_seeds) and doc["slots"] == slots)
        return {r["variant"]: r for r in doc["rows"]} if same else {}
    except (ValueError, KeyError, TypeError):
        return {}   # unreadable: the table is rebuilt from this run's rows


def markdown(doc: dict) -> str:
    base = doc["rows"][0]["efficiency_mean"] if doc["rows"] else float("nan")
    seeds = doc["eval_seeds"]
    lines = [f"Held-out seeds {seeds[0]}-{seeds[-1]} x {doc['slots']} slots, greedy policy; "
             f"mean over training seeds (± their std; each seed's efficiency is its mean over "
             f"the held-out seeds); the same budget for every row.", "",
             "| variant | training seeds | efficiency (Mbit/J) | vs switch set | per seed | "
             "UAVs serving | violations / run | train s / seed |",
             "|---|---|---|---|---|---|---|---|"]
    for r in doc["rows"]:
        per = " / ".join(f"{x['efficiency']:.2f}" for x in r["per_seed"].values())
        lines.append(f"| {r['variant']} | {len(r['per_seed'])} | {r['efficiency_mean']:.2f} ± "
                     f"{r['efficiency_std_training_seeds']:.2f} | "
                     f"{r['efficiency_mean'] - base:+.2f} | {per} | {r['servers_per_slot']:.2f} "
                     f"| {r['violations_per_run']:.1f} | {r['train_s_mean']:.0f} |")
    return "\n".join(lines)
