"""Optimality of the device side (alpha, tau) against brute force over random instances.

The reference here is independent of the implementation: it evaluates each device's battery at
the end of phase 1 and of the slot from the physics of model.md section 3 (what it draws, what it
harvests, phase by phase) on a 10,001-point grid of tau, and the bits and energy of the slot from
(4), (5), (9). ``wpmec_scheduler.device_scheduling`` must be at least as good as every grid
point (relative tolerance 1e-9), feasible whenever a feasible tau exists, and, where none does,
no worse in total shortfall than any grid point.
"""
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings, strategies as st

from wpmec_scheduler.device_scheduling import TAU_RULES, schedule_devices
from wpmec_sim.config import DeviceConfig

GRID = np.linspace(0.0, 1.0, 10_001)
REL = 1e-9
pytestmark = pytest.mark.filterwarnings("error")     # no RuntimeWarning may escape


# --------------------------------------------------------------------------------------------
# Reference physics (per instance; vectorised over the grid)
# --------------------------------------------------------------------------------------------

def slacks(tau, E, ph, tx, alpha, p_loc, T):
    """Battery left at the end of phase 1 and of the slot, (len(tau), M, 2) J; < 0 = violated."""
    t = np.asarray(tau, float)[:, None]
    a = np.asarray(alpha, float)[None, :]
    # phase 1 lasts tau T: type-1 offloads (draws p_loc + P), type-2 harvests (draws p_loc - p_h)
    phase1 = E - (p_loc + a * tx) * t * T + (1 - a) * ph * t * T
    # whole slot: offload share o, harvest share 1 - o; local computing all the time
    o = a * t + (1 - a) * (1 - t)
    whole = E + ph * (1 - o) * T - p_loc * T - tx * o * T
    return np.stack(np.broadcast_arrays(phase1, whole), -1)


def slot_value(tau, alpha, R, tx, uav, p_loc, b_loc, T, objective):
    t = np.asarray(tau, float)[:, None]
    a = np.asarray(alpha, float)[None, :]
    o = a * t + (1 - a) * (1 - t)
    bits = T * (b_loc + o * R).sum(-1)
    energy = T * (p_loc + o * tx).sum(-1) + T * uav
    return bits if objective == "bits" else bits / energy


def own_margin(E, ph, tx, alpha, p_loc, T):
    """max over tau in [0, 1] of min(phase-1, whole-slot slack) per device: >= 0 iff not starved.

    Both slacks are linear in tau, so the max of their min lies at 0, 1 or where they cross.
    """
    s0 = slacks([0.0], E, ph, tx, alpha, p_loc, T)[0]
    s1 = slacks([1.0], E, ph, tx, alpha, p_loc, T)[0]
    d0, d1 = s0[:, 0] - s0[:, 1], s1[:, 0] - s1[:, 1]
    with np.errstate(divide="ignore", invalid="ignore"):
        cross = np.where(d0 * d1 < 0, d0 / (d0 - d1), 0.0)
    cands = [np.zeros_like(E), np.ones_like(E), cross]
    best = np.full(E.shape, -np.inf)
    for c in cands:
        v = s0 + (s1 - s0) * c[:, None]
        best = np.maximum(best, v.min(-1))
    return best


def scale(E, ph, tx, p_loc, T):
    """Energy scale of each device (J), for tolerances."""
    return E + (p_loc + tx + ph) * T + 1e-12


def value_scale(R, uav, b_loc, T, objective):
    """Magnitude of the objective (bits, or bit/J): relative tolerances are taken of this, so
    that a rate of 1e-38 bit/s next to 1e7 bit/s does not ask for 1e-45 accuracy."""
    bits = T * (len(R) * b_loc + R.sum()) + 1e-300
    return bits if objective == "bits" else bits / (T * uav)


# --------------------------------------------------------------------------------------------
# Strategies: realistic magnitudes (model.md defaults) and wider ranges
# --------------------------------------------------------------------------------------------

@st.composite
def instances(draw, max_m=8):
    """A random slot: hypothesis picks the structure (sizes, which values are special: zero,
    exactly at a threshold, out of the realistic range), numpy draws the continuous values."""
    m = draw(st.integers(1, max_m))
    wide = draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    T = draw(st.sampled_from([1.0, 0.5, 2.0])) if not wide else float(rng.uniform(0.05, 10.0))
    k = draw(st.sampled_from([1e-28, 0.0, 8e-28, 4e-27]))
    f = draw(st.sampled_from([5e8, 1e9]))
    P = draw(st.sampled_from([0.1, 0.05, 0.5]))
    dev = DeviceConfig(cpu_frequency=f, cycles_per_bit=50.0, energy_coefficient=k, tx_power=P)
    local = draw(st.booleans())
    p_loc = k * f ** 3 if local else 0.0
    theta = (p_loc + P) * T
    kind = st.lists(st.integers(0, 4), min_size=m, max_size=m)
    # energy: realistic [0, 0.5] J, wide [0, 5] J, empty, exactly Theta_s, half of it
    ek = np.array(draw(kind))
    E = np.select([ek == 0, ek == 1, ek == 2, ek == 3],
                  [rng.uniform(0, 0.5 if not wide else 3.0, m), rng.uniform(0, 5.0, m),
                   np.zeros(m), np.full(m, theta)], 0.5 * theta)
    # harvest: realistic [0, 0.5] W, wide [0, 3] W, none, exactly p_loc
    hk = np.array(draw(kind))
    ph = np.select([hk <= 1, hk == 2, hk == 3], [rng.uniform(0, 0.5, m), rng.uniform(0, 3.0, m),
                                                np.zeros(m)], p_loc)
    offload = draw(st.sampled_from(["some", "all", "none"]))   # none: no type-1 UAV at all
    has = {"some": rng.random(m) < 0.7, "all": np.ones(m, bool), "none": np.zeros(m, bool)}[offload]
    R = np.where(has, rng.uniform(0, 2e7 if not wide else 1e8, m), 0.0)
    tx = np.where(has, P, 0.0)
    uav = draw(st.sampled_from([4 * 6.5, float(rng.uniform(5.0, 40.0)),
                                float(rng.uniform(0.05, 200.0))]))
    alpha_mode = draw(st.sampled_from(["threshold", "threshold", "random", "ones", "zeros"]))
    alpha = {"threshold": None, "random": rng.integers(0, 2, m).astype(np.int8),
             "ones": np.ones(m, np.int8), "zeros": np.zeros(m, np.int8)}[alpha_mode]
    return dict(E=E, ph=ph, R=R, tx=tx, uav=uav, dev=dev, T=T, local=local, alpha=alpha)


def _powers(inst):
    dev = inst["dev"]
    if inst["local"]:
        f = dev.cpu_frequency
        return dev.energy_coefficient * f ** 3, f / dev.cycles_per_bit
    return 0.0, 0.0


def _check_mural(inst, objective, tau_rule):
    E, ph, R, tx, T = inst["E"], inst["ph"], inst["R"], inst["tx"], inst["T"]
    p_loc, b_loc = _powers(inst)
    s = schedule_devices(E, ph, R, tx, inst["uav"], inst["dev"], T, objective=objective,
                         local=inst["local"], tau_rule=tau_rule, alpha=inst["alpha"])
    alpha, tau = s.alpha[0], float(s.tau[0])
    assert s.alpha.shape == (1, len(E)) and s.tau.shape == (1,)
    assert 0.0 <= tau <= 1.0 and np.isfinite(s.objective).all()
    if inst["alpha"] is not None:
        assert (alpha == inst["alpha"]).all()
    else:
        assert (alpha == (E > (p_loc + inst["dev"].tx_power) * T)).all()
    sc = scale(E, ph, tx, p_loc, T)
    tol = 1e-9 * sc

    # starved devices: none of their own tau works; the others have one (beyond rounding)
    margin = own_margin(E, ph, tx, alpha, p_loc, T)
    starved = s.starved[0]
    assert not (starved & (margin > tol)).any(), "a device with a feasible tau marked starved"
    assert not (~starved & (margin < -tol)).any(), "a device with no feasible tau not starved"
    assert s.n_starved[0] == starved.sum()

    ns = ~starved
    grid_slack = slacks(GRID, E, ph, tx, alpha, p_loc, T)[:, ns].reshape(len(GRID), -1)
    joint = grid_slack.min(-1, initial=np.inf)                  # (G,): >= 0 where feasible
    own = slacks([tau], E, ph, tx, alpha, p_loc, T)[0, ns].min(-1)
    value = slot_value([tau], alpha, R, tx, inst["uav"], p_loc, b_loc, T, objective)[0]
    vtol = REL * value_scale(R, inst["uav"], b_loc, T, objective)
    assert s.objective[0] == pytest.approx(value, rel=REL, abs=vtol)
    if not s.infeasible[0]:
        assert (own >= -tol[ns]).all(), "returned tau violates a non-starved device"
        assert s.lower[0] <= tau <= s.upper[0] and s.shortfall[0] == 0.0
        feasible = joint >= 0
        if tau_rule == "theorem3":      # an end of the interval, not necessarily the best one
            assert tau in (s.lower[0], s.upper[0])
        elif feasible.any():
            grid_values = slot_value(GRID[feasible], alpha, R, tx, inst["uav"], p_loc, b_loc, T,
                                     objective)
            best = grid_values.max()
            assert value >= best - vtol, (value, best)
    else:
        assert s.lower[0] > s.upper[0]
        # no grid point is feasible beyond rounding
        assert not (joint >= tol[ns].max()).any(), "infeasible, yet a grid tau works"
        short_grid = np.maximum(-grid_slack, 0).sum(-1)
        short_tau = np.maximum(-slacks([tau], E, ph, tx, alpha, p_loc, T)[0, ns], 0).sum()
        stol = 1e-12 * sc.sum()
        assert s.shortfall[0] == pytest.approx(short_tau, rel=1e-9, abs=stol)
        assert s.shortfall[0] <= short_grid.min() * (1 + 1e-9) + stol
        assert s.shortfall[0] > 0
    return s


# --------------------------------------------------------------------------------------------
# MURAL: efficiency, exact rule (and the Theorem-3 rule stays feasible)
# --------------------------------------------------------------------------------------------

@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_efficiency_tau_is_optimal_on_grid(inst):
    _check_mural(inst, "efficiency", "exact")


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_bits_with_given_alpha_is_optimal_on_grid(inst):
    if inst["alpha"] is None:      # alpha=None with objective='bits' is SCR (tested below)
        p_loc, _ = _powers(inst)
        inst["alpha"] = (inst["E"] > (p_loc + inst["dev"].tx_power) * inst["T"]).astype(np.int8)
    _check_mural(inst, "bits", "exact")


@st.composite
def conflicting(draw):
    """A slot with alpha given and two devices that need disjoint tau: X, a type-1 device with
    little energy (an upper bound), and Y, a type-2 device far from its threshold (a lower
    bound). Most of these are infeasible."""
    inst = draw(instances(max_m=6))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    P, T = inst["dev"].tx_power, inst["T"]
    m = len(inst["E"])
    alpha = inst["alpha"] if inst["alpha"] is not None else rng.integers(0, 2, m).astype(np.int8)
    extra = dict(E=[rng.uniform(0, 0.3) * P * T, rng.uniform(0, 0.3) * P * T],
                 ph=[rng.uniform(0, 1) * P, rng.uniform(0.5, 5) * P],
                 R=[rng.uniform(0, 2e7), rng.uniform(0, 2e7)], tx=[P, P])
    for key, v in extra.items():
        inst[key] = np.concatenate((inst[key], v))
    inst["alpha"] = np.concatenate((alpha, [1, 0])).astype(np.int8)
    return inst


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(conflicting(), st.sampled_from(["efficiency", "bits"]), st.sampled_from(TAU_RULES))
def test_infeasible_slots_minimise_the_total_shortfall(inst, objective, tau_rule):
    _check_mural(inst, objective, tau_rule)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances())
def test_theorem3_rule_picks_an_end_of_the_feasible_interval(inst):
    E, ph, R, tx, T = inst["E"], inst["ph"], inst["R"], inst["tx"], inst["T"]
    kw = dict(local=inst["local"], alpha=inst["alpha"])
    exact = schedule_devices(E, ph, R, tx, inst["uav"], inst["dev"], T, **kw)
    thm3 = schedule_devices(E, ph, R, tx, inst["uav"], inst["dev"], T, tau_rule="theorem3", **kw)
    assert (exact.theorem3_differs == thm3.theorem3_differs).all()
    if not exact.infeasible[0]:
        assert thm3.tau[0] in (exact.lower[0], exact.upper[0])
        assert thm3.objective[0] <= exact.objective[0] * (1 + REL) + 1e-300
        if exact.theorem3_differs[0]:
            assert thm3.tau[0] != exact.tau[0]
        else:
            assert thm3.objective[0] == pytest.approx(exact.objective[0], rel=REL)


# --------------------------------------------------------------------------------------------
# Theorem 3 (sign of A) against the exact sign of AD - BC
# --------------------------------------------------------------------------------------------

def test_finds_slots_where_theorem3_picks_the_wrong_end():
    """Realistic slots where the sign of A and of AD - BC disagree: Theorem 3 loses efficiency.

    Corollary 1 assumes B C is negligible next to A D; with M devices B grows with M f / C1 while
    A is a difference of rates, so for enough devices or weak links the sign flips.
    """
    rng = np.random.default_rng(3)
    dev = DeviceConfig()
    n, m = 400, 40
    E = rng.uniform(0, 0.5, (n, m))
    ph = rng.uniform(0, 0.5, (n, m))
    R = rng.uniform(0, 2e7, (n, m)) * rng.uniform(0.02, 1.0, (n, 1))   # some slots: weak links
    tx = np.full((n, m), 0.1)
    uav = rng.uniform(4 * 5.0, 4 * 7.0, n)
    exact = schedule_devices(E, ph, R, tx, uav, dev, 1.0)
    thm3 = schedule_devices(E, ph, R, tx, uav, dev, 1.0, tau_rule="theorem3")
    found = np.flatnonzero(exact.theorem3_differs)
    assert found.size >= 5, "expected realistic slots where Theorem 3 is wrong"
    assert (thm3.objective[found] < exact.objective[found]).all()
    assert (thm3.tau[found] != exact.tau[found]).all()
    # elsewhere (feasible) the two rules agree
    same = ~exact.theorem3_differs & ~exact.infeasible
    np.testing.assert_array_equal(thm3.tau[same], exact.tau[same])
    # and the losing end really is worse: f at the other end of the interval
    p_loc, b_loc = 0.0125, 1e7
    for i in found[:5]:
        other = slot_value([thm3.tau[i]], exact.alpha[i], R[i], tx[i], uav[i], p_loc, b_loc, 1.0,
                           "efficiency")[0]
        best = slot_value([exact.tau[i]], exact.alpha[i], R[i], tx[i], uav[i], p_loc, b_loc, 1.0,
                          "efficiency")[0]
        assert best > other


# --------------------------------------------------------------------------------------------
# SCR: alpha and tau for the most bits, against a brute force over alpha and a tau grid
# --------------------------------------------------------------------------------------------

@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(instances(max_m=4))
def test_scr_bits_beat_brute_force_over_alpha_and_tau(inst):
    E, ph, R, tx, T, uav = inst["E"], inst["ph"], inst["R"], inst["tx"], inst["T"], inst["uav"]
    m = len(E)
    p_loc, b_loc = _powers(inst)
    s = schedule_devices(E, ph, R, tx, uav, inst["dev"], T, objective="bits",
                         local=inst["local"])
    tau, alpha = float(s.tau[0]), s.alpha[0]
    sc = scale(E, ph, tx, p_loc, T)
    tol = 1e-9 * sc
    thr = (E > (p_loc + inst["dev"].tx_power) * T).astype(np.int8)

    # starved: neither type has a tau of its own
    m0 = own_margin(E, ph, tx, np.zeros(m), p_loc, T)
    m1 = own_margin(E, ph, tx, np.ones(m), p_loc, T)
    margin = np.maximum(m0, m1)
    starved = s.starved[0]
    assert not (starved & (margin > tol)).any()
    assert not (~starved & (margin < -tol)).any()
    assert (alpha[starved] == thr[starved]).all()
    ns = ~starved

    value = slot_value([tau], alpha, R, tx, uav, p_loc, b_loc, T, "bits")[0]
    vtol = REL * value_scale(R, uav, b_loc, T, "bits")
    assert s.objective[0] == pytest.approx(value, rel=REL, abs=vtol)
    own = slacks([tau], E, ph, tx, alpha, p_loc, T)[0].min(-1)

    # brute force: every alpha in {0, 1}^M on the grid (starved devices keep alpha*)
    combos = np.array(np.meshgrid(*[[0, 1]] * m, indexing="ij")).reshape(m, -1).T   # (C, M)
    combos = combos[(combos[:, starved] == thr[starved]).all(-1)]
    sl = np.stack([slacks(GRID, E, ph, tx, np.full(m, k), p_loc, T) for k in (0, 1)])
    ok_type = sl.min(-1) >= 0                                  # (2, G, M)
    short_type = np.maximum(-sl, 0).sum(-1)                    # (2, G, M)
    pick = combos[:, None, :] == 1                             # (C, 1, M)
    ok = np.where(pick, ok_type[1], ok_type[0])[..., ns].all(-1)                   # (C, G)
    short = np.where(pick, short_type[1], short_type[0])[..., ns].sum(-1)          # (C, G)
    o = np.where(pick, GRID[None, :, None], 1 - GRID[None, :, None])               # (C, G, M)
    bits = T * (m * b_loc + (o * R).sum(-1))
    best_bits = bits[ok].max() if ok.any() else -np.inf
    best_short = short.min()
    # with alpha free, every device that is not starved can harvest all slot long (type-1 at
    # tau = 0, type-2 at tau = 1), so SCR always has a feasible tau
    assert not s.infeasible[0] and best_bits > -np.inf
    assert (own[ns] >= -tol[ns]).all()
    assert s.shortfall[0] == 0.0 and s.lower[0] <= tau <= s.upper[0]
    assert value >= best_bits - vtol


# --------------------------------------------------------------------------------------------
# Batches of random slots: realistic magnitudes, many instances at once
# --------------------------------------------------------------------------------------------

@pytest.mark.parametrize("local", [True, False])
def test_realistic_batch_is_feasible_and_optimal(local):
    rng = np.random.default_rng(11 + local)
    dev = DeviceConfig()
    n, m = 300, 12
    E = rng.uniform(0, 0.5, (n, m))
    E[:20] = 0.0                                      # empty batteries
    ph = rng.uniform(0, 0.5, (n, m))
    has = rng.random((n, m)) < 0.8
    R = np.where(has, rng.uniform(0, 2e7, (n, m)), 0.0)
    tx = np.where(has, 0.1, 0.0)
    uav = rng.uniform(20.0, 30.0, n)
    s = schedule_devices(E, ph, R, tx, uav, dev, 1.0, local=local)
    p_loc, b_loc = (0.0125, 1e7) if local else (0.0, 0.0)
    grid = GRID[::10]
    for i in range(n):
        ns = ~s.starved[i]
        sl = slacks(grid, E[i], ph[i], tx[i], s.alpha[i], p_loc, 1.0)[:, ns].min(-1)
        own = slacks([s.tau[i]], E[i], ph[i], tx[i], s.alpha[i], p_loc, 1.0)[0, ns].min(-1)
        if not s.infeasible[i]:
            assert (own >= -1e-12).all()
            vals = slot_value(grid, s.alpha[i], R[i], tx[i], uav[i], p_loc, b_loc, 1.0,
                              "efficiency")
            ok = (sl >= 0).all(-1)
            if ok.any():
                assert s.objective[i] >= vals[ok].max() * (1 - REL)
