"""Training is reproducible: several seeds with a stated selection rule, and a tiny run of every
trainable algorithm against committed digests, so that a change of the code that alters what
is learned shows up here (regenerate deliberately with
`.venv/bin/python tests/unit/test_training_reproducible.py --write`)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from wpmec_scheduler.algorithms import TRAINABLE, load_model
from wpmec_scheduler.distral.config import DistralConfig
from wpmec_scheduler.learning.card import cpu_numerics, weights_digest
from wpmec_scheduler.learning.seeds import seed_dir, seed_model_dirs, selected_seed, train_seeds
from wpmec_scheduler.learning.train import train
from wpmec_sim.config import make_config

FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "tiny_training_digests.json"
CFG = make_config({"world": {"num_devices": 6, "num_uavs": 2, "num_aps": 2}})
TINY = DistralConfig(hidden=16, layers=1, episodes=4, num_envs=2, slots=10, learning_starts=8,
                     batch_size=8, buffer_size=200, eval_seeds=1, eval_slots=5,
                     validate_every=1, validate_seeds=1)


def tiny_digests(tmp: Path) -> dict[str, str]:
    return {alg: train(CFG, TINY, tmp / alg, progress=False, evaluate_after=False,
                       log=lambda m: None, algorithm=alg)["weights_digest"] for alg in TRAINABLE}


def test_tiny_training_matches_the_committed_digests(tmp_path):
    """The fixture holds one digest set per machine it was written on (the last bits of a float
    depend on the CPU's SIMD kernels: AVX2 and AVX-512 machines train different weights from the
    first differently rounded operation on); the run must equal one of them. A code change that
    alters training matches none."""
    machines = json.loads(FIXTURE.read_text())["machines"]
    got = tiny_digests(tmp_path)
    assert any(got == m["digests"] for m in machines), (
        f"training learns something else than the committed fixture (this machine: "
        f"{cpu_numerics()}; fixture: {[m['cpu'] for m in machines]}): if the change is meant, "
        "regenerate it with `.venv/bin/python tests/unit/test_training_reproducible.py --write` "
        "(on each kind of machine) and retrain the committed models")


def test_cpu_numerics_names_the_simd_level():
    cpu = cpu_numerics()
    assert set(cpu) == {"model", "torch_capability", "numpy_simd"}
    assert cpu["torch_capability"] in ("DEFAULT", "AVX2", "AVX512", "ZVECTOR", "VSX", "SVE256",
                                       "NO AVX")


def test_several_seeds_keep_the_stated_one(tmp_path):
    out = tmp_path / "model"
    card = train_seeds(CFG, TINY, out, [3, 5], algorithm="mural", log=lambda m: None,
                       evaluate_after=False)
    per = card["training_seeds"]["per_seed"]
    assert set(per) == {"3", "5"} and card["training_seeds"]["seeds"] == [3, 5]
    best = {s: per[str(s)]["best_validation"]["reward_per_slot"] for s in (3, 5)}
    kept = card["training_seeds"]["kept"]
    assert best[kept] == max(best.values())
    # the kept directory is the kept seed's model, and each seed's directory loads on its own
    assert card["weights_digest"] == per[str(kept)]["weights_digest"]
    agent, _, _ = load_model(out, CFG)
    assert weights_digest(agent) == per[str(kept)]["weights_digest"]
    assert seed_model_dirs(out) == [seed_dir(out, 3), seed_dir(out, 5)]
    for s in (3, 5):
        assert json.loads((seed_dir(out, s) / "card.json").read_text())["seed"] == s
    assert per["3"]["weights_digest"] != per["5"]["weights_digest"]
    assert seed_model_dirs(seed_dir(out, 3)) == [seed_dir(out, 3)]   # a single-seed model
    # an interrupted run resumes: a finished seed with the same settings is not trained again
    said = []
    again = train_seeds(CFG, TINY, out, [3, 5], algorithm="mural", log=said.append,
                        evaluate_after=False)
    assert sum("already trained" in line for line in said) == 2
    assert again["training_seeds"]["per_seed"] == per


def test_selection_rule_ties_go_to_the_lowest_seed():
    card = lambda r: {"training": {"best_validation": {"reward_per_slot": r}}}  # noqa: E731
    assert selected_seed({2: card(1.0), 0: card(1.0), 1: card(0.5)}) == 0
    assert selected_seed({2: card(1.5), 0: card(1.0)}) == 2
    # with a violation limit the seeds within it come first (the checkpoints' own key)
    viol = lambda r, v: {"training": {"best_validation": {"reward_per_slot": r,  # noqa: E731
                                                          "violations": v}}}
    limit = DistralConfig(select_max_violations=1.0)
    assert selected_seed({0: viol(1.5, 3.0), 1: viol(1.2, 0.5)}) == 0
    assert selected_seed({0: viol(1.5, 3.0), 1: viol(1.2, 0.5)}, limit) == 1
    assert selected_seed({0: viol(1.5, 3.0), 1: viol(1.2, 2.0)}, limit) == 0
    with pytest.raises(ValueError):
        train_seeds(CFG, TINY, "unused", [1, 1])


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    import tempfile
    digests = tiny_digests(Path(tempfile.mkdtemp()))
    here = cpu_numerics()
    # keep the other machines' sets; this machine's replaces its own
    kept = [m for m in json.loads(FIXTURE.read_text())["machines"] if m["cpu"] != here]
    FIXTURE.write_text(json.dumps({"config": "tests/unit/test_training_reproducible.py CFG, TINY",
                                   "machines": kept + [{"cpu": here, "digests": digests}]},
                                  indent=1) + "\n")
    print(f"wrote {FIXTURE}: {here}: {digests}")
