"""The WPMEC physics core (``shared/docs/model.md`` sections 1-5), numpy only, no ROS.

Everything is vectorised over a batch of N independent environments, M devices and U UAVs: one
code path serves N = 1 and N = 64 (for N = 1 the UAV books and the record take a scalar fast
path, ``SINGLE_FAST_PATH``, bit for bit equal to it). Each environment draws from its own ``numpy.random.Generator``
seeded by its scenario seed, so member i of a batch is bit-for-bit the single run with seed i.

The slot (section 5) is split in two calls so that schedulers can look at a slot before it runs:
``plan_slot`` flies the UAVs to their clamped waypoints and computes the channels and powers the
device scheduler needs; ``apply_slot`` does the device and UAV accounting with energy causality,
the efficiency and the energy audit, and moves the devices.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from typing import Callable

import numpy as np

from .config import DeviceConfig, WpmecConfig

# Device headings on the street grid: +x, +y, -x, -y (left turn = +1 mod 4), as lookup tables
# indexed by heading (one fancy index instead of a chain of np.where on `heading`).
_HEADING_XY = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])  # unit step
_HEADING_AXIS_MASK = _HEADING_XY != 0.0        # (4, 2): the coordinate a heading walks along
_HEADING_ALONG_X = _HEADING_AXIS_MASK[:, 0].copy()
_HEADING_SIGN = np.array([1.0, 1.0, -1.0, -1.0])                            # direction on it
_ALLOWED_BITS = np.array([1, 2, 4, 8])  # bit d of a code: heading d stays inside the area

# Phase k of a slot is run by offloading devices with alpha == _PHASE_OFFLOADER[k]: type-1
# devices (alpha = 1) offload in phase 1, type-2 devices (alpha = 0) in phase 2.
_PHASE_OFFLOADER = np.array([1, 0], dtype=np.int8)[:, None, None]

# A device phase counts as a shortfall only when its energy deficit exceeds this. The device
# scheduler plans to the energy bound with a 1e-12 tolerance, which leaves deficits of about
# 1e-13 J on the binding tau bound: rounding, not an empty battery; those are counted apart
# (device_shortfalls_rounding). 1e-9 J is far above that rounding and far below what a phase
# consumes (mJ and more).
SHORTFALL_TOLERANCE_J = 1e-9


@dataclass
class ObservedState:
    """What a scheduler sees of the state at the start of a slot: exactly what /wpmec/state
    carries (``wpmec_sim.messages``), batched: arrays lead with the environment axis N.

    The device and UAV side (device_scheduling, the policies, the alternation) read only this;
    the simulator's full ``WorldState`` is one (it adds what only the physics reads)."""
    slot: int                   # index of the next slot to run (0 before the first)
    device_xy: np.ndarray       # (N, M, 2) m, always on a street
    device_energy: np.ndarray   # (N, M) J, residual E_m^(t-1,r)
    ap_gain: np.ndarray         # (N, M) hhat_m at the current device positions
    uav_xy: np.ndarray          # (N, U, 2) m, q_u^(t-1) (altitude H)
    uav_energy: np.ndarray      # (N, U) J
    uav_beta: np.ndarray        # (N, U) int8, last slot's (effective) beta

    @property
    def num_envs(self) -> int:
        return self.device_energy.shape[0]

    def copy(self):
        """A copy of the same type with every array copied."""
        return replace(self, **{f.name: np.copy(getattr(self, f.name))
                                for f in fields(self) if f.name != "slot"})

    def select(self, index):
        """The sub-batch of environments ``index`` (an int keeps the batch axis)."""
        idx = [index] if isinstance(index, (int, np.integer)) else index
        return replace(self, **{f.name: np.copy(getattr(self, f.name)[idx])
                                for f in fields(self) if f.name != "slot"})


@dataclass
class WorldState(ObservedState):
    """The simulator's full state: the observed part plus what only the physics reads (where
    the devices walk next and where the APs stand). It stays with the simulator and the
    headless environment; nothing crosses the wire of it but its ``ObservedState`` fields."""
    device_heading: np.ndarray  # (N, M) int8 in 0..3
    ap_xyz: np.ndarray          # (N, N_AP, 3) m

    def view(self) -> ObservedState:
        """The observed part as its own object (the arrays shared, not copied)."""
        return ObservedState(**{f.name: getattr(self, f.name) for f in fields(ObservedState)})


@dataclass
class UavDecision:
    """What each UAV does this slot: beta (1 serve, 0 charge) and its waypoint (x, y)."""
    beta: np.ndarray      # (N, U) 0/1
    waypoint: np.ndarray  # (N, U, 2) m


@dataclass(frozen=True)
class DeviceDecision:
    """The device schedule of a slot: alpha per device, tau per environment.

    The simulator applies alpha, tau and local. ``n_starved`` and ``infeasible`` travel with it
    on /wpmec/decision/devices; the other fields are what the device scheduler found on the way
    (``device_scheduling.schedule_devices`` fills them; None where the decision came over the
    wire or from the fallback)."""
    alpha: np.ndarray     # (N, M) int8 0/1, 1 = type-1 (offloads in phase 1, harvests in 2)
    tau: np.ndarray       # (N,) in [0, 1], the share of the slot that is phase 1
    local: bool = True    # False: offloading only (no local computing, the OO baseline)
    n_starved: np.ndarray | None = None    # (N,) devices the scheduler could not satisfy
    infeasible: np.ndarray | None = None   # (N,) the non-starved devices share no tau (or
    #                                        not this tau): the schedule violates a constraint
    starved: np.ndarray | None = None      # (N, M) bool: no tau in [0, 1] satisfies it alone
    shortfall: np.ndarray | None = None    # (N,) J: sum over non-starved devices of
    #                                        max(0, a tau - b) T
    lower: np.ndarray | None = None        # (N,) joint feasible interval of the non-starved
    upper: np.ndarray | None = None        # (N,) devices for alpha (lower > upper: empty)
    objective: np.ndarray | None = None    # (N,) nominal objective at tau: bit/J, or bits
    theorem3_differs: np.ndarray | None = None  # (N,) bool: Theorem 3 picks the other end


@dataclass
class SlotPlan:
    """A slot after the flight and before the accounting: what the device scheduler needs."""
    uav_xy: np.ndarray         # (N, U, 2) q_u^t after clamping
    airspeed: np.ndarray       # (N, U) m/s (at least the loiter speed v*)
    flight_power: np.ndarray   # (N, U) W
    beta: np.ndarray           # (N, U) the requested beta
    uav_power: np.ndarray      # (N,) W: flight + beta * k_u f_u^3 summed over UAVs
    rate: np.ndarray           # (N, M) bit/s to the best type-1 UAV, 0 without one
    target: np.ndarray         # (N, M) int, index of that UAV, -1 without one
    tx_power: np.ndarray       # (N, M) W: P_m where the device has a target, else 0
    harvest_power: np.ndarray  # (N, M) W: eps * hhat * P0


#: A device side as the environment, the alternation and the nodes call it: the observed state
#: and the slot's plan (after the UAV decision of the round) -> the round's device decision.
DeviceScheduler = Callable[[ObservedState, SlotPlan, WpmecConfig], DeviceDecision]


@dataclass
class SlotRecord:
    """Per-slot record of every environment, shape (N,) unless noted (model.md section 5)."""
    slot: int
    bits_local: np.ndarray
    bits_offloaded: np.ndarray
    bits: np.ndarray
    energy_devices: np.ndarray     # consumed, J
    energy_uavs: np.ndarray        # consumed, J
    energy: np.ndarray
    efficiency: np.ndarray         # eta_t, bit/J (9)
    harvested_devices: np.ndarray
    harvested_uavs: np.ndarray
    wasted_devices: np.ndarray     # harvest that did not fit in the battery
    wasted_uavs: np.ndarray
    uav_violation: np.ndarray      # (N, U) bool: (10c) failed for the requested beta
    uav_violations: np.ndarray     # (N,) count
    uav_unpaid: np.ndarray         # (N,) J a charging UAV could not pay even with its harvest
    device_shortfalls: np.ndarray  # (N,) devices short of energy in a phase by more than
    #                                SHORTFALL_TOLERANCE_J (ran it at a fraction: battery empty)
    device_shortfalls_rounding: np.ndarray  # (N,) devices short by at most that (rounding) only
    tau: np.ndarray
    n_type1_devices: np.ndarray
    n_type2_devices: np.ndarray
    n_type1_uavs: np.ndarray       # effective (after forced charging)
    n_type2_uavs: np.ndarray
    audit_error: np.ndarray        # relative error of the energy books
    beta: np.ndarray               # (N, U) effective beta
    uav_xy: np.ndarray             # (N, U, 2) positions flown to

    def env(self, i: int) -> dict:
        """The record of environment i as plain Python numbers (JSON-ready)."""
        out = {"slot": self.slot}
        for f in fields(self):
            if f.name == "slot":
                continue
            v = getattr(self, f.name)[i]
            out[f.name] = v.tolist() if np.ndim(v) else v.item()
        return out


# --------------------------------------------------------------------------------------------
# Per-configuration constants
# --------------------------------------------------------------------------------------------
# A note on speed. With tens of devices every array here is tiny, so a step costs what its
# numpy calls cost (about a microsecond each), not their arithmetic. The hot path is therefore
# written to make few calls and cheap ones: constants are cached per configuration as 0-d
# float64 arrays (a Python float operand is converted on every call; being float64, the
# functions compute in float64 whatever the input precision, like the state), operands have the
# same shape and dtype where that can be arranged (broadcasting and casting leave numpy's fast
# path), and per-phase or per-quantity arrays are stacked so that one call serves several.
# Every rewrite keeps the floating-point operations and their order, so the results are
# bit-for-bit those of the plain formulas for every finite input with 0/1 decisions (alpha,
# beta), the documented domain.

def _c(value) -> np.ndarray:
    """A constant as a 0-d float64 array."""
    return np.array(value, dtype=float)


_ZERO, _ONE, _THREE = _c(0.0), _c(1.0), _c(3.0)

# One environment (N = 1) takes fast paths where numpy's per-call cost dominates: the UAV books,
# the totals and the record in Python floats, with the same operations in the same order (the
# transcendental functions stay numpy's, which may round unlike math's). False: the batched
# code for every N, the reference that the tests compare the fast paths with, bit for bit.
SINGLE_FAST_PATH = True


class _Derived:
    """The constants and small tables the hot path derives from a configuration, computed once.

    Each is computed with exactly the expression the formulas evaluate on each call, so caching
    changes no bit. Configurations are frozen dataclasses: an entry never goes stale.
    """

    def __init__(self, cfg: WpmecConfig):
        w, ch, dev, uav = cfg.world, cfg.channel, cfg.device, cfg.uav
        T = w.slot_length
        self.slot_length = _c(T)
        self.area_side = _c(w.area_side)
        self.altitude2 = _c(w.uav_altitude ** 2)
        self.reference_gain = _c(ch.reference_gain)
        self.bandwidth = _c(ch.bandwidth)
        self.tx_power = _c(dev.tx_power)
        self.noise_power = _c(ch.noise_power)
        self.ap_gain = _c(ch.ap_gain)
        lx, ly, lz = w.laser_position
        dz = w.uav_altitude - lz
        self.laser_xy = np.array([lx, ly])
        self.laser_dz2 = _c(dz * dz)
        self.laser_g_theta = _c(ch.laser_aperture * ch.laser_optical_efficiency)
        self.laser_neg_attenuation = _c(-ch.laser_attenuation)
        self.laser_beam_size = _c(ch.laser_beam_size)
        self.laser_divergence = _c(ch.laser_divergence)
        self.zeta1, self.zeta2 = _c(uav.zeta1), _c(uav.zeta2)
        self.reach = _c(uav.max_speed * T)
        self.loiter_speed = _c(uav.min_power_speed)
        p_cpu = uav.energy_coefficient * uav.cpu_frequency ** 3
        self.uav_cpu_power = _c(p_cpu)
        self.uav_cpu_energy = _c(T * p_cpu)                 # beta * T * p_cpu for beta = 1
        self.uav_capacity = _c(uav.battery_capacity)
        # (1 - beta) * eps_u * P1 * T for a charging UAV (beta = 0).
        self.laser_energy = _c(uav.laser_efficiency * ch.laser_power * T)
        self.device_capacity = _c(dev.battery_capacity)
        p_loc = dev.energy_coefficient * dev.cpu_frequency ** 3
        self.device_cpu_power = {True: _c(p_loc), False: _ZERO}                # by `local`
        self.device_cpu_rate = {True: _c(dev.cpu_frequency / dev.cycles_per_bit), False: _ZERO}
        self.harvest_coefficient = _c(dev.harvest_efficiency * ch.ap_power)
        # Theta_s of (13), with and without local computing.
        self.alpha_threshold = {local: _c(alpha_threshold(dev, T, local))
                                for local in (True, False)}
        # Mobility.
        self.speed_min = _c(dev.speed_min)
        self.speed_span = _c(dev.speed_max - dev.speed_min)
        self.street_spacing = _c(w.street_spacing)
        self.signed_spacing = _HEADING_SIGN * w.street_spacing
        self.inner_side = _c(w.area_side - 1e-9)     # an intersection on the far border is at or
        self.turn_thresholds, self.turn_heading = _turn_tables(dev.p_straight)   # beyond this


_DERIVED: dict[int, tuple[WpmecConfig, _Derived]] = {}


def _derived(cfg: WpmecConfig) -> _Derived:
    """The cached ``_Derived`` of ``cfg``, keyed by identity (hashing a nested config on every
    call would cost more than it saves); the entry holds ``cfg``, so its id stays unique."""
    hit = _DERIVED.get(id(cfg))
    if hit is None or hit[0] is not cfg:
        if len(_DERIVED) >= 64:   # sweeps make many configs; keep the cache small
            _DERIVED.clear()
        hit = _DERIVED[id(cfg)] = (cfg, _Derived(cfg))
    return hit[1]


def _turn_tables(p_straight: float):
    """The turn rule at an intersection for every (arrival heading h, open headings) pair.

    Indexed by ``code = 16 h + open bits`` (bit d set: heading d stays inside the area).
    Returns the cumulative probability thresholds of (straight, left), shape (2, 64), and the
    heading taken by a uniform draw that passes 0, 1 or 2 of them, flat at ``3 code + passed``
    (back, (h + 2) % 4, when no other way is open). The per-device formula itself computes the
    thresholds, run once over the 64 codes, so they are bit-for-bit those a per-device
    evaluation gives.
    """
    h = np.repeat(np.arange(4), 16)
    allowed = ((np.arange(64)[:, None] >> np.arange(4)) & 1).astype(bool)
    cand = np.stack([h, (h + 1) % 4, (h + 3) % 4], axis=-1)    # straight, left, right
    ok = np.take_along_axis(allowed, cand, axis=-1)
    ps = p_straight
    w = ok * np.array([ps, (1 - ps) / 2, (1 - ps) / 2])
    none = w.sum(axis=-1) == 0      # e.g. p_straight = 1 and straight leads out: along the border
    w = np.where(none[..., None], ok * np.array([0.0, 1.0, 1.0]), w)
    total = w.sum(axis=-1)
    cum = np.cumsum(w, axis=-1) / np.where(total > 0, total, 1.0)[..., None]
    heading = np.where(total[:, None] > 0, cand, ((h + 2) % 4)[:, None])
    return np.ascontiguousarray(cum[:, :2].T), heading.astype(np.int8).ravel()


# --------------------------------------------------------------------------------------------
# Channels and powers (model.md sections 2-4)
# --------------------------------------------------------------------------------------------

def _gain_by_uav(uav_xy, device_xy, cfg):
    """h_mu of (2) laid out (U, N, M): one contiguous (N, M) block per UAV, so that the
    broadcasts run along rows of devices and the scan over UAVs is over whole blocks."""
    k = _derived(cfg)
    dx = device_xy[..., 0] - uav_xy[..., 0].T[:, :, None]
    dy = device_xy[..., 1] - uav_xy[..., 1].T[:, :, None]
    d2 = np.multiply(dx, dx, out=dx)   # in place: this tensor is the big one
    d2 += np.multiply(dy, dy, out=dy)
    d2 += k.altitude2
    return np.divide(k.reference_gain, d2, out=d2)


def uplink_rate(gain, cfg: WpmecConfig):
    """R = B log2(1 + P_m h / delta^2)."""
    k = _derived(cfg)
    return k.bandwidth * np.log2(_ONE + k.tx_power * gain / k.noise_power)


def ap_gain(device_xy, ap_xyz, cfg: WpmecConfig):
    """hhat_m = sum_n g0 d_mn^-kappa over the APs, with d the 3-D distance (3); shape (N, M)."""
    # The terms are computed laid out (N, N_AP, M), a contiguous row of devices per AP (cheap
    # broadcasts), but summed laid out (N, M, N_AP) as before: numpy sums a contiguous axis
    # pairwise and any other axis term by term, and the order of a sum shows in its last bits.
    dx = device_xy[:, None, :, 0] - ap_xyz[:, :, 0, None]
    dy = device_xy[:, None, :, 1] - ap_xyz[:, :, 1, None]
    d2 = np.multiply(dx, dx, out=dx)
    d2 += np.multiply(dy, dy, out=dy)
    d2 += ap_xyz[:, :, 2, None] ** 2
    kappa = cfg.channel.ap_path_loss_exponent
    per_ap = d2 ** (-0.5 * kappa) if kappa != 2.0 else np.divide(_ONE, d2, out=d2)
    return _derived(cfg).ap_gain * np.add.reduce(per_ap.transpose(0, 2, 1).copy(), axis=2)


def laser_gain(uav_xy, cfg: WpmecConfig):
    """g_ua = G theta exp(-phi d) / (F + nu d)^2 (6), d the 3-D distance to the emitter."""
    k = _derived(cfg)
    dxy = uav_xy - k.laser_xy
    d = np.sqrt(np.add.reduce(dxy * dxy, axis=-1) + k.laser_dz2)   # (dx^2 + dy^2) + dz^2
    return (k.laser_g_theta * np.exp(k.laser_neg_attenuation * d)
            / (k.laser_beam_size + k.laser_divergence * d) ** 2)


def flight_power(airspeed, cfg: WpmecConfig):
    """P_f(v) = zeta1 v^3 + zeta2 / v (7)."""
    k = _derived(cfg)
    return k.zeta1 * np.power(airspeed, _THREE) + k.zeta2 / airspeed


def airspeed_of(displacement, cfg: WpmecConfig):
    """A fixed wing cannot hover: v = max(||dq|| / T, v*) (model.md section 4)."""
    k = _derived(cfg)
    return np.maximum(displacement / k.slot_length, k.loiter_speed)


def clamp_waypoints(uav_xy, waypoint, cfg: WpmecConfig):
    """Clamp waypoints to the area, then the displacement to max_speed * T."""
    k = _derived(cfg)
    delta = _clip_to_area(np.array(waypoint, dtype=float), k.area_side) - uav_xy
    dist = np.sqrt(np.add.reduce(delta * delta, axis=-1))          # dx^2 + dy^2
    # reach / max(dist, reach) is reach / dist beyond the reach and exactly 1.0 within it.
    scale = k.reach / np.maximum(dist, k.reach)
    new_xy = uav_xy + delta * scale[..., None]
    return _clip_to_area(new_xy, k.area_side), np.minimum(dist, k.reach)


def _clip_to_area(xy, side):
    """np.clip(xy, 0, side) in place, as two plain ufunc calls (np.clip's Python wrapper
    costs more than the clipping); equal to it for every value but a negative zero, which no
    position ever is."""
    np.maximum(xy, _ZERO, out=xy)
    return np.minimum(xy, side, out=xy)


def plan_slot(state: ObservedState, decision: UavDecision, cfg: WpmecConfig) -> SlotPlan:
    """Fly the UAVs to their (clamped) waypoints and compute the slot's channels and powers."""
    k = _derived(cfg)
    beta = np.asarray(decision.beta, dtype=np.int8)
    uav_xy, dist = clamp_waypoints(state.uav_xy, decision.waypoint, cfg)
    speed = airspeed_of(dist, cfg)
    p_fly = flight_power(speed, cfg)
    uav_power = np.add.reduce(p_fly + beta.astype(float) * k.uav_cpu_power, axis=1)
    rate, target, tx = _device_links(state.device_xy, uav_xy, beta, cfg)
    harvest = k.harvest_coefficient * state.ap_gain
    return SlotPlan(uav_xy=uav_xy, airspeed=speed, flight_power=p_fly, beta=beta,
                    uav_power=uav_power, rate=rate, target=target, tx_power=tx,
                    harvest_power=harvest)


def _device_links(device_xy, uav_xy, beta, cfg, with_target=True):
    """Each device's best type-1 UAV: rate, target (-1 without one; None unless with_target)
    and transmit power."""
    shape = device_xy.shape[:2]
    if not np.count_nonzero(beta):   # no UAV serves anywhere: no links (rate log2(1 + 0) = 0)
        target = np.empty(shape, dtype=np.intp)
        target.fill(-1)
        return np.zeros(shape), target, np.zeros(shape)
    gain = _gain_by_uav(uav_xy, device_xy, cfg)      # (U, N, M)
    # Charging UAVs do not serve: mask them below every real gain (gains are > 0).
    np.copyto(gain, -1.0, where=(beta == 0).T[:, :, None])
    # Running maximum over the UAVs, in place: its last block is the best gain, and the first
    # UAV that attains it (argmax's tie rule) is the number of UAVs before the running max does.
    for u in range(1, gain.shape[0]):
        np.maximum(gain[u - 1], gain[u], out=gain[u])
    best = gain[-1]
    has = best >= _ZERO
    target = None
    if with_target:
        target = np.where(has, np.add.reduce(gain < best, axis=0, dtype=np.intp), -1)
    rate = uplink_rate(np.maximum(best, _ZERO), cfg)   # best is -1 where no UAV serves
    tx = np.where(has, _derived(cfg).tx_power, _ZERO)
    return rate, target, tx


# --------------------------------------------------------------------------------------------
# Accounting (model.md sections 3-5)
# --------------------------------------------------------------------------------------------

def apply_slot(state: WorldState, plan: SlotPlan, devices: DeviceDecision, cfg: WpmecConfig,
               rngs: list[np.random.Generator]) -> tuple[WorldState, SlotRecord]:
    """Run one slot (steps 3-6 of model.md section 5) and return the next state and the record:
    the accounting (``account_slot``), then the devices walk on and see the APs anew."""
    record, device_energy, uav_energy = account_slot(state, plan, devices, cfg)
    device_xy, heading = move_devices(state.device_xy, state.device_heading, cfg, rngs)
    nxt = WorldState(slot=state.slot + 1, device_xy=device_xy, device_heading=heading,
                     device_energy=device_energy, ap_gain=ap_gain(device_xy, state.ap_xyz, cfg),
                     uav_xy=plan.uav_xy, uav_energy=uav_energy, uav_beta=record.beta,
                     ap_xyz=state.ap_xyz)
    return nxt, record


def account_slot(state: ObservedState, plan: SlotPlan, devices: DeviceDecision,
                 cfg: WpmecConfig) -> tuple[SlotRecord, np.ndarray, np.ndarray]:
    """The slot's accounting (steps 3-5 of model.md section 5): the record and the batteries
    after it, devices (N, M) and UAVs (N, U). It reads only the observed state, so a recorded
    /wpmec/state can be re-run (``wpmec bag compare``).

    The simulator is the ground truth: whatever it was told, energy causality holds. A UAV asked
    to serve that cannot pay for flight + computing is forced to charge (a violation of (10c)).
    """
    k = _derived(cfg)
    T = k.slot_length
    n, n_uav = plan.beta.shape
    single = n == 1 and SINGLE_FAST_PATH

    if single:
        (violation, beta, uav_after, forced, uav_sums) = _uav_books_single(state, plan, cfg, k)
        e_uav, h_uav, w_uav, unpaid_sum, u_before, u_after, n_violations, u_t1 = uav_sums
    else:
        (violation, beta, uav_after, forced, e_uav, h_uav, w_uav, unpaid_sum, u_before,
         u_after, n_violations, u_t1) = _uav_books(state, plan, cfg, k)

    rate, tx = plan.rate, plan.tx_power
    if forced:  # targets change where a serving UAV was forced to charge: redo those envs
        redo = violation.any(axis=1)
        if redo.all():
            rate, _, tx = _device_links(state.device_xy, plan.uav_xy, beta, cfg, False)
        else:
            e = redo.nonzero()[0]
            rate, tx = rate.copy(), tx.copy()
            rate[e], _, tx[e] = _device_links(state.device_xy[e], plan.uav_xy[e], beta[e], cfg,
                                              False)
    return _device_books(state, plan, devices, k, rate, tx, single, violation, beta, uav_after,
                         e_uav, h_uav, w_uav, unpaid_sum, u_before, u_after, n_violations, u_t1)


def _uav_books(state, plan, cfg, k):
    """The UAVs' side of account_slot, batched: forced charging where the requested beta
    cannot be paid, the laser harvest of the charging UAVs, the books and their sums."""
    T = k.slot_length
    n, n_uav = plan.beta.shape
    # UAVs: forced charging where the requested beta cannot be paid.
    serve_cost = T * (plan.flight_power + k.uav_cpu_power)
    violation = (plan.beta == 1) & (state.uav_energy < serve_cost)
    forced = np.count_nonzero(violation) > 0
    beta = plan.beta.astype(np.int8)   # a copy: the effective beta
    if forced:
        beta[violation] = 0
    # The per-UAV quantities summed over the UAVs are rows of one block: one reduction sums
    # them all, the counts too (sums of 0/1 in float64 are exact).
    uav_rows = np.empty((8, n, n_uav))
    paid, harvest_u, wasted_u, unpaid, before_u, after_u, violated, serving = uav_rows
    violated[...] = violation
    serving[...] = beta                # beta is 0/1: beta * x is x or 0, (1 - beta) * x the other
    if np.count_nonzero(beta) == beta.size:    # nobody charges: no laser harvest to compute
        harvest_u.fill(0.0)
    else:
        np.multiply(k.laser_energy * laser_gain(plan.uav_xy, cfg), _ONE - serving, out=harvest_u)
    demand = T * plan.flight_power + serving * k.uav_cpu_energy
    available_u = state.uav_energy + harvest_u
    np.minimum(demand, available_u, out=paid)
    np.subtract(demand, paid, out=unpaid)
    uav_after = available_u - paid     # >= 0: never pays more than is available
    np.maximum(uav_after - k.uav_capacity, _ZERO, out=wasted_u)
    uav_after -= wasted_u
    before_u[...] = state.uav_energy
    after_u[...] = uav_after
    uav_sums = np.add.reduce(uav_rows, axis=-1)
    e_uav, h_uav, w_uav, unpaid_sum, u_before, u_after = uav_sums[:6]
    n_violations, u_t1 = uav_sums[6:].astype(np.int_)
    return (violation, beta, uav_after, forced, e_uav, h_uav, w_uav, unpaid_sum, u_before,
            u_after, n_violations, u_t1)


def _uav_books_single(state, plan, cfg, k):
    """``_uav_books`` for one environment in Python floats (U numbers: a numpy call costs more
    than the arithmetic), the same operations in the same order; the sums over the UAVs in
    numpy's order (``_sum_like_numpy``). Returns the (1, U) arrays and the sums as numbers."""
    T = k.slot_length.item()
    cpu_power, cpu_energy = k.uav_cpu_power.item(), k.uav_cpu_energy.item()
    capacity = k.uav_capacity.item()
    flight = plan.flight_power[0].tolist()
    energy = state.uav_energy[0].tolist()
    requested = plan.beta[0].tolist()
    violation = [b == 1 and e < T * (f + cpu_power) for b, e, f in zip(requested, energy, flight)]
    beta = [0 if v else b for b, v in zip(requested, violation)]
    serving = [float(b) for b in beta]
    if all(beta):                      # nobody charges: no laser harvest to compute
        harvest = [0.0] * len(beta)
    else:
        laser = k.laser_energy.item()
        harvest = [laser * g * (1.0 - s)
                   for g, s in zip(_laser_gain_single(plan.uav_xy[0], k), serving)]
    paid, unpaid, wasted, after = [], [], [], []
    for f, s, e, h in zip(flight, serving, energy, harvest):
        demand = T * f + s * cpu_energy
        available = e + h
        p = demand if demand <= available or demand != demand else available  # np.minimum
        paid.append(p)
        unpaid.append(demand - p)
        a = available - p
        w = a - capacity
        w = w if not w < 0.0 else 0.0                                            # np.maximum
        wasted.append(w)
        after.append(a - w)
    violated = [float(v) for v in violation]
    sums = [_sum_like_numpy(row) for row in (paid, harvest, wasted, unpaid, energy, after,
                                             violated, serving)]
    sums[6], sums[7] = int(sums[6]), int(sums[7])
    return (np.array([violation]), np.array([beta], dtype=np.int8), np.array([after]),
            any(violation), sums)


def _laser_gain_single(uav_xy, k):
    """laser_gain of one environment's (U, 2) positions as a list: the distances in Python
    floats (sqrt is exact), the exponential by numpy as in ``laser_gain`` (math.exp may
    round differently)."""
    lx, ly = k.laser_xy.tolist()
    dz2 = k.laser_dz2.item()
    d = [math.sqrt(((x - lx) * (x - lx) + (y - ly) * (y - ly)) + dz2)
         for x, y in uav_xy.tolist()]
    g_theta, size, div = (k.laser_g_theta.item(), k.laser_beam_size.item(),
                          k.laser_divergence.item())
    exp = np.exp(k.laser_neg_attenuation * np.array(d)).tolist()
    return [g_theta * e / ((size + div * x) * (size + div * x)) for e, x in zip(exp, d)]


def _sum_like_numpy(values: list) -> float:
    """sum(values) rounded exactly as ``np.add.reduce`` rounds a contiguous float64 row: +0.0
    plus the pairwise sum (in order below 8 terms, 8 accumulators up to 128, halves beyond)."""
    return 0.0 + _pairwise_sum(values)


def _pairwise_sum(values: list) -> float:
    n = len(values)
    if n < 8:
        res = 0.0
        for v in values:
            res += v
        return res
    if n <= 128:
        r = values[:8]
        i = 8
        end = n - n % 8
        while i < end:
            r = [a + b for a, b in zip(r, values[i:i + 8])]
            i += 8
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for v in values[i:]:
            res += v
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise_sum(values[:n2]) + _pairwise_sum(values[n2:])


def _device_books(state, plan, devices, k, rate, tx, single, violation, beta, uav_after,
                  e_uav, h_uav, w_uav, unpaid_sum, u_before, u_after, n_violations, u_t1):
    """The devices' side of account_slot and the record (see there); ``single``: one
    environment whose UAV sums are numbers, and so are the totals."""
    T = k.slot_length
    n, n_uav = beta.shape

    # Devices, both phases at once on a leading phase axis: off[p] where the device offloads in
    # phase p, which lasts dur[p] (tau T, then (1 - tau) T); local computing runs in both.
    # The per-device, per-phase quantities that are summed are rows of one block: their phase
    # totals are one addition and their sums over the devices one reduction.
    alpha = np.asarray(devices.alpha, dtype=np.int8)
    tau = np.asarray(devices.tau, dtype=float)
    m = alpha.shape[1]
    off = alpha == _PHASE_OFFLOADER
    offloading = off.astype(float)
    dur = np.empty((2, n, m))
    dur[0] = (tau * T)[:, None]
    dur[1] = ((_ONE - tau) * T)[:, None]
    consume = (k.device_cpu_power[bool(devices.local)] + tx * offloading) * dur   # demand, J
    block = np.empty((5, 2, n, m))
    bits_local, bits_off, used, harvest, lost = block
    np.multiply(np.where(off, _ZERO, plan.harvest_power), dur, out=harvest)

    # Energy causality, phase by phase (phase 2 starts from phase 1's battery): a device short of
    # energy runs the phase's activities at the fraction it can pay for.
    available = np.empty((2, n, m))
    energy = state.device_energy
    for p in range(2):
        np.add(energy, harvest[p], out=available[p])
        np.minimum(consume[p], available[p], out=used[p])
        after = available[p] - used[p]   # >= 0: never uses more than is available
        np.maximum(after - k.device_capacity, _ZERO, out=lost[p])
        energy = after - lost[p]
    frac = np.empty((2, n, m))
    frac.fill(1.0)
    np.divide(available, consume, out=frac, where=consume > available)
    np.multiply(frac * k.device_cpu_rate[bool(devices.local)], dur, out=bits_local)
    np.multiply(frac * rate * dur, offloading, out=bits_off)

    dev_rows = np.empty((10, n, m))
    np.add(block[:, 0], block[:, 1], out=dev_rows[:5])   # phase 1 + phase 2
    dev_rows[5] = state.device_energy
    dev_rows[6] = energy
    short = consume - available > SHORTFALL_TOLERANCE_J
    np.logical_or(short[0], short[1], out=dev_rows[7])   # short of energy in some phase
    dev_rows[8] = alpha
    minor = frac < _ONE                                  # any deficit, rounding included
    np.greater(np.logical_or(minor[0], minor[1]), dev_rows[7], out=dev_rows[9])
    dev_sums = np.add.reduce(dev_rows, axis=-1)
    if single:
        return _record_single(state.slot, dev_sums[:, 0].tolist(), m, n_uav, tau, violation,
                              beta, plan.uav_xy, device_energy=energy, uav_energy=uav_after,
                              uav_sums=(e_uav, h_uav, w_uav, unpaid_sum, u_before, u_after,
                                        n_violations, u_t1))
    b_l, b_o, e_dev, h_dev, w_dev, e_before, e_after = dev_sums[:7]
    n_short, n_t1, n_short_rounding = dev_sums[7:].astype(np.int_)  # exact: sums of 0/1

    total_e = e_dev + e_uav
    bits = b_l + b_o
    efficiency = np.zeros(n)
    np.divide(bits, total_e, out=efficiency, where=total_e > _ZERO)
    lhs = e_before + u_before + h_dev + h_uav
    rhs = e_after + u_after + total_e + w_dev + w_uav
    audit = np.abs(lhs - rhs) / np.maximum(np.abs(lhs), 1e-12)

    record = SlotRecord(
        slot=state.slot, bits_local=b_l, bits_offloaded=b_o, bits=bits,
        energy_devices=e_dev, energy_uavs=e_uav, energy=total_e, efficiency=efficiency,
        harvested_devices=h_dev, harvested_uavs=h_uav, wasted_devices=w_dev, wasted_uavs=w_uav,
        uav_violation=violation, uav_violations=n_violations,
        uav_unpaid=unpaid_sum, device_shortfalls=n_short,
        device_shortfalls_rounding=n_short_rounding,
        tau=tau.copy(), n_type1_devices=n_t1, n_type2_devices=m - n_t1,
        n_type1_uavs=u_t1, n_type2_uavs=n_uav - u_t1, audit_error=audit,
        beta=beta, uav_xy=plan.uav_xy)
    return record, energy, uav_after


def _record_single(slot, dev_sums, m, n_uav, tau, violation, beta, uav_xy, *, device_energy,
                   uav_energy, uav_sums):
    """The totals and the SlotRecord of one environment in Python floats: the operations of
    the batched code in its order; the (1,) fields are slices of one array per dtype."""
    b_l, b_o, e_dev, h_dev, w_dev, e_before, e_after, n_short, n_t1, n_short_r = dev_sums
    e_uav, h_uav, w_uav, unpaid, u_before, u_after, n_violations, u_t1 = uav_sums
    total_e = e_dev + e_uav
    bits = b_l + b_o
    efficiency = bits / total_e if total_e > 0.0 else 0.0
    lhs = e_before + u_before + h_dev + h_uav
    rhs = e_after + u_after + total_e + w_dev + w_uav
    scale = abs(lhs)
    audit = abs(lhs - rhs) / (scale if scale >= 1e-12 or scale != scale else 1e-12)
    f = np.array((b_l, b_o, bits, e_dev, e_uav, total_e, efficiency, h_dev, h_uav, w_dev,
                  w_uav, unpaid, tau.item(), audit))
    n_t1, n_u1 = int(n_t1), u_t1
    i = np.array((n_violations, int(n_short), int(n_short_r), n_t1, m - n_t1, n_u1,
                  n_uav - n_u1), dtype=np.int_)
    record = SlotRecord(
        slot=slot, bits_local=f[0:1], bits_offloaded=f[1:2], bits=f[2:3],
        energy_devices=f[3:4], energy_uavs=f[4:5], energy=f[5:6], efficiency=f[6:7],
        harvested_devices=f[7:8], harvested_uavs=f[8:9], wasted_devices=f[9:10],
        wasted_uavs=f[10:11], uav_violation=violation, uav_violations=i[0:1],
        uav_unpaid=f[11:12], device_shortfalls=i[1:2], device_shortfalls_rounding=i[2:3],
        tau=f[12:13], n_type1_devices=i[3:4], n_type2_devices=i[4:5], n_type1_uavs=i[5:6],
        n_type2_uavs=i[6:7], audit_error=f[13:14], beta=beta, uav_xy=uav_xy)
    return record, device_energy, uav_energy


# --------------------------------------------------------------------------------------------
# Manhattan mobility (model.md section 1)
# --------------------------------------------------------------------------------------------

def _draws(rngs, m):
    """One (2, M) block of uniforms per environment, speed and turn, from the env's own stream."""
    u = np.empty((len(rngs), 2, m))
    for r, block in zip(rngs, u):
        r.random(out=block)
    return u


def move_devices(xy, heading, cfg: WpmecConfig, rngs):
    """Advance every device along its street; turn at an intersection; stay on the grid.

    At most one intersection is crossed per slot (config requires speed_max * T < spacing). At an
    intersection: straight p, left (1-p)/2, right (1-p)/2, among the headings that stay inside
    the area (renormalised); along the border when straight leads out; back only if nothing else.
    """
    k = _derived(cfg)
    u = _draws(rngs, xy.shape[1])
    dist = (k.speed_min + k.speed_span * u[:, 0]) * k.slot_length
    h = heading.astype(np.intp)                 # indexes the heading tables
    planar = xy.transpose(2, 0, 1).copy()        # contiguous x and y
    s = np.where(_HEADING_ALONG_X.take(h), planar[0], planar[1])   # position along the street
    # The next intersection ahead: the next multiple of the spacing in the walking direction.
    # (Walking towards 0 it comes out as -0.0 rather than 0.0 for the intersection at 0; that
    # zero only ever gets non-negative steps added to it, so positions are unaffected.)
    nxt = np.floor(_HEADING_SIGN.take(h) * (s / k.street_spacing) + 1e-9)
    nxt += _ONE
    nxt *= k.signed_spacing.take(h)
    to_int = np.abs(nxt - s)
    passes = dist >= to_int

    # Everyone walks straight on (the other coordinate gets + 0.0); the few devices that reach
    # an intersection this slot are redone below, on flat indices into C-ordered arrays.
    out = np.empty(xy.shape)
    np.add(xy, _HEADING_XY.take(h, axis=0) * dist[..., None], out=out)
    new_heading = np.array(heading, dtype=np.int8, order="C")
    hit = passes.ravel().nonzero()[0]
    if hit.size:
        hh = h.ravel().take(hit)
        # The intersection: the walking coordinate becomes the intersection's, the other stays.
        point = np.where(_HEADING_AXIS_MASK.take(hh, axis=0), nxt.ravel().take(hit)[:, None],
                         xy.reshape(-1, 2).take(hit, axis=0))
        remaining = (dist - to_int).ravel().take(hit)
        # The headings open there (bit d: heading d stays inside the area), then the turn: the
        # heading of the outcome the draw falls into, 3 outcomes per code.
        open_bits = np.concatenate([point < k.inner_side, point > 1e-9], axis=1)
        code = hh * 16 + open_bits @ _ALLOWED_BITS
        u_turn = u[:, 1].ravel().take(hit)
        outcome = code * 3
        outcome += u_turn >= k.turn_thresholds[0].take(code)
        outcome += u_turn >= k.turn_thresholds[1].take(code)
        turned = k.turn_heading.take(outcome)
        out.reshape(-1, 2)[hit] = point + _HEADING_XY.take(turned, axis=0) * remaining[:, None]
        new_heading.reshape(-1)[hit] = turned
    return _clip_to_area(out, k.area_side), new_heading


# --------------------------------------------------------------------------------------------
# Initial state (model.md section 1)
# --------------------------------------------------------------------------------------------

def initial_state(cfg: WpmecConfig, seeds: list[int]) -> tuple[WorldState, list]:
    """Draw the scenario of every seed; return the state and one Generator per environment."""
    w = cfg.world
    m, n_u, n_ap = w.num_devices, w.num_uavs, w.num_aps
    n_streets = int(round(w.area_side / w.street_spacing)) + 1
    rngs = [np.random.default_rng(int(s)) for s in seeds]
    ap, dxy, head, de, uxy, ue = [], [], [], [], [], []
    for r in rngs:
        ap_xy = r.random((n_ap, 2)) * w.area_side
        ap.append(np.concatenate([ap_xy, np.full((n_ap, 1), w.ap_height)], axis=1))
        horizontal = r.random(m) < 0.5
        street = r.integers(0, n_streets, m) * w.street_spacing
        along = r.random(m) * w.area_side
        dxy.append(np.stack([np.where(horizontal, along, street),
                             np.where(horizontal, street, along)], axis=1))
        forward = r.random(m) < 0.5
        h = np.where(horizontal, np.where(forward, 0, 2), np.where(forward, 1, 3))
        # A device at the very end of its street faces inward.
        h = np.where((along >= w.area_side) & (h < 2), h + 2, h)
        h = np.where((along <= 0) & (h >= 2), h - 2, h)
        head.append(h.astype(np.int8))
        de.append(r.random(m) * cfg.device.battery_capacity)
        uxy.append(r.random((n_u, 2)) * w.area_side)
        lo, hi = cfg.uav.initial_energy_min, cfg.uav.initial_energy_max
        ue.append((lo + (hi - lo) * r.random(n_u)) * cfg.uav.battery_capacity)
    device_xy = np.stack(dxy)
    ap_xyz = np.stack(ap)
    state = WorldState(slot=0, device_xy=device_xy, device_heading=np.stack(head),
                       device_energy=np.stack(de), ap_gain=ap_gain(device_xy, ap_xyz, cfg),
                       uav_xy=np.stack(uxy), uav_energy=np.stack(ue),
                       uav_beta=np.ones((len(seeds), n_u), dtype=np.int8), ap_xyz=ap_xyz)
    return state, rngs


def alpha_threshold(device: DeviceConfig, slot_length: float, local: bool = True) -> float:
    """Theta_s of (13) in J: a device is type-1 (alpha* = 1) iff its residual energy E exceeds
    Theta_s = (k f^3 + P) T, the energy of a whole slot of local computing and transmitting at
    the configured P_m (not the per-slot tx_power, which is 0 without a target UAV); offloading
    only (``local=False``, OO): Theta_s = P T. The one formula of Theta_s (threshold_alpha and
    ``device_scheduling`` use it)."""
    p_loc = float(device.energy_coefficient) * float(device.cpu_frequency) ** 3 if local else 0.0
    return (p_loc + float(device.tx_power)) * float(slot_length)


def threshold_alpha(energy, cfg: WpmecConfig, local: bool = True):
    """alpha* = 1 iff E > Theta_s (13, ``alpha_threshold``) — also the simulator's fallback."""
    return (energy > _derived(cfg).alpha_threshold[bool(local)]).astype(np.int8)
