"""MURAL's device side (model.md section 6): hand-checked slots, modes, shapes and bad input."""
import numpy as np
import pytest

from wpmec_scheduler.device_scheduling import device_types, schedule_devices
from wpmec_sim.config import DeviceConfig, make_config
from wpmec_sim.physics import DeviceDecision

pytestmark = pytest.mark.filterwarnings("error")     # no RuntimeWarning may escape

DEV = DeviceConfig()          # f = 5e8, C1 = 50, k = 1e-28 (p_loc = 0.0125 W), P = 0.1 W
P_LOC, B_LOC = 0.0125, 1e7    # W, bit/s
UAV = 26.0                    # 4 UAVs at about 6.5 W


def one(E, ph, R, tx, uav=UAV, **kw):
    return schedule_devices(np.atleast_1d(E), np.atleast_1d(ph), np.atleast_1d(R),
                            np.atleast_1d(tx), uav, DEV, 1.0, **kw)


# --------------------------------------------------------------------------------------------
# alpha* (13)
# --------------------------------------------------------------------------------------------

def test_device_types_threshold_is_strict_and_uses_configured_power():
    theta = (P_LOC + 0.1) * 1.0                       # 0.1125 J
    E = np.array([0.0, theta - 1e-9, theta, theta + 1e-9, 0.5])
    assert device_types(E, DEV, 1.0).tolist() == [0, 0, 0, 1, 1]
    assert device_types(E, DEV, 1.0).dtype == np.int8
    # offloading only: Theta_s = P T
    assert device_types(np.array([0.1, 0.1 + 1e-9]), DEV, 1.0, local=False).tolist() == [0, 1]
    # the slot length scales the threshold; any shape is kept
    assert device_types(np.full((2, 3), 0.2), DEV, 2.0).tolist() == [[0, 0, 0]] * 2
    # the configuration from make_config works as is
    assert device_types(E, make_config().device, 1.0).tolist() == [0, 0, 0, 1, 1]


# --------------------------------------------------------------------------------------------
# Hand-checked slots (T = 1 s, defaults)
# --------------------------------------------------------------------------------------------

def test_single_type1_device_takes_the_upper_end():
    # E = 0.3 > 0.1125: type-1; 17a: 0.1125 tau <= 0.3, 17b: 0.3 tau <= 0.4875: [0, 1]
    s = one(0.3, 0.2, 1e7, 0.1)
    assert isinstance(s, DeviceDecision) and s.local
    assert s.alpha.tolist() == [[1]] and s.alpha.shape == (1, 1) and s.tau.shape == (1,)
    assert s.lower[0] == 0.0 and s.upper[0] == 1.0
    # A = 1e7, B = 1e7, C = 0.1, D = 26.0125: AD - BC > 0, upper end
    assert s.tau[0] == 1.0
    assert s.objective[0] == pytest.approx(2e7 / 26.1125, rel=1e-12)
    assert not s.infeasible[0] and s.shortfall[0] == 0.0 and s.n_starved[0] == 0
    assert not s.theorem3_differs[0]


def test_single_type2_device_takes_the_lower_end():
    # E = 0.05: type-2; 17a: -0.2875 tau <= 0.05 (always), 17b: -0.4 tau <= -0.0625
    s = one(0.05, 0.3, 1e7, 0.1)
    assert s.alpha.tolist() == [[0]]
    assert s.lower[0] == pytest.approx(0.15625, abs=1e-11) and s.upper[0] == 1.0
    # A = -1e7, B = 2e7, C = -0.1, D = 26.1125: AD - BC < 0, lower end
    assert s.tau[0] == pytest.approx(0.15625, abs=1e-11)
    assert s.objective[0] == pytest.approx((2e7 - 1e7 * 0.15625) / (26.1125 - 0.015625),
                                           rel=1e-9)


def test_whole_slot_constraint_of_a_type1_device_is_an_upper_bound():
    # given alpha = 1, E = 0.05, no harvest: 17b reads 0.1 tau <= 0.05 - 0.0125, tau <= 0.375
    # (17a: tau <= 0.444). The paper's (B.3) would turn it into tau >= 0.375.
    s = one(0.05, 0.0, 1e7, 0.1, alpha=np.array([1]))
    assert s.lower[0] == 0.0 and s.upper[0] == pytest.approx(0.375)
    assert s.tau[0] == pytest.approx(0.375) and not s.infeasible[0]


def test_starved_device_is_counted_and_left_out():
    # type-2 with E = 0 and p_h < p_loc: 17a gives tau <= 0, 17b tau >= 1.07: no tau at all
    s = one([0.0, 0.05], [0.005, 0.3], [1e7, 1e7], [0.1, 0.1])
    assert s.starved.tolist() == [[True, False]] and s.n_starved[0] == 1
    assert not s.infeasible[0]
    assert s.tau[0] == pytest.approx(0.15625, abs=1e-11)     # the other device alone decides
    # the starved device still counts in the objective: A = -2e7, B = 4e7, C = -0.2,
    # D = 2 (0.0125 + 0.1) + 26
    t = s.tau[0]
    assert s.objective[0] == pytest.approx((4e7 - 2e7 * t) / (26.225 - 0.2 * t), rel=1e-12)


def test_infeasible_slot_minimises_the_total_shortfall():
    # given alpha (1, 0): X type-1 with E = 0.02 fits tau <= 0.02 / 0.1125 = 0.178,
    # Y type-2 with E = 0 needs tau >= 0.1125 / 0.4 = 0.28125
    s = one([0.02, 0.0], [0.1, 0.3], [1e7, 1e7], [0.1, 0.1], alpha=np.array([1, 0]))
    assert s.infeasible[0] and s.n_starved[0] == 0
    assert s.lower[0] > s.upper[0]
    assert s.upper[0] == pytest.approx(0.02 / 0.1125) and s.lower[0] == pytest.approx(0.28125)
    # S(tau) falls with slope 0.1125 - 0.4 until 0.28125, then rises: minimum at 0.28125
    assert s.tau[0] == pytest.approx(0.28125, abs=1e-11)
    assert s.shortfall[0] == pytest.approx(0.1125 * 0.28125 - 0.02, rel=1e-9)


def test_flat_shortfall_minimum_is_broken_by_the_objective():
    # dyadic numbers so the shortfall slopes cancel exactly: p_loc = 0.125, P = 0.25
    dev = DeviceConfig(cpu_frequency=2.0 ** 29, energy_coefficient=2.0 ** -90, tx_power=0.25)
    E, ph, tx = np.array([0.125, 0.25]), np.zeros(2), np.full(2, 0.25)
    # X type-1 fits tau <= 0 only (17b); Y type-2 needs tau >= 0.5. On [0, 1/3] the shortfall
    # 0.25 tau + (0.125 - 0.25 tau) is flat: both ends are minimisers
    for rates in ([1e3, 1e9], [1e9, 1e3]):
        R = np.array(rates)
        exact = schedule_devices(E, ph, R, tx, UAV, dev, 1.0, alpha=np.array([1, 0]))
        assert exact.infeasible[0]
        assert exact.shortfall[0] == pytest.approx(0.125, rel=1e-9)
        ends = []
        for t in (0.0, 1.0 / 3.0):
            fixed = schedule_devices(E, ph, R, tx, UAV, dev, 1.0, alpha=np.array([1, 0]),
                                     fixed_tau=t)
            assert fixed.shortfall[0] == pytest.approx(0.125, rel=1e-9)
            ends.append(fixed.objective[0])
        best = int(np.argmax(ends))
        assert exact.tau[0] == pytest.approx((0.0, 1.0 / 3.0)[best], abs=1e-9)


def test_theorem3_picks_the_wrong_end_for_a_weak_link():
    # one type-1 device: A = R > 0, so Theorem 3 takes tau = 1. But offloading at 1e5 bit/s
    # for 0.1 W is worse than the slot average: AD - BC = 1e5 * 5.0125 - 1e7 * 0.1 < 0
    s = one(0.3, 0.2, 1e5, 0.1, uav=5.0)
    t3 = one(0.3, 0.2, 1e5, 0.1, uav=5.0, tau_rule="theorem3")
    assert s.tau[0] == 0.0 and t3.tau[0] == 1.0
    assert s.theorem3_differs[0] and t3.theorem3_differs[0]
    assert s.objective[0] == pytest.approx(1e7 / 5.0125)
    assert t3.objective[0] == pytest.approx((1e7 + 1e5) / 5.1125)
    assert t3.objective[0] < s.objective[0]


def test_flat_objective_takes_the_lower_end():
    # no offloading at all (no type-1 UAV): A = C = 0, AD - BC = 0: f is constant, lower end
    s = one([0.3, 0.05], [0.2, 0.3], [0.0, 0.0], [0.0, 0.0])
    assert s.tau[0] == s.lower[0]
    assert s.objective[0] == pytest.approx(2e7 / (2 * P_LOC + UAV))
    assert not s.theorem3_differs[0]


# --------------------------------------------------------------------------------------------
# NSD (fixed tau), OO (no local computing), SCR (bits, alpha chosen)
# --------------------------------------------------------------------------------------------

def test_nsd_fixed_tau_reports_the_shortfall_at_that_tau():
    # all type-1, tau = 0.5: X (E = 0.02) fits only tau <= 0.178
    E, ph, R, tx = [0.02, 0.3], [0.1, 0.2], [1e7, 2e7], [0.1, 0.1]
    s = one(E, ph, R, tx, alpha=np.ones(2, np.int8), fixed_tau=0.5)
    assert s.tau[0] == 0.5 and s.alpha.tolist() == [[1, 1]]
    assert s.infeasible[0] and not s.starved.any()
    assert s.upper[0] == pytest.approx(0.02 / 0.1125) and s.lower[0] == 0.0
    # 17a of X: 0.1125 * 0.5 - 0.02; 17b: 0.2 * 0.5 <= 0.1075 holds
    assert s.shortfall[0] == pytest.approx(0.03625, rel=1e-9)
    assert not s.theorem3_differs[0]
    ok = one(E, ph, R, tx, alpha=np.ones(2, np.int8), fixed_tau=0.1)
    assert not ok.infeasible[0] and ok.shortfall[0] == 0.0
    # the objective at the fixed tau: A = 3e7, B = 2e7, C = 0.2, D = 0.025 + 26
    assert ok.objective[0] == pytest.approx((3e7 * 0.1 + 2e7) / (0.2 * 0.1 + 26.025))


def test_offloading_only_has_no_local_terms():
    E, ph, R, tx = [0.3, 0.05, 0.0], [0.2, 0.3, 0.0], [1e7, 2e7, 0.0], [0.1, 0.1, 0.0]
    oo = one(E, ph, R, tx, local=False)
    # Theta_s = P T = 0.1; with no local computing the device without a UAV needs nothing
    assert oo.alpha.tolist() == [[1, 0, 0]] and not oo.starved.any()
    t = oo.tau[0]
    bits = 1e7 * t + 2e7 * (1 - t)
    power = 0.1 * t + 0.1 * (1 - t) + UAV
    assert oo.objective[0] == pytest.approx(bits / power, rel=1e-12)
    # nobody can offload: no bits at all, and no local energy either
    none = one(E, ph, [0.0] * 3, [0.0] * 3, local=False)
    assert none.objective[0] == 0.0 and not none.starved.any() and not none.infeasible[0]
    bits = one(E, ph, [0.0] * 3, [0.0] * 3, local=False, objective="bits")
    assert bits.objective[0] == 0.0
    # with local computing the empty, harvest-less device would be starved
    assert one(E, ph, R, tx).starved.tolist() == [[False, False, True]]


def test_scr_chooses_alpha_and_tau_for_the_most_bits():
    # A: E = 0.05 is type-1 on [0, 0.444] (bits R tau), type-2 on [0.15625, 1] (R (1 - tau));
    # B: E = 0.3 may be either type on [0, 1] (bits R max(tau, 1 - tau))
    E, ph, R, tx = [0.05, 0.3], [0.3, 0.2], [1e7, 2e7], [0.1, 0.1]
    s = one(E, ph, R, tx, objective="bits")
    assert s.tau[0] == pytest.approx(0.15625, abs=1e-11)
    assert s.alpha.tolist() == [[0, 0]]                  # alpha* would say (0, 1)
    assert s.objective[0] == pytest.approx(2e7 + 0.84375 * 3e7, rel=1e-9)
    assert not s.infeasible[0] and not s.starved.any()
    # MURAL's alpha* with the bits objective is worse here: upper end, 4e7 bits
    mural = one(E, ph, R, tx, objective="bits", alpha=device_types(np.array(E), DEV, 1.0))
    assert mural.alpha.tolist() == [[0, 1]] and mural.tau[0] == 1.0
    assert mural.objective[0] == pytest.approx(4e7) and mural.objective[0] < s.objective[0]
    # SCR at a fixed tau still chooses alpha per device
    fixed = one(E, ph, R, tx, objective="bits", fixed_tau=0.9)
    assert fixed.alpha.tolist() == [[0, 1]]


def test_scr_device_feasible_only_at_the_ends():
    # E = 0, no harvest, no local computing: type-1 only at tau = 0, type-2 only at tau = 1
    s = schedule_devices(np.array([0.0, 0.3]), np.array([0.0, 0.2]), np.array([5e6, 1e7]),
                         np.array([0.1, 0.1]), UAV, DEV, 1.0, objective="bits", local=False)
    assert not s.starved.any() and not s.infeasible[0]
    assert s.tau[0] in (0.0, 1.0)
    assert s.objective[0] == pytest.approx(1e7)        # device 2 offloads the whole slot


# --------------------------------------------------------------------------------------------
# Shapes, batches, degenerate slots
# --------------------------------------------------------------------------------------------

FIELDS = ("alpha", "tau", "starved", "n_starved", "infeasible", "shortfall", "lower", "upper",
          "objective", "theorem3_differs")


@pytest.mark.parametrize("kw", [{}, {"tau_rule": "theorem3"}, {"objective": "bits"},
                                {"local": False}, {"fixed_tau": 0.5},
                                {"objective": "bits", "fixed_tau": 0.3}])
def test_batch_of_n_equals_n_single_calls(kw):
    rng = np.random.default_rng(5)
    n, m = 24, 17
    E = rng.uniform(0, 0.5, (n, m))
    E[3] = 0.0
    ph = rng.uniform(0, 0.5, (n, m))
    has = rng.random((n, m)) < 0.75
    R = np.where(has, rng.uniform(0, 2e7, (n, m)), 0.0)
    tx = np.where(has, 0.1, 0.0)
    uav = rng.uniform(20, 30, n)
    batch = schedule_devices(E, ph, R, tx, uav, DEV, 1.0, **kw)
    for i in range(n):
        single = schedule_devices(E[i], ph[i], R[i], tx[i], uav[i], DEV, 1.0, **kw)
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(batch, f)[i], getattr(single, f)[0], err_msg=f)
    # also with infeasible rows in the batch (random alpha: low-energy type-1 devices cap tau,
    # type-2 devices need it large)
    alpha = rng.integers(0, 2, (n, m)).astype(np.int8)
    batch = schedule_devices(E, ph, R, tx, uav, DEV, 1.0, alpha=alpha)
    assert batch.infeasible.any()
    for i in np.flatnonzero(batch.infeasible)[:5]:
        single = schedule_devices(E[i], ph[i], R[i], tx[i], uav[i], DEV, 1.0, alpha=alpha[i])
        for f in FIELDS:
            np.testing.assert_array_equal(getattr(batch, f)[i], getattr(single, f)[0], err_msg=f)


def test_shapes_and_dtypes():
    m = 5
    s = schedule_devices(np.full(m, 0.2), np.zeros(m), np.zeros(m), np.zeros(m), 26.0, DEV, 1.0)
    assert s.alpha.shape == s.starved.shape == (1, m)
    for f in ("tau", "n_starved", "infeasible", "shortfall", "lower", "upper", "objective",
              "theorem3_differs"):
        assert getattr(s, f).shape == (1,), f
    assert s.alpha.dtype == np.int8 and s.starved.dtype == bool and s.infeasible.dtype == bool
    n = 3
    s = schedule_devices(np.full((n, m), 0.2), np.zeros((n, m)), np.zeros((n, m)),
                         np.zeros((n, m)), np.full(n, 26.0), DEV, 1.0)
    assert s.alpha.shape == (n, m) and s.tau.shape == (n,)
    # a scalar UAV power serves every environment; lists work as arrays
    s2 = schedule_devices([[0.2] * m] * n, [[0.0] * m] * n, [[0.0] * m] * n, [[0.0] * m] * n,
                          26.0, DEV, 1.0)
    np.testing.assert_array_equal(s.tau, s2.tau)
    with pytest.raises(AttributeError):
        s.tau = None                                     # frozen


@pytest.mark.parametrize("objective", ["efficiency", "bits"])
def test_degenerate_slots_never_nan(objective):
    dev_k0 = DeviceConfig(energy_coefficient=0.0)        # free local computing
    cases = [
        dict(E=np.zeros(4), ph=np.zeros(4), R=np.zeros(4), tx=np.zeros(4)),     # nothing at all
        dict(E=np.zeros(4), ph=np.full(4, 0.5), R=np.full(4, 2e7), tx=np.full(4, 0.1)),
        dict(E=np.full(4, 0.5), ph=np.zeros(4), R=np.full(4, 2e7), tx=np.full(4, 0.1)),
        dict(E=np.full(4, 1e6), ph=np.full(4, 1e3), R=np.full(4, 1e12), tx=np.full(4, 10.0)),
        dict(E=np.full(4, 1e-300), ph=np.full(4, 1e-300), R=np.full(4, 1e-300),
             tx=np.full(4, 1e-300)),
    ]
    for c in cases:
        for dev in (DEV, dev_k0):
            for local in (True, False):
                for uav in (26.0, 1e-300, 1e300):
                    s = schedule_devices(c["E"], c["ph"], c["R"], c["tx"], uav, dev, 1.0,
                                         objective=objective, local=local)
                    for f in ("tau", "shortfall", "lower", "upper"):
                        assert np.isfinite(getattr(s, f)).all(), (f, c, local, uav)
                    assert not np.isnan(s.objective).any()
                    assert 0.0 <= s.tau[0] <= 1.0


def test_empty_batches():
    z = np.zeros((3, 0))
    s = schedule_devices(z, z, z, z, np.ones(3), DEV, 1.0)
    assert s.alpha.shape == (3, 0) and (s.objective == 0).all() and not s.infeasible.any()
    z = np.zeros((0, 4))
    s = schedule_devices(z, z, z, z, np.ones(0), DEV, 1.0, objective="bits")
    assert s.tau.shape == (0,) and s.alpha.shape == (0, 4)


# --------------------------------------------------------------------------------------------
# Bad input: ValueError naming the argument and the allowed range
# --------------------------------------------------------------------------------------------

GOOD = dict(energy=np.full(3, 0.2), harvest_power=np.full(3, 0.1), rate=np.full(3, 1e7),
            tx_power=np.full(3, 0.1), uav_power=26.0, device=DEV, slot_length=1.0)


@pytest.mark.parametrize("change, words", [
    (dict(energy=np.array([0.2, -1.0, 0.2])), ["energy[1]", "[0, inf)"]),
    (dict(energy=np.array([0.2, np.nan, 0.2])), ["energy[1]", "finite"]),
    (dict(harvest_power=np.array([0.1, 0.1, np.inf])), ["harvest_power[2]", "finite"]),
    (dict(rate=np.array([-1.0, 0.0, 0.0])), ["rate[0]", "bit/s"]),
    (dict(tx_power=np.array([0.1, np.nan, 0.1])), ["tx_power[1]"]),
    (dict(harvest_power=np.full(4, 0.1)), ["harvest_power", "shape", "energy"]),
    (dict(rate=np.full((1, 3), 1e7)), ["rate", "shape"]),
    (dict(energy=np.zeros((1, 1, 3))), ["energy", "(N, M)"]),
    (dict(energy=["a", "b", "c"]), ["energy", "numbers"]),
    (dict(uav_power=0.0), ["uav_power", "(0, inf)"]),
    (dict(uav_power=-5.0), ["uav_power"]),
    (dict(uav_power=np.nan), ["uav_power"]),
    (dict(uav_power=np.array([26.0, 26.0])), ["uav_power", "shape"]),
    (dict(slot_length=0.0), ["slot_length", "> 0"]),
    (dict(slot_length=np.inf), ["slot_length"]),
    (dict(device="device"), ["device", "DeviceConfig"]),
    (dict(objective="power"), ["objective", "efficiency", "bits"]),
    (dict(tau_rule="sign"), ["tau_rule", "exact", "theorem3"]),
    (dict(fixed_tau=1.5), ["fixed_tau", "[0, 1]"]),
    (dict(fixed_tau=-0.1), ["fixed_tau"]),
    (dict(fixed_tau=float("nan")), ["fixed_tau"]),
    (dict(fixed_tau="half"), ["fixed_tau"]),
    (dict(alpha=np.array([0, 1, 2])), ["alpha", "0 or 1"]),
    (dict(alpha=np.array([0.0, 0.5, 1.0])), ["alpha", "0 or 1"]),
    (dict(alpha=np.ones(4)), ["alpha", "shape"]),
])
def test_bad_input_raises_value_error_naming_it(change, words):
    kw = {**GOOD, **change}
    with pytest.raises(ValueError) as err:
        schedule_devices(**kw)
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_device_types_bad_input():
    with pytest.raises(ValueError, match="energy"):
        device_types(np.array([0.1, -0.1]), DEV, 1.0)
    with pytest.raises(ValueError, match="slot_length"):
        device_types(np.array([0.1]), DEV, -1.0)
    with pytest.raises(ValueError, match="device"):
        device_types(np.array([0.1]), None, 1.0)


def test_accepted_alpha_forms():
    kw = dict(GOOD)
    for a in (np.array([True, False, True]), np.array([1, 0, 1]), [1.0, 0.0, 1.0]):
        s = schedule_devices(**kw, alpha=a)
        assert s.alpha.tolist() == [[1, 0, 1]]
    a = np.array([True, False, True])
    s = schedule_devices(**kw, alpha=a)
    s.alpha[0, 0] = 0
    assert a[0]                       # the result does not alias the caller's alpha
