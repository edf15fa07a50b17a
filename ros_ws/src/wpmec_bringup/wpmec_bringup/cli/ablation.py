"""``wpmec ablation``: each of MURAL's switches beyond the paper turned off, trained with the
same training seeds and budget, evaluated on the held-out seeds (``learning/ablation.py``)."""
from __future__ import annotations

import sys
from pathlib import Path

from wpmec_scheduler.models import REPO_MODELS
from wpmec_scheduler.policy import single_thread_inference

from ..readme_blocks import replace_block
from .common import add_cpu_kernels_option


def register(sub, name: str, help: str) -> None:
    p = sub.add_parser(
        name, help=help,
        description="Train every variant of the base model's switch set with one switch group "
        "back at the paper's value (and one with all of them off), with the same training seeds "
        "and budget; evaluate every seed's model on the held-out seeds and write OUT/ablation.md "
        "and ablation.json. Resumable: seeds already trained with the same settings are kept, "
        "and the rows of an earlier run in OUT that --only leaves out stay in the table when "
        "they were made with the same base, training seeds and evaluation.")
    add_cpu_kernels_option(p)
    p.add_argument("--base", default=str(REPO_MODELS / "mural-default"), metavar="DIR",
                   help="the model whose hyperparameters are the switch set (default: %(default)s)")
    p.add_argument("--out", default="runs/ablation", metavar="DIR",
                   help="where the variants are trained (default: %(default)s)")
    p.add_argument("--training-seeds", type=int, nargs="+", default=[0, 1, 2], metavar="SEED",
                   help="training seeds of every variant (default: 0 1 2)")
    p.add_argument("--seeds", type=int, default=5, help="held-out evaluation seeds 1000+ "
                   "(default: %(default)s)")
    p.add_argument("--slots", type=int, default=300, help="slots per evaluation run "
                   "(default: %(default)s)")
    p.add_argument("--workers", type=int, default=1, help="seeds trained in parallel")
    p.add_argument("--only", nargs="+", metavar="VARIANT", help="only these variants (slugs, "
                   "e.g. without-difference-reward paper-settings-every-switch-off)")
    p.add_argument("--readme", metavar="FILE", help="also rewrite the <!-- ablation:begin --> "
                   "block of FILE with the table")
    p.set_defaults(func=cmd_ablation)


def cmd_ablation(args) -> int:
    from wpmec_scheduler.learning.ablation import markdown, run_ablation   # torch
    base = Path(args.base)
    if not (base / "card.json").is_file():
        print(f"wpmec ablation: --base {base}: no card.json (a trained model directory)",
              file=sys.stderr)
        return 2
    if args.seeds < 1 or args.workers < 1:
        print("wpmec ablation: --seeds and --workers must be at least 1", file=sys.stderr)
        return 2
    single_thread_inference()
    doc = run_ablation(base, Path(args.out), args.training_seeds,
                       list(range(1000, 1000 + args.seeds)), args.slots, workers=args.workers,
                       only=args.only, log=lambda m: print(m, file=sys.stderr))
    table = markdown(doc)
    print(table)
    if args.readme:
        command = "wpmec ablation " + " ".join(sys.argv[2:])
        replace_block(Path(args.readme), "ablation", table, command)
    return 0
