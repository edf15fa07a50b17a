"""Training MURAL's UAV side (Algorithm 1, with Algorithm 2's alternation in every slot).

``num_envs`` headless environments run in lockstep, each slot of each one an episode slot of
Algorithm 1. Per batched slot:

1. ``decide_slot`` alternates tau^(t,i) (the device side) and the task policies pi_u (sampled,
   ``MuralPolicy`` mode ``sample``) until psi1-psi3 hold or I_max rounds: the same loop as in
   execution (Algorithm 2);
2. the environments run the slot; every UAV gets R'_u (19)-(20), per slot (``env.rewards``);
3. the joint transition (s_u of the final round, a_u, R'_u, s_u' of the next slot's first round)
   of every environment goes to the replay buffer;
4. once ``learning_starts`` transitions are in, ``updates_per_slot`` times: one gradient step on
   every Q_u, then one on pi0, then the Polyak targets (``DistralLearner.update``).

Episode e (e = 0, 1, ...) uses scenario seed 1_000_000 * (seed + 1) + e, so a training run never
meets the held-out seeds of ``evaluate.py`` (< 1e6), and starts its UAVs with batteries drawn
from [start_energy_min, start_energy_max] (``training_scenario``: exploring starts). Deterministic on CPU given the seed:
``torch.manual_seed``, one ``numpy.random.Generator`` for replay batches and the policy's
exploration, ``torch.use_deterministic_algorithms`` and a fixed thread count.

The same loop trains the two learned baselines of model.md section 8 (``algorithm``, ``wpmec
train --algorithm team|scr``; ``baselines/team.py``, ``baselines/scr.py``): only the agent, its
update, its per-slot reward and (SCR) the device side change; episodes, seeds, environments,
replay, batch, learning rate, networks, exploration sampler, validation and checkpoint selection
are MURAL's ``DistralConfig``, the same budget.

Output directory: ``weights.pt``, ``card.json`` (see ``model_io.py``), ``training_log.csv`` (one
row per episode), ``training_curve.png``. TensorBoard events are written too if
``torch.utils.tensorboard`` imports (it needs the tensorboard package, which this project does not
install; without it the run says so once and goes on).
"""
from __future__ import annotations

import copy
import csv
import dataclasses
import hashlib
import json
import platform
import subprocess
import time
from pathlib import Path

import numpy as np
import torch

from wpmec_sim.config import WpmecConfig, to_dict, validate
from wpmec_sim.env import WpmecEnv

from ..alternation import DeviceSchedulerRole, decide_slot
from ..device_side import make_device_scheduler
from .agent import DistralLearner, to_tensors
from .config import ALGORITHMS, DistralConfig
from .evaluate import evaluate
from .model_io import make_agent, save_model
from .observation import encode, observation_size
from .policy import MuralPolicy
from .replay import ReplayBuffer

TRAIN_SEED_BASE = 1_000_000
VALIDATION_SEED_BASE = 900_000
LOG_FIELDS = ("episode", "iteration", "scenario_seed", "return", "reward_per_slot",
              "efficiency_mbit_per_j", "uav_violations", "mean_rounds", "q_loss", "pi0_loss",
              "grad_steps", "wall_s", "validation_reward_per_slot",
              "validation_efficiency_mbit_per_j", "validation_violations")


def training_seeds(seed: int, first: int, count: int) -> list[int]:
    """Scenario seeds of episodes first .. first + count - 1 (disjoint from held-out < 1e6)."""
    return [TRAIN_SEED_BASE * (seed + 1) + first + i for i in range(count)]


def training_scenario(cfg: WpmecConfig, hp: DistralConfig) -> WpmecConfig:
    """The scenario of the training episodes: ``cfg`` with the UAVs' initial energy drawn from
    [start_energy_min, start_energy_max] x E_max (exploring starts).

    With the scenario's [0.5, 1] and a near-uniform training policy (charging about half the
    time refills a battery in a few slots) the replay never holds a nearly empty battery, and the
    greedy policy, which serves much more, then drains its battery without having learned what
    (10c) costs. Validation and evaluation run ``cfg`` itself.
    """
    return cfg.replace(uav__initial_energy_min=hp.start_energy_min,
                       uav__initial_energy_max=hp.start_energy_max)


def validate_greedy(cfg, agent, hp, scheduler, slot_reward=None) -> dict:
    """The greedy policy on the validation seeds (one episode each): its mean reward per slot
    (the quantity MURAL maximises: eta / scale - lambda_u per violation, averaged over UAVs; a
    baseline's own reward, ``slot_reward(slot_metrics, cfg)``, when given), its mean efficiency
    (Mbit/J) and its violations per episode."""
    from ..rollout import run_headless
    policy = MuralPolicy(agent, hp, mode="greedy")
    r = cfg.reward
    reward, eff, viol = [], [], []
    for s in range(VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + hp.validate_seeds):
        slots = run_headless(cfg, policy, scheduler, hp.slots, seed=s)[0]
        e = np.array([x["efficiency"] for x in slots])
        v = np.array([x["uav_violations"] for x in slots])
        if slot_reward is None:
            reward.append(np.mean(e / r.efficiency_scale
                                  - r.violation_penalty * v / cfg.world.num_uavs))
        else:
            reward.append(np.mean([slot_reward(x, cfg) for x in slots]))
        eff.append(e.mean() / 1e6)
        viol.append(v.sum())
    return {"reward_per_slot": round(float(np.mean(reward)), 5),
            "efficiency_mbit_per_j": round(float(np.mean(eff)), 4),
            "violations": round(float(np.mean(viol)), 2)}


def first_round_observation(env: WpmecEnv, scheduler, hp: DistralConfig) -> np.ndarray:
    """s' as the next slot's round 1 sees it (tau against the loiter decision, alternation.py)."""
    devices = DeviceSchedulerRole(env.config, scheduler).start_slot(env.state)
    return encode(env.state, devices, env.config, hp)


def algorithm_spec(algorithm: str, n_uavs: int, hp: DistralConfig) -> dict:
    """What differs between the learned algorithms: agent, learner, device side, per-slot reward
    (``rewards(env, env_rewards, cfg) -> (N, U)``; MURAL: the env's (19)-(20)) and the reward
    the validation checks select on. Everything else is the shared loop below."""
    agent = make_agent(algorithm, n_uavs, hp)
    if algorithm == "mural":
        return {"agent": agent, "learner": DistralLearner(agent, hp),
                "device_side": hp.device_side, "rewards": None, "slot_reward": None}
    if algorithm == "team":
        from ..baselines import team
        return {"agent": agent, "learner": team.make_learner(agent, hp),
                "device_side": hp.device_side, "rewards": team.team_rewards,
                "slot_reward": team.team_validation_reward}
    if algorithm == "scr":
        from ..baselines import scr
        side = "scr" if hp.device_side == "mural" else hp.device_side  # fallback stays fallback
        return {"agent": agent, "learner": scr.make_learner(agent, hp), "device_side": side,
                "rewards": scr.scr_rewards, "slot_reward": scr.scr_validation_reward}
    raise ValueError(f"algorithm {algorithm!r}: expected one of {', '.join(ALGORITHMS)}")


# ----------------------------------------------------------------------------------------------
# Convergence
# ----------------------------------------------------------------------------------------------

def smooth(returns, window: int) -> np.ndarray:
    """Trailing moving average (shorter at the start)."""
    r = np.asarray(returns, dtype=float)
    c = np.cumsum(np.concatenate([[0.0], r]))
    idx = np.arange(1, len(r) + 1)
    lo = np.maximum(idx - window, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def convergence(returns) -> dict:
    """Episodes to convergence: the first episode whose smoothed return covers 95 % of the way
    from the start to the final plateau.

    plateau = mean raw return of the last 10 % of episodes; start = the smoothed return after
    the first window (window = 5 % of the episodes, at least 5). Measured on the span
    (start -> plateau) rather than as 95 % of the plateau itself because returns here are a
    ratio whose untrained level is already most of the plateau (and a return can be negative,
    where "95 % of it" means nothing). If the plateau is not above the start, nothing was
    learned: reported as ``learned: false`` and episode 1. The plain "smoothed >= 0.95 plateau"
    episode is kept too (``episodes_to_95pct_of_plateau_absolute``, None when the plateau <= 0).
    """
    r = np.asarray(returns, dtype=float)
    n = len(r)
    window = max(5, n // 20)
    s = smooth(r, window)
    plateau = float(r[-max(1, n // 10):].mean())
    start = float(s[min(window, n) - 1])
    learned = plateau > start
    if learned:
        threshold = start + 0.95 * (plateau - start)
        hit = np.nonzero(s >= threshold)[0]
        episode = int(hit[0]) + 1 if len(hit) else n
    else:
        threshold, episode = plateau, 1
    absolute = None
    if plateau > 0:
        hit = np.nonzero(s >= 0.95 * plateau)[0]
        absolute = int(hit[0]) + 1 if len(hit) else None
    return {"episodes_to_convergence": episode, "learned": bool(learned),
            "plateau_return": plateau, "start_return": start, "threshold_return": float(threshold),
            "smoothing_window": window, "episodes_to_95pct_of_plateau_absolute": absolute,
            "definition": "first episode whose trailing-mean return (window 5% of episodes, "
                          ">= 5) reaches start + 0.95 (plateau - start); plateau = mean return of "
                          "the last 10% of episodes, start = smoothed return after one window"}


# ----------------------------------------------------------------------------------------------
# The loop
# ----------------------------------------------------------------------------------------------

def train(cfg: WpmecConfig, hp: DistralConfig, out: str | Path, *, progress: bool = True,
          evaluate_after: bool = True, log=print, algorithm: str = "mural") -> dict:
    """Train ``algorithm`` (mural, team, scr), write the model directory ``out``, return its card."""
    if algorithm not in ALGORITHMS:
        raise ValueError(f"algorithm {algorithm!r}: expected one of {', '.join(ALGORITHMS)}")
    validate(cfg)
    validate(hp)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    seed = cfg.world.seed
    prev_threads, prev_det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(hp.threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(seed)
    try:
        return _train(cfg, hp, out, seed, progress, evaluate_after, log, algorithm)
    finally:
        torch.set_num_threads(prev_threads)
        torch.use_deterministic_algorithms(prev_det)


def _train(cfg, hp, out, seed, progress, evaluate_after, log, algorithm="mural") -> dict:
    rng = np.random.default_rng(seed)
    n_envs, n_uavs = hp.num_envs, cfg.world.num_uavs
    spec = algorithm_spec(algorithm, n_uavs, hp)
    device_side, reward_of = spec["device_side"], spec["rewards"]
    scheduler = make_device_scheduler(device_side)
    agent, learner = spec["agent"], spec["learner"]
    policy = MuralPolicy(agent, hp, mode="sample", name=algorithm)
    buffer = ReplayBuffer(hp.buffer_size, n_uavs, observation_size(hp))
    env = WpmecEnv(training_scenario(cfg, hp), n_envs, device_scheduler=scheduler)
    writer = _tensorboard(out, log)
    bar = _progress(hp.episodes, progress)
    log_file = open(out / "training_log.csv", "w", newline="")
    csv_out = csv.DictWriter(log_file, fieldnames=LOG_FIELDS)
    csv_out.writeheader()
    returns: list[float] = []
    checks: list[tuple[int, float]] = []   # (episode, validation efficiency)
    best = None                             # the selected checkpoint (select_best)
    t_start = time.perf_counter()
    t_learn, steps_at_learn, validation_s = None, 0, 0.0
    env_slots = 0
    try:
        for it in range(hp.episodes // n_envs):
            first = it * n_envs
            seeds = training_seeds(seed, first, n_envs)
            env.reset(seed=seeds)
            policy.reset(n_envs, seed=int(rng.integers(2 ** 62)))
            ep_reward = np.zeros(n_envs)
            ep_eff = np.zeros(n_envs)
            ep_viol = np.zeros(n_envs)
            rounds, losses = 0, []
            for _ in range(hp.slots):
                d = decide_slot(env.state, policy, scheduler, cfg)
                obs, act = policy.last_obs, policy.last_actions
                _, rewards, *_ = env.step(d.uav, d.devices)
                if reward_of is None:
                    rew = np.stack([rewards[a] for a in env.possible_agents], axis=1)
                else:
                    rew = np.asarray(reward_of(env, rewards, cfg), dtype=np.float64)
                buffer.add(obs, act, rew.astype(np.float32),
                           first_round_observation(env, scheduler, hp))
                rec = env.last_record
                ep_reward += rew.mean(axis=1)
                ep_eff += rec.efficiency
                ep_viol += rec.uav_violations
                rounds += d.rounds
                env_slots += n_envs
                if buffer.size >= hp.learning_starts:
                    if t_learn is None:
                        t_learn, steps_at_learn = time.perf_counter(), learner.steps
                    for _ in range(hp.updates_per_slot):
                        losses.append(learner.update(to_tensors(buffer.sample(rng, hp.batch_size)),
                                                     to_tensors(buffer.sample(rng, hp.batch_size))))
            check = {}
            if hp.validate_every and ((it + 1) % hp.validate_every == 0
                                      or it + 1 == hp.episodes // n_envs):
                t_check = time.perf_counter()
                check = validate_greedy(cfg, agent, hp, scheduler, spec["slot_reward"])
                checks.append((first + n_envs, check["efficiency_mbit_per_j"]))
                if best is None or check["reward_per_slot"] > best["reward_per_slot"]:
                    best = {"episode": first + n_envs, "grad_steps": learner.steps, **check,
                            "state": copy.deepcopy(agent.state_dict())}
                validation_s += time.perf_counter() - t_check
            wall = time.perf_counter() - t_start
            q_loss = float(np.mean([x["q_loss"] for x in losses])) if losses else float("nan")
            pi_loss = float(np.mean([x["pi0_loss"] for x in losses])) if losses else float("nan")
            for i in range(n_envs):
                row = {"episode": first + i + 1, "iteration": it + 1, "scenario_seed": seeds[i],
                       "return": ep_reward[i], "reward_per_slot": ep_reward[i] / hp.slots,
                       "efficiency_mbit_per_j": ep_eff[i] / hp.slots / 1e6,
                       "uav_violations": int(ep_viol[i]), "mean_rounds": rounds / hp.slots,
                       "q_loss": q_loss, "pi0_loss": pi_loss, "grad_steps": learner.steps,
                       "wall_s": round(wall, 3),
                       **{f"validation_{k}": v for k, v in check.items()}}
                csv_out.writerow(row)
                returns.append(float(ep_reward[i]))
                if writer is not None:
                    writer.add_scalar("return", ep_reward[i], first + i + 1)
            log_file.flush()
            bar.update(n_envs)
            bar.set_postfix_str(f"return {ep_reward.mean():.2f} | {env_slots / wall:.0f} slots/s"
                                f" | {learner.steps / wall:.0f} steps/s")
    finally:
        bar.close()
        log_file.close()
        if writer is not None:
            writer.close()
    wall = time.perf_counter() - t_start
    learn_wall = (time.perf_counter() - t_learn - validation_s) if t_learn is not None else 0.0
    conv = convergence(returns)
    wall_at = _wall_at_episode(out / "training_log.csv", conv["episodes_to_convergence"])
    training = {
        "wall_time_s": wall, "validation_s": validation_s, "episodes": hp.episodes,
        "env_slots": env_slots, "env_slots_per_s": env_slots / wall, "grad_steps": learner.steps,
        "grad_steps_per_s": (learner.steps - steps_at_learn) / learn_wall if learn_wall else 0.0,
        "grad_steps_per_s_definition": "gradient steps (one on every Q_u + one on pi0) per "
                                       "second of wall time, from the first update on, "
                                       "simulation and alternation included, validation "
                                       "checks excluded",
        **conv, "seconds_to_convergence": wall_at,
        "final_return_mean_last_10pct": conv["plateau_return"],
        "validation_seeds": list(range(VALIDATION_SEED_BASE,
                                       VALIDATION_SEED_BASE + hp.validate_seeds))
        if hp.validate_every else [],
    }
    if best is not None:
        training["final_validation"] = {k: v for k, v in check.items()}
        training["best_validation"] = {k: v for k, v in best.items() if k != "state"}
    if hp.select_best and best is not None:
        agent.load_state_dict(best["state"])   # the checkpoint with the best validation reward
        training["selected"] = (f"checkpoint after episode {best['episode']} (best validation "
                                f"reward of {len(checks)} checks)")
    else:
        training["selected"] = "final weights"
    card = {
        "name": out.name, "seed": seed, "num_uavs": n_uavs, "device_side": device_side,
        "training": training, "config": to_dict(cfg), "hyperparameters": to_dict(hp),
        "versions": versions(), "command": train_command(cfg, hp, algorithm),
    }
    if algorithm != "mural":
        card["baseline"] = (f"{algorithm}: see wpmec_scheduler/baselines/{algorithm}.py; device "
                            f"side {device_side!r} (hyperparameters.device_side is MURAL's "
                            f"option, which {algorithm} maps to it); the reward in training_log "
                            f"and validation is {algorithm}'s own")
    save_model(out, agent, card, algorithm)  # weights first: a crash in the evaluation keeps it
    card["weights_digest"] = weights_digest(agent)
    if evaluate_after and hp.eval_seeds > 0:
        agent.eval()
        seeds = list(range(hp.eval_seed, hp.eval_seed + hp.eval_seeds))
        card["evaluation"] = evaluate(cfg, MuralPolicy(agent, hp, mode="greedy", name=algorithm),
                                      device_side, seeds, hp.eval_slots, name=algorithm,
                                      baseline_side=hp.device_side)
    save_model(out, agent, card, algorithm)
    plot_curve(out / "training_curve.png", returns, conv, {**card, "algorithm": algorithm}, checks)
    return json.loads((out / "card.json").read_text())


def _wall_at_episode(log_path: Path, episode: int) -> float | None:
    with open(log_path, newline="") as f:
        for row in csv.DictReader(f):
            if int(row["episode"]) == episode:
                return float(row["wall_s"])
    return None


def weights_digest(agent: torch.nn.Module) -> str:
    """sha256 of every tensor of the state_dict in order: equal digests, equal weights."""
    h = hashlib.sha256()
    for k, v in agent.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


def versions() -> dict:
    import matplotlib
    out = {"python": platform.python_version(), "torch": torch.__version__,
           "numpy": np.__version__, "matplotlib": matplotlib.__version__,
           "platform": platform.platform()}
    try:
        out["git_commit"] = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True,
                                           text=True, timeout=5,
                                           cwd=Path(__file__).parent).stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        out["git_commit"] = None
    return out


def train_command(cfg: WpmecConfig, hp: DistralConfig, algorithm: str = "mural") -> str:
    """The ``wpmec train`` options that differ from the defaults (to reproduce this model)."""
    from wpmec_sim.config import flatten
    parts = ["wpmec train"] + ([f"--algorithm {algorithm}"] if algorithm != "mural" else [])
    base = flatten(WpmecConfig())
    for k, v in flatten(cfg).items():
        if v != base[k]:
            parts.append(f"--set {k}={v}")
    dflt = DistralConfig()
    for f in dataclasses.fields(hp):
        if getattr(hp, f.name) != getattr(dflt, f.name):
            parts.append(f"--{f.name.replace('_', '-')} {getattr(hp, f.name)}")
    return " ".join(parts)


def plot_curve(path: Path, returns, conv: dict, card: dict, checks=()) -> None:
    """The reward per episode, its trailing mean, the plateau and the convergence episode; on
    the right axis the greedy policy's efficiency on the validation seeds."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    r = np.asarray(returns)
    ep = np.arange(1, len(r) + 1)
    fig, ax = plt.subplots(figsize=(7, 4), dpi=110)
    ax.plot(ep, r, lw=0.6, alpha=0.35, color="tab:blue", label="return per episode")
    ax.plot(ep, smooth(r, conv["smoothing_window"]), lw=1.8, color="tab:blue",
            label=f"trailing mean ({conv['smoothing_window']} episodes)")
    ax.axhline(conv["plateau_return"], ls="--", lw=1, color="gray", label="plateau (last 10%)")
    ax.axvline(conv["episodes_to_convergence"], ls=":", lw=1, color="tab:red",
               label=f"95% of the rise: episode {conv['episodes_to_convergence']}")
    w = card["config"]["world"]
    label = {"mural": "MURAL (Distral)", "team": "TEAM (independent DQN)",
             "scr": "SCR (shared DQN)"}.get(card.get("algorithm", "mural"), "MURAL (Distral)")
    ax.set_title(f"{label} training, M={w['num_devices']}, U={w['num_uavs']}, "
                 f"APs={w['num_aps']}, seed {card['seed']}", fontsize=10)
    ax.set_xlabel("episode (100 slots)" if card["hyperparameters"]["slots"] == 100 else "episode")
    ax.set_ylabel("return: sum over slots of mean_u R'_u")
    ax.grid(alpha=0.3)
    handles, labels = ax.get_legend_handles_labels()
    if checks:
        ax2 = ax.twinx()
        e, v = zip(*checks)
        ax2.plot(e, v, "o-", ms=3, lw=1, color="tab:green")
        ax2.set_ylabel("greedy pi_u on validation seeds (Mbit/J)", color="tab:green")
        handles.append(ax2.lines[0])
        labels.append("greedy pi_u, validation efficiency (right)")
    ax.legend(handles, labels, fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def _progress(total: int, enabled: bool):
    from tqdm import tqdm
    return tqdm(total=total, unit="episode", dynamic_ncols=True,
                disable=(not enabled) or None, mininterval=1.0)


def _tensorboard(out: Path, log):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:
        log("note: torch.utils.tensorboard does not import (tensorboard is not installed); "
            "no TensorBoard events, training_log.csv has everything")
        return None
    return SummaryWriter(str(out / "tensorboard"))
