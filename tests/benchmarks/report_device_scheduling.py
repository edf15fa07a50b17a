"""How often devices starve, schedules are infeasible and Theorem 3 picks the other end.

    .venv/bin/python tests/benchmarks/report_device_scheduling.py [--seeds 5] [--slots 300]

On the default scenario (M = 40, U = 4, 4 APs) with the greedy UAV policy and MURAL's device
side, every call of the device scheduler (each alternation round) is counted; then the same runs
are repeated with scheduling.tau_rule = theorem3 to show what the approximation costs end to end.
"""
import argparse

import numpy as np

from wpmec_scheduler.baselines.greedy import GreedyPolicy
from wpmec_scheduler.device_scheduling import schedule_devices
from wpmec_scheduler.device_side import make_device_scheduler
from wpmec_scheduler.rollout import run_headless
from wpmec_sim.config import make_config
from wpmec_sim.metrics import summarize


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--slots", type=int, default=300)
    args = ap.parse_args()
    calls = {"n": 0, "starved": 0, "infeasible": 0, "theorem3_differs": 0, "devices": 0}
    mural = make_device_scheduler("mural")

    def counting(state, plan, cfg):
        s = schedule_devices(state.device_energy, plan.harvest_power, plan.rate, plan.tx_power,
                             plan.uav_power, cfg.device, cfg.world.slot_length)
        calls["n"] += s.tau.size
        calls["devices"] += s.alpha.size
        calls["starved"] += int(s.n_starved.sum())
        calls["infeasible"] += int(s.infeasible.sum())
        calls["theorem3_differs"] += int(s.theorem3_differs.sum())
        return mural(state, plan, cfg)

    eff = {"exact": [], "theorem3": []}
    for seed in range(1000, 1000 + args.seeds):
        for rule in ("exact", "theorem3"):
            cfg = make_config(overrides=[f"world.seed={seed}", f"scheduling.tau_rule={rule}"])
            side = counting if rule == "exact" else mural
            eff[rule].append(summarize(run_headless(cfg, GreedyPolicy(), side, args.slots)[0])
                             ["efficiency_mbit_per_j"])
    n = calls["n"]
    print(f"default scenario, greedy UAVs, seeds 1000..{999 + args.seeds}, {args.slots} slots each,"
          f" {n} device-scheduler calls (all alternation rounds)")
    print(f"| starved devices | infeasible schedules | Theorem 3 picks the other end |")
    print(f"|---|---|---|")
    print(f"| {calls['starved']} of {calls['devices']} device-rounds "
          f"({100 * calls['starved'] / calls['devices']:.3f} %) | {calls['infeasible']} of {n} "
          f"({100 * calls['infeasible'] / n:.3f} %) | {calls['theorem3_differs']} of {n} "
          f"({100 * calls['theorem3_differs'] / n:.2f} %) |")
    e, t = np.array(eff["exact"]), np.array(eff["theorem3"])
    print(f"end to end: exact tau* {e.mean():.4f} ± {e.std():.4f} Mbit/J, Theorem 3 rule "
          f"{t.mean():.4f} ± {t.std():.4f} Mbit/J (difference {100 * (t.mean() / e.mean() - 1):+.3f} %)")


if __name__ == "__main__":
    main()
