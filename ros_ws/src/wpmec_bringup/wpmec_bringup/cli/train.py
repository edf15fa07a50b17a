"""``wpmec train``: train a learned UAV side (``algorithms.TRAINABLE``) and write its model
directory. The trainer (torch, ~2 s to import) is imported when the command runs, not when its
options are listed."""
from __future__ import annotations

import dataclasses
import sys
import typing
from pathlib import Path

from wpmec_scheduler.algorithms import TRAINABLE
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_sim.config import describe, from_dict, validate

from .common import add_cpu_kernels_option, add_scenario_options, scenario_from_args


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(
        name, help=help,
        description="Train MURAL's Distral multi-task soft Q-learning on the headless batched "
        "environment (Algorithm 1 with Algorithm 2's alternation in every slot) and write "
        "DIR/weights.pt, card.json, training_log.csv and training_curve.png. The scenario seed "
        "(--seed) seeds everything: same options, same weights.")
    add_scenario_options(p)
    add_cpu_kernels_option(p)
    p.add_argument("--out", metavar="DIR", help="model directory to write (default: "
                   "runs/train-mural-u<U>-s<seed>)")
    p.add_argument("--algorithm", choices=TRAINABLE, default="mural",
                   help="mural (Distral, default) or a learned baseline of model.md section 8 on "
                   "the same loop and hyperparameters: team (independent DQN per UAV, reward "
                   "minus own flight energy) or scr (one shared DQN, reward computed bits, device side "
                   "scr)")
    p.add_argument("--training-seeds", type=int, nargs="+", metavar="SEED",
                   help="train once per scenario seed into OUT/seeds/seed<k>/ and keep one in "
                   "OUT by the stated rule (learning/seeds.py: best validation reward, never the "
                   "evaluation seeds); overrides --seed")
    p.add_argument("--workers", type=int, default=1,
                   help="with --training-seeds: seeds trained in parallel (default: %(default)s)")
    p.add_argument("--no-eval", action="store_true", help="skip the held-out evaluation")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    g = p.add_argument_group("hyperparameters (DistralConfig; defaults of model.md section 7)")
    hints = typing.get_type_hints(DistralConfig)
    for name, default, rng, doc in describe(DistralConfig):
        kind = hints[name]
        g.add_argument("--" + name.replace("_", "-"), dest=f"hp_{name}", default=None,
                       type=kind if kind in (int, float) else str,
                       metavar=name.upper() if kind is not str else None,
                       choices=DistralConfig.__dataclass_fields__[name].metadata.get("choices"),
                       help=f"{doc} (default: {default}; allowed: {rng})".replace("%", "%%"))
    p.set_defaults(func=cmd_train)


def hyperparameters_from_args(args) -> DistralConfig:
    given = {f.name: getattr(args, f"hp_{f.name}") for f in dataclasses.fields(DistralConfig)
             if getattr(args, f"hp_{f.name}", None) is not None}
    hp = from_dict(DistralConfig, given)
    validate(hp)
    return hp


def cmd_train(args) -> int:
    cfg = scenario_from_args(args)
    hp = hyperparameters_from_args(args)
    alg = args.algorithm
    out = Path(args.out or f"runs/train-{alg}-u{cfg.world.num_uavs}-s{cfg.world.seed}")
    log = lambda msg: print(msg, file=sys.stderr)  # noqa: E731
    log(f"wpmec train --algorithm {alg}: M={cfg.world.num_devices}, U={cfg.world.num_uavs}, "
        f"APs={cfg.world.num_aps}, seed {cfg.world.seed}, {hp.episodes} episodes x {hp.slots} "
        f"slots, {hp.num_envs} envs in lockstep -> {out}")
    if args.training_seeds:
        from wpmec_scheduler.learning.seeds import train_seeds   # torch: only when training runs
        card = train_seeds(cfg, hp, out, args.training_seeds, algorithm=alg,
                           workers=args.workers, log=log, evaluate_after=not args.no_eval,
                           command="wpmec train " + " ".join(sys.argv[2:]))
        print(f"kept seed {card['training_seeds']['kept']} of {args.training_seeds} in {out} "
              f"({card['training_seeds']['rule']})")
    else:
        from wpmec_scheduler.learning.train import train   # torch: only when training runs
        card = train(cfg, hp, out, progress=not args.quiet, evaluate_after=not args.no_eval,
                     log=log, algorithm=alg)
    t = card["training"]
    print(f"trained in {t['wall_time_s']:.1f} s: {t['grad_steps']} gradient steps "
          f"({t['grad_steps_per_s']:.0f}/s), {t['env_slots_per_s']:.0f} env-slots/s, "
          f"episodes to convergence {t['episodes_to_convergence']} "
          f"({t['seconds_to_convergence'] or 0:.0f} s), plateau return {t['plateau_return']:.2f}")
    if "evaluation" in card:
        print(card["evaluation"]["markdown"])
    print(f"written {out}/weights.pt, card.json, training_log.csv, training_curve.png")
    return 0
