"""Time of one slot's device side: ``device_types`` + ``schedule_devices`` (a script, not a test).

    .venv/bin/python tests/benchmarks/bench_device_scheduling.py [--repeats 51] [--seconds 0.02]

Prints a markdown table for M = 20, 100, 1000, 10000 devices: single (N = 1) microseconds per
slot, median and best over ``--repeats`` timed runs (each run at least ``--seconds`` long,
after a warm-up), and batched over N = 64 environments, device-slots/s (64 M / time per call).
Rows: MURAL (objective 'efficiency', alpha* and the exact tau rule) and SCR (objective 'bits',
alpha chosen too). Inputs are realistic slots (model.md defaults: E in [0, 0.5] J, harvest
0..0.5 W, rate 0..2e7 bit/s for the 80 % with a target UAV, P = 0.1 W, 4 UAVs at about 6.5 W).
The machine may be shared with other CPU-heavy jobs: the best-of is the cleaner number, the
median shows the noise.

Then the slot core's targets, each against the code before issue 17's changes (the baseline
commit of ``baseline.py``, loaded from git into this process) on the same inputs, interleaved:
``make_device_scheduler("mural")`` on a ``physics.plan_slot`` of a running environment (N = 1),
microseconds per slot, best of many single calls for M = 20 and 100, with the target (under
100 us at M = 100) and the ratio old / new. ``--no-baseline`` skips it (no git checkout).
"""
from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from pathlib import Path

# Run from a checkout without installing: put the ament_python packages on the path.
sys.path.insert(0, str(Path(__file__).resolve().parent))      # baseline.py
for _pkg in ("wpmec_sim", "wpmec_scheduler"):
    _src = Path(__file__).resolve().parents[2] / "ros_ws" / "src" / _pkg
    if _src.is_dir() and str(_src) not in sys.path:
        sys.path.insert(0, str(_src))

import numpy as np  # noqa: E402

from wpmec_scheduler.device_scheduling import device_types, schedule_devices  # noqa: E402
from wpmec_sim.config import make_config  # noqa: E402

SIZES = [20, 100, 1000, 10000]
BATCH = 64


def slot(n: int, m: int, seed: int = 0):
    """A realistic slot for n environments x m devices; 1-D arrays for n = 1 (N = 1 input)."""
    rng = np.random.default_rng(seed)
    has = rng.random((n, m)) < 0.8
    arrays = dict(energy=rng.uniform(0, 0.5, (n, m)), harvest_power=rng.uniform(0, 0.5, (n, m)),
                  rate=np.where(has, rng.uniform(0, 2e7, (n, m)), 0.0),
                  tx_power=np.where(has, 0.1, 0.0))
    uav = rng.uniform(4 * 6.0, 4 * 7.0, n)
    if n == 1:
        arrays = {k: v[0] for k, v in arrays.items()}
    return arrays, uav


def time_cell(n: int, m: int, objective: str, repeats: int, seconds: float) -> list[float]:
    """Seconds per call of device_types + schedule_devices, one value per timed run."""
    dev = make_config().device
    a, uav = slot(n, m)

    def calls(k: int) -> float:
        t0 = time.perf_counter()
        for _ in range(k):
            device_types(a["energy"], dev, 1.0)
            schedule_devices(a["energy"], a["harvest_power"], a["rate"], a["tx_power"], uav,
                             dev, 1.0, objective=objective)
        return time.perf_counter() - t0

    k = 1
    while (dt := calls(k)) < 0.005:          # warm-up, and the call count of one run
        k *= 2
    k = max(1, int(k * seconds / dt))
    return [calls(k) / k for _ in range(repeats)]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=51)
    ap.add_argument("--seconds", type=float, default=0.02, help="minimum time per run")
    ap.add_argument("--sizes", type=int, nargs="*", default=SIZES)
    ap.add_argument("--no-baseline", dest="baseline", action="store_false",
                    help="skip the comparison with the baseline commit")
    args = ap.parse_args(argv)

    print(f"python {platform.python_version()}, numpy {np.__version__}, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} "
          f"(other jobs may share the machine)\n")
    print(f"| algorithm | M | N=1 median us | N=1 best us | N={BATCH} median ms/call "
          f"| N={BATCH} device-slots/s (median) | (best) |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for objective, name in (("efficiency", "MURAL"), ("bits", "SCR")):
        for m in args.sizes:
            single = time_cell(1, m, objective, args.repeats, args.seconds)
            big = max(3, args.repeats // 5) if m >= 1000 else args.repeats
            batch = time_cell(BATCH, m, objective, big, args.seconds)
            med = statistics.median(batch)
            print(f"| {name} | {m} | {statistics.median(single) * 1e6:,.1f} | "
                  f"{min(single) * 1e6:,.1f} | {med * 1e3:,.2f} | {BATCH * m / med:,.0f} | "
                  f"{BATCH * m / min(batch):,.0f} |", flush=True)
    print("\nOne call = device_types + schedule_devices for one slot (N environments).")
    if args.baseline:
        print()
        compare_with_baseline(args.repeats)
    return 0


TARGET_US = 100.0     # issue 17: one slot's alpha* + tau* at M = 100, N = 1


def best_us(call, rounds: int = 400, inner: int = 5) -> float:
    """Best time of one call in microseconds: the minimum over ``rounds`` short runs (the one
    least disturbed by other jobs)."""
    import baseline
    return baseline.best_seconds(call, rounds, inner) * 1e6


def compare_with_baseline(repeats: int) -> None:
    """MURAL's device side as the environment calls it, today's code against the baseline's."""
    import baseline
    from wpmec_scheduler import device_side
    from wpmec_sim.env import WpmecEnv, loiter_decision
    old = baseline.load_or_say_why("wpmec_scheduler.device_scheduling")
    if old is None:
        return
    print(f"MURAL device side on a plan_slot (N = 1), best of single calls in us; baseline = "
          f"commit {baseline.BASELINE_COMMIT}; load average {os.getloadavg()[0]:.2f}\n")
    print("| M | baseline us | now us | baseline / now | target |")
    print("|---:|---:|---:|---:|---|")
    for m in (20, 100):
        cfg = make_config({"world": {"num_devices": m, "num_uavs": 4}})
        env = WpmecEnv(cfg, 1)
        env.reset(seed=0)
        decision = loiter_decision(env.state)
        decision.beta[:] = 1                       # every UAV serves: links for all devices
        plan = env.plan(decision)
        state = env.state
        now = device_side.make_device_scheduler("mural")

        def before():
            return old.schedule_devices(state.device_energy, plan.harvest_power, plan.rate,
                                        plan.tx_power, plan.uav_power, cfg.device,
                                        cfg.world.slot_length,
                                        tau_rule=cfg.scheduling.tau_rule)

        a, b = before(), now(state, plan, cfg)
        same = all(np.array_equal(getattr(a, f), getattr(b, f)) for f in
                   ("alpha", "tau", "starved", "n_starved", "infeasible", "lower", "upper",
                    "objective", "shortfall", "theorem3_differs"))
        pairs = [(best_us(before), best_us(lambda: now(state, plan, cfg)))
                 for _ in range(max(3, repeats // 10))]     # interleaved
        t_old, t_new = min(p[0] for p in pairs), min(p[1] for p in pairs)
        target = (f"under {TARGET_US:.0f} us: {'met' if t_new < TARGET_US else 'not met'}"
                  if m == 100 else "")
        print(f"| {m} | {t_old:.1f} | {t_new:.1f} | {t_old / t_new:.2f} | {target}"
              f"{'' if same else ' RESULTS DIFFER'} |", flush=True)
    print(f"\nload average {os.getloadavg()[0]:.2f} at the end.")


if __name__ == "__main__":
    sys.exit(main())
