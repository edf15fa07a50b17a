"""The hyperparameters of MURAL's Distral learner: one dataclass, validated like the scenario.

Every knob of observation, networks, learning, training and evaluation lives here once, with a
one-line doc and its allowed range (``wpmec_sim.config.param``), so ``validate``, ``from_dict``
and ``describe`` (the ``wpmec train --help`` text) work on it exactly as on ``WpmecConfig``.
The defaults of model.md section 7 / Table II: lambda = 0.5, mu = 5, gamma = 0.95, Adam lr 1e-3,
batch 128. The scenario (M, U, APs, reward scale, penalty, seed) is ``WpmecConfig``'s business.
"""
from __future__ import annotations

from dataclasses import dataclass

from wpmec_sim.config import ConfigError, param

#: the learned UAV sides that write model directories (``wpmec train --algorithm``)
ALGORITHMS = ("mural", "team", "scr")

# Every UAV sees at most MAX_UAVS - 1 others (padded): the observation does not depend on U.
MAX_UAVS_LIMIT = 64


@dataclass(frozen=True)
class DistralConfig:
    """Hyperparameters of Distral multi-task soft Q-learning for the UAV side (model.md 7)."""
    # -- Distral (Teh et al. 2017, eqs 3-5) ------------------------------------------------
    lam: float = param(0.5, "lambda = c_KL / (c_KL + c_ent): exponent of pi0 in V_u and pi_u",
                       ge=0, le=1)
    mu: float = param(5.0, "mu = 1 / (c_KL + c_ent): inverse temperature of the task policies",
                      gt=0, le=1e4)
    gamma: float = param(0.95, "discount of the per-slot reward", ge=0, lt=1)
    # -- networks ---------------------------------------------------------------------------
    hidden: int = param(128, "units per hidden layer (Q networks and pi0)", ge=1, le=4096)
    layers: int = param(2, "hidden layers per network", ge=1, le=8)
    # -- observation (observation.py) -------------------------------------------------------
    max_uavs: int = param(8, "largest U the observation has room for (others padded to "
                          "max_uavs - 1)", ge=1, le=MAX_UAVS_LIMIT)
    rings: int = param(6, "distance rings of the egocentric device grid (x 8 sectors)", ge=1,
                       le=16)
    ring_base: float = param(50.0, "outer radius of the first ring; each next ring doubles it",
                             gt=0, unit="m")
    others_beta: str = param("last_slot", "the others' beta in the observation: last_slot (the "
                             "state's, the paper's reading), round (the beta each other UAV chose "
                             "in the previous alternation round of this slot; round 1: last "
                             "slot's) or sequential (UAVs decide one after another in index "
                             "order inside each round; UAV u sees this round's choice of UAVs "
                             "< u, present flag 1, and last slot's beta of the rest, present "
                             "flag 0.5); not in the paper",
                             choices=("last_slot", "round", "sequential"))
    decision_order: str = param("index", "with others_beta=sequential, the order in which the "
                                "UAVs decide inside a round: index (0, 1, ...), service (the "
                                "best placed first: highest mean uplink rate from its position, "
                                "observation.service_quality) or battery (the fullest first); "
                                "not in the paper",
                                choices=("index", "service", "battery"))
    service_features: bool = param(False, "append each UAV's service quality (the devices' "
                                   "mean uplink rate, as a fraction of the rate at zero "
                                   "distance) at each of its 17 move destinations, and the "
                                   "others' at their positions (observation.py); not in the "
                                   "paper")
    coverage_features: bool = param(False, "append, for each of the UAV's 17 move "
                                    "destinations, the service it would add to what the others "
                                    "known to serve already give the devices (the mean over the "
                                    "devices of the rate above their best known server's, as a "
                                    "fraction of its own q; observation.py); with others_beta="
                                    "sequential it follows the choices of this round; not in "
                                    "the paper")
    model_prior: str = param("none", "the one-step model prior (prior.py): none, or alone "
                             "(the exact gain of each of the UAV's 34 actions in this slot, it "
                             "alone acting and the others charging and loitering, and each "
                             "other UAV's best gain, appended to the observation; Q_u adds its "
                             "own gains to the network's output, so the network learns what "
                             "one step does not see), or sequential (with others_beta="
                             "sequential: the same, but each deciding UAV's gains given the "
                             "actions chosen before it in the round, the undecided ones "
                             "charging and loitering); MURAL only; not in the paper",
                             choices=("none", "alone", "sequential"))
    # -- learning ---------------------------------------------------------------------------
    lr: float = param(1e-3, "Adam learning rate (Q networks and pi0)", gt=0, le=1)
    lr_schedule: str = param("constant", "learning rate over training: constant (Table II) or "
                             "linear (from lr at the first update down to lr_final x lr at the "
                             "last; not in the paper)", choices=("constant", "linear"))
    lr_final: float = param(0.0, "with lr_schedule=linear: the last update's rate as a fraction "
                            "of lr", ge=0, le=1)
    batch_size: int = param(128, "transitions per gradient step", ge=1, le=65536)
    buffer_size: int = param(20000, "replay capacity in joint transitions (slots x envs)",
                             ge=1, le=10_000_000)
    learning_starts: int = param(2000, "joint transitions collected before the first update",
                                 ge=1)
    updates_per_slot: int = param(1, "gradient steps (Q_u then pi0) per batched slot", ge=1,
                                  le=64)
    target_tau: float = param(0.005, "Polyak rate of the target networks (1 = hard copy)",
                              gt=0, le=1)
    target_every: int = param(1, "gradient steps between target updates", ge=1)
    grad_clip: float = param(10.0, "max global gradient norm per network group", gt=0)
    update_every: int = param(1, "batched slots between gradient rounds (not in the paper; 1: "
                              "every slot, Algorithm 1)", ge=1, le=64)
    next_observation: str = param("first_round", "s' of a stored transition: first_round (the "
                                  "next slot's round-1 observation, every other UAV shown as "
                                  "present with last slot's beta) or acted (the observation the "
                                  "UAV acts on in the next slot; with others_beta=sequential it "
                                  "shows the choices of the UAVs before it, as the one acted on "
                                  "at t does); not in the paper", choices=("first_round", "acted"))
    n_step: int = param(1, "n-step targets: a stored transition carries the discounted reward of "
                        "n slots and bootstraps on gamma^n V(s at t + n), fewer at an episode's "
                        "end (1: the one-step loss (30); not in the paper)", ge=1, le=100)
    # -- credit assignment (not in the paper; credit.py) ------------------------------------
    reward: str = param("shared", "per-UAV reward: shared (19)-(20), the paper's, or difference "
                        "(eta minus eta of the same slot without UAV u's service, credit.py)",
                        choices=("shared", "difference"))
    # -- guided exploration (not in the paper; guide.py) ------------------------------------
    guide: str = param("none", "behaviour of some training environments: none (every one "
                       "samples the task policies, Algorithm 1) or table_lookahead (a one-step "
                       "search with the exact slot model over the table's nobody-serves and "
                       "one-UAV-serves actions; off-policy data for (30) and pi0, guide.py)",
                       choices=("none", "table_lookahead"))
    guide_fraction: float = param(0.25, "with guide: the fraction of the num_envs training "
                                  "environments the guide drives (the first round(f x "
                                  "num_envs))", ge=0, le=1)
    # -- training ---------------------------------------------------------------------------
    episodes: int = param(640, "training episodes in all (num_envs run in lockstep)", ge=1,
                          le=10_000_000)
    num_envs: int = param(8, "environments stepped in lockstep", ge=1, le=4096)
    train_devices: str = param("", "M of the training episodes, drawn per iteration from this "
                               "comma-separated list (e.g. 20,40,60,80,100; empty: the "
                               "scenario's M); validation and evaluation run the scenario's; "
                               "not in the paper")
    train_aps: str = param("", "the same for the number of APs (e.g. 4,5,6,7,8,9)")
    slots: int = param(100, "slots per episode", ge=1, le=100_000)
    start_energy_min: float = param(0.0, "training episodes draw each UAV's initial energy from "
                                    "[start_energy_min, start_energy_max] x E_max", ge=0, le=1)
    start_energy_max: float = param(1.0, "(exploring starts: the scenario's [0.5, 1] would never "
                                    "show a nearly empty battery)", ge=0, le=1)
    device_side: str = param("mural", "device scheduler during training (fallback: threshold "
                             "alpha, tau = 0.5)", choices=("mural", "fallback"))
    train_max_rounds: int = param(0, "alternation rounds per training slot (0: the scenario's "
                                  "I_max, as Algorithm 1; fewer is faster, not in the paper)",
                                  ge=0, le=100)
    threads: int = param(1, "torch CPU threads (fixed so that runs are bit-for-bit repeatable)",
                         ge=1, le=256)
    validate_every: int = param(5, "iterations between greedy-policy checks on the validation "
                                "seeds (0: never)", ge=0)
    validate_seeds: int = param(4, "validation scenario seeds 900000, 900001, ... (neither "
                                "training nor held-out)", ge=1, le=100)
    validate_slots: int = param(0, "slots per validation episode (0: slots, the training "
                                "episodes' length); longer ones see the batteries run down as "
                                "a 300-slot evaluation does (not in the paper)", ge=0,
                                le=100_000)
    validate_batched: bool = param(False, "run the validation seeds as one batch of environments "
                                   "(about validate_seeds times faster; the alternation then "
                                   "stops on the whole batch's convergence, so a seed's run can "
                                   "differ slightly from its run alone)")
    policy_weights: str = param("online", "the weights that validation checks and the model "
                                "keeps: online (the networks that learn, as the paper) or "
                                "average (the Polyak average of them that the target networks "
                                "already keep, rate target_tau: weight averaging, smoother "
                                "than one gradient step's weights; not in the paper)",
                                choices=("online", "average"))
    average_rate: float = param(0.0, "with policy_weights=average: the rate of a running "
                                "average of the online weights kept apart from the target "
                                "networks and updated after every gradient step (0: the "
                                "target networks themselves, rate target_tau); under "
                                "target_tau it averages over more steps; not in the paper",
                                ge=0.0, le=1.0)
    select_best: bool = param(True, "keep the checkpoint with the best validation reward "
                              "(else the final weights)")
    select_max_violations: float = param(-1.0, "with select_best: checks whose UAV violations "
                                         "per validation episode are at most this rank above "
                                         "every check with more, the best reward first within "
                                         "each group (-1: off, the reward alone decides; not in "
                                         "the paper)", ge=-1, le=1e6)
    revalidate_top: int = param(0, "with select_best: the number of best checks (by the rule "
                                "above) validated again when training ends, on "
                                "revalidate_seeds further validation seeds; the kept checkpoint "
                                "is the best of them by the same rule over all the validation "
                                "episodes each ran (0: off; fewer of the checks' lucky seeds "
                                "decide; not in the paper)", ge=0, le=1000)
    revalidate_seeds: int = param(48, "with revalidate_top: the further validation seeds, "
                                  "900000 + validate_seeds on", ge=1, le=1000)
    # -- evaluation (evaluate.py) -----------------------------------------------------------
    eval_seed: int = param(1000, "first held-out scenario seed (training seeds are >= 1e6)",
                           ge=0, lt=1_000_000)
    eval_seeds: int = param(5, "held-out scenario seeds evaluated after training", ge=0,
                            le=1000)
    eval_slots: int = param(100, "slots per held-out evaluation run", ge=1, le=100_000)

    def _check(self, prefix: str) -> None:
        if self.episodes % self.num_envs:
            raise ConfigError(f"{prefix}episodes = {self.episodes!r}: must be a multiple of "
                              f"{prefix}num_envs = {self.num_envs!r} (episodes run in lockstep)")
        if self.start_energy_min > self.start_energy_max:
            raise ConfigError(f"{prefix}start_energy_min = {self.start_energy_min!r}: must not "
                              f"exceed {prefix}start_energy_max = {self.start_energy_max!r}")
        if self.model_prior == "sequential" and self.others_beta != "sequential":
            raise ConfigError(f"{prefix}model_prior = 'sequential': needs {prefix}others_beta = "
                              f"'sequential' (got {self.others_beta!r})")
        if self.decision_order != "index" and self.others_beta != "sequential":
            raise ConfigError(f"{prefix}decision_order = {self.decision_order!r}: needs "
                              f"{prefix}others_beta = 'sequential' (got {self.others_beta!r})")
        for name in ("train_devices", "train_aps"):
            scenario_list(getattr(self, name), prefix + name)
        if self.n_step > 1 and self.next_observation != "first_round":
            raise ConfigError(f"{prefix}n_step = {self.n_step!r}: needs "
                              f"{prefix}next_observation = 'first_round' (got "
                              f"{self.next_observation!r})")
        if self.average_rate > 0 and self.policy_weights != "average":
            raise ConfigError(f"{prefix}average_rate = {self.average_rate!r}: needs "
                              f"{prefix}policy_weights = 'average' (got "
                              f"{self.policy_weights!r})")
        if self.revalidate_top > 0 and not (self.select_best and self.validate_every):
            raise ConfigError(f"{prefix}revalidate_top = {self.revalidate_top!r}: needs "
                              f"{prefix}select_best = True and {prefix}validate_every >= 1 (got "
                              f"{self.select_best!r} and {self.validate_every!r})")
        if self.batch_size > self.buffer_size:
            raise ConfigError(f"{prefix}batch_size = {self.batch_size!r}: must not exceed "
                              f"{prefix}buffer_size = {self.buffer_size!r}")


def scenario_list(text: str, path: str = "value") -> tuple[int, ...]:
    """The integers of a comma-separated list such as ``train_devices`` (empty: ()); a
    ConfigError naming ``path`` otherwise. Their range is the scenario's (checked in training)."""
    if not text.strip():
        return ()
    try:
        values = tuple(int(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"{path} = {text!r}: expected comma-separated integers, e.g. "
                          f"20,40,60") from None
    if any(v < 1 for v in values):
        raise ConfigError(f"{path} = {text!r}: every value must be at least 1")
    return values
