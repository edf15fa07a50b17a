"""Training a learned UAV side (Algorithm 1, with Algorithm 2's alternation in every slot).

``num_envs`` headless environments run in lockstep, each slot of each one an episode slot of
Algorithm 1. Per batched slot:

1. ``decide_slot`` alternates tau^(t,i) (the device side) and the task policies pi_u (sampled,
   ``MuralPolicy`` mode ``sample``) until psi1-psi3 hold or I_max rounds: the same loop as in
   execution (Algorithm 2);
2. the environments run the slot; every UAV gets R'_u (19)-(20), per slot (``env.rewards``);
3. the joint transition (s_u of the final round, a_u, R'_u, s_u' of the next slot's first round,
   or with ``next_observation=acted`` the observation UAV u acts on in the next slot) of every
   environment goes to the replay buffer;
4. once ``learning_starts`` transitions are in, ``updates_per_slot`` times: one gradient step on
   every Q_u, then one on pi0, then the Polyak targets (``DistralLearner.update``).

Episode e (e = 0, 1, ...) uses scenario seed 1_000_000 * (seed + 1) + e, so a training run never
meets the held-out seeds of ``evaluate.py`` (< 1e6), and starts its UAVs with batteries drawn
from [start_energy_min, start_energy_max] (``training_scenario``: exploring starts). Deterministic on CPU given the seed:
``torch.manual_seed``, one ``numpy.random.Generator`` for replay batches and the policy's
exploration, ``torch.use_deterministic_algorithms`` and a fixed thread count.

The same loop trains every trainable algorithm of the registry (``algorithms.TRAINABLE``: MURAL
and the learned baselines TEAM and SCR, ``wpmec train --algorithm team|scr``). The algorithm's
module (``AlgorithmSpec.learner``: ``distral/learned.py``, ``baselines/team.py``,
``baselines/scr.py``) supplies ``make_agent``, ``make_learner``, ``slot_rewards``,
``validation_reward`` and ``training_device_side``; episodes, seeds, environments, replay, batch,
learning rate, networks, exploration sampler, validation and checkpoint selection are
``DistralConfig``'s, the same budget for all.

Output directory: ``weights.pt``, ``card.json`` (see ``model_io.py``), ``training_log.csv`` (one
row per episode: return, efficiency, servers per slot, violations, losses, the entropy of the task
policies and of pi0, the validation checks), ``training_curve.png``, and TensorBoard events of the
same in ``tensorboard/`` (``tensorboard --logdir DIR/tensorboard``).
"""
from __future__ import annotations

import copy
import csv
import json
import time
from pathlib import Path

import numpy as np
import torch
from torch.utils.tensorboard import SummaryWriter
from tqdm import tqdm

from wpmec_sim.config import ConfigError, WpmecConfig, to_dict, validate
from wpmec_sim.env import WpmecEnv

from ..algorithms import AlgorithmSpec, spec
from ..alternation import DeviceSchedulerRole, decide_slot
from ..device_side import make_device_scheduler
from ..distral.agent import polyak_update, to_tensors
from ..distral.config import DistralConfig, scenario_list
from ..distral.guide import guide_actions, guided_envs
from ..distral.model_io import save_model
from ..distral.observation import encode, observation_size
from ..distral.policy import MuralPolicy
from ..distral.replay import ReplayBuffer, TransitionStore
from ..rollout import run_headless
from .card import (convergence, plot_curve, train_command, versions, wall_at_episode,
                   weights_digest)
from .evaluate import evaluate

TRAIN_SEED_BASE = 1_000_000
VALIDATION_SEED_BASE = 900_000
LOG_FIELDS = ("episode", "iteration", "scenario_seed", "return", "reward_per_slot",
              "efficiency_mbit_per_j", "uav_violations", "mean_rounds", "q_loss", "pi0_loss",
              "grad_steps", "wall_s", "validation_reward_per_slot",
              "validation_efficiency_mbit_per_j", "validation_violations", "servers_per_slot",
              "entropy_pi_u", "entropy_pi0")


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


def training_mixture(cfg: WpmecConfig, hp: DistralConfig) -> list[WpmecConfig]:
    """The scenarios the training iterations draw from (``train_devices`` x ``train_aps``,
    each checked as a scenario); [cfg] without them."""
    devices = scenario_list(hp.train_devices, "train_devices") or (cfg.world.num_devices,)
    aps = scenario_list(hp.train_aps, "train_aps") or (cfg.world.num_aps,)
    out = []
    for m in devices:
        for n_ap in aps:
            c = cfg.replace(world__num_devices=m, world__num_aps=n_ap)
            validate(c)
            out.append(c)
    return out


def selection_key(hp: DistralConfig, check: dict) -> tuple:
    """What the kept checkpoint maximises (``select_best``): the validation reward, after
    (``select_max_violations`` >= 0) whether the check kept its violations per episode within
    the limit. Why the limit: the reward charges one violation lambda_u / (U x slots), far under
    the checks' differences in efficiency, while the targets allow one a 300-slot run."""
    within = hp.select_max_violations < 0 or check["violations"] <= hp.select_max_violations
    return (within, check["reward_per_slot"])


def validate_greedy(cfg, agent, hp, scheduler, validation_reward, *,
                    first: int = VALIDATION_SEED_BASE, count: int | None = None) -> dict:
    """The greedy policy on the validation seeds (``count``, default validate_seeds, from
    ``first`` on; one episode each, ``validate_slots`` long): its mean reward per slot (the
    algorithm's own, ``validation_reward(slot_metrics, cfg)``; MURAL's is eta / scale -
    lambda_u per violation, averaged over UAVs), its mean efficiency (Mbit/J) and its
    violations per episode."""
    policy = MuralPolicy(agent, hp, mode="greedy")
    reward, eff, viol = [], [], []
    count = hp.validate_seeds if count is None else count
    seeds = range(first, first + count)
    n_slots = hp.validate_slots or hp.slots
    if hp.validate_batched:   # one batch: faster; its alternation stops on the whole batch
        runs = run_headless(cfg, policy, scheduler, n_slots, num_envs=count, seed=first)
    else:
        runs = (run_headless(cfg, policy, scheduler, n_slots, seed=s)[0] for s in seeds)
    for slots in runs:
        e = np.array([x["efficiency"] for x in slots])
        reward.append(np.mean([validation_reward(x, cfg) for x in slots]))
        eff.append(e.mean() / 1e6)
        viol.append(sum(x["uav_violations"] for x in slots))
    return {"reward_per_slot": round(float(np.mean(reward)), 5),
            "efficiency_mbit_per_j": round(float(np.mean(eff)), 4),
            "violations": round(float(np.mean(viol)), 2)}


def revalidate(cfg, agent, hp, scheduler, validation_reward, candidates: list[dict]) -> list[dict]:
    """``revalidate_top``: each candidate checkpoint (the best checks, their state included)
    validated again on ``revalidate_seeds`` further seeds; returns them with the check over
    all their validation episodes (the two means weighted by their seeds) and the new one's
    numbers under ``revalidation``, in the candidates' order."""
    scratch = copy.deepcopy(agent)
    n1, n2 = hp.validate_seeds, hp.revalidate_seeds
    out = []
    for c in candidates:
        scratch.load_state_dict(c["state"])
        again = validate_greedy(cfg, scratch, hp, scheduler, validation_reward,
                                first=VALIDATION_SEED_BASE + n1, count=n2)
        pooled = {k: round((n1 * c[k] + n2 * again[k]) / (n1 + n2), r)
                  for k, r in (("reward_per_slot", 5), ("efficiency_mbit_per_j", 4),
                               ("violations", 2))}
        out.append({**c, **pooled, "first_validation": {k: c[k] for k in pooled},
                    "revalidation": again})
    return out


@torch.no_grad()
def policy_entropies(agent, observations: list[np.ndarray]) -> tuple[np.ndarray, float | None]:
    """Mean entropy (nats) of each UAV's task policy pi_u, and of pi0 when the agent has one, over
    the observations of an iteration (what exploration is left; 34 actions: at most 3.53)."""
    obs = torch.from_numpy(np.concatenate(observations))             # (slots x N, U, D)
    log_pi = agent.log_policies(obs)
    per_uav = -(log_pi.exp() * log_pi).sum(-1).mean(0).numpy()
    if not hasattr(agent, "pi0"):
        return per_uav, None
    log_pi0 = agent.pi0(obs)
    return per_uav, float(-(log_pi0.exp() * log_pi0).sum(-1).mean())


def scheduled_lr(hp: DistralConfig, batched_slot: int, total_slots: int) -> float:
    """The learning rate of the updates at batched slot ``batched_slot`` (1-based) of
    ``total_slots``: ``hp.lr`` (constant, Table II), or with ``lr_schedule=linear`` a straight
    line from ``hp.lr`` at the first update to ``lr_final x lr`` at the last slot. Why: with a
    constant rate the Q estimates keep the noise of the last few batches, and the moves of the
    serving UAV differ by about 1 % of a slot's reward, under that noise; a decaying rate
    averages it out (stochastic approximation's usual condition)."""
    if hp.lr_schedule == "constant":
        return hp.lr
    start = min(hp.learning_starts // hp.num_envs, total_slots)   # about the first update
    span = max(total_slots - start, 1)
    done = min(max(batched_slot - start, 0) / span, 1.0)
    return hp.lr * (1.0 - (1.0 - hp.lr_final) * done)


def set_learning_rate(learner, lr: float) -> None:
    for opt in learner.optimizers():
        for group in opt.param_groups:
            group["lr"] = lr


def first_round_observation(env: WpmecEnv, scheduler, hp: DistralConfig) -> np.ndarray:
    """s' as the next slot's round 1 sees it (tau against the loiter decision, alternation.py)."""
    devices = DeviceSchedulerRole(env.config, scheduler).start_slot(env.state)
    return encode(env.state, devices, env.config, hp)


def decision_config(cfg: WpmecConfig, hp: DistralConfig) -> WpmecConfig:
    """The scenario the training slots alternate in: Algorithm 1 alternates as execution does
    (the scenario's I_max) unless ``train_max_rounds``."""
    return cfg.replace(scheduling__max_rounds=hp.train_max_rounds) if hp.train_max_rounds else cfg


def guide_forced(state, guided: np.ndarray, cfg: WpmecConfig, scheduler) -> np.ndarray:
    """(N, U) the guide's actions in the environments ``guided``, -1 (the policy's) elsewhere."""
    forced = np.full(state.uav_beta.shape, -1, dtype=np.int64)
    forced[guided] = guide_actions(state.view().select(guided), cfg, scheduler)
    return forced


def train(cfg: WpmecConfig, hp: DistralConfig, out: str | Path, *, progress: bool = True,
          evaluate_after: bool = True, log=print, algorithm: str = "mural") -> dict:
    """Train ``algorithm`` (one of ``algorithms.TRAINABLE``), write the model directory ``out``,
    return its card. Deterministic on CPU given the scenario seed."""
    alg = spec(algorithm)
    if not alg.trainable:
        raise ValueError(f"algorithm {algorithm!r} is not trained (trainable: mural, team, scr)")
    validate(cfg)
    validate(hp)
    if hp.model_prior != "none" and alg.name != "mural":   # TEAM's and SCR's Q would not add it
        raise ConfigError(f"model_prior = {hp.model_prior!r}: MURAL's soft Q networks only "
                          f"(algorithm {alg.name!r}: use 'none')")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    prev_threads, prev_det = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    torch.set_num_threads(hp.threads)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(cfg.world.seed)
    try:
        return _train(cfg, hp, out, alg, progress, evaluate_after, log)
    finally:
        torch.set_num_threads(prev_threads)
        torch.use_deterministic_algorithms(prev_det)


def _train(cfg, hp, out, alg: AlgorithmSpec, progress, evaluate_after, log) -> dict:
    seed = cfg.world.seed
    provenance = versions()   # the code as it starts (a commit made during training is not it)
    rng = np.random.default_rng(seed)
    n_envs, n_uavs = hp.num_envs, cfg.world.num_uavs
    learned = alg.learned_module()
    device_side = learned.training_device_side(hp)
    scheduler = make_device_scheduler(device_side)
    agent = learned.make_agent(n_uavs, hp)
    learner = learned.make_learner(agent, hp)
    policy = MuralPolicy(agent, hp, mode="sample", name=alg.name)
    # what validation checks and the model keeps: the learning weights or their average (the
    # target networks', or with average_rate > 0 one of its own)
    averaged = (copy.deepcopy(agent).requires_grad_(False) if hp.average_rate > 0 else None)
    kept = (agent if hp.policy_weights == "online" else
            averaged if averaged is not None else learner.target)
    buffer = ReplayBuffer(hp.buffer_size, n_uavs, observation_size(hp),
                          discounted=hp.n_step > 1)
    store = TransitionStore(buffer, hp.next_observation, hp.n_step, hp.gamma)
    mixture = training_mixture(cfg, hp)
    # its own stream, so that the default (one scenario) draws exactly what it drew before
    mixture_rng = np.random.default_rng([seed, len(mixture)]) if len(mixture) > 1 else None
    env = WpmecEnv(training_scenario(cfg, hp), n_envs, device_scheduler=scheduler)
    writer = SummaryWriter(str(out / "tensorboard"))
    bar = _progress(hp.episodes, progress)
    log_file = open(out / "training_log.csv", "w", newline="")
    csv_out = csv.DictWriter(log_file, fieldnames=LOG_FIELDS)
    csv_out.writeheader()
    returns: list[float] = []
    checks: list[tuple[int, float]] = []   # (episode, validation efficiency)
    # the best checks so far, best first (their weights included): one, or revalidate_top of
    # them; the selected checkpoint (select_best) is the first
    candidates: list[dict] = []
    n_candidates = max(1, hp.revalidate_top)
    t_start = time.perf_counter()
    t_learn, steps_at_learn, validation_s = None, 0, 0.0
    env_slots = 0
    iterations = hp.episodes // n_envs
    decide_cfg = decision_config(cfg, hp)
    batched_slots, total_slots = 0, iterations * hp.slots
    guided = guided_envs(hp, n_envs)
    try:
        for it in range(iterations):
            first = it * n_envs
            seeds = training_seeds(seed, first, n_envs)
            episode_cfg = cfg
            if mixture_rng is not None:   # this iteration's scenario (M, APs) of the mixture
                episode_cfg = mixture[int(mixture_rng.integers(len(mixture)))]
                env = WpmecEnv(training_scenario(episode_cfg, hp), n_envs,
                               device_scheduler=scheduler)
                decide_cfg = decision_config(episode_cfg, hp)
            env.reset(seed=seeds)
            policy.reset(n_envs, seed=int(rng.integers(2 ** 62)))
            ep_reward, ep_eff, ep_viol = np.zeros(n_envs), np.zeros(n_envs), np.zeros(n_envs)
            ep_servers = np.zeros(n_envs)
            rounds, losses, seen = 0, [], []
            for _ in range(hp.slots):
                # collect: one slot of Algorithm 2 with the sampling task policies (the
                # guided environments with the guide's actions)
                if guided.size:
                    policy.forced = guide_forced(env.state, guided, episode_cfg, scheduler)
                d = decide_slot(env.state, policy, scheduler, decide_cfg)
                obs, act = policy.last_obs, policy.last_actions
                seen.append(obs)
                store.acted_on(obs)
                ep_servers += d.uav.beta.sum(axis=1)
                _, env_rewards, *_ = env.step(d.uav, d.devices)
                rew = np.asarray(learned.slot_rewards(env, env_rewards, episode_cfg, hp),
                                 dtype=np.float64)
                # store: the joint transition of every environment
                store.add(obs, act, rew.astype(np.float32),
                          lambda: first_round_observation(env, scheduler, hp))
                rec = env.last_record
                ep_reward += rew.mean(axis=1)
                ep_eff += rec.efficiency
                ep_viol += rec.uav_violations
                rounds += d.rounds
                env_slots += n_envs
                batched_slots += 1
                # update: every Q_u, then pi0, then the targets (every update_every slots)
                if buffer.size >= hp.learning_starts and batched_slots % hp.update_every == 0:
                    if t_learn is None:
                        t_learn, steps_at_learn = time.perf_counter(), learner.steps
                    if hp.lr_schedule != "constant":   # the optimizers keep hp.lr otherwise
                        set_learning_rate(learner, scheduled_lr(hp, batched_slots, total_slots))
                    for _ in range(hp.updates_per_slot):
                        losses.append(learner.update(to_tensors(buffer.sample(rng, hp.batch_size)),
                                                     to_tensors(buffer.sample(rng, hp.batch_size))))
                        if averaged is not None:
                            polyak_update(averaged, agent, hp.average_rate)
            store.end_episode(lambda: first_round_observation(env, scheduler, hp))
            # validate: the greedy policy on the validation seeds, keep the best checkpoint
            check = {}
            if hp.validate_every and ((it + 1) % hp.validate_every == 0 or it + 1 == iterations):
                t_check = time.perf_counter()
                check = validate_greedy(cfg, kept, hp, scheduler, learned.validation_reward)
                checks.append((first + n_envs, check["efficiency_mbit_per_j"]))
                # of equal checks the earlier stays ahead (strictly better to enter, and a
                # stable sort)
                if (len(candidates) < n_candidates
                        or selection_key(hp, check) > selection_key(hp, candidates[-1])):
                    candidates.append({"episode": first + n_envs, "grad_steps": learner.steps,
                                       **check, "state": copy.deepcopy(kept.state_dict())})
                    candidates.sort(key=lambda c: selection_key(hp, c), reverse=True)
                    del candidates[n_candidates:]
                validation_s += time.perf_counter() - t_check
            # log: one CSV row (and TensorBoard scalars) per episode
            wall = time.perf_counter() - t_start
            q_loss = float(np.mean([x["q_loss"] for x in losses])) if losses else float("nan")
            pi_loss = float(np.mean([x["pi0_loss"] for x in losses])) if losses else float("nan")
            entropy_u, entropy_0 = policy_entropies(agent, seen)
            for i in range(n_envs):
                row = {"episode": first + i + 1, "iteration": it + 1, "scenario_seed": seeds[i],
                       "return": ep_reward[i], "reward_per_slot": ep_reward[i] / hp.slots,
                       "efficiency_mbit_per_j": ep_eff[i] / hp.slots / 1e6,
                       "uav_violations": int(ep_viol[i]), "mean_rounds": rounds / hp.slots,
                       "q_loss": q_loss, "pi0_loss": pi_loss, "grad_steps": learner.steps,
                       "wall_s": round(wall, 3),
                       **{f"validation_{k}": v for k, v in check.items()},
                       "servers_per_slot": ep_servers[i] / hp.slots,
                       "entropy_pi_u": float(entropy_u.mean()),
                       "entropy_pi0": "" if entropy_0 is None else entropy_0}
                csv_out.writerow(row)
                returns.append(float(ep_reward[i]))
            log_scalars(writer, first + n_envs, ep_reward, ep_eff / hp.slots / 1e6,
                        ep_servers / hp.slots, ep_viol, q_loss, pi_loss, entropy_u, entropy_0,
                        check)
            log_file.flush()
            bar.update(n_envs)
            bar.set_postfix_str(f"return {ep_reward.mean():.2f} | {env_slots / wall:.0f} slots/s"
                                f" | {learner.steps / wall:.0f} steps/s")
    finally:
        bar.close()
        log_file.close()
        writer.close()
    best = candidates[0] if candidates else None
    if hp.revalidate_top and candidates:
        t_check = time.perf_counter()
        candidates = revalidate(cfg, kept, hp, scheduler, learned.validation_reward, candidates)
        best = max(candidates, key=lambda c: selection_key(hp, c))   # ties: the first
        validation_s += time.perf_counter() - t_check
    wall = time.perf_counter() - t_start
    learn_wall = (time.perf_counter() - t_learn - validation_s) if t_learn is not None else 0.0
    training = _training_summary(out, hp, returns, wall, learn_wall, validation_s, env_slots,
                                 learner.steps - steps_at_learn, learner.steps)
    if best is not None:
        training["final_validation"] = dict(check)
        training["best_validation"] = {k: v for k, v in best.items() if k != "state"}
    if hp.revalidate_top and candidates:
        training["revalidated"] = [{k: v for k, v in c.items() if k != "state"}
                                   for c in candidates]
    if hp.select_best and best is not None:
        agent.load_state_dict(best["state"])   # the checkpoint with the best validation reward
        rule = (f"best validation reward of {len(checks)} checks"
                if hp.select_max_violations < 0 else
                f"best validation reward of the {len(checks)} checks, those with at most "
                f"{hp.select_max_violations:g} violations per episode first")
        if hp.revalidate_top:
            rule += (f"; of the best {len(candidates)} by that, the best again over their "
                     f"{hp.validate_seeds} + {hp.revalidate_seeds} validation episodes")
        training["selected"] = f"checkpoint after episode {best['episode']} ({rule})"
    else:
        agent.load_state_dict(kept.state_dict())
        training["selected"] = ("final weights" if kept is agent else
                                "final weights' average (policy_weights=average)")
    return _write_model(cfg, hp, out, alg, agent, device_side, training, returns, checks,
                        evaluate_after, provenance)


def _training_summary(out, hp, returns, wall, learn_wall, validation_s, env_slots, learn_steps,
                      steps) -> dict:
    conv = convergence(returns)
    return {
        "wall_time_s": wall, "validation_s": validation_s, "episodes": hp.episodes,
        "env_slots": env_slots, "env_slots_per_s": env_slots / wall, "grad_steps": steps,
        "grad_steps_per_s": learn_steps / learn_wall if learn_wall else 0.0,
        "grad_steps_per_s_definition": "gradient steps (one on every Q_u + one on pi0) per "
                                       "second of wall time, from the first update on, "
                                       "simulation and alternation included, validation "
                                       "checks excluded",
        **conv,
        "seconds_to_convergence": wall_at_episode(out / "training_log.csv",
                                                  conv["episodes_to_convergence"]),
        "final_return_mean_last_10pct": conv["plateau_return"],
        "validation_seeds": list(range(VALIDATION_SEED_BASE,
                                       VALIDATION_SEED_BASE + hp.validate_seeds
                                       + (hp.revalidate_seeds if hp.revalidate_top else 0)))
        if hp.validate_every else [],
    }


def _write_model(cfg, hp, out, alg, agent, device_side, training, returns, checks,
                 evaluate_after, provenance) -> dict:
    """weights.pt, card.json (with the held-out evaluation) and training_curve.png."""
    card = {
        "name": out.name, "seed": cfg.world.seed, "num_uavs": cfg.world.num_uavs,
        "device_side": device_side, "training": training, "config": to_dict(cfg),
        "hyperparameters": to_dict(hp), "versions": provenance,
        "command": train_command(cfg, hp, alg.name),
    }
    if alg.name != "mural":
        card["baseline"] = (f"{alg.name}: see wpmec_scheduler/baselines/{alg.name}.py; device "
                            f"side {device_side!r} (hyperparameters.device_side is MURAL's "
                            f"option, which {alg.name} maps to it); the reward in training_log "
                            f"and validation is {alg.name}'s own")
    save_model(out, agent, card, alg.name)  # weights first: a crash in the evaluation keeps it
    card["weights_digest"] = weights_digest(agent)
    if evaluate_after and hp.eval_seeds > 0:
        agent.eval()
        seeds = list(range(hp.eval_seed, hp.eval_seed + hp.eval_seeds))
        card["evaluation"] = evaluate(cfg, MuralPolicy(agent, hp, mode="greedy", name=alg.name),
                                      device_side, seeds, hp.eval_slots, name=alg.name,
                                      baseline_side=hp.device_side)
    save_model(out, agent, card, alg.name)
    plot_curve(out / "training_curve.png", returns, convergence(returns), card, alg.label,
               checks)
    return json.loads((out / "card.json").read_text())


def log_scalars(writer, episode, returns, efficiency, servers, violations, q_loss, pi0_loss,
                entropy_u, entropy_0, check) -> None:
    """One TensorBoard point per iteration (at its last episode): means over its environments."""
    scalars = {"train/return": returns.mean(), "train/efficiency_mbit_per_j": efficiency.mean(),
               "train/servers_per_slot": servers.mean(), "train/uav_violations": violations.mean(),
               "loss/q": q_loss, "loss/pi0": pi0_loss,
               **{f"entropy/pi_u{u}": h for u, h in enumerate(entropy_u)}}
    if entropy_0 is not None:
        scalars["entropy/pi0"] = entropy_0
    scalars.update({f"validation/{k}": v for k, v in check.items()})
    for tag, value in scalars.items():
        writer.add_scalar(tag, float(value), episode)


def _progress(total: int, enabled: bool):
    return tqdm(total=total, unit="episode", dynamic_ncols=True,
                disable=(not enabled) or None, mininterval=1.0)
