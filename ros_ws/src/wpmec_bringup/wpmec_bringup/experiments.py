"""``wpmec experiments``: the sweeps of model.md section 9 for every algorithm of section 8.

Average efficiency (Mbit/J), bits and energy against the number of devices, of APs and of UAVs,
over several held-out seeds; execution time per slot against M; convergence of the learned
algorithms (from their model cards). Runs headless in parallel over the cores, caches every
finished run (an interrupted sweep resumes), and writes ``runs.csv``, PNG plots (one panel per
metric, one line per algorithm, mean +- std over seeds as a band) and ``results.md``.
"""
from __future__ import annotations

import csv
import hashlib
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from wpmec_scheduler.algorithms import ALGORITHMS, make_algorithm
from wpmec_scheduler.learning.seeds import SEEDS_DIR, seed_dir, seed_model_dirs
from wpmec_scheduler.models import REPO_MODELS, ModelError, default_model_dir
from wpmec_scheduler.policy import single_thread_inference
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import WpmecConfig, make_config, to_dict
from wpmec_sim.metrics import WALL_TIME_KEYS, summarize

from .graph import Graph, RunOptions, free_domain_id
from .readme_blocks import replace_block

# Held-out evaluation seeds 1000+: training episodes use 1e6 (seed + 1) + e and validation
# 900000+ (distral/config.py), so the three never overlap.
SEED_BASE = 1000

FULL = {
    "devices": ("world.num_devices", [20, 40, 60, 80, 100]),
    "aps": ("world.num_aps", [4, 5, 6, 7, 8, 9]),
    "uavs": ("world.num_uavs", [4, 5, 6, 7, 8]),
}
QUICK = {
    "devices": ("world.num_devices", [20, 40]),
    "aps": ("world.num_aps", [4, 6]),
    "uavs": ("world.num_uavs", [4, 5]),
}
METRICS = (("efficiency_mbit_per_j", "average efficiency (Mbit/J)", 1.0),
           ("bits_per_slot", "average bits per slot (Mbit)", 1e-6),
           ("energy_per_slot_j", "average energy per slot (J)", 1.0))
ROW_METRICS = tuple(m for m, _, _ in METRICS) + ("uav_violations", "uavs_serving_per_slot")


@dataclass(frozen=True)
class Point:
    algorithm: str
    sweep: str
    value: int
    seed: int
    slots: int
    training_seed: int = -1   # learned: the model of this training seed (-1: the model dir)

    def key(self, base: WpmecConfig, sweeps: dict) -> str:
        """Cache key of the run itself, so the default point shared by the three sweeps runs
        once: the algorithm, the point's full scenario, the slots and, for a learned one, the
        digest of the weights it runs (a retrained model is run again)."""
        cfg = point_config(base, sweeps, self)
        weights = model_digest(self.model_dir(cfg))
        return (f"v2_{self.algorithm}_{config_hash(cfg)}_n{self.slots}"
                + (f"_w{weights[:10]}" if weights else ""))

    def model_dir(self, cfg: WpmecConfig) -> Path | None:
        model = ALGORITHMS[self.algorithm].model
        if model is None:
            return None
        d = default_model_dir(cfg, model)
        return seed_dir(d, self.training_seed) if self.training_seed >= 0 else d


def model_digest(model_dir: Path | None) -> str:
    """The weights digest of a model's card ('' without a model or a digest)."""
    try:
        return json.loads((model_dir / "card.json").read_text()).get("weights_digest", "")
    except (OSError, ValueError, TypeError, AttributeError):
        return ""


def training_seeds_of(cfg: WpmecConfig, algorithm: str) -> list[int]:
    """The training seeds whose models a learned algorithm has for this scenario's U ([-1]: one
    model, or none, or not learned)."""
    model = ALGORITHMS[algorithm].model
    if model is None:
        return [-1]
    dirs = seed_model_dirs(default_model_dir(cfg, model))
    return [int(d.name[4:]) if d.parent.name == SEEDS_DIR else -1 for d in dirs]


def config_hash(cfg: WpmecConfig) -> str:
    return hashlib.sha256(json.dumps(to_dict(cfg), sort_keys=True).encode()).hexdigest()[:10]


def point_config(base: WpmecConfig, sweeps: dict, p: Point) -> WpmecConfig:
    key, _ = sweeps[p.sweep]
    return base.replace(**{key: p.value, "world.seed": p.seed})


def run_point(base: dict, sweeps: dict, p: Point) -> dict:
    """One headless run (in a worker process): the row of runs.csv."""
    single_thread_inference()
    cfg = point_config(make_config(base), sweeps, p)
    try:
        policy, side = make_algorithm(p.algorithm, cfg, p.model_dir(cfg))
    except ModelError as exc:  # e.g. no model trained for this U: reported, not invented
        return {**asdict(p), "missing": str(exc)}
    t0 = time.perf_counter()
    slots = run_headless(cfg, policy, side, p.slots)[0]
    wall = time.perf_counter() - t0
    s = summarize(slots)
    return {**asdict(p), "efficiency_mbit_per_j": s["efficiency_mbit_per_j"],
            "bits_per_slot": s["bits_per_slot"], "energy_per_slot_j": s["energy_per_slot_j"],
            "uav_violations": s["uav_violations"], "device_shortfalls": s["device_shortfalls"],
            "uavs_serving_per_slot": float(np.mean([x["n_type1_uavs"] for x in slots])),
            "decision_ms_per_slot": s.get("mean_decision_latency_ms", float("nan")),
            "wall_s": wall}


def run_sweeps(base: WpmecConfig, algorithms: list[str], sweeps: dict, seeds: int, slots: int,
               cache: Path, workers: int, progress=None) -> list[dict]:
    points = [Point(a, s, v, SEED_BASE + i, slots, ts) for s, (key, values) in sweeps.items()
              for v in values for a in algorithms
              for ts in training_seeds_of(base.replace(**{key: v}), a) for i in range(seeds)]
    keys = {p: p.key(base, sweeps) for p in points}
    cache.mkdir(parents=True, exist_ok=True)
    results: dict[str, dict] = {}
    for k in set(keys.values()):
        f = cache / f"{k}.json"
        if f.exists():
            results[k] = json.loads(f.read_text())
    todo = {}
    for p in points:  # one run per distinct key
        if keys[p] not in results:
            todo.setdefault(keys[p], p)
    if progress:
        progress.total = len(results) + len(todo)
        progress.update(len(results))
    base_dict = to_dict(base)
    if todo:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futs = {pool.submit(run_point, base_dict, sweeps, p): k for k, p in todo.items()}
            for fut in as_completed(futs):
                results[futs[fut]] = row = fut.result()
                if not row.get("missing"):  # a model trained later must be picked up
                    (cache / f"{futs[fut]}.json").write_text(json.dumps(row))
                if progress:
                    progress.update(1)
    # Every point gets its row (the shared default point appears in each sweep); "run" is the
    # cache key of the run it took.
    return [{**results[keys[p]], **asdict(p), "run": keys[p]} for p in points]


def time_per_slot(base: WpmecConfig, algorithms: list[str], values: list[int],
                  slots: int) -> list[dict]:
    """Execution time per slot (alternation: tau* + policy) against M, one process, in turn."""
    single_thread_inference()
    out = []
    for a in algorithms:
        for m in values:
            cfg = base.replace(**{"world.num_devices": m, "world.seed": SEED_BASE})
            try:
                policy, side = make_algorithm(a, cfg)
            except ValueError:  # no model for this scenario (reported in the sweeps)
                continue
            run_headless(cfg, policy, side, 3)  # warm-up (imports, first torch call)
            slots_m = run_headless(cfg, policy, side, slots)[0]
            lat = np.array([s["decision_latency_s"] for s in slots_m]) * 1e3
            out.append({"algorithm": a, "num_devices": m, "ms_per_slot": float(np.median(lat)),
                        "ms_per_slot_p90": float(np.percentile(lat, 90))})
    return out


def convergence(algorithms: list[str]) -> list[dict]:
    """Episodes and seconds to 95 % of the final plateau, from the committed model cards."""
    rows, seen = [], set()
    for a in algorithms:
        model = ALGORITHMS[a].model and f"{ALGORITHMS[a].model}-default"
        if model is None or model in seen:
            continue
        seen.add(model)
        try:
            card = json.loads((REPO_MODELS / model / "card.json").read_text())
        except (OSError, ValueError):
            continue
        tr = card.get("training", card)
        rows.append({"model": model, "algorithm": card.get("algorithm", a),
                     "episodes_to_convergence": tr.get("episodes_to_convergence"),
                     "seconds_to_convergence": tr.get("seconds_to_convergence"),
                     "training_wall_s": tr.get("wall_time_s", tr.get("training_time_s"))})
    return rows


def aggregate(rows: list[dict]) -> dict:
    """(sweep, value, algorithm) -> {metric: (mean, std over evaluation seeds, std over training
    seeds)} and n_training_seeds. The mean is over every run; the spread over evaluation seeds is
    the mean over training seeds of each one's std; the spread over training seeds is the std of
    their means (0 with one model). Runs that had no model are left out."""
    groups: dict = {}
    for r in rows:
        if r.get("missing"):
            continue
        key = (r["sweep"], r["value"], r["algorithm"])
        groups.setdefault(key, {}).setdefault(r.get("training_seed", -1), []).append(r)
    out = {}
    for k, by_seed in groups.items():
        entry = {"n_training_seeds": len(by_seed),
                 "per_training_seed": {ts: {m: float(np.mean([r[m] for r in v]))
                                            for m in ROW_METRICS} for ts, v in by_seed.items()}}
        for m in ROW_METRICS:
            means = [np.mean([r[m] for r in v]) for v in by_seed.values()]
            entry[m] = (float(np.mean([r[m] for v in by_seed.values() for r in v])),
                        float(np.mean([np.std([r[m] for r in v]) for v in by_seed.values()])),
                        float(np.std(means)))
        out[k] = entry
    return out


def plot(rows: list[dict], sweeps: dict, timing: list[dict], out: Path) -> list[Path]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    agg = aggregate(rows)
    algos = list(dict.fromkeys(r["algorithm"] for r in rows))
    files = []
    labels = {"devices": "number of devices M", "aps": "number of APs", "uavs": "number of UAVs U"}
    for sweep, (_, values) in sweeps.items():
        fig, axes = plt.subplots(1, 3, figsize=(15, 4))
        for ax, (metric, title, scale) in zip(axes, METRICS):
            for a in algos:
                xs = [v for v in values if (sweep, v, a) in agg]
                mean = np.array([agg[(sweep, v, a)][metric][0] for v in xs]) * scale
                std = np.array([agg[(sweep, v, a)][metric][1] for v in xs]) * scale
                ax.plot(xs, mean, marker="o", label=a)
                ax.fill_between(xs, mean - std, mean + std, alpha=0.15)
            ax.set_xlabel(labels[sweep])
            ax.set_title(title)
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=8)
        fig.tight_layout()
        f = out / f"sweep_{sweep}.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    if timing:
        fig, ax = plt.subplots(figsize=(6, 4))
        for a in algos:
            t = [r for r in timing if r["algorithm"] == a]
            ax.plot([r["num_devices"] for r in t], [r["ms_per_slot"] for r in t], marker="o",
                    label=a)
        ax.set_xlabel("number of devices M")
        ax.set_ylabel("execution time per slot (ms, median)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        f = out / "execution_time.png"
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(f)
    return files


def markdown(rows, sweeps, timing, conv, meta) -> str:
    agg = aggregate(rows)
    algos = list(dict.fromkeys(r["algorithm"] for r in rows))
    # the runs' own time: a rerun takes most from the cache, so its wall time says little
    distinct = {r["run"]: r.get("wall_s", 0.0) for r in rows if not r.get("missing")}
    lines = [f"Command: `{meta['command']}`  ", f"Seeds: {meta['seeds']}; {meta['slots']} slots "
             f"per run; this command's wall time {meta['wall_s']:.0f} s on {meta['cores']} cores "
             f"(finished runs come from the cache); the runs themselves took "
             f"{sum(distinct.values()):.0f} s of one core.", ""]
    for metric, title, scale in METRICS:
        for sweep, (key, values) in sweeps.items():
            lines += [f"**{title} vs {key}** (mean ± std over evaluation seeds; learned "
                      f"algorithms: (± std over training seeds, their number))", "",
                      "| " + key + " | " + " | ".join(algos) + " |",
                      "|---" * (len(algos) + 1) + "|"]
            for v in values:
                cells = [cell(agg.get((sweep, v, a)), metric, scale) for a in algos]
                lines.append(f"| {v} | " + " | ".join(cells) + " |")
            lines.append("")
    if timing:
        ms = sorted({r["num_devices"] for r in timing})
        lines += ["**Execution time per slot (ms, median; alternation of tau* and the policy)**",
                  "", "| algorithm | " + " | ".join(f"M={m}" for m in ms) + " |",
                  "|---" * (len(ms) + 1) + "|"]
        for a in algos:
            t = {r["num_devices"]: r["ms_per_slot"] for r in timing if r["algorithm"] == a}
            lines.append(f"| {a} | " + " | ".join(f"{t.get(m, float('nan')):.2f}" for m in ms)
                         + " |")
        lines.append("")
    lines += targets(agg, sweeps)
    missing = sorted({(r["algorithm"], r["sweep"], r["value"], r["missing"]) for r in rows
                      if r.get("missing")})
    if missing:
        lines += ["**Points not run (no trained model)**", ""]
        lines += [f"- {a} at {s}={v}: {why}" for a, s, v, why in missing] + [""]
    if conv:
        lines += ["**Convergence of the learned algorithms (from the model cards)**", "",
                  "| model | algorithm | episodes to 95 % of plateau | seconds | training wall s |",
                  "|---|---|---|---|---|"]
        for c in conv:
            lines.append(f"| {c['model']} | {c['algorithm']} | {c['episodes_to_convergence']} | "
                         f"{c['seconds_to_convergence']} | {c['training_wall_s']} |")
        lines.append("")
    return "\n".join(lines)


def cell(entry: dict | None, metric: str, scale: float = 1.0) -> str:
    if entry is None:
        return "–"
    m, s_eval, s_train = entry[metric]
    text = f"{m * scale:.2f} ± {s_eval * scale:.2f}"
    k = entry["n_training_seeds"]
    return text + (f" (± {s_train * scale:.2f}, {k})" if k > 1 else "")


def target_rows(agg: dict, sweeps: dict) -> list[dict]:
    """Issue 14's targets at every point, as measured: MURAL's mean over its training seeds at
    least the lookahead's efficiency minus 1 %; every training seed above rotation and greedy;
    at most 1 UAV violation per run. One dict per point that has all four algorithms."""
    eff = "efficiency_mbit_per_j"
    rows = []
    for sweep, (_, values) in sweeps.items():
        for v in values:
            m, la = agg.get((sweep, v, "mural")), agg.get((sweep, v, "lookahead"))
            ro, gr = agg.get((sweep, v, "rotation")), agg.get((sweep, v, "greedy"))
            if m is None or la is None or ro is None or gr is None:
                continue
            worst = min(x[eff] for x in m["per_training_seed"].values())
            viol = max(x["uav_violations"] for x in m["per_training_seed"].values())
            met = (m[eff][0] >= 0.99 * la[eff][0] and worst > ro[eff][0] and worst > gr[eff][0]
                   and viol <= 1)
            rows.append({"sweep": sweep, "value": v, "mural": m[eff][0],
                         "bound": 0.99 * la[eff][0], "worst": worst, "rotation": ro[eff][0],
                         "greedy": gr[eff][0], "violations": viol, "met": met})
    return rows


def targets(agg: dict, sweeps: dict) -> list[str]:
    """``target_rows`` as a markdown table (no lines when no point has all four algorithms)."""
    head = ["**Targets of the learned UAV side (MURAL) at every point**", "",
            "| sweep | value | MURAL (mean over training seeds) | lookahead - 1 % | "
            "worst training seed | rotation | greedy | max violations per run (mean over "
            "seeds) | met |", "|---|---|---|---|---|---|---|---|---|"]
    rows = [f"| {r['sweep']} | {r['value']} | {r['mural']:.2f} | {r['bound']:.2f} | "
            f"{r['worst']:.2f} | {r['rotation']:.2f} | {r['greedy']:.2f} | "
            f"{r['violations']:.1f} | {'yes' if r['met'] else 'no'} |"
            for r in target_rows(agg, sweeps)]
    return head + rows + [""] if rows else []


def met_by_point(rows: list[dict], sweeps: dict, base: WpmecConfig) -> dict:
    """{point: met} from ``target_rows``, a point being (sweep, value), or "base" for the base
    scenario, which every sweep contains."""
    out = {}
    for r in rows:
        node = base
        for part in sweeps[r["sweep"]][0].split("."):
            node = getattr(node, part)
        out["base" if node == r["value"] else (r["sweep"], r["value"])] = r["met"]
    return out


def default_point_table(agg: dict, m: int) -> str:
    """Every algorithm at the base scenario (the devices sweep's point M = ``m``)."""
    algos = [k[2] for k in agg if k[0] == "devices" and k[1] == m]
    lines = ["| algorithm | efficiency (Mbit/J) | bits / slot (Mbit) | energy / slot (J) | "
             "UAVs serving | violations / run |", "|---|---|---|---|---|---|"]
    for a in algos:
        e = agg[("devices", m, a)]
        lines.append(f"| {a} | {cell(e, 'efficiency_mbit_per_j')} | "
                     f"{cell(e, 'bits_per_slot', 1e-6)} | {cell(e, 'energy_per_slot_j')} | "
                     f"{e['uavs_serving_per_slot'][0]:.2f} | {e['uav_violations'][0]:.1f} |")
    return "\n".join(lines)


def update_readme(readme: Path, out: Path, agg: dict, sweeps: dict, base: WpmecConfig) -> None:
    """Replace the README's generated Results block with this run's default-scenario table, its
    targets line and links to the full tables and plots, so that the README says what the
    command produced."""
    rel = lambda f: os.path.relpath(out / f, readme.parent)  # noqa: E731
    m = base.world.num_devices
    met = met_by_point(target_rows(agg, sweeps), sweeps, base)
    n_met = sum(met.values())
    plots = ", ".join(f"[{name}]({rel(f'sweep_{name}.png')})" for name in ("devices", "aps", "uavs"))
    body = (f"M = {m}, U = {base.world.num_uavs}, {base.world.num_aps} APs (mean ± std over "
            f"evaluation seeds; learned: (± std over training seeds, their number)):\n\n"
            f"{default_point_table(agg, m)}\n\n"
            f"Targets of the learned UAV side met at {n_met} of {len(met)} distinct sweep points "
            f"(the base scenario, shared by the sweeps, counted once). "
            f"All sweeps, targets, timing and convergence: [{rel('results.md')}]"
            f"({rel('results.md')}); plots: {plots}.")
    replace_block(readme, "results", body, "wpmec experiments --readme")


def write_csv(rows: list[dict], path: Path) -> None:
    fields = list(dict.fromkeys(k for r in rows for k in r))
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


def through_graph_check(base: WpmecConfig, spec: str, slots: int, out: Path) -> dict:
    """Run one point ALGORITHM:SWEEP=VALUE through the ROS 2 nodes and compare with headless."""
    try:
        algorithm, point = spec.split(":")
        sweep, value = point.split("=")
        key = {**FULL}[sweep][0]
    except (ValueError, KeyError):
        raise SystemExit(f"--through-graph {spec!r}: expected ALGORITHM:SWEEP=VALUE with SWEEP "
                         f"one of {', '.join(FULL)}, e.g. greedy:devices=40")
    cfg = base.replace(**{key: int(value), "world.seed": SEED_BASE})
    run_dir = out / f"graph_{algorithm}_{sweep}{value}"
    opt = RunOptions(algorithm=algorithm, slots=slots, visualization=False,
                     summary_path=str(run_dir / "summary.json"))
    with Graph(cfg, opt, run_dir, free_domain_id()) as g:
        g.start()
        code = g.wait("simulator", timeout=60 + slots)
    if code != 0:
        raise SystemExit(f"--through-graph: the simulator failed:\n{g.log_tail('simulator')}")
    graph = json.loads((run_dir / "summary.json").read_text())["per_slot"]
    policy, side = make_algorithm(algorithm, cfg)
    head = run_headless(cfg, policy, side, slots)[0]
    skip = set(WALL_TIME_KEYS) | {"deadline_misses", "missed"}
    diffs = sum(1 for g_, h in zip(graph, head) for k in g_ if k not in skip and g_[k] != h[k])
    return {"point": spec, "slots": slots, "graph_efficiency": summarize(graph)["efficiency_mbit_per_j"],
            "headless_efficiency": summarize(head)["efficiency_mbit_per_j"],
            "differing_values": diffs, "agrees": diffs == 0}
