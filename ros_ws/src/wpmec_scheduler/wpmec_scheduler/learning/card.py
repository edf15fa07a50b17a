"""What a training run leaves besides the weights: the convergence measure, the weights digest,
the library versions and commit, the command that reproduces it, and the training curve."""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import platform
import subprocess
from pathlib import Path

import numpy as np
import torch

from wpmec_sim import kernels
from wpmec_sim.config import WpmecConfig, flatten

from ..distral.config import DistralConfig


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


def wall_at_episode(log_path: Path, episode: int) -> float | None:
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
    """Library versions, the commit and whether the package's source differed from it."""
    import matplotlib
    out = {"python": platform.python_version(), "torch": torch.__version__,
           "numpy": np.__version__, "matplotlib": matplotlib.__version__,
           "platform": platform.platform(), "cpu": cpu_numerics(),
           "cpu_kernels": kernels.active()}
    here = Path(__file__).resolve().parents[3]   # ros_ws/src: the four packages
    try:
        out["git_commit"] = _git(["rev-parse", "HEAD"], here) or None
        out["git_dirty"] = bool(_git(["status", "--porcelain", "--untracked-files=no", "."],
                                     here))
    except (OSError, subprocess.SubprocessError):
        out["git_commit"], out["git_dirty"] = None, None
    return out


def cpu_numerics() -> dict:
    """What of the CPU decides the last bits of a float: its model and the SIMD level torch and
    numpy dispatch to. Training is bit for bit repeatable on one such machine; across them
    (AVX2 vs AVX-512 kernels, MKL's paths per vendor) the weights can differ from the first
    differently rounded operation on, so a card says which machine its digest is from."""
    model = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:     # numpy < 2
        from numpy.core._multiarray_umath import __cpu_features__ as features
    # AVX512_SKX and up are numpy's AVX-512 dispatch levels; with them switched off
    # (kernels.py) AVX512F may still read true while numpy computes with AVX2
    simd = [f for f in ("AVX512_SPR", "AVX512_ICL", "AVX512_SKX", "AVX2", "SSE42", "ASIMD")
            if features.get(f)]
    return {"model": model, "torch_capability": torch.backends.cpu.get_cpu_capability(),
            "numpy_simd": simd[0] if simd else "baseline"}


def _git(args: list[str], cwd: Path) -> str:
    return subprocess.run(["git", *args], capture_output=True, text=True, timeout=5,
                          cwd=cwd).stdout.strip()


def train_command(cfg: WpmecConfig, hp: DistralConfig, algorithm: str = "mural") -> str:
    """The ``wpmec train`` options that differ from the defaults (to reproduce this model)."""
    parts = ["wpmec train"] + ([f"--algorithm {algorithm}"] if algorithm != "mural" else [])
    if (kind := kernels.active()) != "native":
        parts.append(f"--cpu-kernels {kind}")
    base = flatten(WpmecConfig())
    for k, v in flatten(cfg).items():
        if v != base[k]:
            parts.append(f"--set {k}={v}")
    dflt = DistralConfig()
    for f in dataclasses.fields(hp):
        if getattr(hp, f.name) != getattr(dflt, f.name):
            parts.append(f"--{f.name.replace('_', '-')} {getattr(hp, f.name)}")
    return " ".join(parts)


def plot_curve(path: Path, returns, conv: dict, card: dict, label: str, checks=()) -> None:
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
