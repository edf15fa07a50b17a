"""MURAL vs random vs greedy on held-out scenario seeds, with the spread over seeds.

Each algorithm runs ``slots`` slots of each held-out seed (1000-1004 by default; training draws
its scenarios from seeds >= 1e6, so none is shared) through ``run_headless``, one environment at
a time, so that a seed's run does not depend on which others share its batch. All three get the
same device side (the one MURAL was trained with), so the table compares UAV policies only. The
baselines are the registry's (``algorithms.make_algorithm``), untuned. MURAL acts greedily
(``MuralPolicy`` mode ``greedy``).

Per run: the paper's averages (model.md section 5): efficiency (Mbit/J, mean of per-slot eta),
bits per slot, energy per slot, UAV energy violations. Per algorithm: mean and sample standard
deviation over seeds, and, against greedy, the mean and std of the per-seed difference (paired
by seed, which removes most of the scenario-to-scenario spread).
"""
from __future__ import annotations

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.metrics import summarize

from ..algorithms import make_algorithm
from ..device_side import make_device_scheduler
from ..rollout import run_headless

METRICS = {  # key in the run summary -> (column title, factor)
    "efficiency_mbit_per_j": ("efficiency (Mbit/J)", 1.0),
    "bits_per_slot": ("bits (Mbit/slot)", 1e-6),
    "energy_per_slot_j": ("energy (J/slot)", 1.0),
    "uav_violations": ("UAV violations (per run)", 1.0),
}


def run_seeds(cfg: WpmecConfig, policy, device_scheduler, seeds: list[int],
              slots: int) -> list[dict]:
    """The run summary of each seed."""
    return [summarize(run_headless(cfg, policy, device_scheduler, slots, num_envs=1,
                                   seed=int(s))[0]) for s in seeds]


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"mean": float(v.mean()), "std": float(v.std(ddof=1)) if len(v) > 1 else 0.0,
            "per_seed": v.tolist()}


def evaluate(cfg: WpmecConfig, mural_policy, device_side: str, seeds: list[int],
             slots: int, name: str = "mural", baseline_side: str | None = None) -> dict:
    """Scores of MURAL (or the learned baseline ``name``: team, scr), random and greedy on
    ``seeds`` (see the module docstring). ``baseline_side``: the device side of random and greedy
    when it is not ``device_side`` (SCR runs its own; random and greedy keep MURAL's)."""
    scheduler = make_device_scheduler(device_side)
    other = scheduler if baseline_side in (None, device_side) else make_device_scheduler(
        baseline_side)
    learned = name
    policies = {name: mural_policy,
                "random": make_algorithm("random", cfg)[0],
                "greedy": make_algorithm("greedy", cfg)[0]}
    runs = {n: run_seeds(cfg, p, scheduler if n == name else other, seeds, slots)
            for n, p in policies.items()}
    table = {}
    for name, summaries in runs.items():
        row = {}
        for key, (_, factor) in METRICS.items():
            row[key] = _stats([s[key] * factor for s in summaries])
        table[name] = row
    paired = {}
    for n in (learned, "random"):
        paired[n] = {key: _stats(np.subtract(table[n][key]["per_seed"],
                                             table["greedy"][key]["per_seed"]))
                     for key in METRICS}
    return {"seeds": [int(s) for s in seeds], "slots": int(slots), "device_side": device_side,
            "mural_mode": getattr(mural_policy, "mode", "greedy"), "scores": table,
            "minus_greedy": paired, "markdown": markdown_table(table, paired, seeds, slots)}


def markdown_table(table: dict, paired: dict, seeds, slots) -> str:
    """The evaluation as a markdown table: mean ± std over seeds."""
    head = "| algorithm | " + " | ".join(t for t, _ in METRICS.values()) + " |"
    lines = [f"Held-out seeds {seeds[0]}-{seeds[-1]} ({len(seeds)} seeds x {slots} slots), "
             f"mean ± std over seeds", "", head, "|---" * (len(METRICS) + 1) + "|"]
    for name, row in table.items():
        cells = [f"{row[k]['mean']:.3f} ± {row[k]['std']:.3f}" for k in METRICS]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for name, row in paired.items():
        cells = [f"{row[k]['mean']:+.3f} ± {row[k]['std']:.3f}" for k in METRICS]
        lines.append(f"| {name} − greedy (paired) | " + " | ".join(cells) + " |")
    return "\n".join(lines)
