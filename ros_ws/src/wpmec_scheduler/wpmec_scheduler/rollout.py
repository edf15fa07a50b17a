"""The headless slot loop: the same device scheduling and policies the nodes run, no messages."""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from wpmec_sim.config import WpmecConfig
from wpmec_sim.env import WpmecEnv
from wpmec_sim.metrics import slot_metrics, summarize

from .alternation import DeviceScheduler, decide_slot
from .policy import UavPolicy


def run_headless(cfg: WpmecConfig, policy: UavPolicy, device_scheduler: DeviceScheduler,
                 slots: int, *, num_envs: int = 1, seed: int | None = None,
                 on_slot: Callable[[int, list[dict]], None] | None = None) -> list[list[dict]]:
    """Run ``slots`` slots in ``num_envs`` environments; return per-env lists of slot metrics.

    ``seed`` defaults to the scenario seed; environment i uses seed + i and the policy is reset
    with the same seed, so a run is reproducible bit for bit.
    """
    seed = cfg.world.seed if seed is None else seed
    env = WpmecEnv(cfg, num_envs, device_scheduler=device_scheduler)
    env.reset(seed=seed)
    policy.reset(num_envs, seed)
    per_env: list[list[dict]] = [[] for _ in range(num_envs)]
    for t in range(slots):
        t0 = time.perf_counter()
        d = decide_slot(env.state, policy, device_scheduler, cfg)
        latency = time.perf_counter() - t0
        env.step(d.uav, d.devices)
        rec = env.last_record
        for i in range(num_envs):
            extra = {"rounds": d.rounds, "decision_latency_s": latency}
            if d.devices.n_starved is not None:
                extra["n_starved"] = int(d.devices.n_starved[i])
                extra["infeasible"] = bool(d.devices.infeasible[i])
            per_env[i].append(slot_metrics(rec, cfg.world.slot_length, i, **extra))
        if on_slot is not None:
            on_slot(t, [e[-1] for e in per_env])
    return per_env


def summarize_envs(per_env: list[list[dict]]) -> dict:
    """Summary of each environment and the mean over environments."""
    each = [summarize(s) for s in per_env]
    keys = [k for k, v in each[0].items() if isinstance(v, (int, float))]
    mean = {k: float(np.mean([e[k] for e in each])) for k in keys}
    return {"per_env": each, "mean": mean}
