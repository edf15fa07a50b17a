"""Comparing runs: per-slot differences of the final decisions of two bags and the efficiency
each gives on the recorded states (re-simulated with the physics core), CSV export, and the
what-if replay of recorded states into live decision nodes.
"""
from __future__ import annotations

import csv
import os
import signal
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from wpmec_msgs_py import topics
from wpmec_msgs_py.schema import METRICS_LABELS
from wpmec_sim.env import fallback_device_schedule, loiter_decision
from wpmec_sim.messages import devices_from_msg, state_from_msg, uav_from_msg
from wpmec_sim.metrics import slot_metrics
from wpmec_sim.physics import account_slot, plan_slot
from wpmec_sim.bag import flown_distance_max_m
from wpmec_sim.bag import BagError, open_bag

from ..graph import Graph, RunOptions, free_domain_id
from .player import PlayError, PlayOptions, PlayStats, Player
from .run_data import RunData, load_run, scenario_of

# =============================================================================================
# compare


def resimulate(cfg, state, uav=None, devices=None) -> tuple[dict, bool]:
    """The metrics of one slot run from a recorded state with the given final decisions
    (contract messages); the simulator's fallback where one is missing. (metrics, fallback)."""
    ws = state_from_msg(state)
    u = uav_from_msg(uav) if uav is not None else loiter_decision(ws)
    plan = plan_slot(ws, u, cfg)
    d = devices_from_msg(devices) if devices is not None else \
        fallback_device_schedule(ws, plan, cfg)
    # Only the accounting: a recorded state has no device headings or AP layout to step on with.
    record, _, _ = account_slot(ws, plan, d, cfg)
    return slot_metrics(record, cfg.world.slot_length), (uav is None or devices is None)


@dataclass
class SlotComparison:
    slot: int
    rounds_a: int
    rounds_b: int
    alpha_diff: int | None      # devices whose alpha differs (None: a side lacks a decision)
    tau_a: float | None
    tau_b: float | None
    beta_diff: int | None
    flown_max_m: float | None
    eta_a: float | None          # re-simulated efficiency, bit/J
    eta_b: float | None
    fallback_a: bool = False
    fallback_b: bool = False
    eta_a_recorded: float | None = None
    eta_b_recorded: float | None = None

    @property
    def same(self) -> bool:
        return (self.alpha_diff == 0 and self.beta_diff == 0 and self.tau_a == self.tau_b
                and self.flown_max_m == 0.0)

    def row(self) -> dict:
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d['same'] = self.same
        return d


def compare_runs(a: RunData, b: RunData) -> tuple[list[SlotComparison], dict]:
    """Per-slot comparison of the final decisions of two runs on the recorded states (A's, or
    B's where A has none), and a summary."""
    cfg = a.cfg or b.cfg
    notes = []
    if cfg is None:
        notes.append(f'no scenario in either bag ({a.cfg_error}); efficiencies not computed')
    elif a.cfg is not None and b.cfg is not None and a.cfg != b.cfg:
        sizes = [(c.world.num_devices, c.world.num_uavs) for c in (a.cfg, b.cfg)]
        if sizes[0] != sizes[1]:
            raise BagError(f'{a.bag.path} and {b.bag.path} are runs of different sizes '
                           f'(M, U) = {sizes[0]} and {sizes[1]}: their decisions do not compare')
        notes.append("the bags' scenarios differ; re-simulating with A's")
    slots = sorted(set(a.states) | set(b.states))
    slots = [s for s in slots if a.uavs.get(s) or b.uavs.get(s) or s in a.metrics or s in b.metrics]
    rows = []
    state_mismatch = 0
    for s in slots:
        state = a.states.get(s, b.states.get(s))
        if s in a.states and s in b.states and a.states[s] != b.states[s]:
            state_mismatch += 1
        ua, da, ra = a.final(s)
        ub, db, rb = b.final(s)
        alpha_diff = tau_a = tau_b = beta_diff = wp = None
        if da is not None:
            tau_a = da.tau
        if db is not None:
            tau_b = db.tau
        if da is not None and db is not None and da.M == db.M:
            alpha_diff = int((da.alpha != db.alpha).sum())
        if ua is not None and ub is not None and ua.U == ub.U:
            beta_diff = int((ua.beta != ub.beta).sum())
            wp = flown_distance_max_m(cfg, state, ua, ub)
        eta_a = eta_b = None
        fa = fb = False
        if cfg is not None and state is not None:
            ma, fa = resimulate(cfg, state, ua, da)
            mb, fb = resimulate(cfg, state, ub, db)
            eta_a, eta_b = ma['efficiency'], mb['efficiency']
        rows.append(SlotComparison(
            s, ra, rb, alpha_diff, tau_a, tau_b, beta_diff, wp, eta_a, eta_b, fa, fb,
            a.metrics.get(s, {}).get('efficiency'), b.metrics.get(s, {}).get('efficiency')))
    if state_mismatch:
        notes.append(f'{state_mismatch} slots have different recorded states in A and B; '
                     f"re-simulated on A's")

    def mean(xs):
        xs = [x for x in xs if x is not None]
        return float(np.mean(xs)) if xs else None

    def max_rel(pairs):
        errs = [abs(x - y) / max(abs(y), 1e-300) for x, y in pairs
                if x is not None and y is not None]
        return float(max(errs)) if errs else None

    ea, eb = mean(r.eta_a for r in rows), mean(r.eta_b for r in rows)
    summary = {
        'a': str(a.bag.path), 'b': str(b.bag.path),
        'algorithm_a': a.algorithm, 'algorithm_b': b.algorithm,
        'slots': len(rows),
        'same_decisions': sum(r.same for r in rows),
        'different_decisions': sum(not r.same for r in rows),
        'alpha_differences': sum(r.alpha_diff or 0 for r in rows),
        'beta_differences': sum(r.beta_diff or 0 for r in rows),
        'missing_a': sum(r.fallback_a for r in rows) if cfg else None,
        'missing_b': sum(r.fallback_b for r in rows) if cfg else None,
        'mean_efficiency_a_mbit_per_j': None if ea is None else ea / 1e6,
        'mean_efficiency_b_mbit_per_j': None if eb is None else eb / 1e6,
        'efficiency_change': None if not ea or eb is None else (eb - ea) / ea,
        # the re-simulation against what each run's simulator recorded (0 when faithful)
        'resim_vs_recorded_a': max_rel((r.eta_a, r.eta_a_recorded) for r in rows),
        'resim_vs_recorded_b': max_rel((r.eta_b, r.eta_b_recorded) for r in rows),
        'notes': notes,
    }
    return rows, summary


def _f(x, fmt='.4g'):
    return '-' if x is None else format(x, fmt)


def print_comparison(rows: list[SlotComparison], summary: dict, *, all_slots: bool = False,
                     out=None) -> None:
    p = lambda s='': print(s, file=out or sys.stdout)  # noqa: E731
    p(f"A  {summary['a']}  ({summary['algorithm_a'] or 'unknown algorithm'})")
    p(f"B  {summary['b']}  ({summary['algorithm_b'] or 'unknown algorithm'})")
    p(f"slots compared             {summary['slots']}")
    p(f"identical final decisions  {summary['same_decisions']} "
      f"(different {summary['different_decisions']}; alpha differs in "
      f"{summary['alpha_differences']} device-slots, beta in {summary['beta_differences']} "
      f"UAV-slots)")
    if summary['mean_efficiency_a_mbit_per_j'] is not None:
        ch = summary['efficiency_change']
        p(f"mean efficiency on the recorded states: A {summary['mean_efficiency_a_mbit_per_j']:.4f}"
          f" Mbit/J, B {summary['mean_efficiency_b_mbit_per_j']:.4f} Mbit/J"
          + (f' ({ch * 100:+.2f} %)' if ch is not None else ''))
        p(f"slots without final decisions (fallback applied): A {summary['missing_a']}, "
          f"B {summary['missing_b']}")
        for side in 'ab':
            v = summary[f'resim_vs_recorded_{side}']
            if v is not None:
                p(f"re-simulated vs recorded efficiency, {side.upper()}: max relative "
                  f"difference {v:.3g}")
    for n in summary['notes']:
        p(f'note: {n}')
    shown = [r for r in rows if all_slots or not r.same]
    if shown:
        p()
        p(f"{'slot':>5} {'rnd':>5} {'alpha≠':>6} {'tau A':>9} {'tau B':>9} {'beta≠':>5} "
          f"{'flown Δ m':>9} {'eta A Mbit/J':>13} {'eta B Mbit/J':>13}")
        for r in shown:
            p(f"{r.slot:>5} {f'{r.rounds_a}/{r.rounds_b}':>5} {_f(r.alpha_diff, 'd'):>6} "
              f"{_f(r.tau_a, '.5f'):>9} {_f(r.tau_b, '.5f'):>9} {_f(r.beta_diff, 'd'):>5} "
              f"{_f(r.flown_max_m, '.2f'):>9} "
              f"{_f(None if r.eta_a is None else r.eta_a / 1e6, '.4f'):>13}"
              f"{'*' if r.fallback_a else ' '}"
              f"{_f(None if r.eta_b is None else r.eta_b / 1e6, '.4f'):>13}"
              f"{'*' if r.fallback_b else ' '}")
        if any(r.fallback_a or r.fallback_b for r in shown):
            p('  * no final decisions recorded for that slot: the simulator fallback')


def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, 'w', newline='') as f:
        if not rows:
            return
        w = csv.DictWriter(f, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)

# =============================================================================================
# export


def export_csv(run: RunData, out_dir: Path, *, all_rounds: bool = False) -> dict[str, int]:
    """metrics.csv, decisions_devices.csv and decisions_uavs.csv in ``out_dir``; returns the
    number of rows of each."""
    out_dir.mkdir(parents=True, exist_ok=True)
    metrics = [{k: run.metrics[s][k] for k in METRICS_LABELS} for s in sorted(run.metrics)]
    for m in metrics:
        for k in ('slot', 'rounds', 'missed', 'deadline_misses', 'n_starved', 'infeasible',
                  'uav_violations', 'device_shortfalls', 'n_type1_devices', 'n_type2_devices',
                  'n_type1_uavs', 'n_type2_uavs'):
            if k in m and float(m[k]).is_integer():
                m[k] = int(m[k])
    dev_rows, uav_rows = [], []
    for s in sorted(set(run.devices) | set(run.uavs)):
        if all_rounds:
            devs = sorted(run.devices.get(s, {}).values(), key=lambda d: d.round)
            uavs = sorted(run.uavs.get(s, {}).values(), key=lambda u: u.round)
            final_round = run.final(s)[2]
        else:
            u, d, final_round = run.final(s)
            devs, uavs = [x for x in (d,) if x is not None], [x for x in (u,) if x is not None]
        for d in devs:
            for i in range(d.M):
                dev_rows.append({'slot': s, 'round': d.round, 'applied': int(d.round == final_round),
                                 'device': i, 'alpha': int(d.alpha[i]), 'tau': d.tau,
                                 'local': int(d.local), 'starved': d.starved,
                                 'infeasible': int(d.infeasible)})
        for u in uavs:
            for i in range(u.U):
                uav_rows.append({'slot': s, 'round': u.round, 'applied': int(u.final),
                                 'uav': i, 'beta': int(u.beta[i]), 'x': float(u.x[i]),
                                 'y': float(u.y[i]), 'z': float(u.z[i])})
    write_csv(out_dir / 'metrics.csv', metrics)
    write_csv(out_dir / 'decisions_devices.csv', dev_rows)
    write_csv(out_dir / 'decisions_uavs.csv', uav_rows)
    return {'metrics.csv': len(metrics), 'decisions_devices.csv': len(dev_rows),
            'decisions_uavs.csv': len(uav_rows)}


# =============================================================================================
# whatif


def whatif(bag_path: str | os.PathLike, out_dir: str | os.PathLike, *, algorithm: str = '',
           device_side: str = '', model_dir: str = '', start_slot: int | None = None,
           end_slot: int | None = None, deadline: float = 5.0, wait_timeout: float = 60.0,
           log: Callable[[str], None] = print) -> tuple[RunData, RunData, PlayStats]:
    """Play the recorded states of a bag in lockstep into a live device_scheduler and policy
    (``algorithm``, default: the bag's), record their decisions into ``out_dir/bag``. Returns
    (run A, run B, play stats)."""
    bag = open_bag(bag_path)
    cfg, why = scenario_of(bag)
    if cfg is None:
        raise BagError(f'{bag.path}: {why}; a what-if replay needs the scenario')
    if topics.STATE not in {t.name for t in bag.topics}:
        raise BagError(f'{bag.path}: no {topics.STATE} recorded: nothing to replay')
    algorithm = algorithm or bag.custom_data.get('algorithm') or 'greedy'
    device_side = device_side or bag.custom_data.get('device_side') or 'mural'
    out = Path(out_dir)
    if (out / 'bag').exists():
        raise BagError(f'{out / "bag"} already exists; give a new --out')
    # The new bag holds the live decisions only: the states are A's (and a state sent again by
    # the lockstep player would otherwise be recorded twice).
    opt = RunOptions(algorithm=algorithm, device_side=device_side, model_dir=model_dir,
                     record=True, bag_dir=str(out / 'bag'), visualization=False,
                     record_topics=f'{topics.DEVICE_DECISION},{topics.UAV_DECISION}')
    domain = free_domain_id()
    with Graph(cfg, opt, out, domain) as graph:
        graph.start(['device_scheduler', 'policy', 'recorder'])
        popt = PlayOptions(rate=0.0, topics=[topics.STATE], start_slot=start_slot, end_slot=end_slot,
                           clock=True, wait={topics.STATE: 2}, wait_recorders=1,
                           wait_timeout=wait_timeout, lockstep=True, deadline=deadline,
                           domain_id=domain)
        try:
            stats = Player(bag, popt, log=log).run()
        except PlayError as exc:
            failed = graph.failed()
            tails = ''.join(f'\n{n} exited with {c}: {graph.log_tail(n, 5)}' for n, c in failed.items())
            raise PlayError(f'{exc}{tails}') from None
        graph.kill('recorder', signal.SIGINT)
        rc = graph.procs['recorder'].returncode
        if rc != 0:
            raise PlayError(f'the recorder exited with {rc}: {graph.log_tail("recorder", 5)}')
    return load_run(bag), load_run(out / 'bag'), stats


