"""The packed fast core (``wpmec_sim.physics``) computes the slot that the plain reference
(``tests/reference_physics.py``, written from model.md sections 1-5) computes.

For random scenarios, states and decisions, over batches of 1-3 environments (a batch where only
some environments have a forced-charging UAV takes the core's partial-redo path), one slot:
the flight, channels, rates and targets of the plan; the effective beta, violations, UAV
flight/computing/laser energy, battery clipping and waste, unpaid energy; each device's phase
accounting with energy causality (bits, consumption, harvest, waste, batteries, shortfalls);
the totals, the efficiency (9), the energy audit; the AP gains of the next state.

Tolerance: relative 1e-9 (the two differ only in the order of floating-point operations, a few
ulps, ~1e-16 relative). Quantities that are a difference that can cancel to zero (waste above a
capacity, unpaid energy, a battery emptied exactly) are compared with an absolute floor of 1e-12
times their natural scale (the battery capacity, or the slot's largest term for sums): there a
relative tolerance means nothing (an ulp of 0.5 J against an exact 0), and 1e-12 of the scale is
still 1e4 ulps below any physical amount.
"""
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import reference_physics as ref
from wpmec_sim.config import make_config
from wpmec_sim.physics import (SHORTFALL_TOLERANCE_J, DeviceDecision, UavDecision, apply_slot,
                               ap_gain, initial_state, plan_slot)

REL = 1e-9
FLOOR = 1e-12
pytestmark = pytest.mark.filterwarnings("error")     # no RuntimeWarning may escape


def close(actual, expected, scale=0.0, what=""):
    actual, expected = float(actual), float(expected)
    tol = REL * max(abs(actual), abs(expected)) + FLOOR * scale
    assert abs(actual - expected) <= tol, f"{what}: physics {actual!r} != reference {expected!r}"


configs = st.fixed_dictionaries({
    "world": st.fixed_dictionaries({
        "num_devices": st.integers(1, 25), "num_uavs": st.integers(1, 5),
        "num_aps": st.integers(1, 5), "area_side": st.sampled_from([1000.0, 200.0]),
        "slot_length": st.sampled_from([1.0, 0.5]),
        "laser_position": st.sampled_from([(500.0, 500.0, 0.0), (100.0, 900.0, 20.0)])}),
    "channel": st.fixed_dictionaries({
        "ap_path_loss_exponent": st.sampled_from([2.0, 2.7]),
        "laser_power": st.sampled_from([200.0, 0.0])}),        # 0: a charging UAV can go unpaid
    "device": st.fixed_dictionaries({"battery_capacity": st.sampled_from([0.5, 0.05])}),
    "uav": st.fixed_dictionaries({"battery_capacity": st.sampled_from([400.0, 12.0])}),
})
# Energies as a fraction of capacity, with the edges: empty, nearly empty, full.
fractions = st.one_of(st.just(0.0), st.just(1.0), st.floats(0.0, 0.03), st.floats(0.0, 1.0))
taus = st.one_of(st.just(0.0), st.just(1.0), st.just(0.5), st.floats(0.0, 1.0))


def points(side):
    """Positions with repeats likely (UAVs on top of each other: ties for a device's target)."""
    fixed = [(0.0, 0.0), (side / 2, side / 2), (side, side), (side / 4, side / 2)]
    return st.one_of(st.sampled_from(fixed),
                     st.tuples(st.floats(-0.2 * side, 1.2 * side), st.floats(-0.2 * side,
                                                                              1.2 * side)))


@st.composite
def slot_case(draw):
    cfg = make_config(draw(configs))
    w = cfg.world
    n, m, u = draw(st.integers(1, 3)), w.num_devices, w.num_uavs
    state, rngs = initial_state(cfg, [draw(st.integers(0, 2**31)) + i for i in range(n)])
    side = w.area_side
    state.uav_xy = np.array([[np.clip(draw(points(side)), 0.0, side) for _ in range(u)]
                             for _ in range(n)])
    state.uav_energy = np.array([[draw(fractions) for _ in range(u)] for _ in range(n)]) \
        * cfg.uav.battery_capacity
    state.device_energy = np.array([[draw(fractions) for _ in range(m)] for _ in range(n)]) \
        * cfg.device.battery_capacity
    beta = np.array([[draw(st.integers(0, 1)) for _ in range(u)] for _ in range(n)])
    waypoint = np.array([[draw(points(side)) for _ in range(u)] for _ in range(n)])
    alpha = np.array([[draw(st.integers(0, 1)) for _ in range(m)] for _ in range(n)])
    tau = np.array([draw(taus) for _ in range(n)])
    local = draw(st.booleans())
    return cfg, state, rngs, UavDecision(beta=beta, waypoint=waypoint), \
        DeviceDecision(alpha=alpha, tau=tau, local=local)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(slot_case())
def test_physics_equals_reference_for_one_slot(case):
    cfg, state, rngs, uav, dev = case
    before = state.copy()
    plan = plan_slot(state, uav, cfg)
    nxt, rec = apply_slot(state, plan, dev, cfg, rngs)
    cap_d, cap_u = cfg.device.battery_capacity, cfg.uav.battery_capacity
    side = cfg.world.area_side
    for i in range(state.num_envs):
        r = ref.slot(cfg, device_xy=before.device_xy[i].tolist(),
                     device_energy=before.device_energy[i].tolist(),
                     ap_xyz=before.ap_xyz[i].tolist(), uav_xy=before.uav_xy[i].tolist(),
                     uav_energy=before.uav_energy[i].tolist(), beta=uav.beta[i].tolist(),
                     waypoint=uav.waypoint[i].tolist(), alpha=dev.alpha[i].tolist(),
                     tau=float(dev.tau[i]), local=dev.local)
        rp = r["plan"]

        # The plan: flight and channels for the requested beta.
        for k in range(cfg.world.num_uavs):
            for c in range(2):
                close(plan.uav_xy[i, k, c], rp["uav_xy"][k][c], side, f"env {i} uav {k} xy")
            close(plan.airspeed[i, k], rp["airspeed"][k], what=f"env {i} uav {k} airspeed")
            close(plan.flight_power[i, k], rp["flight_power"][k], what=f"uav {k} flight power")
        close(plan.uav_power[i], rp["uav_power"], what="uav power")
        for j in range(cfg.world.num_devices):
            close(state.ap_gain[i, j], r["ap_gain"][j], what=f"device {j} AP gain")
            close(plan.harvest_power[i, j], r["harvest_power"][j], what=f"device {j} harvest")
            close(plan.rate[i, j], rp["rate"][j], what=f"device {j} rate")
            close(plan.tx_power[i, j], rp["tx_power"][j], what=f"device {j} transmit power")
            t_fast, t_ref = int(plan.target[i, j]), rp["target"][j]
            if t_fast != t_ref:   # a tie broken differently by rounding: equal gains only
                assert t_ref >= 0 and t_fast >= 0, (j, t_fast, t_ref)
                g = [ref.device_uav_gain(cfg, before.device_xy[i, j], rp["uav_xy"][t])
                     for t in (t_fast, t_ref)]
                close(g[0], g[1], what=f"device {j}: targets {t_fast} / {t_ref} not a tie")

        # UAVs: forced charging, energies, batteries.
        uavs = r["uavs"]
        for k, x in enumerate(uavs):
            assert bool(rec.uav_violation[i, k]) == x["violation"], f"env {i} uav {k} violation"
            assert int(rec.beta[i, k]) == x["beta"], f"env {i} uav {k} effective beta"
            close(nxt.uav_energy[i, k], x["after"], cap_u, f"env {i} uav {k} battery")
            assert int(nxt.uav_beta[i, k]) == x["beta"]
        close(rec.energy_uavs[i], r["energy_uavs"], cap_u, "UAV energy")
        close(rec.harvested_uavs[i], r["harvested_uavs"], cap_u, "UAV harvest")
        close(rec.wasted_uavs[i], r["wasted_uavs"], cap_u, "UAV waste")
        close(rec.uav_unpaid[i], r["uav_unpaid"], cap_u, "UAV unpaid")
        assert int(rec.uav_violations[i]) == r["uav_violations"]
        assert int(rec.n_type1_uavs[i]) == r["n_type1_uavs"]
        assert int(rec.n_type2_uavs[i]) == cfg.world.num_uavs - r["n_type1_uavs"]

        # Devices: phase accounting with energy causality.
        bits_scale = max([1.0] + [d["bits_local"] + d["bits_offloaded"] for d in r["devices"]])
        for j, d in enumerate(r["devices"]):
            close(nxt.device_energy[i, j], d["after"], cap_d, f"env {i} device {j} battery")
        close(rec.bits_local[i], r["bits_local"], bits_scale, "local bits")
        close(rec.bits_offloaded[i], r["bits_offloaded"], bits_scale, "offloaded bits")
        close(rec.bits[i], r["bits"], bits_scale, "bits")
        close(rec.energy_devices[i], r["energy_devices"], cap_d, "device energy")
        close(rec.harvested_devices[i], r["harvested_devices"], cap_d, "device harvest")
        close(rec.wasted_devices[i], r["wasted_devices"], cap_d, "device waste")
        # A phase run at a fraction (deficit > 0) is a shortfall; the record counts deficits at
        # rounding level (up to SHORTFALL_TOLERANCE_J, a reporting threshold) apart. Whether a
        # deficit within rounding of 0 (demand = available to the last bits) is one depends on
        # the order of operations: such a device may count as a rounding shortfall or as none.
        deficits = [d["deficit"] for d in r["devices"]]
        tied = FLOOR * cap_d
        assert int(rec.device_shortfalls[i]) == sum(x > SHORTFALL_TOLERANCE_J for x in deficits)
        assert sum(tied < x <= SHORTFALL_TOLERANCE_J for x in deficits) \
            <= int(rec.device_shortfalls_rounding[i]) \
            <= sum(-tied <= x <= SHORTFALL_TOLERANCE_J for x in deficits), deficits
        assert int(rec.n_type1_devices[i]) == r["n_type1_devices"]
        assert int(rec.n_type2_devices[i]) == cfg.world.num_devices - r["n_type1_devices"]

        # Totals, efficiency (9), audit.
        close(rec.energy[i], r["energy"], cap_d + cap_u, "energy")
        close(rec.efficiency[i], r["efficiency"], what="efficiency")
        assert rec.audit_error[i] < 1e-9 and r["audit_error"] < 1e-9, (
            rec.audit_error[i], r["audit_error"])
        assert float(rec.tau[i]) == float(dev.tau[i])

        # The next state's AP gains are (3) at the moved positions.
        moved = nxt.device_xy[i]
        for j in range(cfg.world.num_devices):
            close(nxt.ap_gain[i, j], ref.ap_gain(cfg, moved[j], before.ap_xyz[i]),
                  what=f"device {j} next AP gain")
    np.testing.assert_array_equal(nxt.uav_xy, plan.uav_xy)
    np.testing.assert_array_equal(nxt.ap_xyz, before.ap_xyz)


def test_reference_catches_a_wrong_core():
    """The comparison can fail: a core that forgets the laser harvest disagrees with it."""
    cfg = make_config({"world": {"num_devices": 3, "num_uavs": 2}})
    state, rngs = initial_state(cfg, [4])
    uav = UavDecision(beta=np.array([[0, 1]]), waypoint=state.uav_xy.copy())
    dev = DeviceDecision(alpha=np.array([[1, 0, 1]]), tau=np.array([0.4]))
    before = state.copy()
    plan = plan_slot(state, uav, cfg)
    _, rec = apply_slot(state, plan, dev, cfg, rngs)
    r = ref.slot(cfg, device_xy=before.device_xy[0].tolist(),
                 device_energy=before.device_energy[0].tolist(), ap_xyz=before.ap_xyz[0].tolist(),
                 uav_xy=before.uav_xy[0].tolist(), uav_energy=before.uav_energy[0].tolist(),
                 beta=[0, 1], waypoint=uav.waypoint[0].tolist(), alpha=[1, 0, 1], tau=0.4)
    close(rec.harvested_uavs[0], r["harvested_uavs"], what="UAV harvest")
    assert r["harvested_uavs"] > 1.0
    with pytest.raises(AssertionError):
        close(rec.harvested_uavs[0] * 0.0, r["harvested_uavs"], what="UAV harvest")
    close(ap_gain(before.device_xy, before.ap_xyz, cfg)[0, 1], r["ap_gain"][1], what="AP gain")
