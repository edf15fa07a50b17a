"""Headless throughput of ``WpmecEnv.step`` (a script, not a test).

    .venv/bin/python tests/benchmarks/bench_env.py [--repeats 7] [--seconds 0.4]

Prints a markdown table of environment-slots per second for (M, U) = (40, 4) and (100, 8),
single (N = 1: slots/s) and batched (N = 64: environment-slots/s = 64 x steps/s), for three kinds
of step:

- ``given``: the UAVs loiter (``loiter_decision(env.state)``, which keeps each UAV's last
  effective beta) and a fixed device schedule is passed to ``step`` (threshold alpha and
  tau = 0.5, drawn once after reset): the physics and the env wrapper alone;
- ``fallback``: the same UAV decision with ``devices=None``, so the env also builds its fallback
  device schedule every slot (the issue's measurement);
- ``serve``: every UAV is asked to serve where it is, ``devices=None``. Loitering UAVs that keep
  their beta all end up charging after a few dozen slots (nobody serves, no links to compute);
  this one keeps UAVs serving, and forced to charge whenever they cannot pay, which exercises the
  channel and forced-charging paths.

Every cell warms up first, then is timed ``--repeats`` times over at least ``--seconds`` each.
The table gives the best and the median wall-clock rate and the best rate in process CPU time.
Other jobs may share the machine: the best-of is the cleaner number, the median shows the noise,
and CPU time leaves out the time the process waited for a core.

Then the target (5,000 single-environment slots/s at (40, 4)) against the code before issue 17's
changes (the baseline commit of ``baseline.py``, loaded from git into this process): the old and
the new ``WpmecEnv`` stepped alternately in the ``fallback`` and ``serve`` modes, best of many
short runs, with the ratio new / old. ``--no-baseline`` skips it (no git checkout).
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

# Run from a checkout without installing: this checkout's simulator package comes first.
_SIM = Path(__file__).resolve().parents[2] / "ros_ws" / "src" / "wpmec_sim"
if _SIM.is_dir():
    sys.path.insert(0, str(_SIM))
sys.path.insert(0, str(Path(__file__).resolve().parent))      # baseline.py

import numpy as np  # noqa: E402

from wpmec_sim.config import make_config  # noqa: E402
from wpmec_sim.env import WpmecEnv, fallback_device_schedule, loiter_decision  # noqa: E402

SHAPES = [(40, 4), (100, 8)]
BATCHES = [1, 64]
MODES = ["given", "fallback", "serve"]


def make_step(m: int, u: int, n: int, mode: str):
    """A zero-argument function that runs one ``env.step`` of the given kind."""
    cfg = make_config({"world": {"num_devices": m, "num_uavs": u}})
    env = WpmecEnv(cfg, n)
    env.reset(seed=0)
    if mode == "given":
        devices = fallback_device_schedule(env.state, env.plan(loiter_decision(env.state)), cfg)

        def step():
            env.step(loiter_decision(env.state), devices)
    elif mode == "fallback":
        def step():
            env.step(loiter_decision(env.state))
    elif mode == "serve":
        def step():
            decision = loiter_decision(env.state)
            decision.beta[:] = 1
            env.step(decision)
    else:
        raise ValueError(f"mode {mode!r}: one of {MODES}")
    return step


def time_cell(m: int, u: int, n: int, mode: str, repeats: int, seconds: float):
    """(wall rates, CPU rates) in environment-slots/s of ``repeats`` timed runs."""
    step = make_step(m, u, n, mode)
    # Warm-up (caches, lazily built constants, the state's drift from reset), then the number
    # of steps that fills `seconds`.
    k, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < max(0.2, seconds / 2):
        step()
        k += 1
    steps = max(5, int(k * seconds / (time.perf_counter() - t0)))
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        for _ in range(steps):
            step()
        wall.append(steps * n / (time.perf_counter() - w0))
        cpu.append(steps * n / max(time.process_time() - c0, 1e-9))
    return wall, cpu


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="timed runs per cell")
    ap.add_argument("--seconds", type=float, default=0.4, help="minimum duration of a run")
    ap.add_argument("--modes", default=",".join(MODES), help="comma-separated step kinds")
    ap.add_argument("--no-baseline", dest="baseline", action="store_false",
                    help="skip the comparison with the baseline commit")
    ap.add_argument("--only-baseline", action="store_true", help="only the comparison")
    args = ap.parse_args(argv)
    modes = [x for x in args.modes.split(",") if x]

    print(f"python {platform.python_version()}, numpy {np.__version__}, {os.cpu_count()} CPUs, "
          f"load average {os.getloadavg()[0]:.2f} at start (other jobs may share the machine)\n")
    if args.only_baseline:
        compare_with_baseline()
        return 0
    print("| M | U | N | step | best (wall) | median (wall) | best (CPU time) |")
    print("|---:|---:|---:|---|---:|---:|---:|")
    for m, u in SHAPES:
        for n in BATCHES:
            for mode in modes:
                wall, cpu = time_cell(m, u, n, mode, args.repeats, args.seconds)
                print(f"| {m} | {u} | {n} | {mode} | {max(wall):,.0f} | "
                      f"{statistics.median(wall):,.0f} | {max(cpu):,.0f} |", flush=True)
    print(f"\nslots/s for N = 1, environment-slots/s (N x steps/s) for N = 64; "
          f"{args.repeats} runs per cell; load average {os.getloadavg()[0]:.2f} at the end.")
    if args.baseline:
        print()
        compare_with_baseline()
    return 0


TARGET_SLOTS_PER_S = 5000     # issue 17: one environment at (M, U) = (40, 4)


def _env_step(env_module, m, u, mode):
    cfg = make_config({"world": {"num_devices": m, "num_uavs": u}})
    env = env_module.WpmecEnv(cfg, 1)
    env.reset(seed=0)

    def step():
        decision = env_module.loiter_decision(env.state)
        if mode == "serve":
            decision.beta[:] = 1
        env.step(decision)
    for _ in range(50):                       # past the start, as time_cell's warm-up
        step()
    return step, env


def _best_rate(step, rounds=300, inner=4):
    import baseline
    return 1.0 / baseline.best_seconds(step, rounds, inner)


def compare_with_baseline() -> None:
    """One environment at (40, 4): today's env against the baseline's, alternately."""
    import baseline
    from wpmec_sim import env as env_now
    env_old = baseline.load_or_say_why("wpmec_sim.env")
    if env_old is None:
        return
    print(f"One environment (N = 1), best slots/s of short runs; baseline = commit "
          f"{baseline.BASELINE_COMMIT}; load average {os.getloadavg()[0]:.2f}\n")
    print("| M | U | step | baseline slots/s | now slots/s | now / baseline | target |")
    print("|---:|---:|---|---:|---:|---:|---|")
    for m, u in SHAPES:
        for mode in ("fallback", "serve"):
            (old, env_o), (new, env_n) = _env_step(env_old, m, u, mode), _env_step(env_now, m, u,
                                                                                   mode)
            rates = [(_best_rate(old), _best_rate(new)) for _ in range(5)]   # interleaved
            r_old, r_new = max(r[0] for r in rates), max(r[1] for r in rates)
            same = (np.array_equal(env_o.state.device_energy, env_n.state.device_energy)
                    and np.array_equal(env_o.state.uav_energy, env_n.state.uav_energy))
            target = ""
            if (m, u) == (40, 4):
                target = (f"{TARGET_SLOTS_PER_S:,}: "
                          f"{'met' if r_new >= TARGET_SLOTS_PER_S else 'not met'}")
            print(f"| {m} | {u} | {mode} | {r_old:,.0f} | {r_new:,.0f} | {r_new / r_old:.2f} | "
                  f"{target}{'' if same else ' STATES DIFFER'} |", flush=True)
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end.")


if __name__ == "__main__":
    sys.exit(main())
